"""Captures: one depth frame, laser scan or point cloud with its pose, as every reader
(capture files, datasets, bags, the simulator) yields them."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Union

import numpy as np

from octofuse.map import InsertResult, OccupancyMap
from octofuse.sensors import DepthCamera, LaserScanner


class CaptureError(ValueError):
    """A capture file that cannot be read; the message names the file and the problem."""


def read_capture_bytes(path, what: str = "point cloud file") -> bytes:
    """The bytes of a capture file: FileNotFoundError when it is absent, CaptureError when
    it is not a regular file or cannot be read, each naming it."""
    from pathlib import Path
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such {what}")
    if not p.is_file():
        raise CaptureError(f"{p}: not a regular file")
    try:
        return p.read_bytes()
    except OSError as e:
        raise CaptureError(f"{p}: cannot read ({e.strerror})") from None


@dataclass
class DepthFrame:
    """One depth image with its camera and world-from-camera pose, and the aligned colour
    image (H, W, 3) uint8 if the reader was asked for colour and the capture has one."""

    depth: np.ndarray
    camera: DepthCamera
    pose: np.ndarray
    timestamp: Optional[float] = None
    rgb: Optional[np.ndarray] = None

    def insert_into(self, m: OccupancyMap, **options) -> InsertResult:
        """Inserts the frame (with its colours, into a colour map)."""
        if m.color and self.rgb is not None:
            options.setdefault("rgb", self.rgb)
        return m.insert_depth_image(self.depth, camera=self.camera, pose=self.pose, **options)


@dataclass
class LaserScan:
    """One 2D laser scan (ranges in metres) with its scanner and world-from-laser pose."""

    ranges: np.ndarray
    scanner: LaserScanner
    pose: np.ndarray
    timestamp: Optional[float] = None

    def insert_into(self, m: OccupancyMap, **options) -> InsertResult:
        return m.insert_scan(self.ranges, scanner=self.scanner, pose=self.pose, **options)


@dataclass
class PointCloud:
    """World-frame points seen from ``origin``, with a colour (N, 3) uint8 per point if the
    source has them, and the sensor's ``max_range`` (metres) when the source knows its sensor:
    longer rays are cut there and only clear (OctoMap's maxrange); None: uncapped."""

    points: np.ndarray
    origin: np.ndarray
    timestamp: Optional[float] = None
    colors: Optional[np.ndarray] = None
    max_range: Optional[float] = None

    def insert_into(self, m: OccupancyMap, **options) -> InsertResult:
        """Inserts the cloud (with its colours, into a colour map), its rays cut at the
        sensor's max range unless ``max_range`` is given."""
        if m.color and self.colors is not None:
            options.setdefault("colors", self.colors)
        options.setdefault("max_range", self.max_range)
        return m.insert_point_cloud(self.points, self.origin, **options)


Capture = Union[DepthFrame, LaserScan, PointCloud]
