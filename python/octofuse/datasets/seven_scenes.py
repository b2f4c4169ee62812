"""The 7-Scenes layout (Microsoft RGB-D relocalisation benchmark, Kinect v1):
``seq-XX/frame-XXXXXX.depth.png`` (millimetres, 65535 = no measurement; ``.pgm`` and
``.tiff`` are read too) beside ``frame-XXXXXX.pose.txt`` (the 4x4 camera-to-world matrix)
and ``frame-XXXXXX.color.png``. The path is a scene folder (all its ``seq-*`` in order) or
one ``seq-*`` folder holding the frames itself. The layout holds no intrinsics: the
benchmark's published ones (585, 585, 320, 240) are used, said in a note. What tells it
from 3DMatch, whose sequences look the same: 3DMatch's ``camera-intrinsics.txt`` beside the
sequences (:mod:`.threedmatch`), which 7-Scenes never has.

Its poses come from KinectFusion tracking and are orthonormal to ~1e-4 only: they are
re-orthonormalised by the pose rule (:mod:`octofuse.poses`).
"""

from __future__ import annotations

import os
from pathlib import Path

from octofuse.captures import CaptureError
from octofuse.datasets.depth_folder import (DEPTH_OPTIONS, DepthFolder, choose_camera,
                                            depth_files, first_image_size, read_intrinsics,
                                            read_matrix)
from octofuse.datasets.registry import Dataloader
from octofuse.sensors import KINECT_V1

SEVEN_SCENES = KINECT_V1.replace(name="seven_scenes", fx=585.0, fy=585.0, cx=320.0, cy=240.0,
                                 depth_scale=1000.0)
INVALID = 65535
#: 3DMatch's camera matrix, beside its sequences: the mark of a 3DMatch scene
THREEDMATCH_INTRINSICS = "camera-intrinsics.txt"


def depth_images(folder: Path) -> list[Path]:
    """A sequence folder's ``frame-XXXXXX.depth.*`` images, in frame order."""
    return depth_files(folder, "frame-*.depth")


def sequences(path: Path) -> list[Path]:
    """The ``seq-*`` folders of a scene, or the folder itself if it holds frames."""
    if depth_images(path):
        return [path]
    return sorted(p for p in path.glob("seq*") if p.is_dir() and depth_images(p))


def threedmatch_intrinsics(path: Path):
    """3DMatch's ``camera-intrinsics.txt`` of a scene folder, or of the scene a sequence
    folder (holding the frames itself) belongs to; None for a 7-Scenes folder."""
    for folder in (path, path.parent):
        if (folder / THREEDMATCH_INTRINSICS).is_file():
            if folder == path or depth_images(path):
                return folder / THREEDMATCH_INTRINSICS
    return None


def frames_with_poses(path: Path) -> tuple[list, int]:
    """(depth image, pose, None) of every frame with a pose file, and the count without."""
    frames, skipped = [], 0
    for seq in sequences(path):
        for depth in depth_images(seq):
            stem = depth.name[:-len(depth.suffix)].removesuffix(".depth")
            pose_file = depth.with_name(f"{stem}.pose.txt")
            if not pose_file.is_file():
                skipped += 1
                continue
            try:
                frames.append((depth, read_matrix(pose_file), None))
            except CaptureError as e:
                if "non-finite" not in str(e):
                    raise
                skipped += 1
    return frames, skipped


def detect(path: Path) -> bool:
    if not path.is_dir() or threedmatch_intrinsics(path) is not None:
        return False
    seqs = sequences(path)
    return bool(seqs) and any(seqs[0].glob("frame-*.pose.txt"))


class SevenScenes(DepthFolder):
    """Depth frames of a 7-Scenes scene (or one of its sequences) with their poses."""

    invalid = INVALID  #: depth value meaning "no measurement" besides 0
    default_camera = SEVEN_SCENES  #: the camera when the layout holds no intrinsics
    base_camera = SEVEN_SCENES  #: ranges, noise and model where a file gives intrinsics

    def intrinsics_path(self, root: Path):
        """The layout's own intrinsics file (7-Scenes has none)."""
        return None

    def __init__(self, path: str | os.PathLike, camera=None, intrinsics=None,
                 depth_scale=None, force_intrinsics=False) -> None:
        root = Path(path)
        frames, skipped = frames_with_poses(root)
        width, height = first_image_size([f[0] for f in frames], root,
                                         "seq-*/frame-*.depth.* or frame-*.depth.*")
        notes: list = []
        k = self.intrinsics_path(root)
        cam = choose_camera(width, height, root.name, notes, camera=camera,
                            intrinsics=intrinsics, depth_scale=depth_scale,
                            file_intrinsics=read_intrinsics(k) if k else None,
                            file_name=k.name if k else "", default=self.default_camera,
                            base=self.base_camera, force=force_intrinsics)
        super().__init__(root, frames, cam, self.invalid, notes, skipped)


DATALOADER = Dataloader(
    "seven_scenes", "7-Scenes (RGB-D relocalisation benchmark) scenes and sequences",
    "seq-XX/frame-XXXXXX.depth.png (mm, 65535 invalid) + frame-XXXXXX.pose.txt (4x4)",
    detect, SevenScenes, DEPTH_OPTIONS)
