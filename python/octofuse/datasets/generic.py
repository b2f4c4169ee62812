"""A generic folder of depth images, poses and intrinsics, for recordings of one's own.

- Depth images: ``depth/*`` or the folder's own images, 16-bit PNG, PGM or TIFF (or float
  TIFF, metres; names holding ``rgb`` or ``color`` are left out), in the order of the
  numbers in their names.
- Poses (world-from-camera, optical frame), the first found of:
  one 4x4 text file per frame (``pose/NAME.txt``, ``poses/NAME.txt`` or ``NAME.pose.txt``);
  or one trajectory file (``poses.txt``, ``trajectory.txt``, ``groundtruth.txt``,
  ``traj.txt``) holding TUM lines ``t tx ty tz qx qy qz qw`` (matched to images whose names
  are timestamps by the nearest stamp within 20 ms, else by order), or one 4x4 per frame
  (16 numbers per line, or 4 rows of 4), or KITTI's 3x4 (12 numbers per line), in order.
- Intrinsics: ``intrinsics.json|yaml|yml|txt``, ``camera_intrinsic.json``,
  ``intrinsic.json``, ``camera.json|yaml|yml``, ``calibration.txt`` or ``K.txt`` (any of the
  forms :func:`~octofuse.datasets.depth_folder.read_intrinsics` reads), or ``--intrinsics``.
- Depth scale: the intrinsics file's ``depth_scale``, ``--depth-scale``, else 1000 per
  metre (millimetres), said in a note.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Optional

import numpy as np

from octofuse.captures import CaptureError
from octofuse.datasets.depth_folder import (DEPTH_OPTIONS, RGBD_CAMERA, DepthFolder, associate,
                                            choose_camera, depth_files, first_image_size,
                                            read_intrinsics, read_matrix, read_tum_trajectory)
from octofuse.datasets.registry import Dataloader
from octofuse.poses import as_pose

INTRINSICS = ("intrinsics.json", "intrinsics.yaml", "intrinsics.yml", "intrinsics.txt",
              "camera_intrinsic.json", "intrinsic.json", "camera.json", "camera.yaml",
              "camera.yml", "calibration.txt", "K.txt")
TRAJECTORIES = ("poses.txt", "trajectory.txt", "groundtruth.txt", "traj.txt")


def depth_images(path: Path) -> list[Path]:
    folder = path / "depth" if (path / "depth").is_dir() else path
    return [p for p in depth_files(folder)
            if not any(k in p.name.lower() for k in ("rgb", "color", "colour"))]


def frame_stem(image: Path) -> str:
    """A depth image's name without its suffix and ``.depth`` (``12.depth.png`` -> ``12``)."""
    return image.name[:-len(image.suffix)].removesuffix(".depth")


def _pose_file(path: Path, image: Path) -> Optional[Path]:
    stem = frame_stem(image)
    for candidate in (path / "pose" / f"{stem}.txt", path / "poses" / f"{stem}.txt",
                      image.with_name(f"{stem}.pose.txt")):
        if candidate.is_file():
            return candidate
    return None


def _trajectory(path: Path) -> Optional[Path]:
    return next((path / n for n in TRAJECTORIES if (path / n).is_file()), None)


def _intrinsics(path: Path) -> Optional[Path]:
    return next((path / n for n in INTRINSICS if (path / n).is_file()), None)


def detect(path: Path) -> bool:
    if not path.is_dir():
        return False
    images = depth_images(path)
    return bool(images) and (_trajectory(path) is not None or _pose_file(path, images[0])
                             is not None)


def _matrices(path: Path) -> Optional[np.ndarray]:
    """One 4x4 (or KITTI 3x4) per frame, or None if the file is not that."""
    rows = [line.split("#")[0].replace(",", " ").split()
            for line in path.read_text(errors="replace").splitlines()]
    rows = [r for r in rows if r]
    widths = {len(r) for r in rows}
    try:
        if widths == {16}:
            return np.array(rows, float).reshape(-1, 4, 4)
        if widths == {12}:
            m = np.array(rows, float).reshape(-1, 3, 4)
            return np.concatenate([m, np.tile([[[0, 0, 0, 1.0]]], (len(m), 1, 1))], axis=1)
        if widths == {4} and len(rows) % 4 == 0:
            return np.array(rows, float).reshape(-1, 4, 4)
    except ValueError as e:
        raise CaptureError(f"{path}: not a file of numbers ({e})") from None
    return None


def _stamp(image: Path) -> Optional[float]:
    try:
        return float(frame_stem(image))
    except ValueError:
        return None


class GenericFolder(DepthFolder):
    """Depth images + poses + intrinsics of a folder (see the module docstring)."""

    looked_in = "depth/* or the folder's own images"  #: where the images are, for errors
    unknown_depth_scale = True  #: the layout does not say its depth unit (1000 assumed)

    def depth_images(self, root: Path) -> list[Path]:
        """The folder's depth images, in frame order."""
        return depth_images(root)

    def stamp(self, image: Path) -> Optional[float]:
        """A frame's timestamp from its image's name, or None."""
        return _stamp(image)

    def without_poses(self, root: Path, images: list, notes: list) -> list:
        """The frames when the folder holds no poses: none, an error naming the sources."""
        raise CaptureError(f"{root}: no poses (a pose/ folder, NAME.pose.txt files, or "
                           f"one of {', '.join(TRAJECTORIES)})")

    def __init__(self, path: str | os.PathLike, camera=None, intrinsics=None,
                 depth_scale=None, force_intrinsics=False) -> None:
        root = Path(path)
        images = self.depth_images(root)
        width, height = first_image_size(images, root, self.looked_in)
        notes: list = []
        frames, skipped = [], 0
        trajectory = _trajectory(root)
        if _pose_file(root, images[0]) is not None:
            for img in images:
                f = _pose_file(root, img)
                if f is None:
                    skipped += 1
                    continue
                frames.append((img, read_matrix(f), self.stamp(img)))
        elif trajectory is not None:
            matrices = _matrices(trajectory)
            if matrices is not None:
                if len(matrices) != len(images):
                    raise CaptureError(f"{trajectory}: {len(matrices)} poses for "
                                       f"{len(images)} depth images")
                for i, (img, m) in enumerate(zip(images, matrices)):
                    if not np.all(np.isfinite(m)):
                        skipped += 1
                        continue
                    try:
                        frames.append((img, as_pose(m, f"{trajectory}: pose {i + 1}"),
                                       self.stamp(img)))
                    except ValueError as e:
                        raise CaptureError(str(e)) from None
            else:
                pose_stamps, poses = read_tum_trajectory(trajectory)
                stamps = [self.stamp(img) for img in images]
                if all(s is not None for s in stamps):
                    match = associate(np.array(stamps), pose_stamps, 0.02)
                    frames = [(img, poses[j], stamps[i]) for i, (img, j) in
                              enumerate(zip(images, match)) if j >= 0]
                    skipped = int((match < 0).sum())
                elif len(poses) == len(images):
                    frames = [(img, p, None) for img, p in zip(images, poses)]
                    notes.append(f"image names are not timestamps: poses of {trajectory.name} "
                                 "taken in order")
                else:
                    raise CaptureError(f"{trajectory}: {len(poses)} poses for {len(images)} "
                                       "depth images whose names are not timestamps")
        else:
            frames = self.without_poses(root, images, notes)
        found = _intrinsics(root)
        file_k = read_intrinsics(found) if found else None
        if depth_scale is None and (file_k is None or "depth_scale" not in file_k) \
                and camera is None and self.unknown_depth_scale:
            notes.append("no depth scale given: 1000 units per metre (millimetres); pass "
                         "--depth-scale or put depth_scale in the intrinsics file")
        cam = choose_camera(width, height, root.name, notes, camera=camera,
                            intrinsics=intrinsics, depth_scale=depth_scale, file_intrinsics=file_k,
                            file_name=found.name if found else "", base=RGBD_CAMERA,
                            force=force_intrinsics)
        super().__init__(root, frames, cam, None, notes, skipped)


DATALOADER = Dataloader(
    "generic", "a folder of depth images with poses and intrinsics (one's own recordings)",
    "depth/*.png|pgm|tiff + poses (pose/NAME.txt, NAME.pose.txt, or poses.txt: TUM lines or "
    "4x4s) + intrinsics (intrinsics.json/yaml, Open3D's JSON, calibration.txt) or --intrinsics",
    detect, GenericFolder, DEPTH_OPTIONS)
