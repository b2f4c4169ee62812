"""The 3DMatch / SUN3D layout: ``camera-intrinsics.txt`` (the 3x3 camera matrix) beside
``seq-XX/frame-XXXXXX.depth.png`` (millimetres, 0 = no measurement) and
``frame-XXXXXX.pose.txt`` (4x4 camera-to-world), as 3DMatch's RGB-D scenes ship."""

from __future__ import annotations

from pathlib import Path

from octofuse.datasets.depth_folder import DEPTH_OPTIONS, RGBD_CAMERA
from octofuse.datasets.registry import Dataloader
from octofuse.datasets.seven_scenes import SevenScenes, sequences

INTRINSICS = "camera-intrinsics.txt"


def detect(path: Path) -> bool:
    return path.is_dir() and (path / INTRINSICS).is_file() and bool(sequences(path))


class ThreeDMatch(SevenScenes):
    """Depth frames of a 3DMatch/SUN3D scene with their poses."""

    invalid = None
    intrinsics_file = INTRINSICS
    default_camera = None
    base_camera = RGBD_CAMERA


DATALOADER = Dataloader(
    "threedmatch", "3DMatch / SUN3D RGB-D scenes",
    "camera-intrinsics.txt (3x3) + seq-XX/frame-XXXXXX.depth.png (mm) + .pose.txt (4x4)",
    detect, ThreeDMatch, DEPTH_OPTIONS)
