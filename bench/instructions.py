"""Instruction counts under valgrind's callgrind: octofuse's exact path on one thread against
native OctoMap, and the projective path per frame. Unlike wall-clock times they repeat on a
loaded machine (they do not show memory stalls or the second core).

    python3 bench/instructions.py [--quick]

Builds bench/instructions.cpp against the core library of the last `pip install .` build
(build/*/liboctofuse_core.a) and Debian's liboctomap; needs valgrind (callgrind.h).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT / "tests"))
from synthetic import back_project, hall_frame, kinect_frame  # noqa: E402

from octofuse import KINECT_V1  # noqa: E402

TUM = ROOT.parent / "shared" / "data" / "tum_fr1_xyz"


def build(work: Path) -> Path:
    libs = sorted(ROOT.glob("build/*/liboctofuse_core.a"), key=lambda p: p.stat().st_mtime)
    if not libs:
        sys.exit("bench/instructions.py: no build/*/liboctofuse_core.a; run `pip install .` first")
    exe = work / "instructions"
    subprocess.run(["g++", "-O3", "-DNDEBUG", "-std=c++17", "-ffp-contract=off",
                    f"-I{ROOT / 'cpp'}", str(HERE / "instructions.cpp"), str(libs[-1]),
                    "-loctomap", "-loctomath", "-lpthread", "-o", str(exe)], check=True)
    return exe


def count(exe: Path, work: Path, *args) -> int:
    out = work / "callgrind.out"
    subprocess.run(["valgrind", "--tool=callgrind", "--instr-atstart=no",
                    f"--callgrind-out-file={out}", str(exe), *map(str, args)], check=True,
                   capture_output=True)
    for line in out.read_text().splitlines():
        if line.startswith("totals:"):
            return int(line.split()[1])
    raise RuntimeError("no totals in callgrind's output")


def write_clouds(path: Path, frames) -> Path:
    from conftest import write_frames
    return write_frames(path, [(back_project(d, p).astype(np.float32), p[:3, 3]) for d, p in frames])


def write_depths(path: Path, frames, camera) -> Path:
    with open(path, "wb") as f:
        for depth, pose in frames:
            h, w = depth.shape
            f.write(np.array([h, w], "<u4").tobytes())
            f.write(np.array([camera.fx, camera.fy, camera.cx, camera.cy, camera.min_range,
                              camera.max_range], "<f8").tobytes())
            f.write(np.asarray(pose, "<f8").tobytes())
            f.write(np.asarray(depth, "<f4").tobytes())
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the room's rows only, fewer frames")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        exe = build(work)
        room = write_clouds(work / "room.bin", [kinect_frame(seed=0)])
        hall = write_clouds(work / "hall.bin", [hall_frame(seed=0)])
        cases = [("room", room, res, disc) for res in (0.05, 0.1, 0.2) for disc in (0, 1)]
        if not args.quick:
            cases += [("hall", hall, 0.05, disc) for disc in (0, 1)]
        print("one frame into a fresh tree, exact path on 1 thread (millions of instructions)")
        print(f"{'scene':>5} {'res':>5} {'disc':>4} {'native':>9} {'octofuse':>9} {'ratio':>6}")
        for scene, frames, res, disc in cases:
            nat = count(exe, work, "native", frames, res, disc, 1, 0)
            ours = count(exe, work, "cloud", frames, res, disc, 1, 0)
            print(f"{scene:>5} {res:>5} {disc:>4} {nat / 1e6:9.1f} {ours / 1e6:9.1f} "
                  f"{ours / nat:6.3f}")
        n = 8 if args.quick else 12
        runs = [("synthetic", write_depths(work / "seq.bin", [kinect_frame(seed=i, yaw=0.02 * i,
                                                                            x=0.02 * i)
                                                              for i in range(n)], KINECT_V1))]
        if TUM.is_dir():
            from octofuse.datasets import TumRgbd
            ds = TumRgbd(TUM)
            frames = [(f.depth / ds.camera.depth_scale, f.pose) for f in list(ds)[:n]]
            runs.append(("TUM fr1/xyz", write_depths(work / "tum.bin", frames, ds.camera)))
        print(f"\nprojective depth path at 0.05 m, frames 5..{n - 1} of a run, 1 thread "
              "(millions of instructions per frame)")
        for name, frames in runs:
            total = count(exe, work, "projective", frames, 0.05, 0, 1, 5)
            print(f"{name:>12}: {total / (n - 5) / 1e6:.1f}")


if __name__ == "__main__":
    main()
