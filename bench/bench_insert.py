"""Inserting one 640x480 Kinect frame: octofuse vs native OctoMap C++ in the same run.

    python bench/bench_insert.py [--repeat 3] [--resolutions 0.05 0.1 0.2]

Builds tests/native/octomap_reference.cpp at -O3 against Debian's liboctomap, times a
fresh-tree insertPointCloud of the same 307,200-pixel frame (all valid pixels) through
both, and prints milliseconds and the ratio octofuse / native (lower is better).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from synthetic import back_project, kinect_frame  # noqa: E402

from octofuse import OccupancyMap  # noqa: E402


def build_native(workdir: Path) -> Path:
    exe = workdir / "octomap_reference"
    subprocess.run(["g++", "-O3", "-DNDEBUG", "-std=c++17",
                    str(HERE.parent / "tests/native/octomap_reference.cpp"), "-o", str(exe),
                    "-loctomap", "-loctomath"], check=True)
    return exe


def native_ms(exe: Path, frames_file: Path, resolution: float, discretize: bool,
              workdir: Path) -> float:
    out = subprocess.run([str(exe), str(frames_file), repr(resolution), "-1",
                          str(int(discretize)), str(workdir / "n.bt"), str(workdir / "n.ot")],
                         check=True, capture_output=True, text=True).stdout
    return float(out.split()[2])


def octofuse_ms(points, origin, resolution, discretize, threads) -> float:
    m = OccupancyMap(resolution, threads=threads)
    start = time.perf_counter()
    m.insert_point_cloud(points, origin, discretize=discretize)
    return (time.perf_counter() - start) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--resolutions", type=float, nargs="+", default=[0.05, 0.1, 0.2])
    args = ap.parse_args()

    depth, pose = kinect_frame(seed=0)
    points = back_project(depth, pose).astype(np.float32)
    origin = pose[:3, 3]
    cores = os.cpu_count() or 1
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        exe = build_native(work)
        sys.path.insert(0, str(HERE.parent / "tests"))
        from conftest import write_frames
        frames = write_frames(work / "frame.bin", [(points, origin)])
        print(f"one Kinect frame, {len(points)} points, fresh tree, median of {args.repeat}")
        print(f"{'res':>5} {'discretize':>10} {'native ms':>10} {'octofuse 1t':>12} "
              f"{'ratio':>6} {f'octofuse {cores}t':>12} {'ratio':>6}")
        for res in args.resolutions:
            for disc in (False, True):
                nat = statistics.median(native_ms(exe, frames, res, disc, work)
                                        for _ in range(args.repeat))
                one = statistics.median(octofuse_ms(points, origin, res, disc, 1)
                                        for _ in range(args.repeat))
                many = statistics.median(octofuse_ms(points, origin, res, disc, 0)
                                         for _ in range(args.repeat))
                print(f"{res:>5} {str(disc):>10} {nat:>10.1f} {one:>12.1f} {one / nat:>6.2f} "
                      f"{many:>12.1f} {many / nat:>6.2f}")


if __name__ == "__main__":
    main()
