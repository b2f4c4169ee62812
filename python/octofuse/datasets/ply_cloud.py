"""Point clouds in PLY files, with the sensor origin from ``--origin`` or a sidecar
``NAME.origin.txt`` (the format is :mod:`octofuse.io.ply`)."""

from __future__ import annotations

from pathlib import Path

from octofuse.datasets.registry import Dataloader
from octofuse.io.ply import load_ply


def detect(path: Path) -> bool:
    return path.is_file() and path.suffix.lower() == ".ply"


def open_ply(path: Path, origin=None) -> list:
    return [load_ply(path, origin)]


DATALOADER = Dataloader("ply", "a PLY point cloud seen from one origin",
                        "a .ply file and its origin (NAME.origin.txt or --origin X Y Z)",
                        detect, open_ply, ("origin",))
