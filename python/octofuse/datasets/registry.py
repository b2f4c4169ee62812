"""The dataloader registry: every input kind octofuse reads, how it is recognised, and one
call that opens any path as an iterable of captures.

A dataloader is one module of :mod:`octofuse.datasets` holding a ``DATALOADER``: its name,
what it reads, what the path must hold, ``detect(path)``, the class that opens it and the
options that class takes. :func:`open_input` picks the first whose ``detect`` accepts the
path (in :data:`ORDER`), unless one is named. A folder that no layout recognises but that
holds one file a dataloader reads (``orebro/orebro.gfs.log``) is that file.
"""

from __future__ import annotations

import importlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, NamedTuple, Optional, Sized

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
         "rosbag", "kitti", "tum", "scannet", "threedmatch", "seven_scenes", "redwood",
         "slambook", "pcl_grabber", "generic")


class Opened(NamedTuple):
    """An input as its dataloader opened it."""

    dataloader: str  #: the dataloader's name
    path: Path  #: what it read: the input, or the one file of a folder input
    captures: Iterable[Capture]
    notes: list  #: how the input was taken (a folder as its one file), for the user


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


#: files of a folder looked at for "a folder holding one log or cloud" (more: not that)
FOLDER_FILES_LIMIT = 1000


def _only_file(folder: Path, loaders) -> Optional[tuple[Dataloader, Path]]:
    """(its dataloader, the file) when ``folder`` holds exactly one file that one of
    ``loaders`` reads; CaptureError naming them when it holds several; else None."""
    found = []
    try:
        entries = sorted(folder.iterdir())[:FOLDER_FILES_LIMIT]
    except OSError:
        return None
    for entry in entries:
        if entry.name.startswith(".") or not entry.is_file():
            continue
        loader = next((d for d in loaders if d.detect(entry)), None)
        if loader is not None:
            found.append((loader, entry))
    if len(found) > 1:
        names = ", ".join(f.name for _, f in found[:5]) + (", ..." if len(found) > 5 else "")
        raise CaptureError(f"{folder}: no layout of a folder, and {len(found)} files of "
                           f"inputs ({names}): name the ones to read")
    return found[0] if found else None


def resolve(path: str | os.PathLike, dataloader: Optional[str] = None
            ) -> tuple[Dataloader, Path, list]:
    """(the dataloader, the path it reads, notes) of an input: the named dataloader or the
    first that recognises ``path``; a folder none recognises (or the named one does not),
    holding one file that it reads, is that file (said in the notes)."""
    p = Path(path)
    loaders = dataloaders()
    if dataloader is not None and dataloader not in loaders:
        raise ValueError(f"unknown dataloader {dataloader!r}; known: {', '.join(loaders)}")
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such file or folder")
    candidates = [loaders[dataloader]] if dataloader else list(loaders.values())
    for loader in candidates:
        if loader.detect(p):
            return loader, p, []
    if p.is_dir():
        only = _only_file(p, candidates)
        if only is not None:
            loader, file = only
            return loader, file, [f"a folder holding one {loader.name} input: read {file.name}"]
    if dataloader:  # the named one reads the path as it is, and says what is wrong
        return loaders[dataloader], p, []
    what = "folder" if p.is_dir() else f"file ({p.suffix or 'no suffix'})"
    raise CaptureError(f"{p}: no dataloader recognises this {what}; known: "
                       f"{', '.join(loaders)} ('octofuse datasets' says what each needs; "
                       "--dataloader NAME chooses one)")


def detect(path: str | os.PathLike) -> Dataloader:
    """The dataloader that recognises ``path``, or CaptureError saying what is known."""
    return resolve(path)[0]


def open_input(path: str | os.PathLike, dataloader: Optional[str] = None,
               **options) -> Iterable[Capture]:
    """The captures of ``path``, read by the named dataloader or the one that recognises it.

    ``options`` (e.g. ``intrinsics=``, ``camera=``, ``scanner=``, ``laser_pose=``, bag
    topics) go to the dataloader where it takes them; None values are left out. Depth
    layouts, laser logs and .npz/.ply files (a :class:`CaptureList`) say what they assumed
    in ``.notes``; depth layouts and .npz/.ply files have ``.camera``, laser logs and
    .npz/.ply files ``.scanner``.
    """
    return open_source(path, dataloader, **options).captures


def open_source(path: str | os.PathLike, dataloader: Optional[str] = None,
                **options) -> Opened:
    """:func:`open_input`, saying which dataloader read what (:class:`Opened`)."""
    loader, p, notes = resolve(path, dataloader)
    given = {k: v for k, v in options.items() if v is not None}
    captures = loader.open(p, **{k: v for k, v in given.items() if k in loader.options})
    return Opened(loader.name, p, CaptureList(captures) if type(captures) is list else captures,
                  notes)


def count(captures: Iterable[Capture]) -> Optional[int]:
    """The number of captures, when the source knows it without reading them."""
    return len(captures) if isinstance(captures, Sized) else None
