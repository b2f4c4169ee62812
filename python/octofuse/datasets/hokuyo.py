"""Hokuyo URG-04LX logs in the BreezySLAM format (``exp2.dat``).

One scan per line, whitespace separated: field 0 the timestamp in microseconds, fields 2
and 3 the left and right wheel encoder ticks, fields 24..705 the 682 ranges in millimetres
(0: the sensor reported no distance). Poses come from wheel odometry (differential drive:
2000 ticks per revolution, wheel radius 77 mm, half axle 165 mm) or are the identity.
Odometry gives the robot's 2D pose; the scanner sits on the robot at ``laser_pose`` (x y z
roll pitch yaw), by default its preset's mount (URG-04LX: 0.36 m up, said in a note).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Iterator

import numpy as np

from octofuse.captures import CaptureError, LaserScan
from octofuse.poses import planar_pose
from octofuse.datasets.registry import Dataloader
from octofuse.sensors import URG_04LX, LaserScanner, laser_mount, laser_preset

FIRST_RANGE_FIELD = 24


class HokuyoLog:
    """Scans of a BreezySLAM-format log.

    Args:
        path: the log file.
        scanner: the laser, a LaserScanner or preset name (its beam count must match the
            log's).
        odometry: poses from the wheel ticks; otherwise every scan at the identity pose.
        laser_pose: the scanner on the robot, (x, y, z, roll, pitch, yaw) metres/radians;
            default the scanner preset's ``mount``.
        zero_as_no_return: read 0 mm as "no return" (clears up to max range) instead of
            "no information". URG-04LX reports error codes below 20 mm, which include
            reflections too weak to measure, so the default keeps 0 as no information.
        ticks_per_revolution, wheel_radius, half_axle: the robot's odometry (metres).
    """

    def __init__(self, path: str | os.PathLike, scanner: LaserScanner | str = URG_04LX,
                 odometry: bool = True, laser_pose=None, zero_as_no_return: bool = False,
                 ticks_per_revolution: int = 2000, wheel_radius: float = 0.077,
                 half_axle: float = 0.165) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise FileNotFoundError(f"{self.path}: no such laser log")
        if self.path.is_dir():
            raise CaptureError(f"{self.path}: is a folder, not a laser log")
        if not self.path.is_file():  # a device (/dev/zero), a FIFO: no end to read
            raise CaptureError(f"{self.path}: exists but is not a regular file (a laser log "
                               "is one)")
        self.scanner = scanner = laser_preset(scanner)
        self.zero_as_no_return = zero_as_no_return
        mount, self.notes = laser_mount(scanner, laser_pose)
        stamps, ticks, ranges = [], [], []
        n = scanner.beams
        with open(self.path, errors="replace") as f:
            for line_no, line in enumerate(f, 1):
                fields = line.split()
                if not fields:
                    continue
                if len(fields) < FIRST_RANGE_FIELD + n:
                    raise CaptureError(f"{self.path}:{line_no}: expected at least "
                                       f"{FIRST_RANGE_FIELD + n} fields, got {len(fields)}")
                try:
                    row = [float(v) for v in fields[:FIRST_RANGE_FIELD + n]]
                except ValueError as e:
                    raise CaptureError(f"{self.path}:{line_no}: not a Hokuyo log line ({e})") from None
                used = (0, 2, 3, *range(FIRST_RANGE_FIELD, FIRST_RANGE_FIELD + n))
                bad = next((i for i in used if not math.isfinite(row[i])), None)
                if bad is not None:
                    raise CaptureError(f"{self.path}:{line_no}: field {bad} is {fields[bad]!r}, "
                                       "not a finite number")
                stamps.append(row[0] * 1e-6)
                ticks.append((row[2], row[3]))
                ranges.append(row[FIRST_RANGE_FIELD:])
        if not stamps:
            raise CaptureError(f"{self.path}: no scans")
        self.timestamps = np.array(stamps)
        self.ranges_mm = np.array(ranges)
        ticks = np.array(ticks)
        if odometry:
            try:
                robot = odometry_poses(ticks, ticks_per_revolution, wheel_radius, half_axle)
            except ValueError as e:
                raise CaptureError(f"{self.path}: {e}") from None
        else:
            robot = np.repeat(np.eye(4)[None], len(stamps), axis=0)
        self.poses = robot @ mount

    def __len__(self) -> int:
        return len(self.timestamps)

    def __iter__(self) -> Iterator[LaserScan]:
        for stamp, mm, pose in zip(self.timestamps, self.ranges_mm, self.poses):
            r = mm / 1000.0
            r[mm <= 0] = np.inf if self.zero_as_no_return else np.nan
            yield LaserScan(r, self.scanner, pose, float(stamp))


def odometry_poses(ticks: np.ndarray, ticks_per_revolution: int, wheel_radius: float,
                   half_axle: float, height: float = 0.0) -> np.ndarray:
    """World-from-body poses (F, 4, 4) integrated from cumulative (left, right) ticks."""
    with np.errstate(all="ignore"):
        metres = (ticks - ticks[0]) * (2 * math.pi * wheel_radius / ticks_per_revolution)
        steps = np.diff(metres, axis=0, prepend=metres[:1])
    x = y = theta = 0.0
    poses = np.repeat(np.eye(4)[None], len(ticks), axis=0)
    for i, (dl, dr) in enumerate(steps):
        ds, dtheta = (dl + dr) / 2, (dr - dl) / (2 * half_axle)
        heading = theta + dtheta / 2
        if math.isfinite(heading):
            x += ds * math.cos(heading)
            y += ds * math.sin(heading)
        theta += dtheta
        if not all(math.isfinite(v) for v in (x, y, theta, heading)):
            raise ValueError(f"the wheel odometry of scan {i + 1} is not finite (ticks "
                             f"{ticks[i].tolist()} overflow the pose)")
        poses[i] = planar_pose(x, y, theta, height)
    return poses


def detect(path: Path) -> bool:
    return path.is_file() and path.suffix.lower() == ".dat"


DATALOADER = Dataloader(
    "hokuyo", "Hokuyo URG-04LX logs in the BreezySLAM format, posed by wheel odometry",
    "a .dat file: timestamp, wheel ticks, 682 ranges in mm per line", detect, HokuyoLog,
    ("scanner", "laser_pose"))
