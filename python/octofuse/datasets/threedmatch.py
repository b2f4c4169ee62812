"""The 3DMatch / SUN3D layout: ``camera-intrinsics.txt`` (the 3x3 camera matrix) beside
``seq-XX/frame-XXXXXX.depth.png`` (millimetres, 0 = no measurement; 65535 too, as in the
7-Scenes scenes 3DMatch repackages) and ``frame-XXXXXX.pose.txt`` (4x4 camera-to-world), as
3DMatch's RGB-D scenes ship. The path is the scene folder or one of its sequences (the
intrinsics are then the scene's, one folder up)."""

from __future__ import annotations

from pathlib import Path

from octofuse.datasets.depth_folder import DEPTH_OPTIONS, RGBD_CAMERA
from octofuse.datasets.registry import Dataloader
from octofuse.datasets.seven_scenes import (THREEDMATCH_INTRINSICS, SevenScenes, sequences,
                                            threedmatch_intrinsics)

INTRINSICS = THREEDMATCH_INTRINSICS


def detect(path: Path) -> bool:
    return path.is_dir() and threedmatch_intrinsics(path) is not None and bool(sequences(path))


class ThreeDMatch(SevenScenes):
    """Depth frames of a 3DMatch/SUN3D scene with their poses."""

    invalid = None  # 0, and 65535 as in every millimetre layout (DepthFolder)
    default_camera = None
    base_camera = RGBD_CAMERA

    def intrinsics_path(self, root: Path):
        return threedmatch_intrinsics(root)


DATALOADER = Dataloader(
    "threedmatch", "3DMatch / SUN3D RGB-D scenes",
    "camera-intrinsics.txt (3x3) + seq-XX/frame-XXXXXX.depth.png (mm) + .pose.txt (4x4)",
    detect, ThreeDMatch, DEPTH_OPTIONS)
