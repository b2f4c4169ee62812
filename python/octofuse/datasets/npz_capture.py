"""octofuse's own ``.npz`` captures (the format is :mod:`octofuse.io.npz`)."""

from __future__ import annotations

from pathlib import Path

from octofuse.datasets.registry import Dataloader
from octofuse.io.npz import load_npz


def detect(path: Path) -> bool:
    return path.is_file() and path.suffix.lower() == ".npz"


DATALOADER = Dataloader("npz", "octofuse .npz captures (depth frames, scans, clouds, sequences)",
                        "a .npz file written by octofuse (format version 1)", detect, load_npz)
