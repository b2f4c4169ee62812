"""Depth frames as PCL's OpenNI recorders write them and its ``ImageGrabber`` reads them:
``frame_<timestamp>_depth.tiff`` (16-bit, millimetres; ``.tif``, ``.png`` and ``.pgm``
too, and 32-bit float TIFF in metres), beside ``frame_<timestamp>_rgb.*`` colour images,
in the folder or its ``depth/``.

- Order and timestamps: PCL's names hold ISO times (``frame_20121214T142255.814212_depth``,
  read as UTC seconds); names with plain numbers are ordered by them.
- Poses: those of a generic folder where the folder has them (``NAME.pose.txt``, ``pose/``,
  ``poses.txt``: see :mod:`.generic`); the recorders write none, and then every frame is at
  the identity pose — a camera that did not move, the map in its optical frame (z forward,
  x right, y down) — said in a note.
- Intrinsics: ``--intrinsics FX FY CX CY`` or ``--camera PRESET`` (or a generic folder's
  intrinsics file); the recorders write none, and the error says so.
- Colour (``color=True``): each frame's ``frame_<timestamp>_rgb.*`` of the same size.
"""

from __future__ import annotations

import re
from datetime import datetime, timezone
from pathlib import Path
from typing import Optional

import numpy as np

from octofuse.datasets.depth_folder import DEPTH_OPTIONS, depth_files
from octofuse.datasets.generic import GenericFolder
from octofuse.datasets.registry import Dataloader

PATTERN = "frame_*_depth"
_ISO = re.compile(r"^frame_(\d{8}T\d{6}(?:\.\d{1,6})?)_depth$")
RGB_SUFFIXES = (".png", ".tiff", ".tif", ".jpg", ".jpeg", ".ppm")


def _folder(path: Path) -> Path:
    return path / "depth" if depth_files(path / "depth", PATTERN) else path


def frame_time(image: Path) -> Optional[float]:
    """UTC seconds of a PCL frame name's ISO time, or None."""
    m = _ISO.match(image.name[:-len(image.suffix)])
    if not m:
        return None
    text = m.group(1)
    try:
        moment = datetime.strptime(text, "%Y%m%dT%H%M%S.%f" if "." in text else "%Y%m%dT%H%M%S")
    except ValueError:  # month 13, second 61: a name, not a time
        return None
    return moment.replace(tzinfo=timezone.utc).timestamp()


def grabber_images(path: Path) -> list[Path]:
    """The ``frame_*_depth.*`` images of a folder (or its ``depth/``), in time order."""
    images = depth_files(_folder(path), PATTERN)
    stamps = [frame_time(p) for p in images]
    if all(s is not None for s in stamps):
        return [p for _, p in sorted(zip(stamps, images), key=lambda sp: (sp[0], sp[1].name))]
    return images


def detect(path: Path) -> bool:
    return path.is_dir() and bool(depth_files(_folder(path), PATTERN))


class PclGrabber(GenericFolder):
    """Depth frames of a PCL / OpenNI recording folder (see the module docstring)."""

    looked_in = "frame_*_depth.* in the folder or depth/"
    unknown_depth_scale = False  # PCL's recorders and grabber: millimetres

    def __init__(self, path, camera=None, intrinsics=None, depth_scale=None,
                 color: bool = False) -> None:
        super().__init__(path, camera, intrinsics, depth_scale)
        if color:
            missing = 0
            for i, (img, pose, stamp, *_) in enumerate(self._frames):
                rgb = self._rgb_image(img)
                missing += rgb is None
                self._frames[i] = (img, pose, stamp, rgb)
            if missing:
                self.notes.append(f"{missing} of {len(self._frames)} frame(s) have no "
                                  "frame_*_rgb.* image: inserted without colour")

    def depth_images(self, root: Path) -> list[Path]:
        return grabber_images(root)

    def stamp(self, image: Path) -> Optional[float]:
        return frame_time(image)

    def without_poses(self, root: Path, images: list, notes: list) -> list:
        notes.append("no poses (PCL's recorders write none): every frame at the identity "
                     "pose, a camera that did not move; the map is in its optical frame "
                     "(z forward, x right, y down)")
        return [(img, np.eye(4), self.stamp(img)) for img in images]

    @staticmethod
    def _rgb_image(depth: Path) -> Optional[Path]:
        stem = depth.name[:-len(depth.suffix)].removesuffix("_depth") + "_rgb"
        for folder in (depth.parent, depth.parent.parent / "rgb"):
            for suffix in RGB_SUFFIXES:
                if (folder / f"{stem}{suffix}").is_file():
                    return folder / f"{stem}{suffix}"
        return None


DATALOADER = Dataloader(
    "pcl_grabber", "PCL / OpenNI recordings (what pcl::ImageGrabber reads)",
    "frame_<time>_depth.tiff (mm, or float metres) [+ frame_<time>_rgb.*] + --intrinsics; "
    "poses optional (default: a fixed camera)", detect, PclGrabber, DEPTH_OPTIONS + ("color",))
