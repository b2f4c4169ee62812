"""The dataloader registry: every input kind octofuse reads, how it is recognised, and one
call that opens any path as an iterable of captures.

A dataloader is one module of :mod:`octofuse.datasets` holding a ``DATALOADER``: its name,
what it reads, what the path must hold, ``detect(path)``, the class that opens it and the
options that class takes. :func:`open_input` picks the first whose ``detect`` accepts the
path (in :data:`ORDER`), unless one is named.
"""

from __future__ import annotations

import importlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Optional, Sized

from octofuse.captures import Capture, CaptureError


@dataclass(frozen=True)
class Dataloader:
    """One input kind: ``open(path, **options)`` gives its captures."""

    name: str
    summary: str  #: what it reads
    needs: str  #: what the path must hold
    detect: Callable[[Path], bool]
    open: Callable[..., Iterable[Capture]]
    options: tuple = ()  #: keyword options ``open`` takes


#: Modules of octofuse.datasets in detection order: files by suffix first (OctoMap's text
#: logs by their content, before the laser logs that share their suffixes), then folder
#: layouts from the most specific marker file to the generic layout.
ORDER = ("npz_capture", "ply_cloud", "pcd", "octomap_graph", "octomap_log", "hokuyo", "carmen",
         "rosbag", "kitti", "tum", "scannet", "threedmatch", "seven_scenes", "redwood", "generic")


def dataloaders() -> dict[str, Dataloader]:
    """Every dataloader by name, in detection order."""
    loaders = (importlib.import_module(f"octofuse.datasets.{m}").DATALOADER for m in ORDER)
    return {d.name: d for d in loaders}


def detect(path: str | os.PathLike) -> Dataloader:
    """The dataloader that recognises ``path``, or CaptureError saying what is known."""
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such file or folder")
    loaders = dataloaders()
    for loader in loaders.values():
        if loader.detect(p):
            return loader
    what = "folder" if p.is_dir() else f"file ({p.suffix or 'no suffix'})"
    raise CaptureError(f"{p}: no dataloader recognises this {what}; known: "
                       f"{', '.join(loaders)} ('octofuse datasets' says what each needs; "
                       "--dataloader NAME chooses one)")


def open_input(path: str | os.PathLike, dataloader: Optional[str] = None,
               **options) -> Iterable[Capture]:
    """The captures of ``path``, read by the named dataloader or the one that recognises it.

    ``options`` (e.g. ``intrinsics=``, ``camera=``, ``scanner=``, ``laser_pose=``, bag
    topics) go to the dataloader where it takes them; None values are left out. The result
    has ``.notes`` (what the dataloader assumed) when the dataloader keeps any.
    """
    p = Path(path)
    if dataloader is None:
        loader = detect(p)
    else:
        loaders = dataloaders()
        if dataloader not in loaders:
            raise ValueError(f"unknown dataloader {dataloader!r}; known: {', '.join(loaders)}")
        loader = loaders[dataloader]
        if not p.exists():
            raise FileNotFoundError(f"{p}: no such file or folder")
    given = {k: v for k, v in options.items() if v is not None}
    return loader.open(p, **{k: v for k, v in given.items() if k in loader.options})


def count(captures: Iterable[Capture]) -> Optional[int]:
    """The number of captures, when the source knows it without reading them."""
    return len(captures) if isinstance(captures, Sized) else None
