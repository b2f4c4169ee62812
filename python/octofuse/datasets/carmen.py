"""CARMEN laser logs (``FLASER`` and ``ROBOTLASER1`` lines), the format of most public 2D
laser datasets. Other lines (ODOM, PARAM, comments) are skipped.

``FLASER n r1..rn x y theta odom_x odom_y odom_theta timestamp host logger_timestamp``:
a 180° scan centred on the robot's heading (odd n: beams at both ends, step 180°/(n-1);
even n: step 180°/n), posed at (x, y, theta).
``ROBOTLASER1 type start_angle fov resolution max_range accuracy remission_mode n r1..rn
m v1..vm laser_x laser_y laser_theta robot_x robot_y robot_theta ...``: the scan carries
its own geometry and the laser's pose.
Readings at or beyond the maximum range are beams without return.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Iterator

import numpy as np

from octofuse.captures import CaptureError, LaserScan
from octofuse.poses import planar_pose
from octofuse.sensors import LaserScanner


class CarmenLog:
    """Laser scans of a CARMEN log.

    Args:
        path: the log file.
        max_range: maximum range for FLASER scans (which do not record one), metres.
        min_range: readings below it give no information, metres.
        laser_height: height of the scan plane, metres.
    """

    def __init__(self, path: str | os.PathLike, max_range: float = 80.0,
                 min_range: float = 0.01, laser_height: float = 0.0) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"{self.path}: no such CARMEN log")
        self.max_range, self.min_range, self.laser_height = max_range, min_range, laser_height
        self._scans: list[LaserScan] = []
        with open(self.path, errors="replace") as f:
            for line_no, line in enumerate(f, 1):
                fields = line.split()
                if not fields or fields[0] not in ("FLASER", "ROBOTLASER1"):
                    continue
                try:
                    scan = (self._flaser if fields[0] == "FLASER" else self._robotlaser)(fields)
                except (ValueError, IndexError) as e:
                    raise CaptureError(f"{self.path}:{line_no}: bad {fields[0]} line ({e})") from None
                self._scans.append(scan)
        if not self._scans:
            raise CaptureError(f"{self.path}: no FLASER or ROBOTLASER1 lines")

    def _flaser(self, f: list[str]) -> LaserScan:
        n = int(f[1])
        if n < 1 or len(f) < 2 + n + 7:
            raise ValueError(f"{n} readings announced, {len(f) - 2} fields follow")
        ranges = np.array(f[2:2 + n], dtype=float)
        x, y, theta = (float(v) for v in f[2 + n:5 + n])
        step = math.pi / (n - 1) if n % 2 == 1 and n > 1 else math.pi / n
        scanner = LaserScanner(f"carmen_flaser_{n}", n, -math.pi / 2, step,
                               min_range=self.min_range, max_range=self.max_range)
        stamp = float(f[8 + n])
        if not math.isfinite(stamp):
            raise ValueError(f"timestamp {f[8 + n]!r} is not finite")
        return LaserScan(ranges, scanner, planar_pose(x, y, theta, self.laser_height), stamp)

    def _robotlaser(self, f: list[str]) -> LaserScan:
        start, _fov, resolution, max_range = (float(v) for v in f[2:6])
        n = int(f[8])
        if n < 1 or len(f) < 10 + n:
            raise ValueError(f"{n} readings announced, {len(f) - 9} fields follow")
        ranges = np.array(f[9:9 + n], dtype=float)
        m = int(f[9 + n])
        if m < 0 or len(f) < 13 + n + m:
            raise ValueError(f"{m} remission values announced, {len(f) - 10 - n} fields follow")
        rest = f[10 + n + m:]
        x, y, theta = (float(v) for v in rest[0:3])
        scanner = LaserScanner(f"carmen_robotlaser_{n}", n, start, resolution,
                               min_range=min(self.min_range, max_range / 2),
                               max_range=max_range)
        stamp = float(rest[11]) if len(rest) > 11 else None
        if stamp is not None and not math.isfinite(stamp):
            raise ValueError(f"timestamp {rest[11]!r} is not finite")
        return LaserScan(ranges, scanner, planar_pose(x, y, theta, self.laser_height), stamp)

    def __len__(self) -> int:
        return len(self._scans)

    def __iter__(self) -> Iterator[LaserScan]:
        return iter(self._scans)
