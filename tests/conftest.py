"""Shared fixtures: a native OctoMap reference program, synthetic clouds, the shared data."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"
TUM_DIR = SHARED_DATA / "tum_fr1_xyz"
URG_LOG = SHARED_DATA / "urg04lx_breezyslam" / "exp2.dat"
OCTOMAP_EXAMPLES = Path("/usr/share/doc/liboctomap-dev/examples/data")

# The installed entry point beside the Python running the tests (a virtual environment's
# bin/, whether or not it is activated, i.e. on PATH), else the module.
_SCRIPT = Path(sys.executable).parent / "octofuse"
OCTOFUSE = [str(_SCRIPT)] if _SCRIPT.is_file() else [sys.executable, "-m", "octofuse.cli"]

needs_tum = pytest.mark.skipif(not TUM_DIR.is_dir(),
                               reason=f"real TUM captures not found at {TUM_DIR}")
needs_urg = pytest.mark.skipif(not URG_LOG.is_file(),
                               reason=f"real URG-04LX log not found at {URG_LOG}")


def write_frames(path: Path, frames) -> Path:
    """Frames [(points (N,3), origin (3,))] in the reference program's binary format; a
    frame (points, origin, rgb (N,3) uint8) adds its colours after the points."""
    with open(path, "wb") as f:
        for points, origin, *rgb in frames:
            pts = np.ascontiguousarray(points, dtype="<f4")
            f.write(np.uint64(len(pts)).tobytes())
            f.write(np.asarray(origin, dtype="<f4").tobytes())
            f.write(pts.tobytes())
            if rgb:
                f.write(np.ascontiguousarray(rgb[0], dtype=np.uint8).tobytes())
    return path


@pytest.fixture(scope="session")
def native_reference(tmp_path_factory):
    """Builds tests/native/octomap_reference.cpp against Debian's liboctomap; returns a
    function (frames, resolution, max_range, discretize, hit, miss) -> (bt, ot) bytes."""
    cxx = shutil.which("g++") or shutil.which("c++")
    if cxx is None:
        pytest.skip("no C++ compiler to build the native OctoMap reference")
    out_dir = tmp_path_factory.mktemp("native")
    exe = out_dir / "octomap_reference"
    subprocess.run([cxx, "-O2", "-std=c++17", str(ROOT / "tests/native/octomap_reference.cpp"),
                    "-o", str(exe), "-loctomap", "-loctomath"], check=True)

    def run(frames, resolution, max_range=-1.0, discretize=False, prob_hit=None, prob_miss=None):
        frames_file = write_frames(out_dir / "frames.bin", frames)
        bt, ot = out_dir / "ref.bt", out_dir / "ref.ot"
        cmd = [str(exe), str(frames_file), repr(resolution), repr(max_range),
               str(int(discretize)), str(bt), str(ot)]
        if prob_hit is not None:
            cmd += [repr(prob_hit), repr(prob_miss)]
        subprocess.run(cmd, check=True, capture_output=True)
        return bt.read_bytes(), ot.read_bytes()

    return run


@pytest.fixture(scope="session")
def native_ops(tmp_path_factory):
    """Runs tests/native/octomap_ops.cpp (built against Debian's liboctomap)."""
    cxx = shutil.which("g++") or shutil.which("c++")
    if cxx is None:
        pytest.skip("no C++ compiler to build the native OctoMap reference")
    out = tmp_path_factory.mktemp("ops")
    exe = out / "octomap_ops"
    subprocess.run([cxx, "-O2", "-std=c++17", str(ROOT / "tests/native/octomap_ops.cpp"),
                    "-o", str(exe), "-loctomap", "-loctomath"], check=True)

    def run(*args, stdin=None):
        r = subprocess.run([str(exe), *map(str, args)], check=True, capture_output=True,
                           text=True, input=stdin)
        return r.stdout

    run.dir = out
    return run


def room_cloud(n: int, seed: int, origin=(0.0, 0.0, 1.0), size=(4.0, 5.0, 2.5)):
    """n points on the walls, floor and ceiling of a box room seen from `origin`: each point
    is where a random ray from the origin meets the box (a depth-sensor-like cloud)."""
    rng = np.random.default_rng(seed)
    half = np.array(size) / 2
    centre = np.array([0.0, 0.0, half[2]])
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = np.asarray(origin, dtype=float)
    lo, hi = centre - half, centre + half
    with np.errstate(divide="ignore"):
        t = np.where(d > 0, (hi - o) / d, (lo - o) / d)
    t = np.min(np.where(np.isfinite(t), t, np.inf), axis=1)
    noise = rng.normal(scale=0.01, size=(n, 1))
    return o + d * (t[:, None] + noise)
