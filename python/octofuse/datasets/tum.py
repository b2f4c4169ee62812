"""TUM RGB-D benchmark folders: ``depth.txt``, ``depth/*.png`` and ``groundtruth.txt``.

Each depth frame is paired with the nearest motion-capture pose; pairs further apart than
``max_difference`` seconds (TUM's tools: 20 ms) are skipped and counted in ``skipped``.
"""

from __future__ import annotations

import math
import os
import re
import warnings
from pathlib import Path
from typing import Iterator, Optional

import numpy as np

from octofuse.captures import CaptureError, DepthFrame
from octofuse.poses import pose_from_quaternion
from octofuse.sensors import TUM_FREIBURG1, TUM_FREIBURG2, TUM_FREIBURG3, DepthCamera


def _read_list(path: Path, columns: int) -> list[list[str]]:
    if not path.is_file():
        raise CaptureError(f"{path}: missing (a TUM folder needs depth.txt and groundtruth.txt)")
    rows = []
    for n, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        fields = line.replace(",", " ").split()
        if len(fields) < columns:
            raise CaptureError(f"{path}:{n}: expected {columns} fields, got {len(fields)}")
        rows.append(fields)
    return rows


def _numbers(path: Path, rows: list[list[str]], columns: int) -> np.ndarray:
    """The first ``columns`` fields of every row as finite numbers, or CaptureError."""
    out = np.empty((len(rows), columns))
    for i, row in enumerate(rows):
        for j in range(columns):
            try:
                v = float(row[j])
            except ValueError:
                v = math.nan
            if not math.isfinite(v):
                raise CaptureError(f"{path}: row {i + 1}: field {j + 1} is {row[j][:40]!r}, "
                                   "not a finite number")
            out[i, j] = v
    return out


def camera_for_folder(folder: Path) -> DepthCamera:
    name = folder.name.lower()
    for pattern, camera in ((r"freiburg2|fr2", TUM_FREIBURG2), (r"freiburg3|fr3", TUM_FREIBURG3)):
        if re.search(pattern, name):
            return camera
    return TUM_FREIBURG1


class TumRgbd:
    """Depth frames of a TUM RGB-D folder with their ground-truth poses.

    Args:
        folder: holds ``depth.txt``, the PNGs it names, and ``groundtruth.txt``.
        camera: the calibration; by default freiburg1/2/3 from the folder's name (fr1 if
            it names none).
        max_difference: largest allowed time between a frame and its pose, seconds.
    """

    def __init__(self, folder: str | os.PathLike, camera: Optional[DepthCamera] = None,
                 max_difference: float = 0.02) -> None:
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise FileNotFoundError(f"{self.folder}: no such TUM folder")
        self.camera = camera or camera_for_folder(self.folder)
        depth_rows = _read_list(self.folder / "depth.txt", 2)
        gt_rows = _read_list(self.folder / "groundtruth.txt", 8)
        gt = _numbers(self.folder / "groundtruth.txt", gt_rows, 8)
        stamps = _numbers(self.folder / "depth.txt", depth_rows, 1)[:, 0]
        if len(gt) == 0:
            raise CaptureError(f"{self.folder / 'groundtruth.txt'}: no poses")
        for line_no, g in enumerate(gt, 1):
            try:
                pose_from_quaternion(g[1:4], g[4:8])
            except ValueError as e:
                raise CaptureError(f"{self.folder / 'groundtruth.txt'}: pose {line_no}: {e}") from None
        order = np.argsort(gt[:, 0])
        gt = gt[order]
        idx = np.clip(np.searchsorted(gt[:, 0], stamps), 1, len(gt) - 1) if len(gt) > 1 else \
            np.zeros(len(stamps), int)
        if len(gt) > 1:
            idx = np.where(np.abs(gt[idx - 1, 0] - stamps) <= np.abs(gt[idx, 0] - stamps),
                           idx - 1, idx)
        ok = np.abs(gt[idx, 0] - stamps) <= max_difference
        self.skipped = int((~ok).sum())
        self._frames = [(stamps[i], depth_rows[i][1], gt[idx[i]]) for i in np.nonzero(ok)[0]]

    def __len__(self) -> int:
        return len(self._frames)

    def __iter__(self) -> Iterator[DepthFrame]:
        from PIL import Image

        for stamp, name, g in self._frames:
            path = self.folder / name
            try:
                with warnings.catch_warnings():
                    # past Image.MAX_IMAGE_PIXELS Pillow warns (and past twice that raises)
                    warnings.simplefilter("error", Image.DecompressionBombWarning)
                    with Image.open(path) as im:
                        if im.size != (self.camera.width, self.camera.height):
                            raise CaptureError(f"{path}: the depth image is {im.size[0]}x"
                                               f"{im.size[1]}, the camera "
                                               f"{self.camera.name!r} {self.camera.width}x"
                                               f"{self.camera.height}")
                        depth = np.asarray(im)
            except CaptureError:
                raise
            except (OSError, ValueError, SyntaxError, Image.DecompressionBombError,
                    Image.DecompressionBombWarning) as e:
                raise CaptureError(f"{path}: cannot read depth image ({e})") from None
            if depth.dtype != np.uint16 or depth.ndim != 2:
                raise CaptureError(f"{path}: expected a 16-bit single-channel PNG, got "
                                   f"{depth.dtype} {depth.shape}")
            yield DepthFrame(depth, self.camera, pose_from_quaternion(g[1:4], g[4:8]), float(stamp))
