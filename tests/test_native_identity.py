"""octofuse's trees are byte-identical to native OctoMap's insertPointCloud."""

import numpy as np
import pytest

from conftest import room_cloud
from octofuse import OccupancyMap


@pytest.mark.parametrize("resolution", [0.05, 0.1, 0.2])
@pytest.mark.parametrize("discretize", [False, True])
@pytest.mark.parametrize("threads", [1, 2])
def test_one_cloud_matches_native_bytes(native_reference, resolution, discretize, threads):
    points = room_cloud(20000, seed=1)
    origin = (0.013, -0.021, 1.007)
    bt, ot = native_reference([(points, origin)], resolution, discretize=discretize)
    m = OccupancyMap(resolution, threads=threads)
    m.insert_point_cloud(points, origin, discretize=discretize)
    assert m.to_bytes("ot") == ot
    assert m.to_bytes("bt") == bt


@pytest.mark.parametrize("far", [False, True])
@pytest.mark.parametrize("threads", [1, 3])
def test_discretize_over_chunks_matches_native(native_reference, far, threads):
    # 140k points: three chunks on three threads, each de-duplicating its own part (a voxel's
    # first ray kept, the later chunks' dropped); with far points, a box of the ends beyond
    # 2^26 voxels (hash sets instead of bits); pixels in a row sharing voxels, as the ray
    # sources' filter expects, and the same voxels again later in the cloud
    points = room_cloud(70000, seed=3)
    points = np.concatenate([points[np.argsort(points[:, 0], kind="stable")], points[::-1]])
    if far:
        points = np.concatenate([points, [[260.0, -250.0, 1.0], [-255.0, 245.0, 2.0]]])
    origin = (0.013, -0.021, 1.007)
    bt, ot = native_reference([(points, origin)], 0.1, discretize=True)
    m = OccupancyMap(0.1, threads=threads)
    m.insert_point_cloud(points, origin, discretize=True)
    assert m.to_bytes("ot") == ot
    assert m.to_bytes("bt") == bt


@pytest.mark.parametrize("threads", [1, 2])
def test_mapping_run_with_max_range_matches_native(native_reference, threads):
    rng = np.random.default_rng(7)
    frames = []
    for i in range(4):
        origin = np.array([0.3 * i - 0.4, 0.2 * i - 0.3, 1.0]) + rng.normal(scale=0.01, size=3)
        frames.append((room_cloud(8000, seed=10 + i, origin=origin), origin))
    bt, ot = native_reference(frames, 0.1, max_range=2.5)
    m = OccupancyMap(0.1, threads=threads)
    for points, origin in frames:
        m.insert_point_cloud(points.astype(np.float32), origin, max_range=2.5)
    assert m.to_bytes("ot") == ot
    assert m.to_bytes("bt") == bt


def test_per_call_sensor_model_matches_native(native_reference):
    points = room_cloud(5000, seed=3)
    frames = [(points, (0, 0, 1)), (points[::-1], (0.1, 0, 1))]
    bt, ot = native_reference(frames, 0.1, prob_hit=0.95, prob_miss=0.4)
    m = OccupancyMap(0.1)
    for p, o in frames:
        m.insert_point_cloud(p, o, prob_hit=0.95, prob_miss=0.4)
    assert m.to_bytes("ot") == ot
    # the override lasts one call only: the map's own model is unchanged
    assert m.prob_hit == 0.7


@pytest.mark.parametrize("discretize", [False, True])
def test_depth_image_in_ray_range_mode_matches_native_insert_point_cloud(native_reference,
                                                                         discretize):
    # OctoMap users reproduce depth images as clouds cut at a Euclidean maxrange
    rng = np.random.default_rng(11)
    h, w, fx, fy, cx, cy = 48, 64, 40.0, 40.0, 31.5, 23.5
    depth = rng.uniform(0.7, 3.2, size=(h, w))
    depth[rng.random(depth.shape) < 0.1] = 0.0
    pose = np.array([[0, 0, 1, 0.31], [-1, 0, 0, -0.12], [0, -1, 0, 1.04], [0, 0, 0, 1.0]])
    v, u = np.nonzero(depth > 0)
    z = depth[v, u]
    x, y = (u - cx) * z / fx, (v - cy) * z / fy
    r, t = pose[:3, :3], pose[:3, 3]
    cloud = np.stack([r[i, 0] * x + r[i, 1] * y + r[i, 2] * z + t[i] for i in range(3)], -1)
    bt, ot = native_reference([(cloud.astype(np.float32), t)], 0.05, max_range=2.5,
                              discretize=discretize)
    args = dict(fx=fx, fy=fy, cx=cx, cy=cy, pose=pose, min_range=0.1, max_range=2.5,
                discretize=discretize)
    m = OccupancyMap(0.05)
    res = m.insert_depth_image(depth, range_mode="ray", **args)
    assert m.to_bytes("ot") == ot and m.to_bytes("bt") == bt
    assert res.no_information == int((depth == 0).sum())
    # the depth convention cuts fewer rays (a ray is longer than its depth): another tree
    d = OccupancyMap(0.05)
    d.insert_depth_image(depth, range_mode="depth", **args)
    assert d.to_bytes("ot") != ot


@pytest.mark.parametrize("resolution", [0.1, 0.037])
@pytest.mark.parametrize("discretize", [False, True])
def test_points_near_the_key_range_border_match_native(native_reference, resolution, discretize):
    # The core's per-point key checks take a fast path for |c| < (2^15 - 1) resolutions and
    # an exact slow one beyond: points on both sides of that bound, and up to the key
    # range's border (2^15 resolutions), get native OctoMap's keys. Each point is one short
    # ray from an origin a few voxels nearer the centre.
    offsets = [32766.5, 32766.999, 32767.0 - 1e-6, 32767.0, 32767.0 + 1e-6, 32767.3, 32767.5,
               32767.99]
    frames = []
    for sign in (1.0, -1.0):
        for k in offsets:
            for axis in range(3):
                p = np.array([0.31, -0.27, 0.5]) * resolution
                p[axis] = sign * k * resolution
                origin = p.copy()
                origin[axis] -= sign * 3.3 * resolution
                q = p.copy()
                q[(axis + 1) % 3] += 0.6 * resolution
                pts = np.array([p, q], np.float32)
                frames.append((pts, origin.astype(np.float32)))
    bt, ot = native_reference(frames, resolution, discretize=discretize)
    m = OccupancyMap(resolution, threads=1)
    dropped = 0
    for points, origin in frames:
        dropped += m.insert_point_cloud(points, origin.astype(np.float64),
                                        discretize=discretize).dropped
    assert dropped == 0
    assert m.to_bytes("ot") == ot
    assert m.to_bytes("bt") == bt


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_discretized_cloud_near_the_key_range_border_matches_native(native_reference, dtype):
    # A discretized cloud's points take their keys 64 at a time (AVX-512) where every
    # coordinate is below the fast bound, one by one otherwise: one cloud whose points sit
    # on both sides of the bound (and up to the border), among points well inside it, all
    # within a few voxels of an origin near the border.
    res = 0.1
    rng = np.random.default_rng(4)
    origin = np.array([32758.3, 0.31, 0.52]) * res
    pts = origin + rng.uniform(-6, 6, (300, 3)) * res
    offsets = [32766.5, 32766.999, 32767.0 - 1e-6, 32767.0, 32767.0 + 1e-6, 32767.3, 32767.5,
               32767.99]
    pts[5::37, 0] = np.array(offsets * 2)[: len(pts[5::37])] * res
    pts = pts.astype(np.float32).astype(dtype)  # (doubles that are floats: native's input)
    bt, ot = native_reference([(pts.astype(np.float32), origin.astype(np.float32))], res,
                              discretize=True)
    m = OccupancyMap(res, threads=1)
    r = m.insert_point_cloud(pts, origin, discretize=True)
    assert r.dropped == 0
    assert m.to_bytes("ot") == ot and m.to_bytes("bt") == bt
    # non-finite points among them are dropped, the rest as without them
    bad = pts.copy()
    bad[[3, 70, 71, 200]] = [[np.nan, 0, 0], [0, np.inf, 0], [0, 0, -np.inf], [np.nan] * 3]
    keep = np.ones(len(pts), bool)
    keep[[3, 70, 71, 200]] = False
    a, b = OccupancyMap(res, threads=1), OccupancyMap(res, threads=1)
    assert a.insert_point_cloud(bad, origin, discretize=True).dropped == 4
    b.insert_point_cloud(pts[keep], origin, discretize=True)
    assert a.to_bytes("ot") == b.to_bytes("ot")


@pytest.mark.parametrize("at", [9, 15, 63])
@pytest.mark.parametrize("gap", [0, 1])
def test_discretized_point_after_one_beyond_the_key_range_is_kept(native_reference, at, gap):
    # A point beyond the key range is dropped; its key by the fast formula (no range guard)
    # can pack to an ordinary point's (k0 = 2^16 + that point's k0, k1 one less). The
    # vector pass skips a point in the previous (or the one before's) voxel: it must not
    # take a dropped point's key for one. The pair within a group of eight, across groups,
    # across blocks of 64, next to each other or one point apart.
    res = 0.1
    k = np.array([12, 5, 3])
    b = (k + 0.5) * res
    a = np.array([(65536 + 12 + 0.5) * res, b[1] - res, b[2]])
    filler = np.array([1.05, -0.35, 0.25])
    pts = np.repeat(filler[None], 140, axis=0)
    pts[at] = a
    pts[at + 1 + gap] = b
    pts = pts.astype(np.float32)
    m = OccupancyMap(res, threads=1)
    assert m.insert_point_cloud(pts, (0.0, 0.0, 0.0), discretize=True).dropped == 1
    kept = np.delete(pts, at, axis=0)
    bt, ot = native_reference([(kept, np.zeros(3, np.float32))], res, discretize=True)
    assert m.classify(b[None]).tolist() == [1]
    assert m.to_bytes("ot") == ot and m.to_bytes("bt") == bt


@pytest.mark.parametrize("case", ["subnormal min_range", "subnormal float32"])
def test_depth_image_chunks_on_threads_keep_every_ray(case):
    # each chunk of rows writes its rays after a bound of the chunks before it: where a
    # bound undercounted (a subnormal min_range, whose z rounds up to it; also min_range *
    # scale overflowing, not tested here: its rays are 10^9 m long), two chunks wrote the
    # same rays, and 2 threads gave another map than 1
    h, w = 128, 4
    m, scale, res, max_range = 1000 * 5e-324, 3.0, 0.05, 4.0
    d = np.full((h, w), 3.0)
    d[:64] = 2999 * 5e-324  # z = raw / 3 rounds up to min_range: measured
    if case == "subnormal float32":  # z subnormal: raw / 1e290
        scale, max_range = 1e290, 2.0
        d = np.full((h, w), np.inf, dtype=np.float32)
        raw = np.float32(m * scale * (1 - 1e-9))
        while float(raw) >= m * scale * (1 - 1e-9):
            raw = np.nextafter(raw, np.float32(0))
        assert float(raw) / scale >= m
        d[:64] = raw
    maps = []
    for threads in (1, 2, 2, 2):
        mp = OccupancyMap(res, threads=threads)
        r = mp.insert_depth_image(d, fx=1000, fy=1000, cx=w / 2, cy=h / 2, pose=np.eye(4),
                                  method="exact", depth_scale=scale, min_range=m,
                                  max_range=max_range)
        maps.append((r.hits, r.free_rays, mp.to_bytes("bt")))
    assert maps[0][0] + maps[0][1] == h * w  # (every pixel measured)
    assert all(m == maps[0] for m in maps[1:])
