"""The ``--up`` option of view, project and frontiers: which of the map's axes points up,
and the one warning when the poses a map was made from say the world's up is another axis
(7-Scenes and KinectFusion worlds are the first camera's frame: their up is -y)."""

from __future__ import annotations

import argparse
import math
import zipfile
import zlib
from pathlib import Path
from typing import Optional

import numpy as np

from octofuse.poses import UP_AXES, nearest_axis, world_up

#: the smallest agreement of the poses' up vectors (the length of their mean) worth a
#: warning: below it the sensors were tilted every which way and the mean says little
MIN_AGREEMENT = 0.5


def up_axis(text: str) -> str:
    """An argparse type: x, y, z, -x, -y, -z (a leading + allowed)."""
    value = text.strip().lower().removeprefix("+")
    if value not in UP_AXES:
        raise argparse.ArgumentTypeError(f"expected one of {', '.join(UP_AXES)}, got {text!r}")
    return value


def add_up_argument(parser, what: str) -> None:
    parser.add_argument("--up", type=up_axis, default="z", metavar="AXIS",
                        help=f"the map's axis that points up: x, y, z, -x, -y or -z; {what}")


def signed(axis: str) -> str:
    return axis if axis.startswith("-") else f"+{axis}"


def capture_poses(captures, cheap: bool = False):
    """(poses (P, 4, 4), optical (P,), oriented (P,)) of a dataloader's captures: each
    frame's or scan's world-from-sensor pose, whether it is an optical camera frame, and
    whether it has an orientation (a point cloud has only its origin). ``cheap``: only
    sources whose poses are read without reading every capture (depth folders, .npz and
    .ply files); None for the others."""
    from octofuse.captures import DepthFrame, PointCloud
    from octofuse.datasets.depth_folder import DepthFolder

    if isinstance(captures, DepthFolder):
        poses = captures.poses()
        flags = np.ones(len(poses), bool)
        return poses, flags, flags
    if cheap and not isinstance(captures, list):
        return None
    poses, optical, oriented = [], [], []
    for capture in captures:
        if isinstance(capture, PointCloud):
            pose = np.eye(4)
            pose[:3, 3] = capture.origin
        else:
            pose = np.asarray(capture.pose, float)
        poses.append(pose)
        optical.append(isinstance(capture, DepthFrame))
        oriented.append(not isinstance(capture, PointCloud))
    return (np.array(poses, float).reshape(-1, 4, 4), np.array(optical, bool),
            np.array(oriented, bool))


def npz_poses(path: Path):
    """:func:`capture_poses` of an octofuse ``.npz`` capture, reading its poses only (not its
    images or ranges); None for a point cloud (no orientation) or an unknown kind."""
    from octofuse.io.npz import read_arrays

    arrays = read_arrays(path, keys={"kind", "pose", "poses"})
    kind = str(arrays.get("kind", ""))
    poses = arrays.get("poses", arrays.get("pose"))
    if kind not in ("depth_frame", "depth_sequence", "laser_scan", "scan_sequence") or \
            poses is None:
        return None
    poses = np.asarray(poses, float).reshape(-1, 4, 4)
    flags = np.ones(len(poses), bool)
    return poses, flags if kind.startswith("depth") else ~flags, flags


def sidecar_poses(map_path: str):
    """The poses of the inputs the map's config (``MAP.yaml``, written by convert) lists,
    where they are cheap to read; None when there is no such config or it says nothing
    (the config is a hint: an unreadable one or a moved input is passed over)."""
    from octofuse.captures import CaptureError
    from octofuse.config import MappingConfig
    from octofuse.datasets.registry import open_input

    config_path = Path(f"{map_path}.yaml")
    if not config_path.is_file():
        return None
    parts = []
    try:
        config = MappingConfig.load(config_path)
        dataloader = config.input.dataloader
        for name in config.input.inputs:
            try:
                if dataloader in (None, "npz") and Path(name).suffix.lower() == ".npz":
                    got = npz_poses(Path(name))
                else:
                    captures = open_input(name, dataloader, **config.dataloader_options())
                    got = capture_poses(captures, cheap=True)
            except (OSError, ValueError, CaptureError, ImportError, zipfile.BadZipFile,
                    zlib.error):
                continue
            if got is not None:
                parts.append(got)
    except (OSError, ValueError, ImportError):
        return None
    if not parts:
        return None
    return tuple(np.concatenate([p[i] for p in parts]) for i in range(3))


def up_warning(up: str, poses_found, source: str) -> Optional[str]:
    """The warning when the poses (as :func:`capture_poses` gives them) say the world's up
    is not ``up``, else None. ``source`` says where the poses come from."""
    if poses_found is None:
        return None
    poses, optical, oriented = poses_found
    if not oriented.any():
        return None
    vector, agreement = world_up(poses[oriented], optical[oriented])
    axis = nearest_axis(vector)
    if agreement < MIN_AGREEMENT or axis == up:
        return None
    cameras = int((optical & oriented).sum())
    others = int(oriented.sum()) - cameras
    counted = " and ".join(f"{n} {what}" for n, what in ((cameras, "camera frames"),
                                                          (others, "laser or robot poses")) if n)
    e = np.zeros(3)
    e["xyz".index(axis[-1])] = -1.0 if axis.startswith("-") else 1.0
    angle = math.degrees(math.acos(min(1.0, float(vector @ e))))
    return (f"the poses of {source} ({counted}) say the world's up is {signed(axis)}, not "
            f"{signed(up)} (their mean up vector lies {angle:.0f} degrees from "
            f"{signed(axis)}): pass --up {axis}")


def warn_about_up(map_path: str, up: str, extra=None, extra_source: str = "") -> None:
    """Prints the one up-axis warning (see :func:`up_warning`) for a map: from the poses
    ``extra`` (e.g. view's --poses) if given, else from the map's config's inputs."""
    import sys

    if extra is not None:
        warning = up_warning(up, extra, extra_source)
    else:
        warning = up_warning(up, sidecar_poses(map_path), f"its inputs ({map_path}.yaml)")
    if warning:
        print(f"octofuse: warning: {map_path}: {warning}", file=sys.stderr)
