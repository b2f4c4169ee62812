"""OctoMap's plain text scan logs, as ``log2graph`` reads them (and ``graph2tree`` then
builds a tree from), plain or compressed (``.bz2``, ``.gz``)::

    NODE x y z roll pitch yaw
    x y z
    x y z
    ...
    NODE x y z roll pitch yaw
    ...

Each ``NODE`` line starts a scan at that pose (metres; radians, OctoMap's roll about x,
pitch about y, yaw about z); the point lines after it are the scan's points in the
sensor's frame (fields beyond three are ignored). Lines that are empty or start with ``#``
are skipped, and so, as log2graph does, are lines that start with a space (said in a
note). A file with no ``NODE`` line is one point cloud seen from the origin, as OctoMap's
viewer opens a ``.dat`` point file (and as log2graph reads it after a line
``NODE 0 0 0 0 0 0``).

Numbers are read as log2graph reads them, straight to float32 (correctly rounded), and the
poses go through OctoMap's float32 arithmetic (:mod:`.octomap_graph`), so a log gives the
tree that log2graph and graph2tree give.
"""

from __future__ import annotations

import bz2
import gzip
import math
import os
import re
import zlib
from fractions import Fraction
from pathlib import Path
from typing import BinaryIO, Iterator

import numpy as np

from octofuse.captures import CaptureError, PointCloud
from octofuse.datasets.octomap_graph import graph2tree_scan, octomath_quaternion
from octofuse.datasets.registry import Dataloader

#: The most text a compressed log may decompress to (a small file can claim far more).
MAX_DECOMPRESSED_BYTES = 4 << 30
SUFFIXES = (".dat", ".log")  # a log without NODE lines is recognised with these only
COMPRESSED = {b"BZh": bz2.open, b"\x1f\x8b": gzip.open}
# a decimal number as C++ streams read one (no inf, nan, hex or digit separators)
_NUMBER = rb"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"
_POINT_LINE = re.compile(rb"[ \t\r\v\f]*(%s)[ \t\r\v\f]+(%s)[ \t\r\v\f]+(%s)(?:[ \t\r\v\f].*)?"
                         % (_NUMBER, _NUMBER, _NUMBER), re.DOTALL)
_NODE_LINE = re.compile(rb"NODE\S*" + rb"[ \t\r\v\f]+(%s)" % _NUMBER * 6
                        + rb"(?:[ \t\r\v\f].*)?", re.DOTALL)
_BATCH = 1 << 16  # point lines parsed at a time
_CHUNK_BYTES = 1 << 20  # read at a time; also the longest line read


def to_float32(tokens: list[bytes]) -> np.ndarray:
    """Decimal numbers to float32 correctly rounded (as C's strtof), not twice rounded
    through float64: a float64 lying exactly halfway between two float32 is decided by the
    exact decimal."""
    d = np.array([float(t) for t in tokens], dtype=np.float64)
    with np.errstate(over="ignore"):
        f = d.astype(np.float32)
    inexact = np.flatnonzero(np.isfinite(f) & (f.astype(np.float64) != d))
    if inexact.size:
        towards = np.where(d[inexact] > f[inexact], np.float32(np.inf), np.float32(-np.inf))
        other = np.nextafter(f[inexact], towards)
        middle = (f[inexact].astype(np.float64) + other.astype(np.float64)) / 2
        for k in np.flatnonzero(middle == d[inexact]):  # halfway: the exact decimal decides
            i, exact = inexact[k], Fraction(tokens[inexact[k]].decode())
            if abs(exact - Fraction(float(other[k]))) < abs(exact - Fraction(float(f[i]))):
                f[i] = other[k]
    return f


def open_text(path: Path) -> BinaryIO:
    """The log's bytes, decompressed when it is bzip2 or gzip (by its first bytes)."""
    with open(path, "rb") as f:
        magic = f.read(3)
    for start, opener in COMPRESSED.items():
        if magic.startswith(start):
            return opener(path, "rb")
    return open(path, "rb")


def _blocks(path: Path, stream: BinaryIO) -> Iterator[bytes]:
    """The log in blocks of whole lines (each block ending with its line end; the last may
    be a line without one), at most MAX_DECOMPRESSED_BYTES in all."""
    total, rest = 0, b""
    try:
        while True:
            chunk = stream.read(_CHUNK_BYTES)
            total += len(chunk)
            if total > MAX_DECOMPRESSED_BYTES:
                raise CaptureError(f"{path}: decompresses to more than "
                                   f"{MAX_DECOMPRESSED_BYTES >> 30} GiB of text")
            if not chunk:
                if rest:
                    yield rest
                return
            data = rest + chunk
            end = data.rfind(b"\n") + 1
            rest = data[end:]
            if len(rest) > _CHUNK_BYTES:
                raise CaptureError(f"{path}: a line longer than {_CHUNK_BYTES >> 20} MiB: "
                                   "not a scan log")
            if end:
                yield data[:end]
    except (OSError, EOFError, zlib.error) as e:  # a corrupt or cut-off compressed stream
        raise CaptureError(f"{path}: cannot be decompressed ({e})") from None


# bytes of a block of point lines only: digits, signs, points, exponents, blanks
_POINT_BYTES = b"0123456789+-.eE \t\r\v\f\n"
_BLANK = np.zeros(256, bool)
_BLANK[list(b" \t\r\v\f\n")] = True


def _fields_per_line(block: bytes) -> np.ndarray:
    """How many whitespace-separated fields each line of ``block`` has."""
    chars = np.frombuffer(block, np.uint8)
    blank = _BLANK[chars]
    starts = ~blank
    starts[1:] &= blank[:-1]
    ends = np.flatnonzero(chars == ord("\n"))
    lines = len(ends) + (not block.endswith(b"\n"))
    return np.bincount(np.searchsorted(ends, np.flatnonzero(starts)), minlength=lines)


class OctomapLog:
    """The scans of an OctoMap text log as world-frame point clouds (read when opened)."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"{self.path}: no such scan log")
        self.notes: list[str] = []
        self._scans: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # points, t, q
        self._pose_now = None  # (translation, quaternion) of the scan being read
        self._tokens: list[bytes] = []  # its point numbers not yet converted
        self._parts: list[np.ndarray] = []  # its points converted
        self._first_point_line = self._space_lines = 0
        line_no, last = 0, b""
        with open_text(self.path) as stream:
            for block in _blocks(self.path, stream):
                if not self._point_block(block, line_no):
                    for k, line in enumerate(block.split(b"\n")[:block.count(b"\n")] if
                                             block.endswith(b"\n") else [block]):
                        self._line(line, line_no + k + 1)
                line_no += block.count(b"\n") + (not block.endswith(b"\n"))
                last = block
        if self._pose_now is None:
            if not self._first_point_line:
                raise CaptureError(f"{self.path}: no NODE lines and no points")
            self._pose_now = self._pose(np.zeros(6, np.float32), 0)
            self.notes.append("no NODE line: one point cloud seen from the origin (as after "
                              "a line 'NODE 0 0 0 0 0 0')")
        self._end_scan()
        if self._space_lines:
            self.notes.append(f"{self._space_lines} line(s) starting with a space skipped, "
                              "as log2graph skips them")
        if last and not last.endswith(b"\n") and last.strip() and last[:1] not in b"# ":
            self.notes.append(f"line {line_no} has no line end: read (log2graph would "
                              "leave it out)")

    def _point_block(self, block: bytes, line_no: int) -> bool:
        """Reads a block of whole lines that are all points (three numbers) or blank, at
        numpy's pace; False (nothing read) for any other block, which is read line by line."""
        if (not block.endswith(b"\n") or block.translate(None, _POINT_BYTES)
                or block.startswith(b" ") or b"\n " in block):
            return False
        fields = _fields_per_line(block)
        if not ((fields == 3) | (fields == 0)).all():
            return False
        tokens = block.split()
        try:
            points = to_float32(tokens).reshape(-1, 3)
        except ValueError:  # e.g. "1e" or "--1": the line by line reading names the line
            return False
        if points.size:
            self._first_point_line = self._first_point_line or \
                line_no + 1 + int(np.argmax(fields == 3))
            self._flush()
            self._parts.append(points)
        return True

    def _line(self, line: bytes, line_no: int) -> None:
        if line[:1] == b" " and line.strip():
            self._space_lines += 1
        if line[:1] in (b"", b"#", b" ") or not line.strip():
            return
        if line.startswith(b"NODE"):
            if self._first_point_line and self._pose_now is None:
                raise CaptureError(f"{self.path}:{self._first_point_line}: a point before "
                                   "the first NODE line")
            match = _NODE_LINE.fullmatch(line)
            if not match:
                raise CaptureError(f"{self.path}:{line_no}: not a NODE line "
                                   f"'NODE x y z roll pitch yaw': {_shown(line)}")
            if self._pose_now is not None:
                self._end_scan()
            self._pose_now = self._pose(to_float32(list(match.groups())), line_no)
            return
        match = _POINT_LINE.fullmatch(line)
        if not match:
            raise CaptureError(f"{self.path}:{line_no}: not a point 'x y z': {_shown(line)}")
        self._first_point_line = self._first_point_line or line_no
        self._tokens.extend(match.groups())
        if len(self._tokens) >= 3 * _BATCH:
            self._flush()

    def _flush(self) -> None:
        if self._tokens:
            self._parts.append(to_float32(self._tokens).reshape(-1, 3))
            self._tokens.clear()

    def _end_scan(self) -> None:
        self._flush()
        points = np.concatenate(self._parts) if self._parts else np.zeros((0, 3), np.float32)
        self._parts.clear()
        if not np.isfinite(points).all():
            bad = np.flatnonzero(~np.isfinite(points).all(axis=1))[0]
            raise CaptureError(f"{self.path}: scan {len(self._scans) + 1}'s point {bad + 1} "
                               f"is {points[bad].tolist()} in float32")
        self._scans.append((points, *self._pose_now))

    def _pose(self, values: np.ndarray, line_no: int) -> tuple[np.ndarray, np.ndarray]:
        if not np.isfinite(values).all():
            raise CaptureError(f"{self.path}:{line_no}: the NODE pose {values.tolist()} is "
                               "not finite in float32")
        # OctoMap's Pose6D(float x, y, z, double roll, pitch, yaw): float32 angles widened
        return values[:3].copy(), octomath_quaternion(*(float(v) for v in values[3:]))

    def __len__(self) -> int:
        return len(self._scans)

    def scans(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Every scan's sensor-frame points (N, 3) float32, translation and quaternion
        (u x y z) float32: the nodes log2graph writes."""
        return list(self._scans)

    def __iter__(self) -> Iterator[PointCloud]:
        for points, t, q in self._scans:
            world, origin = graph2tree_scan(points, t, q)
            if not np.isfinite(origin).all():
                raise CaptureError(f"{self.path}: a NODE pose puts its sensor at "
                                   f"{origin.tolist()}")
            yield PointCloud(world, origin.astype(np.float64))


def _shown(line: bytes) -> str:
    text = line.decode("utf-8", "replace").strip()
    return repr(text if len(text) <= 60 else text[:57] + "...")


def _first_data_line(path: Path) -> bytes:
    """The first line that is not empty, a comment or space-led, from the log's first 64 KB
    (decompressed); b"" if there is none."""
    try:
        with open_text(path) as stream:
            head = stream.read(1 << 16)
    except (OSError, EOFError, ValueError, zlib.error):
        return b""
    for line in head.split(b"\n")[:-1] if len(head) == 1 << 16 else head.split(b"\n"):
        if line[:1] not in (b"", b"#", b" ") and line.strip():
            return line
    return b""


def detect(path: Path) -> bool:
    """A file whose first data line starts with NODE (a bad NODE line is this reader's to
    explain); or a .dat/.log (also .bz2/.gz) whose first data line is three numbers (a
    laser log line has far more, or a word first)."""
    if not path.is_file():
        return False
    line = _first_data_line(path)
    if line.startswith(b"NODE"):
        return True
    name = path.name.lower()
    for suffix in (".bz2", ".gz"):
        name = name.removesuffix(suffix)
    return name.endswith(SUFFIXES) and len(line.split()) == 3 and bool(_POINT_LINE.fullmatch(line))


DATALOADER = Dataloader(
    "octomap_log", "OctoMap text scan logs (log2graph's input) and .dat point files",
    "a text file of 'NODE x y z roll pitch yaw' lines, each followed by its 'x y z' points "
    "(also .bz2/.gz); a .dat/.log of 'x y z' lines only is one cloud seen from the origin",
    detect, OctomapLog)
