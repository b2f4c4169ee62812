"""The 3DMatch / SUN3D layout: ``camera-intrinsics.txt`` (the 3x3 camera matrix) beside
``seq-XX/frame-XXXXXX.depth.png`` (millimetres, 0 = no measurement) and
``frame-XXXXXX.pose.txt`` (4x4 camera-to-world), as 3DMatch's RGB-D scenes ship."""

from __future__ import annotations

import os
from pathlib import Path

from octofuse.datasets.depth_folder import (DEPTH_OPTIONS, RGBD_CAMERA, DepthFolder,
                                            choose_camera, first_image_size, read_intrinsics)
from octofuse.datasets.registry import Dataloader
from octofuse.datasets.seven_scenes import frames_with_poses, sequences

INTRINSICS = "camera-intrinsics.txt"


def detect(path: Path) -> bool:
    return path.is_dir() and (path / INTRINSICS).is_file() and bool(sequences(path))


class ThreeDMatch(DepthFolder):
    """Depth frames of a 3DMatch/SUN3D scene with their poses."""

    def __init__(self, path: str | os.PathLike, camera=None, intrinsics=None,
                 depth_scale=None) -> None:
        root = Path(path)
        frames, skipped = frames_with_poses(root)
        width, height = first_image_size([f[0] for f in frames], root)
        notes: list = []
        cam = choose_camera(width, height, root.name, notes, camera=camera,
                            intrinsics=intrinsics, depth_scale=depth_scale,
                            file_intrinsics=read_intrinsics(root / INTRINSICS),
                            file_name=INTRINSICS, base=RGBD_CAMERA)
        super().__init__(root, frames, cam, None, notes, skipped)


DATALOADER = Dataloader(
    "threedmatch", "3DMatch / SUN3D RGB-D scenes",
    "camera-intrinsics.txt (3x3) + seq-XX/frame-XXXXXX.depth.png (mm) + .pose.txt (4x4)",
    detect, ThreeDMatch, DEPTH_OPTIONS)
