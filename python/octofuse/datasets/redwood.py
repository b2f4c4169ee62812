"""The Redwood / Open3D reconstruction-system layout: ``depth/*.png`` (millimetres; ``.pgm``
and ``.tiff`` too) and a ``.log`` trajectory (per frame a line starting with its index, then
the 4x4 camera-to-world matrix), as the Redwood indoor scenes and Open3D's pipelines write
them.

Intrinsics: an Open3D ``PinholeCameraIntrinsic`` JSON (``camera_intrinsic.json``,
``intrinsic.json`` or ``intrinsics.json``) when present, else Open3D's PrimeSense default
(525, 525, 319.5, 239.5), said in a note.
"""

from __future__ import annotations

import os
from pathlib import Path

from octofuse.captures import CaptureError
from octofuse.datasets.depth_folder import (DEPTH_OPTIONS, RGBD_CAMERA, DepthFolder,
                                            choose_camera, depth_files, first_image_size,
                                            read_intrinsics, read_redwood_log)
from octofuse.datasets.registry import Dataloader

INTRINSICS = ("camera_intrinsic.json", "intrinsic.json", "intrinsics.json")


def _trajectory(path: Path):
    logs = sorted(path.glob("*.log"))
    return logs[0] if len(logs) == 1 else next((p for p in logs if "traj" in p.name), None)


def detect(path: Path) -> bool:
    return path.is_dir() and (path / "depth").is_dir() and _trajectory(path) is not None


class Redwood(DepthFolder):
    """Depth frames of a Redwood-layout folder with the poses of its ``.log`` trajectory."""

    def __init__(self, path: str | os.PathLike, camera=None, intrinsics=None,
                 depth_scale=None, force_intrinsics=False) -> None:
        root = Path(path)
        log = _trajectory(root)
        if log is None:
            raise CaptureError(f"{root}: no .log trajectory (several .log files: name one "
                               "*traj*.log)")
        poses = read_redwood_log(log)
        images = depth_files(root / "depth")
        frames = [(img, poses[i], None) for i, img in enumerate(images) if i in poses]
        width, height = first_image_size(images, root, "depth/*")
        notes: list = []
        found = next((root / n for n in INTRINSICS if (root / n).is_file()), None)
        cam = choose_camera(width, height, root.name, notes, camera=camera,
                            intrinsics=intrinsics, depth_scale=depth_scale,
                            file_intrinsics=read_intrinsics(found) if found else None,
                            file_name=found.name if found else "", default=RGBD_CAMERA,
                            force=force_intrinsics)
        super().__init__(root, frames, cam, None, notes, len(images) - len(frames))


DATALOADER = Dataloader(
    "redwood", "Redwood / Open3D reconstruction-system folders",
    "depth/*.png (mm) + a .log trajectory; camera_intrinsic.json (Open3D) optional",
    detect, Redwood, DEPTH_OPTIONS)
