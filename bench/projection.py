"""The 2D projection of a whole building: a synthetic laser map of a 200 m x 200 m floor
(a few long walls, scans from a grid of poses), projected over octofuse project's default
band (0.05..2.0 m); prints the map's size, the projection's time and the process's peak
memory.

    python bench/projection.py [--size 200] [--resolution 0.05] [--spacing 15]
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python"))

from octofuse import UTM_30LX, OccupancyMap  # noqa: E402
from octofuse.poses import planar_pose  # noqa: E402

LASER_HEIGHT = 0.3


def building_walls(size: float) -> np.ndarray:
    """Wall segments (W, 2, 2) of a square floor of ``size`` metres: the outer walls, three
    long walls across it with a door near each end, and two along it."""
    s = size
    walls = [((0, 0), (s, 0)), ((s, 0), (s, s)), ((s, s), (0, s)), ((0, s), (0, 0))]
    for y in (0.25 * s, 0.5 * s, 0.75 * s):
        walls += [((0.05 * s, y), (0.45 * s, y)), ((0.5 * s, y), (0.95 * s, y))]
    for x in (0.33 * s, 0.66 * s):
        walls += [((x, 0.3 * s), (x, 0.45 * s)), ((x, 0.55 * s), (x, 0.7 * s))]
    return np.array(walls, float)


def scan_ranges(walls: np.ndarray, x: float, y: float, yaw: float, scanner=UTM_30LX):
    """The ranges a scanner at (x, y, yaw) measures to the nearest wall (inf: no return)."""
    angles = yaw + scanner.angle_min + scanner.angle_increment * np.arange(scanner.beams)
    d = np.stack([np.cos(angles), np.sin(angles)], -1)  # (B, 2)
    a, b = walls[:, 0], walls[:, 1]  # (W, 2)
    e = b - a
    o = np.array([x, y])
    denom = d[:, None, 0] * e[None, :, 1] - d[:, None, 1] * e[None, :, 0]
    w = a[None, :, :] - o
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[..., 0] * e[None, :, 1] - w[..., 1] * e[None, :, 0]) / denom
        u = (w[..., 0] * d[:, None, 1] - w[..., 1] * d[:, None, 0]) / denom
    hit = (t > 0) & (u >= 0) & (u <= 1) & np.isfinite(t)
    r = np.where(hit, t, np.inf).min(axis=1)
    return np.where(r < scanner.max_range, r, np.inf)


def building_map(size: float = 200.0, resolution: float = 0.05,
                 spacing: float = 15.0) -> OccupancyMap:
    """A laser map of the floor: one UTM-30LX scan (30 m) from every point of a grid of
    ``spacing`` metres, at the laser's height."""
    walls = building_walls(size)
    m = OccupancyMap(resolution)
    steps = np.arange(spacing / 2, size, spacing)
    for i, x in enumerate(steps):
        for j, y in enumerate(steps):
            yaw = 0.7 * (i + 2 * j)
            m.insert_scan(scan_ranges(walls, x, y, yaw), scanner=UTM_30LX,
                          pose=planar_pose(x, y, yaw, LASER_HEIGHT))
    return m


def main() -> None:
    from octofuse.grid2d import project

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=float, default=200.0, help="floor side, metres")
    ap.add_argument("--resolution", type=float, default=0.05, help="map resolution, metres")
    ap.add_argument("--spacing", type=float, default=15.0, help="metres between scans")
    args = ap.parse_args()
    start = time.perf_counter()
    m = building_map(args.size, args.resolution, args.spacing)
    built = time.perf_counter() - start
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    start = time.perf_counter()
    grid = project(m, 0.05, 2.0)
    seconds = time.perf_counter() - start
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    counts = {n: int((grid.state == v).sum()) for n, v in (("occupied", 1), ("free", 0))}
    st = m.stats
    print(f"{args.size:g} m x {args.size:g} m laser map at {args.resolution:g} m: {st.leaves} "
          f"leaves, built in {built:.1f} s")
    print(f"project (band 0.05..2.0 m): {grid.state.shape[0]}x{grid.state.shape[1]} cells "
          f"({counts['occupied']} occupied, {counts['free']} free) in {seconds:.2f} s; peak "
          f"RSS {before:.0f} MiB before, {peak:.0f} MiB after")


if __name__ == "__main__":
    main()
