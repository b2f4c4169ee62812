"""Spinning multi-beam LiDAR: the presets' beam layouts, range images through the scanner
ray source, byte-identical to native OctoMap's insertPointCloud of the same points, holes
that clear along their known rays, and the range model on range images."""

from __future__ import annotations

import math

import numpy as np
import pytest

import octofuse as of
from octofuse import OccupancyMap
from octofuse.sensors.noise import NoiseModel

RES = 0.1


def test_presets_have_the_published_layouts():
    assert (of.VLP_16.rings, of.VLP_16.columns) == (16, 1875)
    assert np.allclose(np.degrees(of.VLP_16.elevations), np.arange(15, -16, -2))
    assert (of.HDL_32E.rings, round(of.HDL_32E.vertical_fov_deg, 2)) == (32, 41.33)
    e64 = np.degrees(of.HDL_64E.elevations)
    assert of.HDL_64E.rings == 64 and e64[0] == pytest.approx(2.0) and e64[-1] == pytest.approx(-24.33)
    assert np.allclose(np.diff(e64[:32]), -1 / 3) and np.allclose(np.diff(e64[32:]), -0.5)
    assert (of.OS1_64.rings, of.OS1_64.columns, of.OS1_128.rings) == (64, 1024, 128)
    assert of.OS1_128.vertical_fov_deg == pytest.approx(45.0)
    assert of.HDL_64E.max_range == 120.0 and of.VLP_16.max_range == 100.0
    d = of.VLP_16.directions()
    assert d.shape == (16, 1875, 3) and np.allclose(np.linalg.norm(d, axis=-1), 1.0)
    assert np.degrees(np.arcsin(d[0, 0, 2])) == pytest.approx(15.0)
    assert of.sensors.lidar_preset("vlp-16") is of.VLP_16


def test_range_image_shape_is_checked():
    m = OccupancyMap(RES)
    with pytest.raises(ValueError, match=r"\(16, 1875\)"):
        m.insert_scan(np.ones((16, 100)), scanner=of.VLP_16, pose=np.eye(4))
    with pytest.raises(ValueError, match="needs scanner"):
        m.insert_scan(np.ones((4, 5)), angles=np.zeros(5), pose=np.eye(4), min_range=0.1,
                      max_range=5)


def simulated(scanner, pose):
    pytest.importorskip("open3d")
    from octofuse.eval.scenes import Scene
    from octofuse.eval.simulator import Simulator
    sim = Simulator(Scene.load("corridor"), seed=1, dropout=0.0, noise=True)
    return sim.scan(scanner, pose)


CORRIDOR_POSE = np.array([[1, 0, 0, 3.0], [0, 1, 0, 1.0], [0, 0, 1, 1.0], [0, 0, 0, 1.0]])


@pytest.mark.parametrize("scanner", [of.VLP_16, of.OS1_64], ids=lambda s: s.name)
def test_range_image_is_native_insertpointcloud_of_its_points(native_reference, scanner):
    yaw = np.radians(20)
    pose = CORRIDOR_POSE.copy()
    pose[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    r = simulated(scanner, pose)
    assert r.shape == (scanner.rings, scanner.columns)
    returns = np.isfinite(r)
    assert returns.mean() > 0.3
    r = np.where(returns, r, np.nan)  # beams without return have no point to give native
    m = OccupancyMap(RES, threads=2)
    result = m.insert_scan(r, scanner=scanner, pose=pose)
    ends, hits = m._map.scan_ends(np.ascontiguousarray(r), scanner.layout(r.shape), pose,
                                  of._core.InsertOptions(min_range=scanner.min_range,
                                                         max_range=scanner.max_range))
    assert hits.all() and len(ends) == result.hits == returns.sum()
    bt, ot = native_reference([(ends, pose[:3, 3])], RES)
    assert m.to_bytes("bt") == bt and m.to_bytes("ot") == ot
    # the same points as a cloud from the sensor's origin: the same tree
    c = OccupancyMap(RES)
    c.insert_point_cloud(ends, pose[:3, 3])
    assert c.to_bytes("ot") == ot


def test_holes_clear_along_their_known_rays():
    scanner = of.VLP_16.replace(max_range=6.0)
    r = np.full((scanner.rings, scanner.columns), 4.0)
    r[8, 0] = np.inf   # no return: the ring at -1° towards +x clears to 6 m
    r[7, 0] = np.nan   # no information
    m = OccupancyMap(RES)
    res = m.insert_scan(r, scanner=scanner, pose=np.eye(4))
    assert (res.hits, res.free_rays, res.no_information) == (scanner.beams - 2, 1, 1)
    e = scanner.elevations[8]
    far = 5.5 * np.array([math.cos(e), 0.0, math.sin(e)])
    assert m.classify([far])[0] == 0                        # cleared beyond the others' 4 m
    assert m.classify([6.05 * far / 5.5])[0] == -1           # nothing past max range
    assert m.classify([4.0 * np.array([math.cos(scanner.elevations[3]), 0,
                                       math.sin(scanner.elevations[3])])])[0] == 1


def test_range_model_on_a_range_image_weakens_far_hits():
    scanner = of.VLP_16
    r = np.full((scanner.rings, scanner.columns), 20.0)
    r[:, : scanner.columns // 2] = 2.0
    model = NoiseModel.rigid(0.2, ("range",))   # σ = 0.2 m: hits weighted by erf(...)
    plain, weighted = OccupancyMap(RES), OccupancyMap(RES)
    plain.insert_scan(r, scanner=scanner, pose=np.eye(4))
    weighted.insert_scan(r, scanner=scanner, pose=np.eye(4), model=model)
    near = 2.0 * scanner.directions()[8, 10]
    lo_plain, lo_weighted = plain.log_odds([near])[0], weighted.log_odds([near])[0]
    w = math.erf(RES / (2 * math.sqrt(2) * 0.2))
    assert lo_weighted == pytest.approx(w * lo_plain, rel=1e-5)


@pytest.mark.parametrize("kind", [dict(), dict(color=True), dict(stamped=True)],
                         ids=["plain", "color", "stamped"])
def test_every_model_with_every_source_and_tree_kind(kind):
    model = NoiseModel.rigid(0.05, ("range",))
    depth_model = NoiseModel.rigid(0.05, ("depth",))
    m = OccupancyMap(RES, **kind)
    rng = np.random.default_rng(0)
    pts = rng.uniform(-3, 3, (2000, 3))
    colors = dict(colors=rng.integers(0, 256, (2000, 3), dtype=np.uint8)) if m.color else {}
    a = m.insert_point_cloud(pts, (0, 0, 0), model=model, **colors)
    depth = np.full((60, 80), 2.5, np.float32)
    rgb = dict(rgb=np.zeros((60, 80, 3), np.uint8)) if m.color else {}
    b = m.insert_depth_image(depth, 60, 60, 40, 30, pose=np.eye(4), min_range=0.1,
                             max_range=4, model=depth_model, method="projective", **rgb)
    c = m.insert_scan(np.full(of.URG_04LX.beams, 2.0), scanner=of.URG_04LX, pose=np.eye(4),
                      model=model)
    d = m.insert_scan(np.full((16, 1875), 3.0), scanner=of.VLP_16, pose=np.eye(4), model=model)
    assert min(x.occupied_voxels for x in (a, b, c, d)) > 90
    # the model weakens hits: no voxel reaches the constant model's single-hit log-odds
    assert 0 < m.log_odds([pts[0]])[0] < np.log(0.7 / 0.3)


def test_lidar_captures_round_trip_through_npz(tmp_path):
    from octofuse.captures import LaserScan
    from octofuse.io.npz import load_npz, save_npz
    scanner = of.OS1_64.replace(columns=64)
    rng = np.random.default_rng(2)
    scans = [LaserScan(rng.uniform(0.5, 30, (64, 64)), scanner, np.eye(4), float(i))
             for i in range(3)]
    save_npz(tmp_path / "one.npz", scans[0])
    save_npz(tmp_path / "seq.npz", scans)
    (one,), seq = load_npz(tmp_path / "one.npz"), load_npz(tmp_path / "seq.npz")
    assert [s.timestamp for s in seq] == [0.0, 1.0, 2.0]
    for got, want in zip([one, *seq], [scans[0], *scans]):
        assert isinstance(got.scanner, of.LidarScanner)
        assert got.scanner.elevations == scanner.elevations
        assert got.scanner.azimuth_start == scanner.azimuth_start
        assert np.array_equal(got.ranges, want.ranges)
    a, b = OccupancyMap(RES), OccupancyMap(RES)
    one.insert_into(a)
    scans[0].insert_into(b)
    assert a.to_bytes("ot") == b.to_bytes("ot")
    bad = dict(np.load(tmp_path / "one.npz"))
    bad["elevations"] = bad["elevations"][:10]
    np.savez(tmp_path / "bad.npz", **bad)
    from octofuse.captures import CaptureError
    with pytest.raises(CaptureError, match="elevations"):
        load_npz(tmp_path / "bad.npz")


def test_simulate_and_convert_a_lidar_rig(tmp_path):
    pytest.importorskip("open3d")
    import subprocess
    from conftest import OCTOFUSE
    (tmp_path / "poses.txt").write_text("2 1 0\n3 1 0.1\n")
    r = subprocess.run([*OCTOFUSE, "simulate", "corridor", "--rig", "vlp16", "--poses",
                        str(tmp_path / "poses.txt"), "-o", str(tmp_path / "sim")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([*OCTOFUSE, "convert", str(tmp_path / "sim" / "lidar.npz"), "-r", "0.2",
                        "--max-range", "8", "-o", str(tmp_path / "lidar.bt")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    m = OccupancyMap.load(tmp_path / "lidar.bt")
    # the corridor's walls (y = 0 and y = 2) are seen by the sweep, 1 m up
    assert m.classify([(3.0, 2.05, 1.0), (3.0, -0.05, 1.0)]).tolist() == [1, 1]
    assert m.classify([(4.5, 1.0, 1.2)]).tolist() == [0]  # in the fan, 7.6° up


def test_a_lidar_is_described_by_its_rings_columns_elevations_and_ranges(tmp_path):
    from octofuse.captures import LaserScan
    from octofuse.config import MappingConfig
    from octofuse.io.npz import save_npz
    from octofuse.pipeline import build_map, describe_sensor
    assert describe_sensor(of.HDL_64E) == ("LiDAR hdl_64e (64 rings x 2083 columns, elevations "
                                           "2° to -24.33°, 0.9-120 m)")
    assert describe_sensor(of.OS1_64) == ("LiDAR os1_64 (64 rings x 1024 columns, elevations "
                                          "22.5° to -22.5°, column 0 at azimuth 180°, "
                                          "0.3-120 m)")
    assert describe_sensor(of.VLP_16.replace(no_return_codes=(130.0,))) == (
        "LiDAR vlp_16 (16 rings x 1875 columns, elevations 15° to -15°, 0.5-100 m, no return "
        "at 130 m and 0.1 m below)")
    # an input's line in convert's notes (and its .bt.yaml)
    scanner = of.VLP_16.replace(columns=32)
    save_npz(tmp_path / "sweeps.npz", [LaserScan(np.full((16, 32), 5.0), scanner, np.eye(4), t)
                                       for t in (0.0, 0.1)])
    result = build_map(MappingConfig(resolution=0.2, inputs=[str(tmp_path / "sweeps.npz")]))
    assert result.notes == [f"{tmp_path / 'sweeps.npz'}: read by npz: 2 frame(s), LiDAR vlp_16 "
                            "(16 rings x 32 columns, elevations 15° to -15°, 0.5-100 m)"]
