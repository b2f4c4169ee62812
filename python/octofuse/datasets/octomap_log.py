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


def to_float32(tokens: list[bytes]) -> np.ndarray:
    """Decimal numbers to float32 correctly rounded (as C's strtof), not twice rounded
    through float64: a float64 lying exactly halfway between two float32 is decided by the
    exact decimal."""
    d = np.array([float(t) for t in tokens], dtype=np.float64)
    with np.errstate(over="ignore"):
        f = d.astype(np.float32)
    ties = np.flatnonzero(np.isfinite(f) & (f.astype(np.float64) != d))
    if ties.size:
        towards = np.where(d[ties] > f[ties], np.float32(np.inf), np.float32(-np.inf))
        other = np.nextafter(f[ties], towards)
        middle = (f[ties].astype(np.float64) + other.astype(np.float64)) / 2
        for k in np.flatnonzero(middle == d[ties]):
            i, exact = ties[k], Fraction(tokens[ties[k]].decode())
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


def _lines(path: Path, stream: BinaryIO) -> Iterator[bytes]:
    total = 0
    try:
        for line in stream:
            total += len(line)
            if total > MAX_DECOMPRESSED_BYTES:
                raise CaptureError(f"{path}: decompresses to more than "
                                   f"{MAX_DECOMPRESSED_BYTES >> 30} GiB of text")
            yield line
    except (OSError, EOFError, ValueError, zlib.error) as e:  # a corrupt, cut-off stream
        if isinstance(e, CaptureError):
            raise
        raise CaptureError(f"{path}: cannot be decompressed ({e})") from None


class OctomapLog:
    """The scans of an OctoMap text log as world-frame point clouds (read when opened)."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"{self.path}: no such scan log")
        self.notes: list[str] = []
        self._scans: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # points, t, q
        with open_text(self.path) as stream:
            self._read(stream)

    def _read(self, stream: BinaryIO) -> None:
        pose = None  # (translation, quaternion) of the scan being read
        batch: list[bytes] = []
        parts: list[np.ndarray] = []
        first_point_line = space_lines = 0
        line_no, last = 0, b"\n"

        def flush() -> None:
            if batch:
                parts.append(to_float32(batch).reshape(-1, 3))
                batch.clear()

        def end_scan() -> None:
            flush()
            points = np.concatenate(parts) if parts else np.zeros((0, 3), np.float32)
            parts.clear()
            if not np.isfinite(points).all():
                bad = np.flatnonzero(~np.isfinite(points).all(axis=1))[0]
                raise CaptureError(f"{self.path}: scan {len(self._scans) + 1}'s point "
                                   f"{bad + 1} is {points[bad].tolist()} in float32")
            self._scans.append((points, *pose))

        for line_no, line in enumerate(_lines(self.path, stream), 1):
            last = line
            if line.endswith(b"\n"):
                line = line[:-1]
            if line[:1] == b" " and line.strip():
                space_lines += 1
            if line[:1] in (b"", b"#", b" ") or not line.strip():
                continue
            if line.startswith(b"NODE"):
                if first_point_line and pose is None:
                    raise CaptureError(f"{self.path}:{first_point_line}: a point before the "
                                       "first NODE line")
                match = _NODE_LINE.fullmatch(line)
                if not match:
                    raise CaptureError(f"{self.path}:{line_no}: not a NODE line "
                                       f"'NODE x y z roll pitch yaw': {_shown(line)}")
                if pose is not None:
                    end_scan()
                pose = self._pose(to_float32(list(match.groups())), line_no)
                continue
            match = _POINT_LINE.fullmatch(line)
            if not match:
                raise CaptureError(f"{self.path}:{line_no}: not a point 'x y z': "
                                   f"{_shown(line)}")
            first_point_line = first_point_line or line_no
            batch.extend(match.groups())
            if len(batch) >= 3 * _BATCH:
                flush()
        if pose is None:
            if not first_point_line:
                raise CaptureError(f"{self.path}: no NODE lines and no points")
            pose = self._pose(np.zeros(6, np.float32), 0)
            self.notes.append("no NODE line: one point cloud seen from the origin (as after "
                              "a line 'NODE 0 0 0 0 0 0')")
        end_scan()
        if space_lines:
            self.notes.append(f"{space_lines} line(s) starting with a space skipped, as "
                              "log2graph skips them")
        if not last.endswith(b"\n") and last.strip() and last[:1] not in (b"#", b" "):
            self.notes.append(f"line {line_no} has no line end: read (log2graph would "
                              "leave it out)")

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
    """A file whose first data line is a NODE line (as log2graph: starts with NODE); or a .dat/.log (also .bz2/.gz) whose
    first data line is three numbers (a laser log line has far more, or a word first)."""
    if not path.is_file():
        return False
    line = _first_data_line(path)
    if line.startswith(b"NODE"):  # a bad NODE line is for this reader to explain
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
