"""octomap_server's point-cloud filters, before insertion: the height band (its
``pointcloud_min/max_x/y/z`` pass-through) and the ground plane (its ``filter_ground``).

Both work in the frame the points are given in; octomap_server applies them in the robot's
base frame (z up, the ground at z = 0), which is the world frame of a robot on a flat floor.
"""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

from octofuse._support.validate import as_points

#: octomap_server's defaults: ground_filter/distance, /angle (radians), /plane_distance.
GROUND_DISTANCE = 0.04
GROUND_ANGLE = 0.15
GROUND_PLANE_DISTANCE = 0.07
_MIN_POINTS = 50      # octomap_server skips ground extraction for smaller clouds
_MIN_REMAINING = 10   # ... and stops looking for planes below this many points


def height_band(points, min: Optional[Sequence[float]] = None,
                max: Optional[Sequence[float]] = None) -> np.ndarray:
    """The mask (N,) of points inside ``[min, max]`` per axis, both included (PCL's
    PassThrough, as octomap_server's ``pointcloud_min_x`` ... ``pointcloud_max_z``); None or
    ±inf leaves an axis open. Points outside give no information at all (no free space)."""
    p = as_points(points)
    lo = np.full(3, -np.inf) if min is None else np.asarray(min, dtype=float)
    hi = np.full(3, np.inf) if max is None else np.asarray(max, dtype=float)
    if lo.shape != (3,) or hi.shape != (3,):
        raise ValueError("min and max must be 3 numbers each (use ±inf for an open axis)")
    if np.any(np.isnan(lo)) or np.any(np.isnan(hi)) or np.any(lo > hi):
        raise ValueError(f"height band min {lo.tolist()} must not exceed max {hi.tolist()}")
    return np.all((p >= lo) & (p <= hi), axis=1)


def plane_draws(points: np.ndarray, rng: np.random.Generator, iterations: int,
                min_cross: float = 1e-12):
    """RANSAC's draws: for each of ``iterations`` draws of three distinct points of
    ``points`` (N, 3), (the first point, the unit normal of the plane through the three).
    Draws whose cross product is shorter than ``min_cross`` (repeated or collinear points)
    are left out, and still count as draws."""
    n = len(points)
    for _ in range(iterations):
        a, b, c = points[rng.choice(n, 3, replace=False)]
        normal = np.cross(b - a, c - a)
        norm = np.linalg.norm(normal)
        if norm < min_cross:
            continue
        normal /= norm
        yield a, normal


def _fit_plane(p: np.ndarray, angle: float, distance: float, iterations: int,
               rng: np.random.Generator):
    """RANSAC for a plane whose normal is within ``angle`` of z (PCL's
    SACMODEL_PERPENDICULAR_PLANE): (normal, d, inlier mask) of the most inliers, or None."""
    best = None
    cos_eps = np.cos(angle)
    for a, normal in plane_draws(p, rng, iterations):
        if abs(normal[2]) < cos_eps:
            continue
        d = -normal @ a
        inliers = np.abs(p @ normal + d) <= distance
        if best is None or inliers.sum() > best[2].sum():
            best = (normal, d, inliers)
    if best is None:
        return None
    # least-squares refinement on the inliers (PCL's setOptimizeCoefficients)
    q = p[best[2]]
    centre = q.mean(axis=0)
    normal = np.linalg.svd(q - centre, full_matrices=False)[2][-1]
    if normal[2] < 0:
        normal = -normal
    if abs(normal[2]) < cos_eps:
        return best
    d = -normal @ centre
    return normal, d, np.abs(p @ normal + d) <= distance


def ground_mask(points, *, distance: float = GROUND_DISTANCE, angle: float = GROUND_ANGLE,
                plane_distance: float = GROUND_PLANE_DISTANCE, iterations: int = 200,
                seed: int = 0) -> np.ndarray:
    """The mask (N,) of ground points, octomap_server's ``filterGroundPlane``: find planes
    whose normal lies within ``angle`` radians of z (RANSAC, ``iterations`` draws, inliers
    within ``distance`` m); the first whose offset from z = 0 is below ``plane_distance`` is
    the ground, other planes are set aside and the search goes on. Without a ground plane,
    points with |z| <= plane_distance are the ground. Clouds under 50 points have no ground.
    Seeded: the same cloud gives the same mask."""
    p = as_points(points)
    for name, v in (("distance", distance), ("angle", angle), ("plane_distance", plane_distance)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be finite and > 0, got {v}")
    ground = np.zeros(len(p), dtype=bool)
    if len(p) < _MIN_POINTS:
        return ground
    rng = np.random.default_rng(seed)
    remaining = np.arange(len(p))
    while len(remaining) > _MIN_REMAINING:
        fit = _fit_plane(p[remaining], angle, distance, int(iterations), rng)
        if fit is None or not fit[2].any():
            break
        normal, d, inliers = fit
        if abs(d) < plane_distance:
            ground[remaining[inliers]] = True
            return ground
        remaining = remaining[~inliers]
    return np.abs(p[:, 2]) <= plane_distance
