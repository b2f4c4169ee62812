"""KITTI Velodyne scans: one ``NNNNNN.bin`` file, or a sequence of the odometry benchmark's
layout, each scan one point cloud seen from the sensor.

A scan is float32 little-endian ``x y z reflectance`` per point (16 bytes), in the sensor's
frame (x forward, y left, z up). A single file is read at the identity pose: the sensor at
the origin. A sequence is ``sequences/XX/`` holding ``velodyne/*.bin`` (numbered from 0),
``calib.txt`` (its ``Tr:`` line: the velodyne-to-camera-0 transform, 12 numbers, a 3x4 row
by row) and optionally ``times.txt`` (seconds); the poses are 3x4 camera-0 poses, one line
of 12 numbers per scan, from ``poses.txt`` inside the sequence (as SemanticKITTI ships
them), else ``poses/XX.txt`` at the dataset root, else ``poses.txt`` beside the sequence.
Each scan's pose in the world is ``inv(Tr) · P · Tr`` (KITTI's camera-0 poses moved to the
velodyne: the world is the first scan's sensor frame, z up), every matrix under
:mod:`octofuse.poses`' rule. A sequence without poses is read at the identity (said in a
note). The dataset root, ``sequences/`` (holding one sequence) and ``XX/velodyne/`` are
accepted for the sequence.

The scanner is a Velodyne HDL-64E: every ray is capped at the preset's max range, 120 m
(:data:`octofuse.sensors.HDL_64E`; a longer one clears up to it and marks nothing), as every
sensor's preset caps its rays; ``--max-range`` caps them shorter (said in a note).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Iterator, Optional

import numpy as np

from octofuse.captures import CaptureError, PointCloud
from octofuse.datasets.registry import Dataloader
from octofuse.poses import as_pose
from octofuse.sensors import HDL_64E

POINT_BYTES = 16  # float32 x, y, z, reflectance
RANGE_NOTE = (f"Velodyne HDL-64E scans: rays capped at the HDL-64E's max range, "
              f"{HDL_64E.max_range:g} m (--max-range caps them shorter)")
CALIB_KEYS = ("Tr", "Tr_velo_to_cam")  # odometry calib.txt; the object benchmark's name


def read_scan(path: str | os.PathLike) -> np.ndarray:
    """The (N, 3) float64 points of one ``.bin`` scan (reflectance dropped), or CaptureError."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as e:
        raise CaptureError(f"{p}: cannot read ({e.strerror})") from None
    if not data or len(data) % POINT_BYTES:
        raise CaptureError(f"{p}: not a KITTI velodyne scan: {len(data)} bytes is not a "
                           f"positive multiple of {POINT_BYTES} (float32 x y z reflectance)")
    with np.errstate(invalid="ignore"):  # a signalling NaN becomes a quiet one, dropped
        return np.frombuffer(data, "<f4").reshape(-1, 4)[:, :3].astype(np.float64)


def _rows(path: Path, numbers: int) -> list:
    """(line number, ``numbers`` finite floats) of every non-empty line of a text file, or
    CaptureError naming the file and line."""
    try:
        text = path.read_bytes()
    except OSError as e:
        raise CaptureError(f"{path}: cannot read ({e.strerror})") from None
    rows = []
    for line_no, line in enumerate(text.split(b"\n"), 1):
        words = line.split()
        if not words:
            continue
        try:
            values = [float(w) for w in words]
        except ValueError:
            values = []
        if len(values) != numbers or not all(math.isfinite(v) for v in values):
            raise CaptureError(f"{path}:{line_no}: expected {numbers} finite number"
                               f"{'s' if numbers > 1 else ''}, got {_shown(line)}")
        rows.append((line_no, values))
    return rows


def _shown(line: bytes) -> str:
    text = line.strip()[:60].decode("ascii", "backslashreplace")
    return "'" + "".join(c if c.isprintable() else f"\\x{ord(c):02x}" for c in text) + "'"


def _rigid(m: np.ndarray, what: str) -> np.ndarray:
    """``m`` by octofuse.poses' rule (the nearest rotation of a nearly rigid one)."""
    try:
        return as_pose(m, what)
    except ValueError as e:
        raise CaptureError(str(e)) from None


def _matrix(values: list) -> np.ndarray:
    """The 4x4 of a 3x4 given row by row."""
    m = np.eye(4)
    m[:3, :] = np.reshape(values, (3, 4))
    return m


def read_calibration(path: Path) -> np.ndarray:
    """The velodyne-to-camera-0 transform (4x4) of a KITTI ``calib.txt``."""
    try:
        text = path.read_bytes()
    except OSError as e:
        raise CaptureError(f"{path}: cannot read ({e.strerror})") from None
    for line_no, line in enumerate(text.split(b"\n"), 1):
        key, colon, rest = line.partition(b":")
        if colon and key.strip().decode("ascii", "replace") in CALIB_KEYS:
            try:
                values = [float(w) for w in rest.split()]
            except ValueError:
                values = []
            if len(values) != 12 or not all(math.isfinite(v) for v in values):
                raise CaptureError(f"{path}:{line_no}: Tr must be 12 finite numbers (a 3x4 "
                                   "matrix row by row)")
            return _rigid(_matrix(values), f"{path}:{line_no}: Tr")
    raise CaptureError(f"{path}: no 'Tr:' line (the velodyne-to-camera transform)")


def _rigid_inverse(pose: np.ndarray) -> np.ndarray:
    inv = np.eye(4)
    inv[:3, :3] = pose[:3, :3].T
    inv[:3, 3] = -pose[:3, :3].T @ pose[:3, 3]
    return inv


def _scan_number(path: Path) -> Optional[int]:
    return int(path.stem) if path.stem.isdigit() and path.stem.isascii() else None


def sequence_folders(path: Path) -> list:
    """The sequence folders (holding ``velodyne/``) that ``path`` names: itself, its
    ``velodyne/`` parent, or those in it or in its ``sequences/``."""
    def is_sequence(p: Path) -> bool:
        v = p / "velodyne"
        return v.is_dir() and next(v.glob("*.bin"), None) is not None

    if not path.is_dir():
        return []
    if is_sequence(path):
        return [path]
    if path.name == "velodyne" and next(path.glob("*.bin"), None) is not None:
        return [path.parent]
    holder = path / "sequences" if (path / "sequences").is_dir() else path
    try:
        return sorted(p for p in holder.iterdir() if p.is_dir() and is_sequence(p))
    except OSError:
        return []


class KittiScans:
    """The scans of a KITTI ``.bin`` file or odometry sequence, as world-frame PointClouds
    with the sensor's position as origin; ``poses`` (F, 4, 4) world-from-velodyne."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.notes: list = []
        self.timestamps: Optional[list] = None
        if self.path.is_file():
            self.files = [self.path]
            self.poses = np.eye(4)[None]
            self.notes.append("one scan in the sensor's frame (the sensor at the origin); the "
                              "sequence folder gives the scans their poses")
        else:
            self._open_sequence()
        self.notes.append(RANGE_NOTE)

    def _open_sequence(self) -> None:
        found = sequence_folders(self.path)
        if not found:
            raise CaptureError(f"{self.path}: no KITTI sequence (a folder with velodyne/*.bin)")
        if len(found) > 1:
            names = ", ".join(p.name for p in found[:6]) + (", ..." if len(found) > 6 else "")
            raise CaptureError(f"{self.path}: holds {len(found)} KITTI sequences ({names}), each "
                               f"in its own world frame: give one, e.g. {found[0]}")
        self.sequence = seq = found[0]
        files = sorted((seq / "velodyne").glob("*.bin"))
        numbers = [_scan_number(f) for f in files]
        numbered = all(n is not None for n in numbers)
        if numbered:
            files = [f for _, f in sorted(zip(numbers, files))]
            numbers = sorted(numbers)
        self.files = files
        pose_file = self._pose_file(seq)
        if pose_file is None:
            self.poses = np.repeat(np.eye(4)[None], len(files), axis=0)
            self.notes.append(f"no poses (poses.txt, or poses/{seq.name}.txt at the dataset "
                              "root): every scan at the identity pose")
        else:
            rows = _rows(pose_file, 12)
            if numbered and numbers[-1] >= len(rows) or not numbered and len(rows) != len(files):
                raise CaptureError(f"{pose_file}: {len(rows)} poses for the scans "
                                   f"{files[0].name}..{files[-1].name} of {seq / 'velodyne'}")
            tr = read_calibration(self._calib_file(seq, pose_file))
            tr_inv = _rigid_inverse(tr)
            poses = []
            for i in numbers if numbered else range(len(files)):
                line_no, values = rows[i]
                camera = _rigid(_matrix(values), f"{pose_file}:{line_no}")
                poses.append(_rigid(tr_inv @ camera @ tr, f"{pose_file}:{line_no} (at the "
                                                           "velodyne)"))
            self.poses = np.stack(poses)
            self.notes.append(f"poses from {_shown_path(pose_file, seq)} (camera 0), moved to "
                              "the velodyne by calib.txt's Tr")
        times = seq / "times.txt"
        if times.is_file():
            stamps = [values[0] for _, values in _rows(times, 1)]
            if (numbers[-1] if numbered else len(files) - 1) < len(stamps):
                self.timestamps = [stamps[i] for i in (numbers if numbered else range(len(files)))]
            else:
                self.notes.append(f"times.txt has {len(stamps)} times for the scans "
                                  f"{files[0].name}..{files[-1].name}: scans without timestamps")

    @staticmethod
    def _pose_file(seq: Path) -> Optional[Path]:
        root = seq.parent.parent if seq.parent.name == "sequences" else None
        candidates = [seq / "poses.txt"]
        if root is not None:
            candidates.append(root / "poses" / f"{seq.name}.txt")
        candidates.append(seq.parent / "poses.txt")
        return next((c for c in candidates if c.is_file()), None)

    @staticmethod
    def _calib_file(seq: Path, pose_file: Path) -> Path:
        calib = seq / "calib.txt"
        if not calib.is_file():
            raise CaptureError(f"{seq}: no calib.txt: {pose_file.name}'s camera-0 poses need its "
                               "Tr line (velodyne to camera 0) to pose the scans")
        return calib

    def __len__(self) -> int:
        return len(self.files)

    def __iter__(self) -> Iterator[PointCloud]:
        for i, (f, pose) in enumerate(zip(self.files, self.poses)):
            points = read_scan(f)
            with np.errstate(all="ignore"):  # overflowing points become inf: dropped on insert
                world = points @ pose[:3, :3].T + pose[:3, 3]
            stamp = None if self.timestamps is None else self.timestamps[i]
            yield PointCloud(world, pose[:3, 3].copy(), stamp, max_range=HDL_64E.max_range)


def _shown_path(path: Path, seq: Path) -> str:
    try:
        return str(path.relative_to(seq.parent.parent))
    except ValueError:
        return path.name


def detect(path: Path) -> bool:
    if path.is_file():
        return path.suffix.lower() == ".bin"
    return bool(sequence_folders(path))


DATALOADER = Dataloader(
    "kitti", "KITTI Velodyne scans: one .bin, or an odometry sequence posed by its poses",
    "a .bin scan (float32 x y z reflectance), or sequences/XX/ with velodyne/*.bin, calib.txt "
    "and poses (poses.txt, or poses/XX.txt at the root)", detect, KittiScans)
