"""ScanNet exports (what its SensReader writes): ``depth/N.png`` (millimetres),
``pose/N.txt`` (4x4 camera-to-world; frames where tracking failed hold ``-inf`` and are
skipped), ``intrinsic/intrinsic_depth.txt`` (4x4 camera matrix of the depth camera)."""

from __future__ import annotations

import os
from pathlib import Path

from octofuse.captures import CaptureError
from octofuse.datasets.depth_folder import (DEPTH_OPTIONS, RGBD_CAMERA, DepthFolder,
                                            choose_camera, depth_files, first_image_size,
                                            read_intrinsics, read_matrix)
from octofuse.datasets.registry import Dataloader

INTRINSICS = Path("intrinsic") / "intrinsic_depth.txt"


def detect(path: Path) -> bool:
    return path.is_dir() and (path / "depth").is_dir() and (path / "pose").is_dir() \
        and (path / INTRINSICS).is_file()


class ScanNet(DepthFolder):
    """Depth frames of a ScanNet export with their poses."""

    def __init__(self, path: str | os.PathLike, camera=None, intrinsics=None,
                 depth_scale=None, force_intrinsics=False) -> None:
        root = Path(path)
        images = depth_files(root / "depth")
        frames, skipped = [], 0
        for img in images:
            pose_file = root / "pose" / f"{img.stem}.txt"
            try:
                frames.append((img, read_matrix(pose_file), None))
            except CaptureError as e:
                if pose_file.is_file() and "non-finite" not in str(e):
                    raise
                skipped += 1  # no pose, or -inf (tracking lost)
        width, height = first_image_size(images, root, "depth/*")
        notes: list = []
        k = root / INTRINSICS
        cam = choose_camera(width, height, root.name, notes, camera=camera,
                            intrinsics=intrinsics, depth_scale=depth_scale,
                            file_intrinsics=read_intrinsics(k) if k.is_file() else None,
                            file_name=str(INTRINSICS), base=RGBD_CAMERA, force=force_intrinsics)
        super().__init__(root, frames, cam, None, notes, skipped)


DATALOADER = Dataloader(
    "scannet", "ScanNet exports (SensReader output)",
    "depth/N.png (mm) + pose/N.txt (4x4) + intrinsic/intrinsic_depth.txt (4x4)",
    detect, ScanNet, DEPTH_OPTIONS)
