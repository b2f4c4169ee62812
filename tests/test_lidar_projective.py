"""The projective path of LiDAR range images (insert_scan(method="projective")) against the
exact one: the same free space on simulated sweeps of the corridor, the range rules (no
return clears to max range, holes and the space above the top ring stay unknown), every
tree kind and model, the same bytes on any thread count, the far parts of long rays traced,
and when it traces instead. The exact path's dense trace is cheaper than projecting on
most sweeps, so these tests project by OCTOFUSE_ALWAYS_PROJECT, but the one of the cost
rule."""

from __future__ import annotations

import math

import numpy as np
import pytest

import octofuse as of
from octofuse import OccupancyMap
from octofuse.sensors.noise import NoiseModel

RES = 0.1


@pytest.fixture(autouse=True)
def always_project(monkeypatch):
    monkeypatch.setenv("OCTOFUSE_ALWAYS_PROJECT", "1")


def agreement(a, b):
    """Share of voxels (finest resolution) with the same state over the union of known ones."""
    ca, _, _ = a.leaves("all", expand=True)
    cb, _, _ = b.leaves("all", expand=True)
    pts = np.unique(np.vstack([ca, cb]).round(6), axis=0)
    return float((a.classify(pts) == b.classify(pts)).mean())


def both(ranges, scanner, pose, res=RES, **kw):
    """(exact map, its result, projective map, its result) of one sweep."""
    kinds = {k: kw.pop(k) for k in ("threads", "color", "stamped") if k in kw}
    out = []
    for method in ("exact", "projective"):
        m = OccupancyMap(res, **kinds)
        out += [m, m.insert_scan(ranges, scanner=scanner, pose=pose, method=method, **kw)]
    return out


def direction(scanner, ring, azimuth):
    e = scanner.elevations[ring]
    return np.array([math.cos(e) * math.cos(azimuth), math.cos(e) * math.sin(azimuth),
                     math.sin(e)])


@pytest.fixture(scope="module")
def corridor_sweeps():
    pytest.importorskip("open3d")
    from octofuse.eval.scenes import Scene
    from octofuse.eval.simulator import Simulator
    yaw = np.radians(20)
    pose = np.array([[math.cos(yaw), -math.sin(yaw), 0, 3.0], [math.sin(yaw), math.cos(yaw), 0, 1.0],
                     [0, 0, 1, 1.0], [0, 0, 0, 1.0]])
    sim = Simulator(Scene.load("corridor"), seed=1, dropout=0.0, noise=True)
    return pose, {s.name: sim.scan(s, pose) for s in (of.VLP_16, of.OS1_64)}


@pytest.mark.parametrize("scanner", [of.VLP_16, of.OS1_64], ids=lambda s: s.name)
@pytest.mark.parametrize("no_return", ["hole", "clears"])
def test_agrees_with_exact_on_simulated_sweeps(corridor_sweeps, scanner, no_return):
    pose, sweeps = corridor_sweeps
    r = sweeps[scanner.name]
    assert 0.3 < np.isfinite(r).mean() < 1.0  # the corridor's open ends: beams without return
    if no_return == "hole":  # returns only: beams without return give no information
        r = np.where(np.isfinite(r), r, np.nan)
    else:  # they clear up to max range
        scanner = scanner.replace(max_range=8.0)
    exact, e, proj, p = both(r, scanner, pose)
    assert p.projected and not e.projected
    assert (p.hits, p.free_rays, p.no_information) == (e.hits, e.free_rays, e.no_information)
    assert p.occupied_voxels == e.occupied_voxels
    # measured: every voxel the same (a beam frees what tracing frees)
    assert agreement(exact, proj) >= 0.9999
    assert abs(p.free_voxels - e.free_voxels) <= 1e-4 * e.free_voxels


def test_beams_without_return_clear_to_max_range():
    scanner = of.VLP_16.replace(max_range=6.0)
    r = np.full((scanner.rings, scanner.columns), 4.0)
    r[8, 0] = np.inf  # ring 8 (-1°) towards +x
    exact, e, proj, p = both(r, scanner, np.eye(4))
    assert p.projected and (p.hits, p.free_rays) == (scanner.beams - 1, 1)
    d = direction(scanner, 8, 0.0)
    points = [5.5 * d,   # cleared beyond the other beams' 4 m
              5.95 * d,  # the voxel holding the ray's end at 6 m: not cleared (as tracing)
              6.2 * d,   # nothing beyond max range
              4.0 * direction(scanner, 3, 0.3)]  # a return
    assert proj.classify(points).tolist() == [0, -1, -1, 1]
    assert exact.classify(points).tolist() == [0, -1, -1, 1]


def test_holes_leave_their_voxels_unknown():
    scanner = of.VLP_16.replace(max_range=6.0)
    r = np.full((scanner.rings, scanner.columns), 4.0)
    hole = scanner.azimuths < np.radians(10)  # every ring, azimuths 0°..10°: NaN
    r[:, hole] = np.nan
    r[:, np.argmin(np.abs(scanner.azimuths - np.radians(40)))] = 0.0  # a column of zeros
    exact, e, proj, p = both(r, scanner, np.eye(4))
    assert p.projected and p.no_information == scanner.rings * (hole.sum() + 1)
    points = [3.0 * direction(scanner, 8, np.radians(5)),    # inside the hole
              3.0 * direction(scanner, 8, np.radians(20))]   # seen
    assert proj.classify(points).tolist() == [-1, 0]
    assert exact.classify(points).tolist() == [-1, 0]
    assert agreement(exact, proj) == 1.0


def test_voxels_above_the_top_ring_are_untouched():
    scanner = of.VLP_16.replace(max_range=6.0)  # the top ring at +15°
    r = np.full((scanner.rings, scanner.columns), 4.0)
    exact, e, proj, p = both(r, scanner, np.eye(4))
    assert p.projected

    def at(elevation_deg, distance):
        e = math.radians(elevation_deg)
        return distance * np.array([math.cos(e) * math.cos(0.1), math.cos(e) * math.sin(0.1),
                                    math.sin(e)])

    # the top ring's beams cross the voxels they pass through (half a voxel is 1.4° at 2 m),
    # and nothing above them: at 3 m, 3° up is 16 cm above the top beams
    points = [at(14.0, 3.0), at(15.0, 2.0), at(18.0, 3.0), at(25.0, 2.0), at(60.0, 1.5)]
    assert proj.classify(points).tolist() == [0, 0, -1, -1, -1]
    assert exact.classify(points).tolist() == [0, 0, -1, -1, -1]
    assert proj.to_bytes("ot") == exact.to_bytes("ot")


def test_the_same_bytes_on_one_and_two_threads(corridor_sweeps):
    pose, sweeps = corridor_sweeps
    scanner = of.OS1_64.replace(max_range=8.0)
    trees = []
    for threads in (1, 2):
        m = OccupancyMap(RES, threads=threads)
        assert m.insert_scan(sweeps[scanner.name], scanner=scanner, pose=pose,
                             method="projective").projected
        trees.append(m.to_bytes("ot"))
    assert trees[0] == trees[1]


@pytest.mark.parametrize("kind", [dict(), dict(color=True), dict(stamped=True)],
                         ids=["plain", "color", "stamped"])
def test_every_tree_kind_and_the_sensors_model(kind):
    scanner = of.OS1_64.replace(max_range=5.0)
    rng = np.random.default_rng(3)
    r = rng.uniform(1.0, 4.0, (scanner.rings, scanner.columns))
    r[rng.random(r.shape) < 0.1] = np.inf
    pose = of.poses.euler_pose(1.0, -2.0, 0.5, 0.05, -0.1, 0.7)
    exact, e, proj, p = both(r, scanner, pose, prob_hit=0.8, prob_miss=0.3, **kind)
    assert p.projected and p.as_dict() == e.as_dict()
    assert proj.to_bytes("ot") == exact.to_bytes("ot")
    # a model weighs each beam's evidence: traced, as the exact path with the model
    model = NoiseModel.rigid(0.05, ("range",))
    exact, e, proj, p = both(r, scanner, pose, model=model, **kind)
    assert not p.projected and proj.to_bytes("ot") == exact.to_bytes("ot")


def test_far_parts_of_long_rays_are_traced():
    # rays without return to 60 m: far out, the beams are sparser than the voxels, and the
    # rays' parts beyond a radius (here ~45 m) are traced, near the scanner the voxels
    # projected; on two threads
    scanner = of.OS1_64.replace(max_range=60.0)
    r = np.full((scanner.rings, scanner.columns), np.inf)
    r[:, : scanner.columns // 2] = 3.0
    exact, e, proj, p = both(r, scanner, of.poses.euler_pose(0.3, 0.2, 1.0, 0.0, 0.05, 0.4),
                             res=0.5, threads=2)
    assert p.projected and p.as_dict() == e.as_dict()
    assert proj.to_bytes("ot") == exact.to_bytes("ot")


def test_traced_when_tracing_is_cheaper(corridor_sweeps, monkeypatch):
    monkeypatch.delenv("OCTOFUSE_ALWAYS_PROJECT")
    # the corridor's sweep: a voxel's projection costs more than the dense trace's steps
    # through it (measured: twice the time)
    pose, sweeps = corridor_sweeps
    scanner = of.OS1_64.replace(max_range=8.0)
    exact, e, proj, p = both(sweeps[scanner.name], scanner, pose)
    assert not p.projected and proj.to_bytes("ot") == exact.to_bytes("ot")
    # few beams with information
    scanner = of.OS1_64
    r = np.full((scanner.rings, scanner.columns), np.nan)
    r[:, 100] = 3.0
    exact, e, proj, p = both(r, scanner, np.eye(4))
    assert not p.projected and proj.to_bytes("ot") == exact.to_bytes("ot")
    # a 2D laser's scan (one ring) is traced
    exact, e, proj, p = both(np.full(of.URG_04LX.beams, 2.0), of.URG_04LX, np.eye(4), res=0.05)
    assert not p.projected and proj.to_bytes("ot") == exact.to_bytes("ot")


def test_bad_input_is_one_clear_error():
    m = OccupancyMap(RES)
    with pytest.raises(ValueError, match=r"shape \(16, 100\), but scanner 'vlp_16' gives \(16, 1875\)"):
        m.insert_scan(np.ones((16, 100)), scanner=of.VLP_16, pose=np.eye(4), method="projective")
    with pytest.raises(ValueError, match=r"shape \(1875, 16\)"):
        m.insert_scan(np.ones((1875, 16)), scanner=of.VLP_16, pose=np.eye(4), method="projective")
    with pytest.raises(ValueError, match=r"shape \(30000,\)"):
        m.insert_scan(np.ones(30000), scanner=of.VLP_16, pose=np.eye(4), method="projective")
    with pytest.raises(ValueError, match="method must be one of"):
        m.insert_scan(np.ones((16, 1875)), scanner=of.VLP_16, pose=np.eye(4), method="fast")
    with pytest.raises(ValueError, match="dtype int64"):
        m.insert_scan(np.ones((16, 1875), int), scanner=of.VLP_16, pose=np.eye(4),
                      method="projective")
    assert m.voxel_counts() == OccupancyMap(RES).voxel_counts()  # nothing was inserted


def test_convert_takes_the_insertion_method_for_range_images(tmp_path, monkeypatch):
    from octofuse.captures import LaserScan
    from octofuse.config import MappingConfig
    from octofuse.io.npz import save_npz
    from octofuse.pipeline import build_map
    scanner = of.VLP_16.replace(max_range=6.0)
    r = np.random.default_rng(5).uniform(1.0, 5.0, (scanner.rings, scanner.columns))
    save_npz(tmp_path / "sweeps.npz", [LaserScan(r, scanner, np.eye(4), float(i))
                                       for i in range(2)])
    seen = []
    insert_scan = OccupancyMap.insert_scan

    def spy(self, *args, **kw):
        result = insert_scan(self, *args, **kw)
        seen.append((kw.get("method", "exact"), result.projected))
        return result

    monkeypatch.setattr(OccupancyMap, "insert_scan", spy)
    trees = {}
    for method in ("exact", "projective"):
        config = MappingConfig(resolution=RES, method=method)
        trees[method] = build_map(config, [str(tmp_path / "sweeps.npz")]).map.to_bytes("ot")
    assert seen == [("exact", False)] * 2 + [("projective", True)] * 2
    assert trees["exact"] == trees["projective"]


def test_depth_images_say_which_path_ran_too():
    depth = np.full((60, 80), 2.5, np.float32)
    kw = dict(fx=60, fy=60, cx=40, cy=30, pose=np.eye(4), min_range=0.1, max_range=4)
    assert OccupancyMap(RES).insert_depth_image(depth, method="projective", **kw).projected
    assert not OccupancyMap(RES).insert_depth_image(depth, **kw).projected
