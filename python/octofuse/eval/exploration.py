"""Where to look next: the heading from a position whose field of view holds the most unknown
space within reach (unknown voxels in range that no occupied voxel hides), and the frontier
voxels (free voxels next to unknown space) it would face — a greedy next-best-view for the
camera + laser rig."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from octofuse.map import OccupancyMap
from octofuse.poses import up_rotation


@dataclass
class NextView:
    yaw: float              # radians, counter-clockwise from +x: the best heading
    unknown: int            # visible unknown cells in the field of view at that heading
    frontiers: int          # frontier voxels in the field of view at that heading
    yaws: np.ndarray        # the headings tried
    counts: np.ndarray      # visible unknown cells per heading


def _visible(m: OccupancyMap, p: np.ndarray, targets: np.ndarray, max_range: float,
             rotation: np.ndarray):
    d = targets - p
    dist = np.linalg.norm(d, axis=1)
    keep = (dist <= max_range) & (dist > 0)
    targets, d, dist = targets[keep], d[keep], dist[keep]
    if len(targets):
        hit, end = m.cast_ray(p, d, max_range=max_range, ignore_unknown=True)
        blocked = hit & (np.linalg.norm(end - p, axis=1) < dist - m.resolution)
        d = d[~blocked] @ rotation.T  # headings about the up axis
    return np.arctan2(d[:, 1], d[:, 0]) if len(d) else np.zeros(0)


def _in_view(azimuth: np.ndarray, yaws: np.ndarray, fov: float) -> np.ndarray:
    off = np.abs((azimuth[None, :] - yaws[:, None] + np.pi) % (2 * np.pi) - np.pi)
    return (off <= fov / 2).sum(axis=1)


def next_view(m: OccupancyMap, position, box, *, fov: float = np.radians(57.0),
              max_range: float = 4.0, depth: int = 15, steps: int = 72,
              up: str = "z") -> NextView:
    """The heading (yaw, radians) from ``position`` whose horizontal field of view ``fov``
    holds the most unknown cells of ``box=(min, max)`` (cells of tree depth ``depth``: 15 is
    twice the resolution) within ``max_range``, counting only cells a ray from the position
    reaches without meeting an occupied voxel. Also counts the frontier voxels in view.
    ``up`` is the map's axis the heading turns about (:func:`octofuse.poses.up_rotation`:
    yaw 0 along the axis after it)."""
    rotation = up_rotation(up)
    p = np.asarray(position, dtype=float)
    lo, hi = box
    yaws = np.linspace(-np.pi, np.pi, steps, endpoint=False)
    unknown = _in_view(_visible(m, p, m.unknown_voxels(lo, hi, depth=depth), max_range,
                                rotation), yaws, fov)
    frontier = _in_view(_visible(m, p, m.frontiers(box=(lo, hi)), max_range, rotation), yaws,
                        fov)
    best = int(np.argmax(unknown))
    return NextView(float(yaws[best]), int(unknown[best]), int(frontier[best]), yaws, unknown)
