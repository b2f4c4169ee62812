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


#: Modules of octofuse.datasets in detection order: files by suffix first, then folder
#: layouts from the most specific marker file to the generic layout.
ORDER = ("npz_capture", "ply_cloud", "hokuyo", "carmen", "rosbag", "tum", "scannet",
         "threedmatch", "seven_scenes", "redwood", "generic")


class CaptureList(list):
    """Captures a dataloader reads all at once (.npz, .ply): a list with what the other
    dataloaders' results say of themselves: ``camera`` (the depth frames' camera; None
    without depth frames or with several cameras), ``scanner`` (likewise, of the laser
    scans) and ``notes`` (what the dataloader assumed: nothing, the files say it all)."""

    def __init__(self, captures: Iterable[Capture] = (), notes: Iterable[str] = ()) -> None:
        super().__init__(captures)
        self.notes = list(notes)

    def _one(self, kind, field: str):
        found = [getattr(c, field) for c in self if isinstance(c, kind)]
        return found[0] if found and all(f == found[0] for f in found) else None

    @property
    def camera(self):
        from octofuse.captures import DepthFrame

        return self._one(DepthFrame, "camera")

    @property
    def scanner(self):
        from octofuse.captures import LaserScan

        return self._one(LaserScan, "scanner")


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
    topics) go to the dataloader where it takes them; None values are left out. Depth
    layouts, laser logs and .npz/.ply files (a :class:`CaptureList`) say what they assumed
    in ``.notes``; depth layouts and .npz/.ply files have ``.camera``, laser logs and
    .npz/.ply files ``.scanner``.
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
    captures = loader.open(p, **{k: v for k, v in given.items() if k in loader.options})
    return CaptureList(captures) if type(captures) is list else captures


def count(captures: Iterable[Capture]) -> Optional[int]:
    """The number of captures, when the source knows it without reading them."""
    return len(captures) if isinstance(captures, Sized) else None
