"""The layout of the RGB-D examples of "14 Lectures on Visual SLAM" (slambook): a folder of
``depth/N.pgm`` (16-bit, millimetres: depth scale 1000), ``color/N.png`` and ``pose.txt``.

- Depth images: ``depth/*`` (PGM as the book's data ships, or 16-bit PNG/TIFF), in the order
  of the numbers in their names.
- Poses: ``pose.txt``, one line per frame, ``tx ty tz qx qy qz qw`` (world-from-camera,
  optical frame, quaternion last with w last) and no timestamps: frame i takes line i, so
  the counts of images and lines must match (an error says both otherwise).
- Colour (``color=True``, ``convert --color``): ``color/NAME.png`` (or ``.jpg``) of each
  depth image's name.
- Intrinsics: the layout holds none (the book's programs carry them in their code):
  ``--intrinsics FX FY CX CY`` or ``--camera PRESET``, else an error naming the flags.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Optional

import numpy as np

from octofuse.captures import CaptureError
from octofuse.datasets.depth_folder import (DEPTH_OPTIONS, RGBD_CAMERA, DepthFolder,
                                            choose_camera, depth_files, first_image_size)
from octofuse.datasets.registry import Dataloader
from octofuse.poses import pose_from_quaternion

POSES = "pose.txt"
#: the largest pose file read (a line per frame: a million frames fit)
POSES_LIMIT = 200 * 1024 * 1024
COLOR_SUFFIXES = (".png", ".jpg", ".jpeg")


def read_pose_lines(path: Path) -> np.ndarray:
    """(N, 4, 4) world-from-camera poses of a file of ``tx ty tz qx qy qz qw`` lines (blank
    and ``#`` lines skipped); errors name the file and the line."""
    try:
        if path.stat().st_size > POSES_LIMIT:
            raise CaptureError(f"{path}: {path.stat().st_size} bytes is more than a pose file "
                               f"holds ({POSES_LIMIT} at most)")
        text = path.read_text(errors="replace")
    except OSError as e:
        raise CaptureError(f"{path}: cannot read ({e.strerror})") from None
    poses = []
    for n, line in enumerate(text.splitlines(), 1):
        fields = line.split("#")[0].replace(",", " ").split()
        if not fields:
            continue
        if len(fields) != 7:
            raise CaptureError(f"{path}:{n}: expected 'tx ty tz qx qy qz qw' (7 numbers), got "
                               f"{len(fields)} fields")
        try:
            v = [float(x) for x in fields]
            if not all(math.isfinite(x) for x in v):
                raise ValueError("non-finite value")
            poses.append(pose_from_quaternion(v[:3], v[3:]))
        except ValueError as e:
            raise CaptureError(f"{path}:{n}: {e}") from None
    if not poses:
        raise CaptureError(f"{path}: no poses")
    return np.array(poses)


def detect(path: Path) -> bool:
    return path.is_dir() and (path / POSES).is_file() and (path / "depth").is_dir() \
        and bool(depth_files(path / "depth"))


def _color_image(root: Path, depth: Path) -> Optional[Path]:
    stem = depth.name[:-len(depth.suffix)]
    return next((root / "color" / f"{stem}{s}" for s in COLOR_SUFFIXES
                 if (root / "color" / f"{stem}{s}").is_file()), None)


class Slambook(DepthFolder):
    """Depth frames of a slambook-layout folder with the poses of its ``pose.txt``."""

    def __init__(self, path: str | os.PathLike, camera=None, intrinsics=None,
                 depth_scale=None, color: bool = False) -> None:
        root = Path(path)
        images = depth_files(root / "depth")
        width, height = first_image_size(images, root, "depth/*")
        poses = read_pose_lines(root / POSES)
        if len(poses) != len(images):
            raise CaptureError(f"{root / POSES}: {len(poses)} pose line(s) for {len(images)} "
                               "depth image(s) in depth/ (frame i takes line i: the counts "
                               "must match)")
        notes: list = []
        frames = []
        for img, pose in zip(images, poses):
            rgb = _color_image(root, img) if color else None
            frames.append((img, pose, None, rgb))
        if color:
            missing = sum(1 for f in frames if f[3] is None)
            if missing:
                notes.append(f"{missing} of {len(frames)} frame(s) have no colour image in "
                             "color/: inserted without colour")
        cam = choose_camera(width, height, root.name, notes, camera=camera,
                            intrinsics=intrinsics, depth_scale=depth_scale,
                            base=RGBD_CAMERA.replace(depth_scale=1000.0))
        super().__init__(root, frames, cam, None, notes)


DATALOADER = Dataloader(
    "slambook", "slambook (14 Lectures on Visual SLAM) RGB-D folders",
    "depth/*.pgm (mm) + pose.txt (tx ty tz qx qy qz qw per frame, in order) + --intrinsics; "
    "color/*.png optional", detect, Slambook, DEPTH_OPTIONS + ("color",))
