"""Point clouds in PCL's PCD files (``.pcd``, format v0.7 and older headers without a
VIEWPOINT), each one capture seen from one origin.

The header names the fields (``FIELDS``, with ``SIZE`` in bytes, ``TYPE`` I/U/F and
``COUNT`` per field; missing ones default to PCL's 4, F and 1), the cloud's ``WIDTH`` and
``HEIGHT`` (organized clouds, e.g. 640x480 depth-camera frames, have HEIGHT > 1),
``VIEWPOINT tx ty tz qw qx qy qz`` and ``POINTS``, and ends with ``DATA ascii``, ``binary``
(points one after another) or ``binary_compressed`` (uint32 compressed size, uint32
uncompressed size, then LZF data that decodes to field after field: every point's first
field, then every point's second, ...; ``_`` padding fields are not stored there).

Read: ``x y z`` (any numeric type, COUNT 1) and, as the colour, ``rgb`` (packed float32 or
uint32 ``0x00RRGGBB``) or ``rgba`` (uint32 ``0xAARRGGBB``); every other field is skipped.
Points with a non-finite coordinate (PCL's NaN: the sensor had no return) are left out. The
points are taken as given (world frame) and the sensor origin is VIEWPOINT's translation,
unless an origin is given; without a VIEWPOINT it is (0, 0, 0), as PCL reads such files.
Every size the header declares is checked against the file's length before anything is
allocated.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Optional

import numpy as np

from octofuse._support.validate import as_vector3
from octofuse.captures import CaptureError, PointCloud, read_capture_bytes
from octofuse.datasets.registry import Dataloader
from octofuse.io import lzf

#: PCL's field types: TYPE letter -> numpy kind, and the sizes each may have
_KINDS = {"F": ("f", (4, 8)), "I": ("i", (1, 2, 4, 8)), "U": ("u", (1, 2, 4, 8))}
DATA_KINDS = ("ascii", "binary", "binary_compressed")
COLOR_FIELDS = ("rgb", "rgba")  # the first present is the colour
_KEYWORDS = ("VERSION", "FIELDS", "COLUMNS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT",
             "VIEWPOINT", "POINTS", "DATA")
_WHOLE_NUMBER = re.compile(rb"\d{1,20}")  # header numbers (no 5000-digit int() to fail)


@dataclass(frozen=True)
class PcdField:
    name: str
    size: int
    type: str
    count: int

    @property
    def dtype(self) -> np.dtype:
        return np.dtype(f"<{_KINDS[self.type][0]}{self.size}")

    @property
    def nbytes(self) -> int:  #: bytes per point
        return self.size * self.count


@dataclass(frozen=True)
class PcdHeader:
    fields: tuple
    width: int
    height: int
    points: int
    viewpoint: Optional[tuple]  #: (tx, ty, tz, qw, qx, qy, qz), None in older headers
    data: str  #: ascii, binary or binary_compressed
    body_start: int  #: offset of the data in the file

    @property
    def point_bytes(self) -> int:
        return sum(f.nbytes for f in self.fields)


@dataclass
class PcdCloud:
    """What a PCD file holds, as octofuse reads it."""

    points: np.ndarray  #: (M, 3) float64, the points with finite coordinates
    colors: Optional[np.ndarray]  #: (M, 3) uint8 from rgb/rgba, or None
    header: PcdHeader
    nonfinite: int  #: points left out for a non-finite coordinate (no return)


def _shown(text: bytes) -> str:
    s = text.strip()[:60].decode("ascii", "backslashreplace")
    return "'" + "".join(c if c.isprintable() else f"\\x{ord(c):02x}" for c in s) + "'"


def _whole_numbers(words: list, what: str, path: Path, line: bytes) -> list:
    if not all(_WHOLE_NUMBER.fullmatch(w) for w in words):
        raise CaptureError(f"{path}: PCD {what}: expected whole numbers (up to 20 digits), "
                           f"got {_shown(line)}")
    return [int(w) for w in words]


def parse_header(data: bytes, path: Path) -> PcdHeader:
    """The header of the PCD file ``data`` (its bytes), or CaptureError naming ``path``."""
    entries: dict = {}
    pos = 0
    while True:
        if pos >= len(data):
            raise CaptureError(f"{path}: not a PCD file, or a truncated header (no DATA line)")
        end = data.find(b"\n", pos)
        end = len(data) if end < 0 else end
        line, pos = data[pos:end], min(end + 1, len(data))
        words = line.split()
        if not words or words[0].startswith(b"#"):
            continue
        key = words[0].decode("ascii", "replace")
        if key not in _KEYWORDS:
            what = "not a PCD file" if not entries else "bad PCD header line"
            raise CaptureError(f"{path}: {what} {_shown(line)}")
        key = "FIELDS" if key == "COLUMNS" else key
        if key in entries:
            raise CaptureError(f"{path}: the PCD header has two {key} lines")
        entries[key] = (words[1:], line)
        if key == "DATA":
            break
    if "FIELDS" not in entries or not entries["FIELDS"][0]:
        raise CaptureError(f"{path}: the PCD header names no FIELDS")
    try:
        names = [w.decode("ascii") for w in entries["FIELDS"][0]]
    except UnicodeDecodeError:
        raise CaptureError(f"{path}: bad PCD FIELDS line {_shown(entries['FIELDS'][1])}") from None
    n = len(names)
    named = [x for x in names if x != "_"]
    if len(set(named)) != len(named):
        raise CaptureError(f"{path}: the PCD header repeats a field name ({' '.join(names)})")
    columns = {}
    for key, default in (("SIZE", [b"4"] * n), ("TYPE", [b"F"] * n), ("COUNT", [b"1"] * n)):
        words, line = entries.get(key, (default, b""))
        if len(words) != n:
            raise CaptureError(f"{path}: PCD {key} has {len(words)} entries for {n} FIELDS")
        columns[key] = words
    sizes = _whole_numbers(columns["SIZE"], "SIZE", path, entries.get("SIZE", (0, b""))[1])
    counts = _whole_numbers(columns["COUNT"], "COUNT", path,
                            entries.get("COUNT", (0, b""))[1])
    fields = []
    for name, size, word, count in zip(names, sizes, columns["TYPE"], counts):
        kind = word.decode("ascii", "replace")
        if kind not in _KINDS or size not in _KINDS[kind][1]:
            raise CaptureError(f"{path}: PCD field {name} has TYPE {_shown(word)} SIZE {size}; "
                               "known: F 4/8, I and U 1/2/4/8")
        if count < 1:
            raise CaptureError(f"{path}: PCD field {name} has COUNT {count}, expected >= 1")
        fields.append(PcdField(name, size, kind, count))
    by_name = {f.name: f for f in fields}
    for axis in "xyz":
        if axis not in by_name:
            raise CaptureError(f"{path}: the PCD file has no {axis} field (FIELDS "
                               f"{' '.join(names)[:80]})")
        if by_name[axis].count != 1:
            raise CaptureError(f"{path}: PCD field {axis} has COUNT {by_name[axis].count}, "
                               "expected 1")
    for name in COLOR_FIELDS:
        f = by_name.get(name)
        if f is not None and (f.size, f.count) != (4, 1):
            raise CaptureError(f"{path}: PCD field {name} has SIZE {f.size} COUNT {f.count}; "
                               "a packed colour is SIZE 4 COUNT 1")

    def number(key):
        words, line = entries[key]
        if len(words) != 1:
            raise CaptureError(f"{path}: bad PCD header line {_shown(line)}")
        return _whole_numbers(words, key, path, line)[0]

    width = number("WIDTH") if "WIDTH" in entries else None
    height = number("HEIGHT") if "HEIGHT" in entries else None
    points = number("POINTS") if "POINTS" in entries else None
    # PCL's rules for older headers: no WIDTH and no HEIGHT is POINTS x 1; no HEIGHT is 1
    if width is None and height is None:
        if points is None:
            raise CaptureError(f"{path}: the PCD header gives neither WIDTH/HEIGHT nor POINTS")
        width, height = points, 1
    elif width is None:
        raise CaptureError(f"{path}: the PCD header gives HEIGHT but no WIDTH")
    height = 1 if height is None else height
    if points is None:
        points = width * height
    if width * height != points:
        raise CaptureError(f"{path}: PCD WIDTH {width} x HEIGHT {height} is not POINTS {points}")
    viewpoint = None
    if "VIEWPOINT" in entries:
        words, line = entries["VIEWPOINT"]
        try:
            viewpoint = tuple(float(w) for w in words)
        except ValueError:
            viewpoint = ()
        if len(viewpoint) != 7 or not all(np.isfinite(viewpoint)):
            raise CaptureError(f"{path}: PCD VIEWPOINT must be 7 finite numbers tx ty tz qw qx "
                               f"qy qz, got {_shown(line)}")
    words, line = entries["DATA"]
    kind = words[0].decode("ascii", "replace").lower() if len(words) == 1 else ""
    if kind not in DATA_KINDS:
        raise CaptureError(f"{path}: unknown PCD DATA {_shown(line)} (known: "
                           f"{', '.join(DATA_KINDS)})")
    return PcdHeader(tuple(fields), width, height, points, viewpoint, kind, pos)


def _binary_columns(data: bytes, h: PcdHeader, path: Path, want: list) -> dict:
    """name -> values of the fields in ``want``, from ``DATA binary``: points one after
    another, every field in place (``_`` padding included)."""
    need = h.points * h.point_bytes
    have = max(len(data) - h.body_start, 0)
    if need > have:  # PCL pads its files with zeros past the data: more is fine
        raise CaptureError(f"{path}: truncated PCD data ({have} of {need} bytes for "
                           f"{h.points} points of {h.point_bytes} bytes)")
    rows = np.frombuffer(data, np.dtype({
        "names": [f"f{i}" for i in range(len(h.fields))],
        "formats": [(f.dtype, (f.count,)) if f.count > 1 else f.dtype for f in h.fields]}),
        h.points, h.body_start)
    index = {f.name: i for i, f in enumerate(h.fields)}
    return {name: rows[f"f{index[name]}"] for name in want}


def _compressed_columns(data: bytes, h: PcdHeader, path: Path, want: list) -> dict:
    """The same from ``DATA binary_compressed``: two uint32 sizes, then LZF data decoding
    to one block per stored field (``_`` padding fields are not stored)."""
    start = h.body_start
    if len(data) < start + 8:
        raise CaptureError(f"{path}: truncated PCD data (no compressed and uncompressed sizes)")
    compressed, uncompressed = np.frombuffer(data, "<u4", 2, start).tolist()
    stored = [f for f in h.fields if f.name != "_"]
    expected = h.points * sum(f.nbytes for f in stored)
    if uncompressed != expected:
        raise CaptureError(f"{path}: the compressed PCD data says it holds {uncompressed} bytes; "
                           f"{h.points} points of its fields take {expected}")
    if compressed > len(data) - start - 8:
        raise CaptureError(f"{path}: truncated PCD data ({len(data) - start - 8} of "
                           f"{compressed} compressed bytes)")
    try:
        raw = lzf.decompress(data[start + 8:start + 8 + compressed], expected)
    except lzf.LzfError as e:
        raise CaptureError(f"{path}: bad compressed PCD data: {e}") from None
    out, offset = {}, 0
    for f in stored:
        if f.name in want:
            values = np.frombuffer(raw, f.dtype, h.points * f.count, offset)
            out[f.name] = values.reshape(h.points, f.count) if f.count > 1 else values
        offset += h.points * f.nbytes
    return out


def _ascii_columns(data: bytes, h: PcdHeader, path: Path, want: list) -> dict:
    """The same from ``DATA ascii``: one line per point, each field's COUNT values."""
    per_line = sum(f.count for f in h.fields)
    body = data[h.body_start:]
    # the lines' shapes are checked before anything is split: a header that lies about
    # POINTS is an error, not a huge allocation
    counts = _values_per_line(body)
    if len(counts) != h.points:
        more = "more" if len(counts) > h.points else "fewer"
        raise CaptureError(f"{path}: the PCD data has {len(counts)} point lines, {more} than "
                           f"POINTS {h.points}")
    bad = np.flatnonzero(counts != per_line)
    if bad.size:
        raise CaptureError(f"{path}: PCD point {bad[0] + 1} has {counts[bad[0]]} values, its "
                           f"fields take {per_line}")
    words = body.split()  # as many as counted: the same whitespace
    try:
        values = np.array(list(map(float, words)), np.float64)
    except ValueError:
        word = next(w for w in words if not _is_number(w))
        raise CaptureError(f"{path}: the PCD data holds {_shown(word)}, not a number") from None
    table = values.reshape(h.points, per_line)
    out, column = {}, 0
    for f in h.fields:
        if f.name in COLOR_FIELDS and f.name in want:
            out[f.name] = _ascii_color(table[:, column], words[column::per_line], f, path)
        elif f.name in want:  # a float32 field's text is read as float32, as its binary twin
            with np.errstate(over="ignore"):  # beyond float32: inf, left out
                out[f.name] = table[:, column].astype(f.dtype) if f.type == "F" else \
                    table[:, column]
        column += f.count
    return out


_WHITESPACE = np.zeros(256, bool)
_WHITESPACE[list(b" \t\n\r\x0b\x0c")] = True  # what bytes.split() splits on


def _values_per_line(body: bytes) -> np.ndarray:
    """How many whitespace-separated values each non-empty line of ``body`` holds."""
    b = np.frombuffer(body, np.uint8)
    space = _WHITESPACE[b]
    starts = ~space
    starts[1:] &= space[:-1]
    lines = np.searchsorted(np.flatnonzero(b == ord("\n")), np.flatnonzero(starts))
    counts = np.bincount(lines)
    return counts[counts > 0]


def _is_number(word: bytes) -> bool:
    try:
        float(word)
        return True
    except ValueError:
        return False


def _ascii_color(values: np.ndarray, words: list, f: PcdField, path: Path) -> np.ndarray:
    """Packed colours as text, as uint32: a whole number is the packed value itself (PCL
    writes rgb so, whatever its TYPE); other numbers are float32s whose bits pack it."""
    whole = np.array([w.isdigit() for w in words], bool)
    if np.any(values[whole] > 0xFFFFFFFF):
        raise CaptureError(f"{path}: PCD field {f.name} holds a value above 0xFFFFFFFF")
    packed = np.zeros(len(values), np.uint32)
    packed[whole] = values[whole]
    with np.errstate(over="ignore", invalid="ignore"):  # out of float32's range: inf bits
        packed[~whole] = values[~whole].astype(np.float32).view(np.uint32)
    return packed


def read_pcd(path: str | os.PathLike) -> PcdCloud:
    """The points (finite ones) and colours of a ``.pcd`` file, or CaptureError naming it."""
    p = Path(path)
    data = read_capture_bytes(p)
    h = parse_header(data, p)
    names = {f.name for f in h.fields}
    color = next((c for c in COLOR_FIELDS if c in names), None)
    want = ["x", "y", "z"] + ([color] if color else [])
    read = {"ascii": _ascii_columns, "binary": _binary_columns,
            "binary_compressed": _compressed_columns}[h.data]
    columns = read(data, h, p, want)
    with np.errstate(invalid="ignore"):  # a signalling NaN becomes a quiet one, left out
        xyz = np.stack([np.asarray(columns[a], np.float64) for a in "xyz"], -1)
    finite = np.all(np.isfinite(xyz), axis=1)
    colors = None
    if color:
        packed = np.ascontiguousarray(columns[color]).view("<u4")[finite]
        colors = np.stack([(packed >> 16) & 255, (packed >> 8) & 255, packed & 255],
                          -1).astype(np.uint8)
    return PcdCloud(np.ascontiguousarray(xyz[finite]), colors, h, int((~finite).sum()))


class PcdFile:
    """The one capture of a ``.pcd`` file: its cloud seen from the VIEWPOINT's translation,
    or from ``origin`` (x, y, z) if given; ``notes`` say where the origin came from."""

    def __init__(self, path: str | os.PathLike, origin=None) -> None:
        self.path = Path(path)
        cloud = read_pcd(self.path)
        self.header = h = cloud.header
        self.notes: list = []
        viewpoint = None if h.viewpoint is None else np.array(h.viewpoint[:3])
        if origin is not None:
            origin = as_vector3(origin, "origin")
            if viewpoint is not None and not np.array_equal(origin, viewpoint):
                self.notes.append(f"sensor origin {_xyz(origin)} as given, not its VIEWPOINT's "
                                  f"{_xyz(viewpoint)}")
        elif viewpoint is not None:
            origin = viewpoint
            rotated = h.viewpoint[3:] != (1.0, 0.0, 0.0, 0.0)
            unset = not rotated and not origin.any()  # what PCL writes when nobody set it
            self.notes.append(f"sensor origin {_xyz(origin)} from its VIEWPOINT"
                              + (" (PCL's default, often left unset: --origin X Y Z sets it)"
                                 if unset else "")
                              + "; the points are taken as given (world frame)"
                              + (", the VIEWPOINT's rotation is not applied" if rotated else ""))
        else:
            origin = np.zeros(3)
            self.notes.append("no VIEWPOINT (an older PCD header): sensor origin (0, 0, 0), as "
                              "PCL reads it; --origin X Y Z sets it")
        if cloud.nonfinite:
            self.notes.append(f"{cloud.nonfinite} of {h.points} points have no return (NaN) "
                              "and are left out")
        self.cloud = PointCloud(cloud.points, origin, colors=cloud.colors)

    def __len__(self) -> int:
        return 1

    def __iter__(self) -> Iterator[PointCloud]:
        yield self.cloud


def _xyz(v) -> str:
    return "(" + ", ".join(f"{float(c):g}" for c in v) + ")"


def detect(path: Path) -> bool:
    return path.is_file() and path.suffix.lower() == ".pcd"


DATALOADER = Dataloader("pcd", "a PCL point cloud (ascii, binary or binary_compressed)",
                        "a .pcd file; its origin from VIEWPOINT or --origin X Y Z",
                        detect, PcdFile, ("origin",))
