"""Pieces the commands share: the user-error type, checked argument types, the sensor-model
options, output checks, and the map summary the commands print."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Sequence

import numpy as np

from octofuse.map import OccupancyMap
from octofuse.sensors import XTION_PAPER_MODEL

EXIT_USAGE = 2


class UsageError(Exception):
    """A user error: reported in one line, exit code 2."""


def checked(convert, ok, what: str, kind: str = "number"):
    """An argparse type: ``convert`` the text, then require ``ok(value)`` ("must ``what``")."""
    def parse(text: str):
        try:
            value = convert(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a {kind}: {text!r}") from None
        if not ok(value):
            raise argparse.ArgumentTypeError(f"must {what}, got {value}")
        return value
    return parse


probability = checked(float, lambda v: 0.0 < v < 1.0, "lie in (0, 1)")
positive = checked(float, lambda v: bool(np.isfinite(v) and v > 0), "be > 0")
count_type = checked(int, lambda v: v >= 1, "be >= 1", "whole number")


def sensor_model(text: str):
    """``HIT,MISS`` probabilities, the name of a preset model (``xtion_paper``), or a noise
    model file (``FILE.json``, octofuse.noise: the range-dependent model), returned as its
    path once it has been read."""
    presets = {"xtion_paper": XTION_PAPER_MODEL, "octomap": {"prob_hit": 0.7, "prob_miss": 0.4}}
    if text.lower().endswith(".json"):
        from octofuse.noise import NoiseModel

        try:
            NoiseModel.load(text)
        except (OSError, ValueError) as e:
            raise argparse.ArgumentTypeError(str(e)) from None
        return text
    if text in presets:
        return presets[text]["prob_hit"], presets[text]["prob_miss"]
    parts = text.split(",")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(
            f"expected HIT,MISS or one of {', '.join(presets)}, got {text!r}")
    return probability(parts[0]), probability(parts[1])


def check_output(output: str, suffixes: Sequence[str], inputs: Sequence[str] = ()) -> Path:
    out = Path(output)
    if out.suffix.lower() not in suffixes:
        raise UsageError(f"{out}: unknown output format {out.suffix or '(none)'!r}; "
                         f"use {' or '.join(suffixes)}")
    for name in inputs:
        if Path(name).exists() and Path(name).resolve() == out.resolve():
            raise UsageError(f"{out}: refusing to overwrite an input")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"{out}: cannot create its folder ({e.strerror})") from None
    return out


def map_summary(m: OccupancyMap) -> dict:
    st = m.stats
    bounds = m.bounds
    return {
        "resolution": st.resolution, "nodes": st.nodes, "leaves": st.leaves,
        "occupied_leaves": st.occupied_leaves, "free_leaves": st.free_leaves,
        "occupied_volume_m3": round(st.occupied_volume, 6),
        "free_volume_m3": round(st.free_volume, 6), "memory_bytes": st.memory_bytes,
        "bounds_min": None if bounds is None else [round(v, 6) for v in bounds[0].tolist()],
        "bounds_max": None if bounds is None else [round(v, 6) for v in bounds[1].tolist()],
    }


def print_table(d: dict) -> None:
    width = max(len(k) for k in d)
    for k, v in d.items():
        print(f"  {k:<{width}}  {v}")


def read_poses(path: str) -> np.ndarray:
    """Body poses (F, 4, 4) from .npy, or text rows of 'x y yaw' or 16 numbers."""
    from octofuse.poses import as_pose, planar_pose

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such poses file")
    try:
        if p.suffix == ".npy":
            a = np.load(p, allow_pickle=False)
        else:
            a = np.loadtxt(p, ndmin=2, comments="#")
            if a.shape[1] == 3:
                a = np.stack([planar_pose(x, y, yaw) for x, y, yaw in a])
            elif a.shape[1] == 16:
                a = a.reshape(-1, 4, 4)
            else:
                raise ValueError(f"rows have {a.shape[1]} numbers, expected 3 or 16")
        a = np.asarray(a, float).reshape(-1, 4, 4)
        return np.stack([as_pose(q, f"pose {i + 1}") for i, q in enumerate(a)])
    except ValueError as e:
        raise UsageError(f"{p}: {e}") from None


