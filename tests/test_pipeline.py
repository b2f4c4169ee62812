"""The insertion pipeline: one thread pool for every insert, the colour and stamped trees
through the same sharded commit as the plain tree (against native ColorOcTree and the serial
path), every measurement model with every ray source and tree kind."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from conftest import room_cloud, write_frames
from octofuse import OccupancyMap, _core

RES = 0.1
ORIGINS = [(0.0, 0.0, 1.0), (0.4, -0.3, 1.2), (-0.5, 0.6, 0.9)]


def threads_now() -> int:
    return len(os.listdir("/proc/self/task"))


def test_inserts_start_no_thread_after_the_first():
    m = OccupancyMap(RES, threads=4)
    pts = room_cloud(20000, seed=1).astype(np.float32)
    m.insert_point_cloud(pts, (0, 0, 1))
    pool = _core.pool_threads()
    assert pool == 3  # the caller is the fourth
    before = threads_now()
    for i in range(20):
        m.insert_point_cloud(room_cloud(5000, seed=i), (0, 0, 1))
        depth = np.full((48, 64), 2.0, np.float32)
        m.insert_depth_image(depth, 50, 50, 32, 24, pose=np.eye(4), min_range=0.1,
                             max_range=4, method="projective" if i % 2 else "exact")
    assert threads_now() == before
    assert _core.pool_threads() == pool


@pytest.mark.skipif(shutil.which("strace") is None, reason="strace is not installed")
def test_strace_counts_no_more_clones_than_the_pool(tmp_path):
    script = tmp_path / "inserts.py"
    script.write_text(
        "import numpy as np, octofuse as of\n"
        "m = of.OccupancyMap(0.1, threads=3)\n"
        "rng = np.random.default_rng(0)\n"
        "for i in range(20):\n"
        "    m.insert_point_cloud(rng.uniform(-3, 3, (20000, 3)), (0, 0, 0))\n"
        "print(of._core.pool_threads())\n")
    trace = tmp_path / "trace.txt"
    out = subprocess.run(["strace", "-f", "-qq", "-e", "trace=clone,clone3", "-o", str(trace),
                          sys.executable, str(script)], capture_output=True, text=True,
                         env={**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"})
    assert out.returncode == 0, out.stderr
    pool = int(out.stdout.split()[-1])
    assert pool == 2
    baseline = subprocess.run(["strace", "-f", "-qq", "-e", "trace=clone,clone3", "-o",
                               str(tmp_path / "base.txt"), sys.executable, "-c",
                               "import numpy, octofuse"], env={**os.environ,
                               "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"})
    assert baseline.returncode == 0
    clones = sum("clone" in line and "= " in line for line in trace.read_text().splitlines())
    base = sum("clone" in line and "= " in line
               for line in (tmp_path / "base.txt").read_text().splitlines())
    assert clones - base == pool


def big_colored_frames(n=30000, frames=3):
    rng = np.random.default_rng(11)
    out = []
    for i in range(frames):
        pts = room_cloud(n, seed=20 + i, origin=ORIGINS[i]).astype(np.float32)
        rgb = rng.integers(0, 256, size=(n, 3), dtype=np.uint8)
        out.append((pts, ORIGINS[i], rgb))
    return out


def colour_map(frames, threads):
    m = OccupancyMap(RES, color=True, threads=threads)
    for pts, origin, rgb in frames:
        m.insert_point_cloud(pts, origin, colors=rgb)
    return m


def test_sharded_colour_pass_is_native_colorooctree(native_ops, tmp_path):
    # (OctoMap's own result depends on the order of its hash sets where a node is pruned and
    # expanded again within one insert: small frames keep clear of that)
    frames = big_colored_frames(4000)
    write_frames(tmp_path / "f.bin", frames)
    native_ops("colorinsert", tmp_path / "f.bin", RES, -1.0, tmp_path / "n.ot")
    for threads in (1, 2, 7):
        assert colour_map(frames, threads).to_bytes("ot") == (tmp_path / "n.ot").read_bytes()


def test_sharded_colour_pass_equals_the_serial_one():
    frames = big_colored_frames(30000)
    serial = colour_map(frames, 1).to_bytes("ot")  # one thread: the serial colour loop
    assert colour_map(frames, 2).to_bytes("ot") == serial
    assert colour_map(frames, 7).to_bytes("ot") == serial


def test_colour_points_inside_a_pruned_leaf_keep_their_order():
    # a 3.2 m cube of clamped occupied voxels above a clamped free one: rays from inside the
    # free one to the cube's face change nothing (both clamped), so both stay single pruned
    # leaves, larger than a shard, and every colour of the face lands in one node, in order
    def build(threads):
        m = OccupancyMap(RES, color=True, threads=threads)
        g = (np.arange(32) + 0.5) * RES
        cube = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
        m.set_voxels(cube, np.full(len(cube), 10.0, np.float32))
        m.set_voxels(cube - (0, 0, 3.2), np.full(len(cube), -10.0, np.float32))
        rng = np.random.default_rng(3)
        face = rng.integers(0, 32, (6000, 2)) * RES + RES / 2 + rng.uniform(-0.02, 0.02, (6000, 2))
        face = np.column_stack([face, np.full(6000, 0.001)])
        far = room_cloud(20000, seed=4) + (20.0, 0.0, 0.0)  # elsewhere: the parallel shards
        pts = np.concatenate([face, far])
        rgb = rng.integers(0, 256, (len(pts), 3), dtype=np.uint8)
        m.insert_point_cloud(pts, (1.6, 1.6, -1.6), colors=rgb)
        return m
    one, two = build(1), build(2)
    assert one.classify([(1.6, 1.6, 1.6), (1.6, 1.6, -1.6)]).tolist() == [1, 0]
    c, s, _, rgb = one._map.colored_leaves(_core.LeafFilter.OCCUPIED, False, 1e7)
    big = s.ravel() >= 3.2
    assert big.sum() == 1 and tuple(rgb[big][0]) != (255, 255, 255)  # the face's colours
    assert one.to_bytes("ot") == two.to_bytes("ot")
