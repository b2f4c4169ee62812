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


@dataclass
class DepthFrame:
    """One depth image with its camera and world-from-camera pose."""

    depth: np.ndarray
    camera: DepthCamera
    pose: np.ndarray
    timestamp: Optional[float] = None

    def insert_into(self, m: OccupancyMap, **options) -> InsertResult:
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
    """World-frame points seen from ``origin``."""

    points: np.ndarray
    origin: np.ndarray
    timestamp: Optional[float] = None

    def insert_into(self, m: OccupancyMap, **options) -> InsertResult:
        return m.insert_point_cloud(self.points, self.origin, **options)


Capture = Union[DepthFrame, LaserScan, PointCloud]
