"""Issue 16 items 1, 2 and 7: colour maps (OctoMap's ColorOcTree), time stamps
(OcTreeStamped), change detection and speckle deletion — against native OctoMap
(tests/native/octomap_ops.cpp) where OctoMap has the feature, hand-computed otherwise."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import room_cloud, write_frames
from octofuse import OccupancyMap

RES = 0.1
ORIGINS = [(0.0, 0.0, 1.0), (0.4, -0.3, 1.2), (-0.5, 0.6, 0.9)]


def colored_frames(n=4000, frames=3):
    rng = np.random.default_rng(7)
    out = []
    for i in range(frames):
        pts = room_cloud(n, seed=i, origin=ORIGINS[i]).astype(np.float32)
        rgb = rng.integers(0, 256, size=(n, 3), dtype=np.uint8)
        rgb[rng.random(n) < 0.05] = 255  # white: OctoMap's "no colour" as an input
        out.append((pts, ORIGINS[i], rgb))
    return out


def key_of(points, res=RES):
    return np.floor(np.asarray(points, float) / res).astype(np.int64) + 32768


# ---- item 1: colour ------------------------------------------------------------------------
@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("max_range", [-1.0, 2.0])
def test_color_ot_is_native_colorooctree_bytes(native_ops, tmp_path, threads, max_range):
    frames = colored_frames()
    write_frames(tmp_path / "f.bin", frames)
    native_ops("colorinsert", tmp_path / "f.bin", RES, max_range, tmp_path / "n.ot")
    m = OccupancyMap(RES, color=True, threads=threads)
    for pts, origin, rgb in frames:
        m.insert_point_cloud(pts, origin, colors=rgb,
                             max_range=None if max_range < 0 else max_range)
    ours = m.to_bytes("ot")
    assert b"\nid ColorOcTree\n" in ours
    assert ours == (tmp_path / "n.ot").read_bytes()
    # the occupancy is the plain map's, byte for byte (.bt stays a plain OcTree's)
    plain = OccupancyMap(RES, threads=threads)
    for pts, origin, _ in frames:
        plain.insert_point_cloud(pts, origin, max_range=None if max_range < 0 else max_range)
    assert m.to_bytes("bt") == plain.to_bytes("bt")
    assert b"\nid OcTree\n" in m.to_bytes("bt")


def voxel_block_frame(side=36, res=0.01, seed=5):
    """One point in each voxel of a side^3 block, in shuffled order, near the sensor."""
    rng = np.random.default_rng(seed)
    cells = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), -1).reshape(-1, 3)
    cells = cells[rng.permutation(len(cells))]
    pts = np.array([0.5, -0.18, -0.18]) + (cells + rng.uniform(0.1, 0.9, cells.shape)) * res
    rgb = rng.integers(0, 256, size=(len(cells), 3), dtype=np.uint8)
    return [(pts.astype(np.float32), (0.0, 0.0, 0.0), rgb)]


# 5,000 points a frame: above the 4,096 from which the colour pass blends on the workers;
# 36^3 = 46,656 voxels: above the 32,768 from which it finds their nodes there too
@pytest.mark.parametrize("res", [RES, 0.01])
def test_color_parallel_pass_is_native_colorooctree_bytes(native_ops, tmp_path, res):
    frames = colored_frames(5000, 3) if res == RES else voxel_block_frame(res=res)
    write_frames(tmp_path / "f.bin", frames)
    native_ops("colorinsert", tmp_path / "f.bin", res, -1.0, tmp_path / "n.ot")
    expected = (tmp_path / "n.ot").read_bytes()
    for threads in (2, 3):
        m = OccupancyMap(res, color=True, threads=threads)
        for pts, origin, rgb in frames:
            m.insert_point_cloud(pts, origin, colors=rgb)
        assert m.to_bytes("ot") == expected, threads


def pruned_block_frames(points_per_voxel=40, seed=3):
    """Points in the 8 finest voxels of one 2x2x2 block, seen from far along x: every voxel
    is hit (occupied wins over the rays through it), so the 8 are equal and OctoMap prunes
    them into their parent; the points visit the 8 voxels in a shuffled order, so the
    parent's colour depends on the order of points from different voxels."""
    rng = np.random.default_rng(seed)
    corner = np.array([1.0, 0.2, 0.4])
    cells = np.array([(i, j, k) for i in (0, 1) for j in (0, 1) for k in (0, 1)], float)
    which = rng.permutation(np.repeat(np.arange(8), points_per_voxel))
    pts = corner + (cells[which] + rng.uniform(0.1, 0.9, (len(which), 3))) * RES
    rgb = rng.integers(0, 255, size=(len(which), 3), dtype=np.uint8)
    return [(pts.astype(np.float32), (-3.0, 0.25, 0.45), rgb)] * 2


@pytest.mark.parametrize("threads", [1, 2])
# 5,600 points: above the parallel pass's 4,096; 136,000: a cloud of two chunks on two
# threads, the node's points in both
@pytest.mark.parametrize("per_voxel", [700, 17000])
def test_colors_of_a_pruned_node_blend_in_input_order(native_ops, tmp_path, threads, per_voxel):
    frames = pruned_block_frames(per_voxel)
    write_frames(tmp_path / "f.bin", frames)
    native_ops("colorinsert", tmp_path / "f.bin", RES, -1.0, tmp_path / "n.ot")
    m = OccupancyMap(RES, color=True, threads=threads)
    for pts, origin, rgb in frames:
        m.insert_point_cloud(pts, origin, colors=rgb)
    # (the block is one pruned leaf: its 8 voxels share one colour)
    assert len(np.unique(m.colors(frames[0][0]), axis=0)) == 1
    assert m.to_bytes("ot") == (tmp_path / "n.ot").read_bytes()


def test_discretize_colors_every_point():
    # discretize keeps one ray per end voxel; a ColorOcTree user still colours every point
    pts = np.array([[1.01, 0.01, 0.01], [1.02, 0.02, 0.02]], np.float32)
    rgb = np.array([[10, 20, 30], [200, 100, 50]], np.uint8)
    got = []
    for discretize in (False, True):
        m = OccupancyMap(RES, color=True)
        m.insert_point_cloud(pts, (0, 0, 0), colors=rgb, discretize=discretize)
        got.append(m.colors(pts[:1]).tolist())
    # the second point blends into the first's colour (occupancy 0.7: 10 * 0.7 + 200 * 0.29)
    assert got == [[[65, 43, 35]], [[65, 43, 35]]]


def test_colors_outside_the_insert_box_are_not_integrated():
    # a point whose voxel the insert box keeps out has no node: its colour goes nowhere
    pts = np.array([[1.01, 0.01, 0.01], [1.02, 0.02, 0.02], [2.05, 0.05, 0.05]], np.float32)
    rgb = np.array([[10, 20, 30], [200, 100, 50], [1, 2, 3]], np.uint8)
    m = OccupancyMap(RES, color=True)
    m.insert_box = ((-1, -1, -1), (1.5, 1, 1))
    m.insert_point_cloud(pts, (0, 0, 0), colors=rgb)
    assert m.colors(pts).tolist() == [[65, 43, 35], [65, 43, 35], [255, 255, 255]]
    assert m.classify(pts[2:]).tolist() == [-1]


def test_color_hand_computed_integrate_node_color():
    # one voxel, seen twice by one ray each: first colour set, then ColorOcTree's blend
    # new = prev * p + c * (0.99 - p), p the voxel's occupancy after the second update
    m = OccupancyMap(RES, color=True)
    end = np.array([[1.05, 0.05, 0.05]])
    m.insert_point_cloud(end, (0.05, 0.05, 0.05), colors=[[200, 100, 10]])
    assert m.colors(end).tolist() == [[200, 100, 10]]
    m.insert_point_cloud(end, (0.05, 0.05, 0.05), colors=[[0, 50, 250]])
    p = 1 / (1 + np.exp(-2 * np.float32(np.log(0.7 / 0.3))))  # two hits: 0.8448
    expect = [int(200 * p + 0 * (0.99 - p)), int(100 * p + 50 * (0.99 - p)),
              int(10 * p + 250 * (0.99 - p))]
    assert expect == [168, 91, 44]
    assert m.colors(end).tolist() == [expect]
    # the free voxels along the ray have no colour: OctoMap's white
    assert m.colors([[0.55, 0.05, 0.05]]).tolist() == [[255, 255, 255]]
    centers, sizes, colors = m.colored_voxels("occupied")
    assert colors.tolist() == [expect] and sizes.tolist() == [RES]


def test_color_points_in_one_voxel_integrate_in_order():
    m = OccupancyMap(RES, color=True)
    pts = np.array([[1.02, 0.05, 0.05], [1.08, 0.05, 0.05]])
    m.insert_point_cloud(pts, (0.05, 0.05, 0.05), colors=[[100, 100, 100], [0, 0, 0]])
    # one update: the float log-odds 0.8472979 give p = 0.69999999..., so the second point's
    # black blends the first's 100 to int(100 * p + 0) = 69, not 70
    p = 1 - 1 / (1 + np.exp(np.float64(np.float32(np.log(0.7 / 0.3)))))
    assert p < 0.7 and int(100 * p) == 69
    assert m.colors(pts[:1]).tolist() == [[69, 69, 69]]


def test_colors_of_points_near_the_key_range_edge_are_native(native_ops, tmp_path):
    # at 1 cm the key range ends at 327.68 m; ends beyond 327.67 m take the exact key path
    # one by one (the colour points' keys are otherwise taken eight at a time); every 7th
    # point lies there, in blocks of rays that are otherwise near
    res = 0.01
    rng = np.random.default_rng(11)
    n = 160
    pts = rng.uniform([0.5, -0.5, 0.0], [2.0, 0.5, 0.5], (n, 3))
    far = np.arange(n) % 7 == 3
    pts[far, 0] = rng.uniform(327.671, 327.679, far.sum())
    pts = pts.astype(np.float32)
    rgb = rng.integers(0, 256, size=(n, 3), dtype=np.uint8)
    frames = [(pts, (0.0, 0.0, 0.2), rgb)]
    write_frames(tmp_path / "f.bin", frames)
    native_ops("colorinsert", tmp_path / "f.bin", res, -1.0, tmp_path / "n.ot")
    m = OccupancyMap(res, color=True)
    m.insert_point_cloud(pts, (0.0, 0.0, 0.2), colors=rgb)
    assert m.to_bytes("ot") == (tmp_path / "n.ot").read_bytes()
    # the far points have colours (they were integrated)
    assert (m.colors(pts[far].astype(float)) != 255).any()


def test_color_depth_image_ray_mode_is_native_cloud(native_ops, tmp_path):
    h, w, f = 48, 64, 50.0
    v, u = np.mgrid[0:h, 0:w]
    depth = (1.5 + 0.3 * np.sin(u / 9.0) + 0.2 * (v / h)).astype(np.float32)
    depth[5, 7] = 0  # no information: no colour either
    rgb = np.stack([u * 4, v * 5, (u + v) % 256], -1).astype(np.uint8)
    pose = np.eye(4)
    pose[:3, 3] = (0.2, -0.1, 1.0)
    m = OccupancyMap(RES, color=True)
    m.insert_depth_image(depth, f, f, w / 2, h / 2, pose=pose, min_range=0.1, max_range=1.7,
                         range_mode="ray", rgb=rgb)
    # the back-projected cloud (float32, as OctoMap holds it), colours alongside
    z = depth.astype(np.float64)
    pts = np.stack([(u - w / 2) * z / f, (v - h / 2) * z / f, z], -1).reshape(-1, 3)
    keep = z.reshape(-1) > 0
    pts = (pts[keep] + pose[:3, 3]).astype(np.float32)
    write_frames(tmp_path / "f.bin", [(pts, pose[:3, 3], rgb.reshape(-1, 3)[keep])])
    native_ops("colorinsert", tmp_path / "f.bin", RES, 1.7, tmp_path / "n.ot")
    assert m.to_bytes("ot") == (tmp_path / "n.ot").read_bytes()
    # the projective path marks the same voxels occupied, with the same colours
    q = OccupancyMap(RES, color=True)
    q.insert_depth_image(depth, f, f, w / 2, h / 2, pose=pose, min_range=0.1, max_range=1.7,
                         range_mode="ray", rgb=rgb, method="projective")
    a, _, ca = m.colored_voxels("occupied", expand=True)
    b, _, cb = q.colored_voxels("occupied", expand=True)
    order_a, order_b = np.lexsort(a.T), np.lexsort(b.T)
    np.testing.assert_array_equal(a[order_a], b[order_b])
    np.testing.assert_array_equal(ca[order_a], cb[order_b])


@pytest.mark.parametrize("range_mode", ["ray", "depth"])
@pytest.mark.parametrize("stride", [1, 2])
def test_projective_colors_are_the_exact_paths(range_mode, stride):
    # a frame the projective path integrates itself (result.projected), pixels beyond max
    # range among them: its colours are the exact path's, voxel for voxel
    h, w, f = 120, 160, 120.0
    v, u = np.mgrid[0:h, 0:w]
    depth = (1.2 + 0.5 * np.sin(u / 7.0) + 0.4 * (v / h)).astype(np.float32)
    depth[::9, ::5] = 0
    rgb = np.stack([(u * 3) % 256, (v * 7) % 256, (u * v) % 256], -1).astype(np.uint8)
    pose = np.eye(4)
    pose[:3, 3] = (0.3, -0.2, 1.1)
    maps = {}
    for method in ("exact", "projective"):
        m = OccupancyMap(RES, color=True, threads=2)
        r = m.insert_depth_image(depth, f, f, w / 2, h / 2, pose=pose, min_range=0.1,
                                 max_range=1.9, range_mode=range_mode, stride=stride, rgb=rgb,
                                 method=method)
        assert r.projected == (method == "projective")
        maps[method] = m.colored_voxels("occupied", expand=True)
        # the colours change no occupancy: the plain map's bytes (and counts)
        plain = OccupancyMap(RES, threads=2)
        rp = plain.insert_depth_image(depth, f, f, w / 2, h / 2, pose=pose, min_range=0.1,
                                      max_range=1.9, range_mode=range_mode, stride=stride,
                                      method=method)
        assert m.to_bytes("bt") == plain.to_bytes("bt") and r == rp
    (a, _, ca), (b, _, cb) = maps["exact"], maps["projective"]
    order_a, order_b = np.lexsort(a.T), np.lexsort(b.T)
    np.testing.assert_array_equal(a[order_a], b[order_b])
    np.testing.assert_array_equal(ca[order_a], cb[order_b])
    assert len(a) > 300 and len(np.unique(ca, axis=0)) > 100


def test_color_ot_round_trip_and_octomap_tools(tmp_path):
    import shutil
    import subprocess

    m = OccupancyMap(RES, color=True)
    for pts, origin, rgb in colored_frames(2000, 2):
        m.insert_point_cloud(pts, origin, colors=rgb)
    m.save(tmp_path / "c.ot")
    back = OccupancyMap.load(tmp_path / "c.ot")
    assert back.color and back.to_bytes("ot") == m.to_bytes("ot")
    probe = colored_frames(2000, 1)[0][0]
    assert back.colors(probe).tolist() == m.colors(probe).tolist()
    assert back.to_bytes("bt") == m.to_bytes("bt")
    tool = shutil.which("convert_octree")
    if tool is None:
        pytest.skip("octomap-tools' convert_octree not installed")
    r = subprocess.run([tool, str(tmp_path / "c.ot"), str(tmp_path / "t.ot")],
                       capture_output=True, text=True, check=True)
    assert "Reading octree type ColorOcTree" in r.stderr + r.stdout
    assert (tmp_path / "t.ot").read_bytes() == m.to_bytes("ot")


def test_color_arguments_are_checked():
    plain = OccupancyMap(RES)
    with pytest.raises(ValueError, match="colors= needs a colour map"):
        plain.insert_point_cloud(np.ones((2, 3)), (0, 0, 0), colors=np.zeros((2, 3), np.uint8))
    m = OccupancyMap(RES, color=True)
    with pytest.raises(ValueError, match=r"colors has shape \(3, 3\), expected \(2, 3\)"):
        m.insert_point_cloud(np.ones((2, 3)), (0, 0, 0), colors=np.zeros((3, 3), np.uint8))
    with pytest.raises(ValueError, match="expected uint8"):
        m.insert_point_cloud(np.ones((2, 3)), (0, 0, 0), colors=np.full((2, 3), 300))
    with pytest.raises(ValueError, match="expected uint8"):
        m.insert_point_cloud(np.ones((2, 3)), (0, 0, 0), colors=np.full((2, 3), 0.5))
    with pytest.raises(ValueError, match="rgb has shape"):
        m.insert_depth_image(np.ones((4, 5)), 5, 5, 2, 2, pose=np.eye(4), min_range=0.1,
                             max_range=3, rgb=np.zeros((5, 4, 3), np.uint8))
    with pytest.raises(ValueError, match="not both"):
        OccupancyMap(RES, color=True, stamped=True)
    with pytest.raises(ValueError, match="needs a colour map"):
        plain.colors(np.zeros((1, 3)))


# ---- item 2: time stamps -------------------------------------------------------------------
def parse_stamped(text):
    rows = np.array([[float(v) for v in line.split()] for line in text.strip().splitlines()])
    return {tuple(map(int, r[:4])): (np.float32(r[4]), int(r[5])) for r in rows}


def leaf_keys(centers, sizes):
    """OctoMap's (key, depth) of leaves from their centres and sizes: a finest leaf's key
    holds its centre; a bigger node's key is the one just above its centre."""
    depth = (16 - np.round(np.log2(sizes / RES))).astype(int)
    u = centers / RES + 32768
    k = np.where((depth == 16)[:, None], np.floor(u), np.round(u)).astype(np.int64)
    return k, depth


@pytest.mark.parametrize("threads", [1, 2])
def test_stamped_matches_native_octreestamped_and_degrade(native_ops, tmp_path, threads):
    frames = [(p, o) for p, o, _ in colored_frames(3000, 3)]
    write_frames(tmp_path / "f.bin", frames)
    t0, step = 1_000_000, 7
    out = native_ops("stamped", tmp_path / "f.bin", RES, t0, step, 10, t0 + 20, tmp_path / "n.ot")
    m = OccupancyMap(RES, stamped=True, threads=threads)
    for i, (pts, origin) in enumerate(frames):
        m.time = t0 + i * step
        m.insert_point_cloud(pts, origin)
    # frame 0 (stamp t0) is 20 s old at t0 + 20, frame 1 (t0 + 7) 13 s: both > 10
    n = m.decay(older_than=10, now=t0 + 20)
    assert n > 0
    # every finest voxel: the same log-odds and stamp (the plain tree, which answers the
    # queries, prunes more: OcTreeStamped keeps children whose stamps differ)
    native = {}
    for (*key, d), value in parse_stamped(out).items():
        n = 2 ** (16 - d)
        first = np.array(key) - (n // 2 if d < 16 else 0)
        for off in np.ndindex(n, n, n):
            native[(*(first + off).tolist(), 16)] = value
    c, s, lo = m.leaves(expand=True)
    k, _ = leaf_keys(c, s)
    ours = {(*kk, 16): (np.float32(v), t)
            for kk, v, t in zip(k.tolist(), lo, m.stamps(c).tolist())}
    assert ours == native
    assert {t for _, t in native.values()} == {t0, t0 + step, t0 + 2 * step}
    assert min(v for v, _ in native.values()) < np.float32(np.log(0.4 / 0.6))  # decayed
    assert m.to_bytes("ot") == (tmp_path / "n.ot").read_bytes()
    assert b"\nid OcTreeStamped\n" in m.to_bytes("ot")


def test_decay_hand_computed():
    m = OccupancyMap(RES, stamped=True)
    end = np.array([[1.05, 0.05, 0.05]])
    m.time = 100
    m.insert_point_cloud(end, (0.05, 0.05, 0.05))
    hit, miss = np.float32(np.log(0.7 / 0.3)), np.float32(np.log(0.4 / 0.6))
    assert m.stamps(end).tolist() == [100] and m.log_odds(end)[0] == hit
    assert m.decay(older_than=5, now=105) == 0  # 5 s old: not more than 5
    assert m.decay(older_than=5, now=106) == 1
    assert m.log_odds(end)[0] == np.float32(hit + miss)  # 0.847 - 0.405 = 0.442
    assert m.stamps(end).tolist() == [100]  # integrateMissNoTime: the stamp stays
    assert m.decay(older_than=5, now=106) == 1  # 0.442 - 0.405 = 0.036: occupied still
    assert m.classify(end).tolist() == [1]
    assert m.decay(older_than=5, now=106) == 1  # -0.369: free, and out of decay's reach
    assert m.classify(end).tolist() == [0]
    assert m.decay(older_than=5, now=106) == 0
    assert m.stamps([[9.0, 9.0, 9.0]]).tolist() == [-1]


def test_auto_decay_clears_what_walked_away():
    # a "person" seen at t = 0 at x = 1 m, then the same view without them for 3 frames
    m = OccupancyMap(RES, stamped=True)
    m.auto_decay = 1
    person = np.array([[1.05, 0.05, 0.05]])
    wall = np.array([[2.05, 0.05, 0.05]])
    m.time = 0
    m.insert_point_cloud(person, (0.05, 0.05, 0.05))
    assert m.classify(person).tolist() == [1]
    for t in (1, 2, 3):
        m.time = t
        m.insert_point_cloud(np.array([[2.05, 0.5, 0.05]]), (0.05, 0.5, 0.05))
    # t = 2 and 3: older than 1 s -> two misses: 0.847 - 2 * 0.405 = 0.036 >= 0: occupied;
    # the ray at y = 0.5 never crosses the person's voxel
    assert m.log_odds(person)[0] == pytest.approx(0.847298 - 2 * 0.405465, abs=1e-5)
    m.time = 4
    m.insert_point_cloud(wall, (0.05, 0.5, 0.05))
    assert m.classify(person).tolist() == [0]


def test_stamped_ot_reads_back_with_zero_stamps(tmp_path):
    m = OccupancyMap(RES, stamped=True)
    m.time = 50
    m.insert_point_cloud(room_cloud(500, 0), (0, 0, 1))
    m.save(tmp_path / "s.ot")
    back = OccupancyMap.load(tmp_path / "s.ot")
    assert back.stamped and back.to_bytes("ot") == m.to_bytes("ot")
    c, _, _ = back.leaves()
    assert set(back.stamps(c).tolist()) == {0}
    with pytest.raises(ValueError, match="needs a stamped map"):
        OccupancyMap(RES).decay(1)
    with pytest.raises(ValueError, match=r"seconds in \[0, 2\^32\)"):
        m.time = -1


# ---- change detection -----------------------------------------------------------------------
@pytest.mark.parametrize("threads", [1, 2])
def test_change_detection_matches_native(native_ops, tmp_path, threads):
    frames = [(p, o) for p, o, _ in colored_frames(3000, 3)]
    frames.append(frames[0])  # the first view again: flips back are dropped
    write_frames(tmp_path / "f.bin", frames)
    text = native_ops("changes", tmp_path / "f.bin", RES)
    native = [set() for _ in frames]
    i = -1
    for line in text.splitlines():
        if line.startswith("frame"):
            i += 1
        else:
            native[i].add(tuple(map(int, line.split())))
    m = OccupancyMap(RES, threads=threads)
    m.change_detection = True
    for i, (pts, origin) in enumerate(frames):
        m.insert_point_cloud(pts, origin)
        keys, created = m.changed_keys()
        ours = {(*k, int(c)) for k, c in zip(keys.tolist(), created.tolist())}
        assert ours == native[i], i
        if i % 2 == 1:
            m.reset_change_detection()
    assert len(native[2]) > 0 and any(not c for *_, c in native[2])


def test_change_detection_records_updates_decay_and_deletions():
    m = OccupancyMap(RES, stamped=True)
    m.change_detection = True
    p = np.array([[0.55, 0.55, 0.55]])
    m.update_voxels(p, [2.0])
    keys, created = m.changed_keys()
    assert keys.tolist() == key_of(p).tolist() and created.tolist() == [True]
    m.reset_change_detection()
    m.time = 0
    m.update_voxels(p, [-1.0])  # 2.0 -> 1.0: still occupied, no record
    assert len(m.changed_keys()[0]) == 0
    assert m.decay(older_than=0, now=10) == 1  # 1.0 - 0.405: occupied still
    assert m.decay(older_than=0, now=10) == 1  # 0.189: occupied
    assert len(m.changed_keys()[0]) == 0
    m.decay(older_than=0, now=10)  # -0.216: free, recorded
    keys, created = m.changed_keys()
    assert keys.tolist() == key_of(p).tolist() and created.tolist() == [False]
    np.testing.assert_allclose(m.changed_voxels(), p)


# ---- item 7: speckle deletion ---------------------------------------------------------------
def test_delete_speckles_matches_native_deletenode(native_ops, tmp_path):
    m = OccupancyMap(RES)
    m.insert_point_cloud(room_cloud(3000, 0), (0, 0, 1))
    # isolated occupied voxels: one in a branch of its own (the branch empties), two beside
    # free voxels
    m.update_voxels([[30.05, 30.05, 30.05], [1.05, 0.35, 1.05], [-1.05, 1.25, 0.85]], [2.0] * 3)
    m.save(tmp_path / "in.ot")
    speckles = m.speckles()
    assert len(speckles) >= 3
    count = int(native_ops("despeckle", tmp_path / "in.ot", tmp_path / "n.ot"))
    m.change_detection = True
    assert m.delete_speckles() == count == len(speckles)
    assert m.to_bytes("ot") == (tmp_path / "n.ot").read_bytes()
    assert m.classify(speckles).tolist() == [-1] * len(speckles)
    assert len(m.speckles()) == 0
    assert sorted(map(tuple, m.changed_keys()[0].tolist())) == sorted(
        map(tuple, key_of(speckles).tolist()))


def test_delete_the_last_voxel_empties_the_tree():
    m = OccupancyMap(RES, color=True)
    m.update_voxels([[0.05, 0.05, 0.05]], [1.0])
    assert m.delete_speckles() == 1
    assert len(m) == 0 and m.bounds is None
    m.insert_point_cloud([[1.05, 0.05, 0.05]], (0.05, 0.05, 0.05), colors=[[1, 2, 3]])
    assert m.colors([[1.05, 0.05, 0.05]]).tolist() == [[1, 2, 3]]
