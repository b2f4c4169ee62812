"""TUM RGB-D layout: ``depth.txt`` (``timestamp filename``), ``depth/*.png`` (scale 5000) and
a TUM trajectory (``t tx ty tz qx qy qz qw``), as the TUM RGB-D benchmark publishes it and
as the TUM-format exports of ICL-NUIM and ETH3D use it.

- Poses: ``groundtruth.txt`` (TUM, ETH3D) or ``*.gt.freiburg`` (ICL-NUIM). Each depth frame
  takes the nearest pose; pairs more than ``max_difference`` (TUM's tools: 20 ms) apart are
  skipped and counted.
- Frames: ``depth.txt``, or an association file (``associations.txt``/``associated.txt``:
  ``t_rgb rgb_file t_depth depth_file`` as TUM's associate.py writes it, or ICL-NUIM's
  ``t_depth depth_file t_rgb rgb_file``).
- Colour (``color=True``, ``convert --color``): each frame's RGB image, from the association
  file's rgb column, else ``rgb.txt`` (the nearest image within ``max_difference``); frames
  without one go in without colour, counted in a note.
- Camera: ``calibration.txt`` (ETH3D: ``fx fy cx cy``) when present; else freiburg1/2/3 when
  the folder's name says it (``freiburg2``, ``fr3``, ...); ICL-NUIM's published intrinsics
  when the trajectory is a ``.gt.freiburg``; else freiburg1's, said in a note.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path
from typing import Optional

import numpy as np

from octofuse.captures import CaptureError
from octofuse.datasets.depth_folder import (DEPTH_OPTIONS, DepthFolder, associate,
                                            choose_camera, image_size, read_intrinsics,
                                            read_tum_trajectory)
from octofuse.datasets.registry import Dataloader
from octofuse.sensors import TUM_FREIBURG1, TUM_FREIBURG2, TUM_FREIBURG3, DepthCamera

# ICL-NUIM (Handa et al., ICRA 2014), TUM-format export: depth scale 5000. The benchmark
# gives fy = -480 for its renderer's upward y axis; the TUM-format images and trajectories
# use the optical frame's downward y, hence +480.
ICL_NUIM = DepthCamera("icl_nuim", 640, 480, 481.20, 480.00, 319.5, 239.5, min_range=0.1,
                       max_range=8.0, depth_scale=5000.0, noise_k=0.0)


def _folder_camera(folder: Path) -> Optional[DepthCamera]:
    name = folder.name.lower()
    for pattern, camera in ((r"freiburg1|fr1", TUM_FREIBURG1), (r"freiburg2|fr2", TUM_FREIBURG2),
                            (r"freiburg3|fr3", TUM_FREIBURG3)):
        if re.search(pattern, name):
            return camera
    return None


def _trajectory(folder: Path) -> Optional[Path]:
    if (folder / "groundtruth.txt").is_file():
        return folder / "groundtruth.txt"
    found = sorted(folder.glob("*.gt.freiburg"))
    return found[0] if found else None


def _frames_file(folder: Path) -> Optional[Path]:
    for name in ("depth.txt", "associations.txt", "associated.txt", "association.txt"):
        if (folder / name).is_file():
            return folder / name
    return None


def detect(path: Path) -> bool:
    return path.is_dir() and _frames_file(path) is not None and _trajectory(path) is not None


def _depth_rows(path: Path, kind: str = "depth") -> list[tuple[float, str, int, Optional[str]]]:
    """(timestamp, file of ``kind``, line number, the row's rgb file or None) of a
    depth.txt, rgb.txt or association file."""
    rows = []
    for n, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
        fields = line.split("#")[0].replace(",", " ").split()
        if not fields:
            continue
        pairs = [(fields[i], fields[i + 1]) for i in range(0, len(fields) - 1, 2)]
        depth = [(t, f) for t, f in pairs if kind in f.lower()] or pairs[:1]
        if not depth:
            raise CaptureError(f"{path}:{n}: expected 'timestamp filename', got {line.strip()!r}")
        try:
            stamp = float(depth[0][0])
        except ValueError as e:
            raise CaptureError(f"{path}:{n}: {e}") from None
        if not math.isfinite(stamp):
            raise CaptureError(f"{path}:{n}: timestamp {depth[0][0]!r} is not finite")
        rgb = [f for _, f in pairs if "rgb" in f.lower()] if len(pairs) > 1 else []
        rows.append((stamp, depth[0][1], n, rgb[0] if rgb else None))
    return rows


def _rgb_files(folder: Path, rows: list, max_difference: float) -> list[Optional[Path]]:
    """Each depth row's colour image: the association file's, else rgb.txt's nearest."""
    if any(rgb for *_, rgb in rows):
        return [folder / rgb if rgb else None for *_, rgb in rows]
    listing = folder / "rgb.txt"
    if not listing.is_file():
        return [None] * len(rows)
    images = _depth_rows(listing, "rgb")
    if not images:
        return [None] * len(rows)
    match = associate(np.array([t for t, *_ in rows]), np.array([t for t, *_ in images]),
                      max_difference)
    return [folder / images[j][1] if j >= 0 else None for j in match]


class TumRgbd(DepthFolder):
    """Depth frames of a TUM-layout folder with their poses.

    Args:
        folder: the dataset folder (see the module docstring for what it holds).
        camera: a DepthCamera or preset name; intrinsics: (fx, fy, cx, cy); depth_scale:
            units per metre (default 5000) — given ones win over the folder's own.
        max_difference: largest allowed time between a frame and its pose (and its colour
            image), seconds.
        color: read each frame's colour image (DepthFrame.rgb), where there is one.
    """

    def __init__(self, folder: str | os.PathLike, camera=None, intrinsics=None,
                 depth_scale: Optional[float] = None, max_difference: float = 0.02,
                 color: bool = False, force_intrinsics: bool = False) -> None:
        folder = Path(folder)
        if not folder.is_dir():
            raise FileNotFoundError(f"{folder}: no such TUM folder")
        frames_file, trajectory = _frames_file(folder), _trajectory(folder)
        if frames_file is None or trajectory is None:
            raise CaptureError(f"{folder}: a TUM folder needs depth.txt (or an association "
                               "file) and groundtruth.txt (or a .gt.freiburg trajectory)")
        rows = _depth_rows(frames_file)
        if not rows:
            raise CaptureError(f"{frames_file}: no frames")
        pose_stamps, poses = read_tum_trajectory(trajectory)
        stamps = np.array([t for t, *_ in rows])
        match = associate(stamps, pose_stamps, max_difference)
        # a listed image that is not there: the list's line says which, before any is read
        # (an absolute or mistyped name would otherwise be an error about a file elsewhere)
        for i, j in enumerate(match):
            if j >= 0 and not (folder / rows[i][1]).is_file():
                raise CaptureError(f"{frames_file}:{rows[i][2]}: depth image {rows[i][1]!r} "
                                   f"is not a file ({folder / rows[i][1]})")
        rgb = _rgb_files(folder, rows, max_difference) if color else [None] * len(rows)
        frames = [(folder / rows[i][1], poses[j], float(stamps[i]), rgb[i])
                  for i, j in enumerate(match) if j >= 0]
        notes: list = []
        if color:
            missing = sum(1 for f in frames if f[3] is None)
            if missing:
                notes.append(f"{missing} of {len(frames)} frame(s) have no colour image "
                             "(rgb.txt or an association file's rgb column): inserted "
                             "without colour")
        calibration = folder / "calibration.txt"
        default = None
        named = _folder_camera(folder)
        if camera is None and intrinsics is None and not calibration.is_file():
            if named is not None:
                camera = named  # the benchmark's calibration, known from the folder's name
                notes.append(f"calibration of {named.name} (from the folder's name)")
            elif trajectory.name.endswith(".gt.freiburg"):
                default = ICL_NUIM
            else:
                default = TUM_FREIBURG1
        width, height = image_size(frames[0][0]) if frames else (640, 480)
        cam = choose_camera(width, height, folder.name, notes, camera=camera,
                            intrinsics=intrinsics, depth_scale=depth_scale,
                            file_intrinsics=read_intrinsics(calibration) if calibration.is_file()
                            else None, file_name=calibration.name, default=default,
                            base=TUM_FREIBURG1, force=force_intrinsics)
        super().__init__(folder, frames, cam, notes=notes, skipped=int((match < 0).sum()))


DATALOADER = Dataloader(
    "tum", "TUM RGB-D folders (also the TUM-format exports of ICL-NUIM and ETH3D)",
    "depth.txt or associations.txt, depth/*.png (5000 per metre), groundtruth.txt or "
    "*.gt.freiburg; calibration.txt (fx fy cx cy) if not freiburg1/2/3 or ICL-NUIM",
    detect, TumRgbd, DEPTH_OPTIONS + ("color",))
