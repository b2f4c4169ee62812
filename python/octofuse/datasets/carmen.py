"""CARMEN laser logs (``FLASER`` and ``ROBOTLASER1`` lines), the format of most public 2D
laser datasets. Other lines (ODOM, PARAM, comments) are skipped.

``FLASER n r1..rn x y theta odom_x odom_y odom_theta timestamp host logger_timestamp``:
a 180° scan centred on the heading (odd n: beams at both ends, step 180°/(n-1); even n:
step 180°/n) at the laser's 2D pose (x, y, theta). FLASER lines carry no maximum range:
it comes from the scanner preset (default SICK LMS 200, 80 m).
``ROBOTLASER1 type start_angle fov resolution max_range accuracy remission_mode n r1..rn
m v1..vm laser_x laser_y laser_theta robot_x robot_y robot_theta ...``: the scan carries
its own geometry, maximum range and the laser's 2D pose.

Readings at or above the maximum range, and the scanner's saturation codes (SICK: 8.191,
32.767, 81.91 m, and up to its ``no_return_tolerance``, 0.1 m, below them), are beams
without return: they clear, never mark. The logged poses are
the laser's own in the plane; the scan plane's height (and roll, pitch) come from
``laser_pose`` (x y z roll pitch yaw; its x, y, yaw are in the logged pose already), by
default the preset's mount (SICK: 0.30 m).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Iterator

import numpy as np

from octofuse.captures import CaptureError, LaserScan
from octofuse.datasets.registry import Dataloader
from octofuse.poses import planar_pose
from octofuse.sensors import SICK_LMS200, LaserScanner, laser_mount, laser_preset

MARKERS = ("FLASER", "ROBOTLASER1")


class CarmenLog:
    """Laser scans of a CARMEN log.

    Args:
        path: the log file.
        scanner: the scanner (a LaserScanner or preset name) giving the maximum range of
            FLASER lines, the no-return codes, the minimum range, the noise and the mount;
            its beam count and angles are the log's own.
        laser_pose: the scan plane's (x, y, z, roll, pitch, yaw); only z, roll and pitch
            apply (the log holds the laser's 2D pose). Default: the scanner's mount.
    """

    def __init__(self, path: str | os.PathLike, scanner: LaserScanner | str = SICK_LMS200,
                 laser_pose=None) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise FileNotFoundError(f"{self.path}: no such CARMEN log")
        if self.path.is_dir():
            raise CaptureError(f"{self.path}: is a folder, not a CARMEN log")
        if not self.path.is_file():  # a device (/dev/zero), a FIFO: no end to read
            raise CaptureError(f"{self.path}: exists but is not a regular file (a CARMEN log "
                               "is one)")
        self.scanner = laser_preset(scanner)
        mount, self.notes = laser_mount(self.scanner, laser_pose)
        # the log's 2D pose already places the laser in the plane: keep z, roll and pitch
        self._lift = np.eye(4)
        self._lift[:3, :3] = planar_pose(0, 0, -math.atan2(mount[1, 0], mount[0, 0]))[:3, :3] \
            @ mount[:3, :3]
        self._lift[2, 3] = mount[2, 3]
        self._scans: list[LaserScan] = []
        flaser = 0
        with open(self.path, errors="replace") as f:
            for line_no, line in enumerate(f, 1):
                fields = line.split()
                if not fields or fields[0] not in MARKERS:
                    continue
                try:
                    if fields[0] == "FLASER":
                        scan = self._flaser(fields)
                        flaser += 1
                    else:
                        scan = self._robotlaser(fields)
                except (ValueError, IndexError, OverflowError) as e:
                    raise CaptureError(f"{self.path}:{line_no}: bad {fields[0]} line ({e})") from None
                self._scans.append(scan)
        if not self._scans:
            raise CaptureError(f"{self.path}: no FLASER or ROBOTLASER1 lines")
        if flaser:
            self.notes.append(f"FLASER lines carry no maximum range: using {self.scanner.name}'s "
                              f"{self.scanner.max_range:g} m and its no-return codes (--laser "
                              "to choose another scanner)")

    def _pose(self, x: float, y: float, theta: float) -> np.ndarray:
        return planar_pose(x, y, theta) @ self._lift

    def _flaser(self, f: list[str]) -> LaserScan:
        n = int(f[1])
        if n < 1 or len(f) < 2 + n + 7:
            raise ValueError(f"{n} readings announced, {len(f) - 2} fields follow")
        ranges = np.array(f[2:2 + n], dtype=float)
        x, y, theta = (float(v) for v in f[2 + n:5 + n])
        step = math.pi / (n - 1) if n % 2 == 1 and n > 1 else math.pi / n
        scanner = self.scanner.replace(name=f"{self.scanner.name}_flaser_{n}", beams=n,
                                       angle_min=-math.pi / 2, angle_increment=step)
        stamp = float(f[8 + n])
        if not math.isfinite(stamp):
            raise ValueError(f"timestamp {f[8 + n]!r} is not finite")
        return LaserScan(ranges, scanner, self._pose(x, y, theta), stamp)

    def _robotlaser(self, f: list[str]) -> LaserScan:
        start, _fov, resolution, max_range = (float(v) for v in f[2:6])
        n = int(f[8])
        if n < 1 or len(f) < 10 + n:
            raise ValueError(f"{n} readings announced, {len(f) - 9} fields follow")
        ranges = np.array(f[9:9 + n], dtype=float)
        if len(ranges) != n:
            raise ValueError(f"{n} readings announced, {len(ranges)} follow")
        m = int(f[9 + n])
        if m < 0 or len(f) < 13 + n + m:
            raise ValueError(f"{m} remission values announced, {len(f) - 10 - n} fields follow")
        rest = f[10 + n + m:]
        x, y, theta = (float(v) for v in rest[0:3])
        scanner = self.scanner.replace(
            name=f"{self.scanner.name}_robotlaser_{n}", beams=n, angle_min=start,
            angle_increment=resolution, max_range=max_range,
            min_range=min(self.scanner.min_range, max_range / 2))
        stamp = float(rest[11]) if len(rest) > 11 else None
        if stamp is not None and not math.isfinite(stamp):
            raise ValueError(f"timestamp {rest[11]!r} is not finite")
        return LaserScan(ranges, scanner, self._pose(x, y, theta), stamp)

    def __len__(self) -> int:
        return len(self._scans)

    def __iter__(self) -> Iterator[LaserScan]:
        return iter(self._scans)


def detect(path: Path) -> bool:
    return path.is_file() and path.suffix.lower() in (".log", ".clf")


DATALOADER = Dataloader(
    "carmen", "CARMEN laser logs (FLASER, ROBOTLASER1), e.g. the Radish / Freiburg datasets",
    "a .log/.clf file with FLASER or ROBOTLASER1 lines; --laser PRESET for FLASER's scanner",
    detect, CarmenLog, ("scanner", "laser_pose"))
