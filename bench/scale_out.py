"""The distributed engine's stages, measured in one process, and whole runs on a LocalCluster.

    python bench/scale_out.py [--frames N] [--resolution 0.05] [--workers 1 2]

Per frame of the real TUM fr1/xyz sequence (../shared/data; synthetic Kinect frames when it is
absent): the map step (record the update set), its size on the wire (keys uint16 x 3 +
log-odds float32 = 10 bytes per update), the reduce step (apply the set to group maps), the
compose step, and the serial insert for comparison. The same for synthetic 3D LiDAR scans of a campus (a 3D laser log). Then build_map on
LocalClusters of the
given worker counts against the serial pipeline (same bytes checked). These are the inputs of
docs/design.md's "Scale on paper".
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

from octofuse import KINECT_V1, OccupancyMap  # noqa: E402
from octofuse.config import MappingConfig  # noqa: E402
from octofuse.map import shard_levels_of  # noqa: E402
from octofuse.pipeline import build_map, insert_capture, open_inputs  # noqa: E402

TUM = ROOT.parent / "shared" / "data" / "tum_fr1_xyz"


def captures(config: MappingConfig, n: int):
    if TUM.is_dir():
        [(_, source)] = open_inputs(config, [str(TUM)])
        return list(source)[:n], "TUM fr1/xyz"
    from synthetic import kinect_frame

    from octofuse.captures import DepthFrame

    frames = [kinect_frame(seed=i, yaw=0.05 * i, x=0.02 * i) for i in range(n)]
    return [DepthFrame(d, KINECT_V1, p) for d, p in frames], "synthetic Kinect"


def stages(config: MappingConfig, frames: list, groups: int) -> dict:
    from octofuse import distributed

    levels = shard_levels_of(config.map.resolution)
    record = OccupancyMap(config.map.resolution, threads=1)
    t_map, sizes, sets = [], [], []
    for capture in frames:
        t = time.perf_counter()
        with record.recording() as s:
            insert_capture(record, capture, config)
        t_map.append(time.perf_counter() - t)
        sets += s
        sizes.append(sum(len(k) for k, _ in s))
    t = time.perf_counter()
    cut = []
    for keys, log_odds in sets:
        g = distributed.shard_groups(keys, levels, groups)
        cut.append([(keys[g == i], log_odds[g == i]) for i in range(groups)])
    t_shuffle = time.perf_counter() - t
    parts = [OccupancyMap(config.map.resolution, threads=1) for _ in range(groups)]
    t_reduce = [0.0] * groups
    for frame in cut:
        for i, (keys, log_odds) in enumerate(frame):
            t = time.perf_counter()
            parts[i].apply_update_set(keys, log_odds)
            t_reduce[i] += time.perf_counter() - t
    group_bytes = [len(p.to_bytes("ot")) for p in parts]
    t = time.perf_counter()
    composed = OccupancyMap.compose(parts)
    t_compose = time.perf_counter() - t
    serial = OccupancyMap(config.map.resolution, threads=1)
    t = time.perf_counter()
    for capture in frames:
        insert_capture(serial, capture, config)
    t_serial = time.perf_counter() - t
    assert composed.to_bytes("bt") == serial.to_bytes("bt"), "composed map differs"
    return {"map_ms_per_frame": 1e3 * statistics.median(t_map),
            "updates_per_frame": statistics.median(sizes),
            "wire_kB_per_frame": statistics.median(sizes) * 10 / 1e3,
            "shuffle_ms_per_frame": 1e3 * t_shuffle / len(frames),
            "reduce_ms_per_frame": 1e3 * sum(t_reduce) / len(frames),
            "compose_ms": 1e3 * t_compose, "map_MB": len(serial.to_bytes("ot")) / 1e6,
            "group_map_MB": sum(group_bytes) / 1e6,
            "serial_ms_per_frame": 1e3 * t_serial / len(frames)}


def lidar_scan(k: int, rays=(32, 1800), max_range=70.0):
    """(points (N, 3), origin) of a spinning 32-beam LiDAR (-30..+10 degrees, 0.2 degree
    steps) 1.8 m above a 300 x 300 m campus of buildings; the robot drives 1 m per scan."""
    from synthetic import _ray_box

    origin = np.array([-40.0 + 1.0 * k, 3.0, 1.8])
    elev = np.radians(np.linspace(-30, 10, rays[0]))
    azim = np.radians(np.arange(rays[1]) * 360.0 / rays[1])
    e, a = np.meshgrid(elev, azim, indexing="ij")
    d = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], -1).reshape(-1, 3)
    with np.errstate(divide="ignore"):
        t = np.where(d[:, 2] < 0, -origin[2] / d[:, 2], np.inf)
    rng = np.random.default_rng(7)
    for _ in range(60):
        lo = rng.uniform([-150, -150, 0], [150, 150, 0]) + [0, 0, 0]
        if np.all(np.abs(lo[:2] - [0, 3]) < [60, 12]):
            continue  # the road stays free
        t = np.minimum(t, _ray_box(origin, d, lo, lo + rng.uniform([8, 8, 4], [30, 30, 20])))
    keep = t < max_range
    return origin + d[keep] * t[keep, None], origin


def lidar_stages(resolution: float, scans: int, groups: int) -> dict:
    from octofuse import distributed

    levels = shard_levels_of(resolution)
    record = OccupancyMap(resolution, threads=1)
    t_map, sizes, sets = [], [], []
    data = [lidar_scan(k) for k in range(scans)]
    for points, origin in data:
        t = time.perf_counter()
        with record.recording() as s:
            record.insert_point_cloud(points, origin, max_range=70.0)
        t_map.append(time.perf_counter() - t)
        sets += s
        sizes.append(sum(len(k) for k, _ in s))
    parts = [OccupancyMap(resolution, threads=1) for _ in range(groups)]
    t = time.perf_counter()
    for keys, log_odds in sets:
        g = distributed.shard_groups(keys, levels, groups)
        for i in range(groups):
            parts[i].apply_update_set(keys[g == i], log_odds[g == i])
    t_reduce = time.perf_counter() - t
    t = time.perf_counter()
    composed = OccupancyMap.compose(parts)
    t_compose = time.perf_counter() - t
    return {"points_per_scan": len(data[0][0]),
            "map_ms_per_scan": 1e3 * statistics.median(t_map),
            "updates_per_scan": statistics.median(sizes),
            "wire_MB_per_scan": statistics.median(sizes) * 10 / 1e6,
            "reduce_ms_per_scan": 1e3 * t_reduce / scans, "compose_ms": 1e3 * t_compose,
            "map_nodes": composed.stats.nodes, "map_MB": len(composed.to_bytes("ot")) / 1e6}


def cluster_runs(config: MappingConfig, workers: list) -> list:
    from octofuse import distributed

    inputs = [str(TUM)]
    t = time.perf_counter()
    serial = build_map(config, inputs)
    rows = [("serial pipeline", time.perf_counter() - t, serial.frames)]
    for n in workers:
        with distributed.connect(f"local:{n}") as client:
            distributed.build_map(config, inputs, client, batch=4)  # warm the workers
            t = time.perf_counter()
            run = distributed.build_map(config, inputs, client, batch=4)
            seconds = time.perf_counter() - t
        assert run.map.to_bytes("bt") == serial.map.to_bytes("bt")
        rows.append((f"LocalCluster {n} worker(s)", seconds, run.frames))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=37)
    ap.add_argument("--resolution", type=float, default=0.05)
    ap.add_argument("--groups", type=int, default=4)
    ap.add_argument("--workers", type=int, nargs="*", default=[1, 2])
    ap.add_argument("--lidar-scans", type=int, default=5,
                    help="synthetic 3D LiDAR scans at 0.1 m (0: skip)")
    args = ap.parse_args()
    config = MappingConfig(resolution=args.resolution, threads=1)
    frames, what = captures(config, args.frames)
    print(f"stages, {len(frames)} frames of {what} at {args.resolution} m, "
          f"{args.groups} groups, one thread:")
    for k, v in stages(config, frames, args.groups).items():
        print(f"  {k:<22} {v:10.2f}")
    if args.lidar_scans:
        print(f"stages, {args.lidar_scans} synthetic 32-beam LiDAR scans (70 m) at 0.1 m, "
              f"{args.groups} groups, one thread:")
        for k, v in lidar_stages(0.1, args.lidar_scans, args.groups).items():
            print(f"  {k:<22} {v:10.2f}")
    if TUM.is_dir() and args.workers:
        print("whole runs (1 thread per worker):")
        for name, seconds, n in cluster_runs(config, args.workers):
            print(f"  {name:<26} {seconds:7.2f} s  {n / seconds:6.1f} frames/s")


if __name__ == "__main__":
    main()
