"""Issue 16 (OctoMap/octomap_server parity): regions, maps combined, unknown space, frontiers,
multi-resolution, speckles — against native OctoMap (tests/native/octomap_ops.cpp and
OctoMap's own compare_octrees tool) where OctoMap has the feature, hand-computed otherwise."""

from __future__ import annotations

import re
import shutil
import subprocess

import numpy as np
import pytest

from conftest import ROOT, room_cloud
from octofuse import OccupancyMap
from octofuse.map import Comparison, MergeResult

RES = 0.1


def room_map(seed=0, origin=(0.0, 0.0, 1.0), n=4000, prob_hit=None) -> OccupancyMap:
    m = OccupancyMap(RES, threads=1)
    m.insert_point_cloud(room_cloud(n, seed, origin=origin), origin, prob_hit=prob_hit)
    return m


def as_keys(centers, res=RES):
    """Integer voxel indices of centres, as a set (order-free comparison)."""
    return set(map(tuple, np.floor(np.asarray(centers) / res).astype(np.int64).tolist()))


def parse_rows(text):
    return np.array([[float(v) for v in line.split()] for line in text.strip().splitlines()])


# ---- item 8: maps combined ----------------------------------------------------------------
@pytest.mark.parametrize("mode", ["add", "max"])
def test_merge_matches_native_updatenode_on_expanded_tree(native_ops, tmp_path, mode):
    a, b = room_map(0), room_map(1, origin=(0.5, -0.4, 1.2))
    a.save(tmp_path / "a.ot")
    b.save(tmp_path / "b.ot")
    result = a.merge(b, mode)
    assert isinstance(result, MergeResult)
    assert result.voxels == len(b.leaves(expand=True)[0])
    native_ops("merge", tmp_path / "a.ot", tmp_path / "b.ot", mode, tmp_path / "n.ot")
    assert a.to_bytes("ot") == (tmp_path / "n.ot").read_bytes()


def test_merge_add_is_the_bayes_sum_clamped_and_max_is_conservative():
    p = np.array([[0.05, 0.05, 0.05], [0.15, 0.05, 0.05], [0.25, 0.05, 0.05]])
    a, b = OccupancyMap(RES), OccupancyMap(RES)
    a.set_voxels(p[:2], [0.85, -0.4])
    b.set_voxels(p[1:], [-1.0, 1.5])
    added = a.copy()
    r = added.merge(b)
    assert (r.voxels, r.added) == (2, 1)
    np.testing.assert_allclose(added.log_odds(p), [0.85, -1.4, 1.5], rtol=1e-6)
    maxed = a.copy()
    maxed.merge(b, "max")
    np.testing.assert_allclose(maxed.log_odds(p), [0.85, -0.4, 1.5], rtol=1e-6)
    # clamping at the map's bounds: logit(0.971) = 3.5115
    c = OccupancyMap(RES)
    c.set_voxels(p[:1], [3.0])
    c.merge(c.copy())
    assert c.log_odds(p[:1])[0] == pytest.approx(np.log(0.971 / 0.029), rel=1e-6)
    c.merge(c)  # into itself: no deadlock, stays clamped
    assert c.log_odds(p[:1])[0] == pytest.approx(np.log(0.971 / 0.029), rel=1e-6)


def test_merge_and_compare_refuse_other_resolutions():
    with pytest.raises(ValueError, match="different resolutions"):
        OccupancyMap(0.1).merge(OccupancyMap(0.2))
    with pytest.raises(ValueError, match="different resolutions"):
        OccupancyMap(0.1).compare(OccupancyMap(0.2))
    with pytest.raises(ValueError, match="mode"):
        OccupancyMap(0.1).merge(OccupancyMap(0.1), "mean")


def test_compare_kld_matches_native_compare_octrees(tmp_path):
    tool = shutil.which("compare_octrees")
    if tool is None:
        pytest.skip("OctoMap's compare_octrees (octomap-tools) is not installed")
    # the same rays with two sensor models: the same voxels, other values
    a, b = room_map(0, prob_hit=0.7), room_map(0, prob_hit=0.9)
    a.save(tmp_path / "a.ot")
    b.save(tmp_path / "b.ot")
    out = subprocess.run([tool, tmp_path / "a.ot", tmp_path / "b.ot"], capture_output=True,
                         text=True, check=True).stdout
    native_kld = float(re.search(r"KLD: (\S+)", out).group(1))
    native_leaves = int(re.search(r"Expanded num. leafs: (\d+)", out).group(1))
    c = a.compare(b)
    assert isinstance(c, Comparison)
    assert c.both == native_leaves and c.only_first == 0 and c.only_second == 0
    assert c.kld == pytest.approx(native_kld, rel=1e-5)
    assert c.kld > 0 and c.agreement == 1.0  # same states, other probabilities


def test_compare_counts_by_hand():
    p = np.array([[0.05, 0.05, 0.05], [0.15, 0.05, 0.05], [0.25, 0.05, 0.05], [0.35, 0.05, 0.05]])
    a, b = OccupancyMap(RES), OccupancyMap(RES)
    a.set_voxels(p[:3], [2.0, -2.0, 2.0])
    b.set_voxels(p[1:], [-2.0, 1.0, -1.0])
    c = a.compare(b)
    assert (c.both, c.only_first, c.only_second) == (2, 1, 1)
    assert (c.agree, c.occupied_free, c.free_occupied) == (2, 0, 0)
    assert c.max_abs_log_odds == pytest.approx(1.0)
    p1, p2 = 1 / (1 + np.exp(-2.0)), 1 / (1 + np.exp(-1.0))
    kl = p1 * np.log(p1 / p2) + (1 - p1) * np.log((1 - p1) / (1 - p2))
    assert c.kld == pytest.approx(kl, rel=1e-5)
    same = a.compare(a)
    assert same.kld == 0 and same.agreement == 1.0 and same.both == 3


# ---- item 3: regions ------------------------------------------------------------------------
BOX = ((-0.55, -0.75, 0.0), (0.85, 0.45, 0.95))


def test_clear_box_matches_native_and_touches_nothing_outside(native_ops, tmp_path):
    m = room_map(2)
    m.save(tmp_path / "in.ot")
    before_c, _, before_lo = m.leaves(expand=True)
    n = m.clear_box(*BOX)
    native_ops("clearbox", tmp_path / "in.ot", *BOX[0], *BOX[1], tmp_path / "n.ot")
    assert m.to_bytes("ot") == (tmp_path / "n.ot").read_bytes()
    lo_key = np.floor(np.array(BOX[0]) / RES)
    hi_key = np.floor(np.array(BOX[1]) / RES)
    keys = np.floor(before_c / RES)
    inside = np.all((keys >= lo_key) & (keys <= hi_key), axis=1)
    assert n == inside.sum() > 0
    after = m.log_odds(before_c)
    np.testing.assert_allclose(after[inside], np.log(0.1192 / 0.8808), rtol=1e-4)
    np.testing.assert_array_equal(after[~inside], before_lo[~inside])
    # unknown voxels stay unknown
    assert len(m.leaves(expand=True)[0]) == len(before_c)


def test_crop_matches_native_and_keeps_only_the_box(native_ops, tmp_path):
    m = room_map(3)
    m.save(tmp_path / "in.ot")
    c = m.crop(*BOX)
    native_ops("crop", tmp_path / "in.ot", *BOX[0], *BOX[1], tmp_path / "n.ot")
    assert c.to_bytes("ot") == (tmp_path / "n.ot").read_bytes()
    centers, _, lo = c.leaves(expand=True)
    assert np.all(centers >= np.floor(np.array(BOX[0]) / RES) * RES)
    assert np.all(centers <= (np.floor(np.array(BOX[1]) / RES) + 1) * RES)
    np.testing.assert_array_equal(m.log_odds(centers), lo)
    assert c.model == m.model and c.resolution == m.resolution


def test_leaves_in_box_are_octomaps_bbx_leaves():
    m = OccupancyMap(RES)
    m.set_voxels([[0.05, 0.05, 0.05], [1.05, 0.05, 0.05], [0.15, 0.05, 0.05]], [1.0, 1.0, -1.0])
    centers, sizes, lo = m.leaves_in_box((0, 0, 0), (0.5, 0.5, 0.5))
    assert as_keys(centers) == {(0, 0, 0), (1, 0, 0)}
    occ = m.leaves_in_box((0, 0, 0), (0.5, 0.5, 0.5), "occupied")[0]
    assert as_keys(occ) == {(0, 0, 0)}
    with pytest.raises(ValueError, match="exceeds"):
        m.clear_box((1, 0, 0), (0, 1, 1))
    with pytest.raises(ValueError, match="key range"):
        m.crop((0, 0, 0), (1e6, 1, 1))


# ---- item 5: unknown space and frontiers ---------------------------------------------------
@pytest.mark.parametrize("depth", [0, 15])
def test_unknown_voxels_are_native_getunknownleafcenters_plus_the_min_layer(native_ops, tmp_path,
                                                                           depth):
    m = room_map(4, n=1500)
    m.save(tmp_path / "in.ot")
    lo, hi = (1.65, -0.45, 0.25), (2.45, 0.35, 1.05)  # across the wall at x = 2
    ours = m.unknown_voxels(lo, hi, depth=depth)
    out = native_ops("unknown", tmp_path / "in.ot", *lo, *hi, depth)
    size = RES * (2 if depth == 15 else 1)
    native = as_keys(parse_rows(out), size) if out.strip() else set()
    mine = as_keys(ours, size)
    min_key = np.floor(np.array(lo) / size).astype(int)
    max_key = np.floor(np.array(hi) / size).astype(int)
    # OctoMap steps from the min corner's voxel (excluded) by floor(float diff / step) steps:
    # it never visits the min-side layer and, by float rounding, may miss the max-side one
    assert len(mine) > len(native) > 0
    assert native <= mine
    assert all(np.any((np.array(k) == min_key) | (np.array(k) == max_key)) for k in mine - native)
    interior = {k for k in mine if np.all((np.array(k) > min_key) & (np.array(k) < max_key))}
    assert interior <= native
    assert np.all(m.classify(ours) == -1) if depth == 0 else True


def test_unknown_voxels_and_frontiers_by_hand():
    m = OccupancyMap(RES)
    # a free 3x3x3 block with its centre voxel unknown... not possible to be unknown inside
    # a pruned block, so: a free 3x1x1 row and one occupied voxel
    row = np.array([[0.05, 0.05, 0.05], [0.15, 0.05, 0.05], [0.25, 0.05, 0.05]])
    m.set_voxels(row, -1.0)
    m.set_voxels([[0.35, 0.05, 0.05]], 2.0)
    unknown = m.unknown_voxels((0, 0, 0), (0.39, 0.09, 0.09))
    assert len(unknown) == 0
    unknown = m.unknown_voxels((0, 0, 0), (0.49, 0.19, 0.09))
    assert len(unknown) == 5 * 2 - 4
    # every free voxel of a thin row touches unknown space: all three are frontiers
    assert as_keys(m.frontiers()) == {(0, 0, 0), (1, 0, 0), (2, 0, 0)}
    assert as_keys(m.frontiers(box=((0.1, 0, 0), (0.3, 0.1, 0.1)))) == {(1, 0, 0), (2, 0, 0)}


def test_frontiers_of_a_pruned_free_cube_are_its_surface():
    m = OccupancyMap(RES)
    g = (np.arange(4) + 0.5) * RES  # a 4^3 cube aligned to a depth-14 node: one pruned leaf
    cube = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    m.set_voxels(cube, -1.0)
    assert m.stats.leaves == 1
    f = as_keys(m.frontiers())
    assert len(f) == 4 ** 3 - 2 ** 3  # all but the inner 2^3 voxels
    assert all(0 in k or 3 in k for k in f)


# ---- item 4: multi-resolution ---------------------------------------------------------------
def test_queries_and_leaves_at_depth_match_native_search_and_begin_leafs(native_ops, tmp_path):
    m = room_map(5, n=2000)
    m.save(tmp_path / "in.ot")
    rng = np.random.default_rng(0)
    pts = rng.uniform((-2, -2.5, 0), (2, 2.5, 2.5), size=(300, 3))
    for depth in (16, 14, 12):
        ours = m.log_odds_at_depth(pts, depth)
        text = native_ops("search", tmp_path / "in.ot", depth,
                          stdin="\n".join(" ".join(repr(float(v)) for v in p) for p in pts))
        native = np.array([float(v) for v in text.split()], dtype=np.float32)
        np.testing.assert_array_equal(ours, native)
        c, s, lo = m.leaves_at_depth(depth)
        rows = parse_rows(native_ops("leaves", tmp_path / "in.ot", depth))
        np.testing.assert_allclose(c, rows[:, :3], atol=1e-6)
        np.testing.assert_allclose(s, rows[:, 3])
        np.testing.assert_allclose(lo, rows[:, 4], rtol=1e-6)
    np.testing.assert_array_equal(m.log_odds_at_depth(pts, 16), m.log_odds(pts))
    np.testing.assert_array_equal(m.classify_at_depth(pts, 16), m.classify(pts))


def test_inner_nodes_hold_the_max_and_coarsen_by_hand():
    m = OccupancyMap(0.05)
    # one occupied and one free voxel in the same 0.1 m cell, one free voxel in another
    m.set_voxels([[0.025, 0.025, 0.025], [0.075, 0.025, 0.025], [0.125, 0.025, 0.025]],
                 [1.5, -1.0, -1.0])
    q = np.array([[0.07, 0.07, 0.07], [0.17, 0.07, 0.07], [0.3, 0.3, 0.3]])
    np.testing.assert_allclose(m.log_odds_at_depth(q, 15), [1.5, -1.0, np.nan], rtol=1e-6)
    np.testing.assert_array_equal(m.classify_at_depth(q, 15), [1, 0, -1])
    np.testing.assert_allclose(m.occupancy_at_depth(q[:1], 15), [1 / (1 + np.exp(-1.5))])
    c = m.coarsen(0.1)
    assert c.resolution == pytest.approx(0.1)
    np.testing.assert_allclose(c.log_odds(q), [1.5, -1.0, np.nan], rtol=1e-6)
    assert c.stats.leaves == 2
    with pytest.raises(ValueError, match="power of two"):
        m.coarsen(0.15)


def test_coarsened_map_leaves_are_native_leaves_at_depth(native_ops, tmp_path):
    m = room_map(6, n=2000)
    m.save(tmp_path / "in.ot")
    rows = parse_rows(native_ops("leaves", tmp_path / "in.ot", 14))  # 0.4 m
    coarse = m.coarsen(0.4)
    c, s, lo = coarse.leaves(expand=True)
    # every finest voxel of the coarse map lies in a native depth-14 leaf with its value
    np.testing.assert_allclose(coarse.log_odds(rows[:, :3]), rows[:, 4], rtol=1e-6)
    native_volume = np.sum(rows[:, 3] ** 3)
    assert np.sum(s ** 3) == pytest.approx(native_volume)


# ---- item 7: octomap_server's speckle filter -----------------------------------------------
def test_speckles_are_occupied_voxels_without_an_occupied_neighbour():
    m = OccupancyMap(RES)
    lone = [0.55, 0.55, 0.55]
    pair = [[1.05, 1.05, 1.05], [1.15, 1.15, 1.15]]  # diagonal neighbours: not speckles
    m.set_voxels([lone, *pair], 2.0)
    m.set_voxels([[0.65, 0.55, 0.55]], -2.0)  # a free neighbour does not count
    assert as_keys(m.speckles()) == {(5, 5, 5)}
    assert m.classify([lone])[0] == 1  # reported, not removed


# ---- the commands ---------------------------------------------------------------------------
def test_merge_compare_crop_frontiers_commands(tmp_path):
    from test_cli import run

    a, b = room_map(0), room_map(1, origin=(0.5, -0.4, 1.2))
    a.save(tmp_path / "a.ot")
    b.save(tmp_path / "b.bt")
    run("merge", tmp_path / "a.ot", tmp_path / "b.bt", "-o", tmp_path / "ab.ot", "--mode", "max")
    expected = a.copy()
    expected.merge(OccupancyMap.load(tmp_path / "b.bt"), "max")
    assert (tmp_path / "ab.ot").read_bytes() == expected.to_bytes("ot")

    import json
    c = json.loads(run("compare", tmp_path / "a.ot", tmp_path / "ab.ot", "--json").stdout)
    ref = a.compare(expected)
    assert c["known_in_both"] == ref.both and c["only_second"] == ref.only_second > 0
    assert c["kld"] == pytest.approx(ref.kld)

    run("crop", tmp_path / "a.ot", "--min", *BOX[0], "--max", *BOX[1], "-o", tmp_path / "c.ot")
    assert (tmp_path / "c.ot").read_bytes() == a.crop(*BOX).to_bytes("ot")
    run("crop", tmp_path / "a.ot", "--min", *BOX[0], "--max", *BOX[1], "--clear",
        "-o", tmp_path / "cl.ot")
    cleared = a.copy()
    cleared.clear_box(*BOX)
    assert (tmp_path / "cl.ot").read_bytes() == cleared.to_bytes("ot")

    out = run("frontiers", tmp_path / "a.ot", "-o", tmp_path / "f.ply").stdout
    assert f"{len(a.frontiers())} frontier voxels" in out
    out = run("frontiers", tmp_path / "a.ot", "-o", tmp_path / "f.ply", "--min", -3, -3, 0,
              "--max", 3, 3, 2.5, "--from", 0, 0, 1).stdout
    assert "look next: yaw" in out

    err = run("merge", tmp_path / "a.ot", "-o", tmp_path / "x.ot", check_exit=2).stderr
    assert "at least two maps" in err and err.count("\n") == 1
    OccupancyMap(0.2).save(tmp_path / "coarse.bt")
    err = run("compare", tmp_path / "a.ot", tmp_path / "coarse.bt", check_exit=2).stderr
    assert "different resolutions" in err
    err = run("crop", tmp_path / "a.ot", "--min", 1, 1, 1, "--max", 0, 0, 0, "-o",
              tmp_path / "x.ot", check_exit=2).stderr
    assert "exceeds" in err


def test_box_limited_insertion_matches_native_computeupdate_filtered_by_inbbx(native_ops,
                                                                              tmp_path):
    from conftest import write_frames

    box = ((-1.05, -0.95, 0.15), (1.25, 0.85, 1.55))  # above the floor voxels (z < 0.1)
    frames = [(room_cloud(3000, s, origin=o).astype(np.float32), np.array(o, np.float32))
              for s, o in ((7, (0.0, 0.0, 1.0)), (8, (0.6, -0.3, 1.3)))]
    m = OccupancyMap(RES, threads=2)
    m.insert_box = box
    assert np.allclose(m.insert_box[0], box[0]) and np.allclose(m.insert_box[1], box[1])
    for pts, o in frames:
        r = m.insert_point_cloud(pts, o)
        assert r.occupied_voxels == 0  # every wall lies outside the box...
        assert r.free_voxels > 0       # ...but the rays to it clear the box
    write_frames(tmp_path / "frames.bin", frames)
    native_ops("bbxinsert", tmp_path / "frames.bin", RES, *box[0], *box[1], tmp_path / "n.ot")
    assert m.to_bytes("ot") == (tmp_path / "n.ot").read_bytes()
    # nothing outside the box is known
    centers = m.leaves(expand=True)[0]
    keys = np.floor(centers / RES)
    assert np.all((keys >= np.floor(np.array(box[0]) / RES))
                  & (keys <= np.floor(np.array(box[1]) / RES)))
    # the limit removed, insertion is the plain one again
    m.insert_box = None
    assert m.insert_box is None
    full = OccupancyMap(RES)
    r = full.insert_point_cloud(*frames[0])
    assert m.insert_point_cloud(*frames[0]).occupied_voxels == r.occupied_voxels > 0


def test_box_limited_depth_image_keeps_the_box_only():
    from octofuse.sensors import DepthCamera  # noqa: F401  (camera-free call below)

    depth = np.full((24, 32), 2.0)
    m = OccupancyMap(RES)
    m.insert_box = ((-0.5, -0.5, 0.0), (0.5, 0.5, 1.0))
    for method in ("exact", "projective"):
        r = m.insert_depth_image(depth, 30.0, 30.0, 16.0, 12.0, pose=np.eye(4), min_range=0.1,
                                 max_range=5.0, method=method)
        assert r.occupied_voxels == 0 and r.free_voxels > 0
    keys = np.floor(m.leaves(expand=True)[0] / RES)
    assert np.all(keys.min(axis=0) >= [-5, -5, 0]) and np.all(keys.max(axis=0) <= [5, 5, 10])


# ---- item 7: octomap_server's filters and insertScan ---------------------------------------
def test_segmented_insert_matches_native_octomap_server_insertscan(native_ops, tmp_path):
    from conftest import write_frames

    frames, ours = [], OccupancyMap(RES, threads=2)
    for seed, origin in ((9, (0.0, 0.0, 1.0)), (10, (0.4, 0.3, 1.1))):
        pts = room_cloud(3000, seed, origin=origin).astype(np.float32)
        ground = pts[:, 2] < 0.05
        o = np.array(origin, np.float32)
        frames += [(pts[ground], o), (pts[~ground], o)]
        r = ours.insert_segmented_cloud(pts[ground], pts[~ground], o, min_range=0.3,
                                        max_range=2.2)
        assert r.hits + r.free_rays + r.no_information + r.dropped == len(pts)
    write_frames(tmp_path / "frames.bin", frames)
    native_ops("serverinsert", tmp_path / "frames.bin", RES, 0.3, 2.2, tmp_path / "n.ot")
    assert ours.to_bytes("ot") == (tmp_path / "n.ot").read_bytes()


def test_segmented_insert_by_hand():
    m = OccupancyMap(RES)
    origin = (0.05, 0.05, 1.05)
    r = m.insert_segmented_cloud([[0.05, 0.05, 0.65]], [[1.05, 0.05, 1.05]], origin,
                                 max_range=0.5)
    assert (r.hits, r.free_rays) == (0, 2)
    # the ground ray's end voxel is left alone, the voxels above it are free
    assert m.classify([[0.05, 0.05, 0.65], [0.05, 0.05, 0.75]]).tolist() == [-1, 0]
    # the non-ground ray is cut at 0.5 m and its end voxel (x = 0.55) is cleared too
    assert m.classify([[0.55, 0.05, 1.05], [0.65, 0.05, 1.05]]).tolist() == [0, -1]


def test_height_band_and_ground_mask():
    from octofuse.sensors import filters

    p = np.array([[0, 0, -0.5], [0, 0, 0.0], [0, 0, 2.0], [5, 0, 1.0]])
    assert filters.height_band(p, (-np.inf, -np.inf, 0.0), (4, np.inf, 2.0)).tolist() == \
        [False, True, True, False]
    with pytest.raises(ValueError, match="exceed"):
        filters.height_band(p, (0, 0, 1), (0, 0, 0))
    rng = np.random.default_rng(1)
    floor = np.c_[rng.uniform(-2, 2, (400, 2)), rng.normal(0, 0.01, 400)]
    wall = np.c_[np.full(300, 2.0), rng.uniform(-2, 2, 300), rng.uniform(0.1, 2.5, 300)]
    table = np.c_[rng.uniform(0, 1, (200, 2)), np.full(200, 0.75)]
    cloud = np.vstack([table, wall, floor])
    mask = filters.ground_mask(cloud)
    assert mask[-400:].mean() > 0.97 and not mask[:500].any()
    # the floor out of reach: the table is a horizontal plane but not the ground; the
    # fallback keeps |z| <= plane_distance
    assert not filters.ground_mask(np.vstack([table, wall])).any()
    assert not filters.ground_mask(floor[:40]).any()  # under 50 points: no ground
    np.testing.assert_array_equal(filters.ground_mask(cloud), mask)  # seeded


def test_the_ground_filter_and_the_sensor_model_fit_draw_planes_alike():
    # both RANSAC fits draw by filters.plane_draws; these are their results of before it
    from octofuse.eval import sensor_models
    from octofuse.sensors import filters

    rng = np.random.default_rng(4)
    floor = np.c_[rng.uniform(-2, 2, (300, 2)), rng.normal(0, 0.01, 300)]
    table = np.c_[rng.uniform(0, 1, (50, 2)), rng.normal(0.75, 0.005, 50)]
    wall = np.c_[np.full(200, 2.0), rng.uniform(-2, 2, 200), rng.uniform(0.1, 2.5, 200)]
    cloud = np.vstack([np.repeat(table, 4, axis=0), wall, floor])  # repeats: degenerate draws
    draws = list(filters.plane_draws(cloud, np.random.default_rng(7), 300))
    assert len(draws) == 299 and all(np.linalg.norm(n) == pytest.approx(1) for _, n in draws)
    draw = np.random.default_rng(7)
    normal, d, inliers = filters._fit_plane(cloud, filters.GROUND_ANGLE,
                                            filters.GROUND_DISTANCE, 200, draw)
    assert normal.tolist() == pytest.approx([0.0005308426335993878, 0.00025400204516652815,
                                             0.9999998268445147], abs=1e-12)
    assert d == pytest.approx(0.00026837931954089517, abs=1e-12)
    assert inliers[-300:].all() and not inliers[:-300].any()
    assert draw.integers(1 << 30) == 1067665073  # 200 draws taken, as before
    assert filters.ground_mask(cloud, seed=3).tolist() == [False] * 400 + [True] * 300
    draw = np.random.default_rng(7)
    normal, d, inliers = sensor_models._ransac_plane(cloud, draw, 300, 0.02)
    assert normal.tolist() == pytest.approx([0.0006588121108976814, 8.610835718015145e-05,
                                             0.9999997792759524], abs=1e-12)
    assert d == pytest.approx(7.532884260765858e-05, abs=1e-12)
    assert inliers.sum() == inliers[-300:].sum() == 284
    assert draw.integers(1 << 30) == 517922679


def test_filtered_insert_keeps_the_floor_out_of_the_obstacles():
    origin = (0.0, 0.0, 1.0)
    pts = room_cloud(6000, 11, origin=origin)
    plain, filtered = OccupancyMap(RES), OccupancyMap(RES)
    plain.insert_point_cloud(pts, origin)
    filtered.insert_filtered_cloud(pts, origin, filter_ground=True, band_max=(np.inf,) * 2 + (2.4,))
    occ_plain = plain.occupied_voxels(expand=True)[0]
    occ_filtered = filtered.occupied_voxels(expand=True)[0]
    def floor(c):  # away from the walls (x = ±2, y = ±2.5)
        return (c[:, 2] < 0.1) & (np.abs(c[:, 0]) < 1.8) & (np.abs(c[:, 1]) < 2.3)

    assert np.sum(floor(occ_plain)) > 100
    assert np.sum(floor(occ_filtered)) == 0               # the floor is not an obstacle
    assert np.sum(occ_filtered[:, 2] > 2.4) == 0          # the ceiling is out of the band
    assert np.sum(occ_filtered[:, 2] > 0.1) > 100         # the walls are


# ---- item 5: where the rig should look next, in the bundled room -----------------------------
def test_next_view_in_the_bundled_room_turns_away_from_what_the_rig_has_seen():
    from octofuse.eval.experiments import view_pose
    from octofuse.eval.exploration import next_view
    from octofuse.eval.scenes import Scene
    from octofuse.eval.simulator import Simulator, rig_by_name

    scene = Scene.load("kinect_laser_room")
    rig = rig_by_name(scene.rig)
    body = scene.trajectories["start"][0]  # faces +x
    m = OccupancyMap(0.1)
    for items in Simulator(scene, seed=0, noise=False).trajectory(rig, [body]).values():
        for c in items:
            c.insert_into(m)
    position = view_pose(rig, body)[:3, 3]
    v = next_view(m, position, (scene.eval_box.lo, scene.eval_box.hi))
    assert v.unknown == v.counts.max() > 0
    # the rig has looked along +x: the most frontier voxels lie outside that view
    seen_yaw = np.arctan2(body[1, 0], body[0, 0])
    off = abs((v.yaw - seen_yaw + np.pi) % (2 * np.pi) - np.pi)
    assert off > np.radians(57) / 2
    ahead = int(np.argmin(np.abs((v.yaws - seen_yaw + np.pi) % (2 * np.pi) - np.pi)))
    assert v.counts[ahead] < 0.8 * v.unknown


# ---- item 6: distance maps (OctoMap's DynamicEDT3D) ------------------------------------------
needs_edt = pytest.mark.skipif(not __import__("octofuse._core")._core.HAS_DISTANCE,
                               reason="octofuse built without libdynamicedt3d")


@needs_edt
def test_distances_are_brute_force_distances_between_voxel_centres():
    m = room_map(12, n=1500)
    box = ((-0.95, -1.15, 0.05), (0.95, 1.15, 1.55))  # voxel centres: no rounding doubt
    grid, first, cap = m.distance_grid(box, max_distance=0.8)
    assert cap >= 0.8 and cap == pytest.approx(round(cap / RES) * RES)
    lo_key = np.floor(np.array(box[0]) / RES)
    hi_key = np.floor(np.array(box[1]) / RES)
    assert grid.shape == tuple((hi_key - lo_key + 1).astype(int))
    np.testing.assert_allclose(first, (lo_key + 0.5) * RES, atol=1e-6)
    occ = m.occupied_voxels(expand=True)[0]
    ok = np.floor(occ / RES)
    occ = occ[np.all((ok >= lo_key) & (ok <= hi_key), axis=1)]
    assert len(occ) > 0
    ijk = np.stack(np.meshgrid(*[np.arange(n) for n in grid.shape], indexing="ij"), -1)
    centres = first + ijk.reshape(-1, 3) * RES
    rng = np.random.default_rng(0)
    pick = rng.choice(len(centres), 400, replace=False)
    brute = np.min(np.linalg.norm(centres[pick, None, :] - occ[None], axis=2), axis=1)
    got = grid.reshape(-1)[pick]
    near = brute < 0.8
    np.testing.assert_allclose(got[near], brute[near], rtol=1e-5, atol=1e-6)
    assert np.all(got[~near] >= 0.8 - 1e-6)
    # the point query gives the grid's values, NaN outside the box
    d = m.distances(np.vstack([centres[pick], [[5.0, 5.0, 5.0]]]), box, max_distance=0.8)
    np.testing.assert_array_equal(d[:-1], got)
    assert np.isnan(d[-1])


@needs_edt
def test_unknown_as_occupied_by_hand():
    m = OccupancyMap(RES)
    g = (np.arange(5) + 0.5) * RES
    block = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    m.set_voxels(block, -2.0)  # a free 5^3 block, unknown around it
    box = ((0.0, 0.0, 0.0), (0.49, 0.49, 0.49))
    centre = [[0.25, 0.25, 0.25]]
    assert m.distances(centre, box, max_distance=1.0)[0] >= 1.0  # nothing occupied
    # unknown counts only inside the box: the block fills it, so still nothing
    assert m.distances(centre, box, max_distance=1.0, unknown="occupied")[0] >= 1.0
    wider = ((-0.1, 0.0, 0.0), (0.49, 0.49, 0.49))  # one unknown layer at x = -0.05
    assert m.distances(centre, wider, max_distance=1.0, unknown="occupied")[0] == \
        pytest.approx(0.3)
    m.set_voxels([[0.45, 0.25, 0.25]], 2.0)
    assert m.distances(centre, box, max_distance=1.0)[0] == pytest.approx(0.2)


def test_box_limited_insertion_applies_to_the_range_dependent_model():
    from octofuse.sensors.noise import NoiseModel

    angles = np.linspace(-1.0, 1.0, 181)
    ranges = np.full(181, 3.0)
    m = OccupancyMap(RES)
    m.insert_box = ((0.0, -1.0, -0.5), (1.5, 1.0, 0.5))
    r = m.insert_scan(ranges, angles=angles, pose=np.eye(4), min_range=0.1, max_range=5.0,
                      model=NoiseModel.rigid(0.03))
    assert r.occupied_voxels == 0 and r.free_voxels > 0  # the wall at 3 m is outside
    keys = np.floor(m.leaves(expand=True)[0] / RES)
    assert np.all(keys.min(axis=0) >= [0, -10, -5]) and np.all(keys.max(axis=0) <= [15, 10, 5])
