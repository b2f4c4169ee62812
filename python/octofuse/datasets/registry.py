"""Opening any supported input — a capture file or a dataset — as an iterable of captures."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable, Optional, Sized

import numpy as np

from octofuse.captures import Capture, CaptureError
from octofuse.io.npz import load_npz
from octofuse.datasets.carmen import CarmenLog
from octofuse.datasets.hokuyo import HokuyoLog
from octofuse.datasets.tum import TumRgbd
from octofuse.io.ply import load_ply

KINDS = {
    ".npz": "octofuse .npz capture",
    ".ply": "PLY point cloud",
    ".dat": "Hokuyo log (BreezySLAM format)",
    ".log": "CARMEN laser log",
    ".clf": "CARMEN laser log",
    ".bag": "ROS 1 bag",
    ".mcap": "ROS 2 bag (mcap)",
    "/": "TUM RGB-D folder or ROS 2 bag folder",
}


def open_input(path: str | os.PathLike, origin: Optional[np.ndarray] = None,
               **bag_options) -> Iterable[Capture]:
    """The captures of ``path``: a folder is a TUM RGB-D dataset or a ROS 2 bag; files go by
    suffix (``.npz``, ``.ply``, ``.dat`` Hokuyo, ``.log``/``.clf`` CARMEN, ``.bag`` ROS 1,
    ``.mcap``/``.db3`` ROS 2). ``bag_options`` go to :class:`~octofuse.datasets.RosBag`."""
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such file or folder")
    if p.is_dir() and (p / "metadata.yaml").is_file() or p.suffix.lower() in (".bag", ".mcap", ".db3"):
        from octofuse.datasets.rosbag import RosBag

        return RosBag(p, **bag_options)
    if p.is_dir():
        if not (p / "depth.txt").is_file():
            raise CaptureError(f"{p}: a folder input must be a TUM RGB-D dataset (depth.txt) "
                               "or a ROS 2 bag (metadata.yaml)")
        return TumRgbd(p)
    suffix = p.suffix.lower()
    if suffix == ".npz":
        return load_npz(p)
    if suffix == ".ply":
        return [load_ply(p, origin)]
    if suffix == ".dat":
        return HokuyoLog(p)
    if suffix in (".log", ".clf"):
        return CarmenLog(p)
    raise CaptureError(f"{p}: unknown input format {suffix or '(no suffix)'!r}; known: "
                       f"{', '.join(f'{k} ({v})' for k, v in KINDS.items())}")


def count(captures: Iterable[Capture]) -> Optional[int]:
    return len(captures) if isinstance(captures, Sized) else None
