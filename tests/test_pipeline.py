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
    assert pool >= 3  # the caller is the fourth (earlier tests of this process may ask more)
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


# ---- defects of the separate insertion paths, each a regression test -------------------
CONVERT_OCTREE = shutil.which("convert_octree")


def test_empty_colour_map_writes_a_valid_ot(tmp_path):
    from conftest import OCTOFUSE
    m = OccupancyMap(RES, color=True)
    data = m.to_bytes("ot")  # was a segfault
    assert b"\nid ColorOcTree\n" in data and b"\nsize 0\n" in data
    m.save(tmp_path / "x.ot")
    assert (tmp_path / "x.ot").read_bytes() == data
    back = OccupancyMap.load(tmp_path / "x.ot")
    assert back.color and back.to_bytes("ot") == data
    m.insert_point_cloud(room_cloud(500, seed=1), (0, 0, 1),
                         colors=np.zeros((500, 3), np.uint8))
    m.clear()
    assert m.to_bytes("ot") == data
    if CONVERT_OCTREE:  # OctoMap's own tool reads it
        out = subprocess.run([CONVERT_OCTREE, str(tmp_path / "x.ot"), str(tmp_path / "y.ot")],
                             capture_output=True, text=True)
        assert out.returncode == 0, out.stderr
    np.savez(tmp_path / "all_nan.npz", octofuse_format=1, kind="point_cloud",
             points=np.full((10, 3), np.nan), origin=np.zeros(3))
    r = subprocess.run([*OCTOFUSE, "convert", str(tmp_path / "all_nan.npz"), "--color", "-o",
                        str(tmp_path / "out.ot")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert b"\nid ColorOcTree\n" in (tmp_path / "out.ot").read_bytes()


def colour_and_stamped_maps():
    rng = np.random.default_rng(5)
    pts = room_cloud(6000, seed=2)
    rgb = rng.integers(0, 256, (6000, 3), dtype=np.uint8)
    c = OccupancyMap(RES, color=True)
    c.insert_point_cloud(pts, (0, 0, 1), colors=rgb)
    s = OccupancyMap(RES, stamped=True)
    s.time = 1000
    s.insert_point_cloud(pts[:3000], (0, 0, 1))
    s.time = 1500
    s.insert_point_cloud(pts[3000:], (0.3, 0, 1))
    return c, s


def test_crop_and_coarsen_keep_colours_and_stamps():
    c, s = colour_and_stamped_maps()
    lo, hi = (-1.0, -1.5, 0.0), (1.5, 1.0, 2.0)
    for src in (c, s):
        cropped = src.crop(lo, hi)
        assert (cropped.color, cropped.stamped) == (src.color, src.stamped)
        centres, _, _ = cropped.leaves(expand=True)
        assert len(centres) > 1000
        assert np.array_equal(cropped.classify(centres), src.classify(centres))
        if src.color:
            assert np.array_equal(cropped.colors(centres), src.colors(centres))
            assert b"\nid ColorOcTree\n" in cropped.to_bytes("ot")
        else:
            assert np.array_equal(cropped.stamps(centres), src.stamps(centres))
            assert set(np.unique(cropped.stamps(centres))) == {1000, 1500}
            assert b"\nid OcTreeStamped\n" in cropped.to_bytes("ot")
    coarse = c.coarsen(0.2)
    assert coarse.color and coarse.resolution == 0.2
    # a coarse voxel's colour is the source's node at that depth: the integer average of its
    # coloured children (OctoMap's getAverageChildColor)
    centres, sizes, _, rgb = c._map.colored_leaves(_core.LeafFilter.ALL, False, 1e7)
    fine = sizes.ravel() < 0.15
    parent = np.floor(centres[fine] / 0.2).astype(np.int64)
    groups, inverse, counts = np.unique(parent, axis=0, return_inverse=True,
                                        return_counts=True)
    checked = 0
    for g in np.flatnonzero(counts >= 2)[:200]:
        members = rgb[fine][inverse.ravel() == g].astype(int)
        members = members[~np.all(members == 255, axis=1)]
        if len(members) == 0:
            continue
        expected = members.sum(axis=0) // len(members)
        got = coarse.colors([(groups[g] + 0.5) * 0.2])[0]
        assert tuple(got) == tuple(expected)
        checked += 1
    assert checked > 50
    sc = s.coarsen(0.4)
    assert sc.stamped
    cc, _, _ = sc.leaves(expand=True)
    assert set(np.unique(sc.stamps(cc))) <= {1000, 1500} and 1500 in set(sc.stamps(cc))


def test_cli_crop_of_a_colour_map_writes_a_colour_tree(tmp_path):
    from conftest import OCTOFUSE
    c, _ = colour_and_stamped_maps()
    c.save(tmp_path / "color.ot")
    r = subprocess.run([*OCTOFUSE, "crop", str(tmp_path / "color.ot"), "--min", "-1", "-1", "0",
                        "--max", "1", "1", "2", "-o", str(tmp_path / "out.ot")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert b"\nid ColorOcTree\n" in (tmp_path / "out.ot").read_bytes()


def test_segmented_cloud_refuses_uninformative_models_and_drops_far_points():
    m = OccupancyMap(RES)
    with pytest.raises(ValueError, match="prob_hit"):
        m.insert_segmented_cloud(np.zeros((0, 3)), [[1.0, 0, 0]], (0, 0, 0),
                                 prob_hit=0.3, prob_miss=0.6)
    r = m.insert_segmented_cloud([[1e30, 0, 0]], [[1e30, 1e30, 0], [2.0, 0, 0], [-1e38, 0, 0]],
                                 (0, 0, 0))
    assert (r.dropped, r.hits) == (3, 1)


@pytest.mark.parametrize("threshold", [0.99, 0.972, 0.1192, 0.05])
def test_threshold_outside_the_clamps_is_refused(threshold, tmp_path):
    from conftest import OCTOFUSE
    with pytest.raises(ValueError, match="occupancy_threshold"):
        OccupancyMap(RES, occupancy_threshold=threshold)
    r = subprocess.run([*OCTOFUSE, "convert", "data/examples/room_cloud.npz",
                        "--occupancy-threshold", str(threshold), "-o", str(tmp_path / "x.bt")],
                       capture_output=True,
                       text=True, cwd=os.path.dirname(os.path.dirname(__file__)))
    assert r.returncode == 2 and "occupancy_threshold" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "x.bt").exists()
    OccupancyMap(RES, occupancy_threshold=0.971)  # at clamp_max: clamped voxels are occupied


def bound_signatures():
    """(name, parameters) of every function and method the core binds, from pybind11's
    signature lines (overloads each)."""
    import inspect
    import re
    found = []
    objects = [(n, o) for n, o in vars(_core).items() if not n.startswith("__")]
    for cls_name, cls in list(objects):
        if inspect.isclass(cls):
            objects += [(f"{cls_name}.{n}", o) for n, o in vars(cls).items()
                        if not n.startswith("__") or n == "__init__"]
    for name, obj in objects:
        doc = getattr(obj, "__doc__", None) or ""
        if not callable(obj) or inspect.isclass(obj):
            continue
        for line in doc.splitlines():
            m = re.match(r"^(?:\d+\. )?(\w+)\((.*)\) -> ", line)
            if not m:
                continue
            params = [p for p in re.split(r", (?![^\[]*\])", m.group(2)) if p and p != "*"]
            params = [p for p in params if not p.startswith("self")]
            found.append((name, params))
    return found


def test_no_bound_function_takes_more_than_8_parameters_or_a_sentinel():
    signatures = bound_signatures()
    assert len(signatures) > 60
    names = {n for n, _ in signatures}
    assert {"_OccupancyMap.insert_depth_image", "_OccupancyMap.insert_scan",
            "InsertOptions.__init__"} <= names
    assert [(n, len(p)) for n, p in signatures if len(p) > 8] == []
    # "not given" is None (std::optional), never NaN or -1
    defaults = [p for _, ps in signatures for p in ps if "=" in p]
    assert not [p for p in defaults if p.endswith(("= nan", "= -1", "= -1.0"))]
    insert = dict(signatures)["_OccupancyMap.insert_depth_image"]
    assert [p.split(":")[0] for p in insert] == ["depth", "camera", "pose", "options", "sigma",
                                                 "rgb"]


@pytest.mark.parametrize("log_odds", [-2.0, 2.0])
def test_a_root_that_is_a_leaf_writes_a_bt_of_the_same_voxels(log_odds):
    # an .ot may hold a root without children (one leaf over the whole key range); a .bt
    # cannot: it is written as the root's eight equal children
    data = (b"# Octomap OcTree file\nid OcTree\nsize 1\nres 0.1\ndata\n"
            + np.float32(log_odds).tobytes() + b"\x00")
    m = OccupancyMap.from_bytes(data)
    far = [(1000.0, -2000.0, 3000.0), (0.05, 0.05, 0.05)]
    state = 1 if log_odds > 0 else 0
    assert m.classify(far).tolist() == [state, state]
    back = OccupancyMap.from_bytes(m.to_bytes("bt"))
    assert back.classify(far).tolist() == [state, state]
    assert back.voxel_counts() == m.voxel_counts()
