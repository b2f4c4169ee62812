"""Learned sensor models: ML fits, training pairs, noise models in sensors and the simulator,
grids from point posteriors, model-weighted fusion, the range-dependent inverse model."""

import json
import math

import numpy as np
import pytest
from scipy.special import erf, ndtr

from conftest import TUM_DIR, URG_LOG, needs_tum, needs_urg
from octofuse import OccupancyMap, _core
from octofuse.eval import sensor_models as sm
from octofuse.eval.point_grids import fuse_points, posterior_grid
from octofuse.eval.scenes import GroundTruth
from octofuse.grid2d import FREE, OCCUPIED, UNKNOWN
from octofuse.sensors.noise import NoiseModel
from octofuse.sensors import KINECT_V1, URG_04LX


# -- fits ---------------------------------------------------------------------------------
def test_rigid_fit_is_the_ml_sigma_and_reports_its_likelihood():
    rng = np.random.default_rng(0)
    x = rng.uniform(0.5, 4.0, 5000)
    z = x + rng.normal(0, 0.02, x.shape)
    m = sm.fit_rigid(z, x, heldout=0.2, seed=1)
    train, held = sm.split(len(z), 0.2, 1)
    assert m.sigma0 == pytest.approx(np.sqrt(np.mean((z[train] - x[train]) ** 2)))
    assert m.sigma0 == pytest.approx(0.02, rel=0.03)
    ll = sm.log_likelihoods(m.sigma0, z[train], x[train]).sum()
    assert m.info["log_likelihood"] == pytest.approx(ll)
    assert m.info["n_train"] == 4000 and m.info["n_heldout"] == 1000
    # the closed form is the maximum: any other constant σ is less likely
    for s in (0.9 * m.sigma0, 1.1 * m.sigma0):
        assert sm.log_likelihoods(s, z[train], x[train]).sum() < ll


def test_learned_fit_on_constant_noise_does_not_beat_rigid_held_out():
    rng = np.random.default_rng(2)
    x = rng.uniform(0.5, 4.0, 6000)
    z = x + rng.normal(0, 0.01, x.shape)
    rigid = sm.fit_rigid(z, x)
    learned = sm.fit_learned({"range": z}, z, x, restarts=2, max_samples=4000)
    train, held = sm.split(len(z), 0.2, 0)
    r = sm.likelihood_ratio(learned, rigid, {"range": z[held]}, z[held], x[held])
    assert 0.98 < r["ratio"] < 1.02
    assert learned.info["heldout_mean_log_likelihood"] is not None


def test_simulator_fit_recovers_the_camera_sigma_k_z2():
    """The learned σ(z) of simulated Kinect pairs is within 12% (max) / 3% (RMS) of the
    simulator's 1.6e-3·z² over the training depths (their 2–98% range; the largest errors
    sit at the ends, where pairs are few)."""
    s = sm.simulated_camera_samples(stride=8, seed=0)
    learned = sm.fit_learned(s, s.z, s.x, names=("depth",), restarts=3, max_samples=None)
    rigid = sm.fit_rigid(s.z, s.x, ("depth",))
    lo, hi = np.quantile(s.z, [0.02, 0.98])
    inside = (s.z >= lo) & (s.z <= hi)
    rec = sm.sigma_recovery(learned, KINECT_V1.noise_k * s.x[inside] ** 2,
                            {"depth": s.z[inside]})
    assert rec["max_relative_error"] < 0.12 and rec["rms_relative_error"] < 0.03
    train, held = sm.split(len(s), 0.2, 0, s.group)  # whole frames held out
    assert len(np.unique(s.group[held])) == 1 and not np.isin(s.group[held], s.group[train]).any()
    h = s.subset(held)
    ratio = sm.likelihood_ratio(learned, rigid, h, h.z, h.x)["ratio"]
    assert ratio > 1.5  # σ spans 0.9–25 mm: a constant fits poorly


def test_simulator_fit_recovers_the_laser_sigma_max_floor_fraction():
    """The learned σ(r) of simulated URG-04LX pairs is within 10% (max) / 4% (RMS) of
    max(0.01, 0.01·r) over the ranges it was trained on (0.35–0.5 m, on the floor, and
    1.5–4 m, on the fraction: the room has no surface between)."""
    s = sm.simulated_laser_samples(repeats=4, seed=0)
    learned = sm.fit_learned(s, s.z, s.x, names=("range",), restarts=3, max_samples=None)
    lo, hi = np.quantile(s.z, [0.02, 0.98])
    inside = (s.z >= lo) & (s.z <= hi)
    rec = sm.sigma_recovery(learned, URG_04LX.range_sigma(s.x[inside]), {"range": s.z[inside]})
    assert rec["max_relative_error"] < 0.10 and rec["rms_relative_error"] < 0.04


# -- noise models in files, sensors and the simulator -----------------------------------
def test_noise_model_json_round_trip(tmp_path):
    rng = np.random.default_rng(3)
    z = rng.uniform(0.6, 4, 3000)
    x = z + rng.normal(0, 1e-3 * z ** 2)
    m = sm.fit_learned({"depth": z, "pixel_radius": rng.uniform(0, 0.6, 3000)}, z, x,
                       restarts=1, max_samples=2000)
    path = m.save(tmp_path / "cam.json")
    back = NoiseModel.load(path)
    assert back == m and back.inputs == ("depth", "pixel_radius")
    q = np.stack([np.linspace(0.6, 4, 7), np.full(7, 0.2)], -1)
    np.testing.assert_array_equal(back.sigma(q), m.sigma(q))
    assert back.sigma(q).shape == (7,)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"kind": "rigid"}))
    with pytest.raises(ValueError, match="bad.json: not an octofuse noise model"):
        NoiseModel.load(bad)
    with pytest.raises(ValueError, match="unknown noise-model inputs"):
        NoiseModel.rigid(0.01, ("voltage",))


def test_sensors_and_simulator_use_a_noise_model():
    from octofuse.eval.scenes import Scene
    from octofuse.eval.simulator import Simulator, rig_by_name

    model = NoiseModel.tabulated("depth", [0.5, 4.0], [0.002, 0.05])
    cam = KINECT_V1.replace(noise=model)
    np.testing.assert_allclose(cam.depth_sigma(np.array([0.5, 2.25, 4.0])), [0.002, 0.026, 0.05])
    assert KINECT_V1.depth_sigma(2.0) == pytest.approx(1.6e-3 * 4)
    las = URG_04LX.replace(noise=NoiseModel.rigid(0.03))
    np.testing.assert_allclose(las.range_sigma(np.array([0.5, 3.0])), [0.03, 0.03])
    scene = Scene.load("kinect_laser_room")
    rig = rig_by_name(scene.rig)
    sim = Simulator(scene, seed=0, dropout=0.0)
    body = scene.trajectories["sweep"][0]
    z, x = sim.depth_image(cam, rig.pose_of("camera", body), return_truth=True)
    ok = (z > 0) & (x > 0)
    r = (z[ok] - x[ok]) / model.sigma(x[ok])  # σ of the truth renders the noise
    assert abs(r.std() - 1) < 0.02 and abs(r.mean()) < 0.02
    r, t = sim.scan(las, rig.pose_of("laser", body), return_truth=True)
    ok = np.isfinite(r) & np.isfinite(t)
    assert np.std(r[ok] - t[ok]) == pytest.approx(0.03, rel=0.12)
    with pytest.raises(ValueError, match="noise must be a NoiseModel"):
        KINECT_V1.replace(noise=0.01)


# -- grids from point posteriors ---------------------------------------------------------
def _gt(shape, res=0.1, lo=(0, 0, 0)):
    return GroundTruth(res, np.array(lo[:len(shape)]), np.zeros(shape, np.int8),
                       np.full(shape, -1, np.int16), [])


def _brute_force(points, sigma, res, lo, shape):
    log_free = np.zeros(shape)
    for p, s in zip(points, sigma):
        for idx in np.ndindex(*shape):
            lo_edge = (np.array(idx) + lo) * res
            pa = ndtr((lo_edge + res - p) / s) - ndtr((lo_edge - p) / s)
            log_free[idx] += math.log1p(-min(np.prod(pa), 1 - 1e-15))
    return -np.expm1(log_free)


@pytest.mark.parametrize("dim", [2, 3])
def test_posterior_grid_matches_eqs_13_to_15_cell_by_cell(dim):
    rng = np.random.default_rng(4)
    shape = (6, 5, 4)[:dim]
    lo = (-2, 1, 0)[:dim]
    gt = _gt(shape, 0.1, lo)
    pts = (np.array(lo) + rng.uniform(1, 4, (12, dim))) * 0.1
    sig = rng.uniform(0.01, 0.08, (12, dim))
    g = posterior_grid(pts, sig, gt, reach=6.0)
    ref = _brute_force(pts, sig, 0.1, np.array(lo), shape)
    known = ~np.isnan(g.probability)
    np.testing.assert_allclose(g.probability[known], ref[known], atol=1e-9)
    assert np.all(ref[~known] < 1e-6)  # cells no point reaches hold (almost) nothing
    assert np.array_equal(g.state == OCCUPIED, known & (ref > 0.5))
    assert g.origin == tuple(np.array(lo) * 0.1) and g.resolution == 0.1


def test_posterior_grid_single_point_and_union():
    gt = _gt((5, 5), 0.125)  # binary fractions: the cell edges are exact
    centre = np.array([[0.3125, 0.3125]])
    g = posterior_grid(centre, np.array([0.005]), gt)
    assert g.state[2, 2] == OCCUPIED and g.probability[2, 2] > 0.999
    # a point on the boundary between two cells, σ small: P = 0.5 in each, not > 0.5
    edge = np.array([[0.375, 0.3125]])
    g = posterior_grid(edge, np.array([0.005]), gt)
    assert g.probability[2, 2] == pytest.approx(0.5, abs=1e-6)
    assert g.state[2, 2] == FREE and g.state[0, 0] == UNKNOWN
    # two such independent points: P(A ∪ B) = 0.5 + 0.5 − 0.25 = 0.75 -> occupied
    g = posterior_grid(np.vstack([edge, edge]), np.array([0.005, 0.005]), gt)
    assert g.probability[2, 2] == pytest.approx(0.75, abs=1e-6) and g.state[2, 2] == OCCUPIED


def test_fuse_points_weights_by_sigma():
    p1 = np.array([[1.0, 0.0], [5.0, 5.0]])
    s1 = np.array([[0.01, 0.01], [0.01, 0.01]])
    p2 = np.array([[1.02, 0.0]])
    s2 = np.array([[0.02, 0.02]])
    pts, sig, pairs = fuse_points(p1, s1, p2, s2)
    assert pairs == 1 and len(pts) == 2
    # x = (σ2² z1 + σ1² z2)/(σ1² + σ2²) = (4·1.0 + 1·1.02)/5
    np.testing.assert_allclose(pts[0], [1.004, 0.0])
    np.testing.assert_allclose(sig[0], np.sqrt(1 / (1 / 0.01 ** 2 + 1 / 0.02 ** 2)))
    np.testing.assert_allclose(pts[1], [5.0, 5.0])


# -- the range-dependent inverse sensor model ---------------------------------------------
def test_weights_are_erf_and_phi():
    for s in (0.001, 0.02, 0.1):
        assert _core.hit_weight(s, 0.05) == pytest.approx(erf(0.05 / (2 * math.sqrt(2) * s)), rel=1e-6)
        assert _core.miss_weight(s, 2.0, 1.95) == pytest.approx(ndtr(0.05 / s), rel=1e-6)
    assert _core.hit_weight(0.0, 0.05) == 1.0 and _core.miss_weight(0.0, 2.0, 1.9) == 1.0


def _camera_frame():
    from octofuse.eval.scenes import Scene
    from octofuse.eval.simulator import Simulator, rig_by_name

    scene = Scene.load("kinect_laser_room")
    rig = rig_by_name(scene.rig)
    body = scene.trajectories["sweep"][2]
    sim = Simulator(scene, seed=1)
    cam, las = rig.sensors["camera"], rig.sensors["laser"]
    return (sim.depth_image(cam, rig.pose_of("camera", body)), cam, rig.pose_of("camera", body),
            sim.scan(las, rig.pose_of("laser", body)), las, rig.pose_of("laser", body))


@pytest.mark.parametrize("threads", [1, 2])
def test_model_none_is_the_constant_path_and_tiny_sigma_gives_its_bytes(threads):
    depth, cam, cpose, ranges, las, lpose = _camera_frame()
    a, b, c = (OccupancyMap(0.05, threads=threads) for _ in range(3))
    ra = a.insert_depth_image(depth, camera=cam, pose=cpose, stride=2)
    a.insert_scan(ranges, scanner=las, pose=lpose)
    b.insert_depth_image(depth, camera=cam, pose=cpose, stride=2, model=None)
    b.insert_scan(ranges, scanner=las, pose=lpose, model=None)
    assert a.to_bytes("ot") == b.to_bytes("ot") and a.to_bytes("bt") == b.to_bytes("bt")
    # σ -> 0: every weight is 1, the range-dependent path builds the constant model's tree
    rc = c.insert_depth_image(depth, camera=cam, pose=cpose, stride=2,
                              model=NoiseModel.rigid(1e-7, ("depth",)))
    c.insert_scan(ranges, scanner=las, pose=lpose, model=NoiseModel.rigid(1e-7))
    assert rc == ra
    assert c.to_bytes("ot") == a.to_bytes("ot")
    # the same in range_mode="ray" (Euclidean ranges, rays cut at max_range), with a cap
    # that cuts some rays
    d, e = OccupancyMap(0.05, threads=threads), OccupancyMap(0.05, threads=threads)
    rd = d.insert_depth_image(depth, camera=cam, pose=cpose, stride=2, range_mode="ray",
                              max_range=2.5)
    re_ = e.insert_depth_image(depth, camera=cam, pose=cpose, stride=2, range_mode="ray",
                               max_range=2.5, model=NoiseModel.rigid(1e-7, ("depth",)))
    assert rd == re_ and rd.free_rays > 0
    assert d.to_bytes("ot") == e.to_bytes("ot")


def test_range_model_tree_does_not_depend_on_threads():
    depth, cam, cpose, ranges, las, lpose = _camera_frame()
    model = NoiseModel.tabulated("depth", [0.5, 4.0], [0.002, 0.06])
    trees = []
    for threads in (1, 2, 7):
        m = OccupancyMap(0.05, threads=threads)
        m.insert_depth_image(depth, camera=cam, pose=cpose, stride=2, model=model)
        m.insert_scan(ranges, scanner=las, pose=lpose, model=NoiseModel.rigid(0.03))
        trees.append(m.to_bytes("ot"))
    assert trees[0] == trees[1] == trees[2]


def test_range_model_weakens_hits_and_near_surface_misses_only():
    """One beam at a wall 2.0 m away, σ = 0.1 m: the end voxel gets erf(res/(2√2σ))·L_hit,
    a voxel well before the wall the full L_miss, the last voxels before it Φ(gap/σ)·L_miss."""
    res = 0.05
    o = np.array([0.025, 0.025, 0.025])
    pose = np.eye(4)
    pose[:3, 3] = o
    r = np.array([2.0])
    const, ranged = OccupancyMap(res), OccupancyMap(res)
    const.insert_scan(r, angles=[0.0], pose=pose, min_range=0.01, max_range=5.0)
    ranged.insert_scan(r, angles=[0.0], pose=pose, min_range=0.01, max_range=5.0,
                       model=NoiseModel.rigid(0.1))
    end = o + [2.0, 0, 0]
    L_hit, L_miss = math.log(0.7 / 0.3), math.log(0.4 / 0.6)
    assert const.log_odds([end])[0] == pytest.approx(L_hit, rel=1e-6)
    assert ranged.log_odds([end])[0] == pytest.approx(erf(res / (2 * math.sqrt(2) * 0.1)) * L_hit, rel=1e-5)
    far = o + [0.5, 0, 0]  # leaves its voxel at 0.525 m, 1.475 m = 14.75σ before the wall
    assert ranged.log_odds([far])[0] == pytest.approx(L_miss, rel=1e-6)
    for k in (1, 2, 4):
        p = end - [k * res, 0, 0]
        exit_distance = 2.0 + res / 2 - k * res  # the voxel's far face, from o
        expected = ndtr((2.0 - exit_distance) / 0.1) * L_miss
        assert ranged.log_odds([p])[0] == pytest.approx(expected, rel=1e-4)
        assert const.log_odds([p])[0] == pytest.approx(L_miss, rel=1e-6)


def test_an_occupied_key_takes_its_strongest_ray():
    """Two beams ending in one voxel, one with σ = 1 mm and one with σ = 0.2 m (a model of
    the bearing): the voxel gets the larger hit log-odds, whatever the beams' order."""
    res = 0.1
    pose = np.eye(4)
    pose[:3, 3] = [0.05, 0.05, 0.05]
    model = NoiseModel.tabulated("bearing", [-0.01, -0.001, 0.001, 0.01], [0.001, 0.001, 0.2, 0.2])
    L_hit = math.log(0.7 / 0.3)
    for angles in ([-0.005, 0.005], [0.005, -0.005]):
        m = OccupancyMap(res)
        m.insert_scan(np.array([3.0, 3.0]), angles=angles, pose=pose, min_range=0.01,
                      max_range=5.0, model=model)
        end = [0.05 + 3.0, 0.05, 0.05]
        lo = m.log_odds([end])[0]
        assert lo == pytest.approx(L_hit, rel=1e-6)  # erf(0.1 / (2√2 · 0.001)) = 1
    weak = OccupancyMap(res)  # the σ = 0.2 m beam alone
    weak.insert_scan(np.array([3.0]), angles=[0.005], pose=pose, min_range=0.01, max_range=5.0,
                     model=model)
    assert weak.log_odds([end])[0] == pytest.approx(erf(res / (2 * math.sqrt(2) * 0.2)) * L_hit,
                                                    rel=1e-5)


def test_model_with_the_projective_method_traces_the_rays_and_needs_finite_sigma():
    depth, cam, cpose, *_ = _camera_frame()
    model = NoiseModel.rigid(0.05, ("depth",))
    trees = []
    for method in ("exact", "projective"):
        m = OccupancyMap(0.1)
        m.insert_depth_image(depth, camera=cam, pose=cpose, method=method, model=model)
        trees.append(m.to_bytes("ot"))
    assert trees[0] == trees[1]
    m = OccupancyMap(0.1)
    with pytest.raises(ValueError, match="needs range"):
        m.insert_depth_image(depth, camera=cam, pose=cpose, model=NoiseModel.rigid(0.01))
    with pytest.raises(TypeError, match="NoiseModel"):
        m.insert_scan(np.ones(3), angles=[0, 0.1, 0.2], pose=np.eye(4), min_range=0.1,
                      max_range=4, model=0.01)


def test_convert_with_a_learned_model_file(tmp_path):
    """A noise-model file drives convert and changes the map only where σ says: with
    σ = 1 mm up to 1.5 m (weights 1) the near voxels keep the constant model's log-odds;
    beyond, where σ grows to 8 cm, hits are weaker."""
    import subprocess
    import sys

    from conftest import ROOT
    from octofuse.datasets.registry import open_input

    model = NoiseModel.tabulated("depth", [0.5, 1.5, 4.0], [0.001, 0.001, 0.08])
    path = model.save(tmp_path / "learned.json")
    example = ROOT / "data" / "examples" / "kinect_frame.npz"
    cmd = [sys.executable, "-m", "octofuse.cli"]  # this interpreter's octofuse
    outs = {}
    for label, extra in (("const", []), ("learned", ["--camera-model", str(path)])):
        out = tmp_path / f"{label}.ot"
        p = subprocess.run(cmd + ["convert", str(example), "-o", str(out), "-r", "0.05", "--json"]
                           + extra, capture_output=True, text=True)
        assert p.returncode == 0, p.stderr
        outs[label] = (json.loads(p.stdout), OccupancyMap.load(out))
    (sc, mc), (sl, ml) = outs["const"], outs["learned"]
    assert sc["hits"] == sl["hits"]
    frame = next(iter(open_input(example)))
    c_occ, _, c_lo = mc.leaves("occupied", expand=True)
    l_lo = ml.log_odds(c_occ)
    dist = np.linalg.norm(c_occ - frame.pose[:3, 3], axis=1)
    near, far = dist < 1.4, dist > 3.0
    assert near.sum() > 50 and far.sum() > 50
    np.testing.assert_allclose(l_lo[near], c_lo[near], rtol=1e-6)  # σ ≪ voxel: unchanged
    assert np.all(l_lo <= c_lo + 1e-6)  # no hit is stronger than the constant model's
    assert np.median(l_lo[far] / c_lo[far]) < 0.6  # σ ~ voxel: weaker
    bad = tmp_path / "broken.json"
    bad.write_text("{")
    p = subprocess.run(cmd + ["convert", str(example), "-o", str(tmp_path / "x.bt"),
                              "--camera-model", str(bad)], capture_output=True, text=True)
    assert p.returncode == 2 and "broken.json" in p.stderr


# -- real captures -----------------------------------------------------------------------
@needs_tum
def test_tum_pairs_show_kinect_noise_growing_with_depth():
    s = sm.tum_samples(TUM_DIR)
    assert len(s) > 20000
    r = s.z - s.x
    near, far = r[s.z < 0.8], r[(s.z > 1.5)]
    assert np.std(near) < 0.006 and np.std(far) > 2 * np.std(near)
    learned = sm.fit_learned(s, s.z, s.x, names=("depth",), restarts=2, max_samples=4000)
    assert learned.sigma([1.8])[0] > 2 * learned.sigma([0.7])[0]


@needs_urg
def test_urg_pairs_against_line_fits():
    from octofuse.datasets import HokuyoLog

    s = sm.laser_line_samples(HokuyoLog(URG_LOG), every=8)
    assert len(s) > 3000
    r = s.z - s.x
    assert abs(np.median(r)) < 0.003 and 0.003 < np.sqrt(np.mean(r * r)) < 0.03


def test_demo_prints_learned_vs_rigid_and_writes_the_models(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "demo"
    p = subprocess.run([sys.executable, "-m", "octofuse.cli", "demo", "-o", str(out), "-r", "0.1",
                        "--no-plots", "--sensor-models", "--json"], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    s = d["sensor_models"]
    assert set(s["errors"]) >= {"fused, learned σ", "fused, rigid σ", "opinion pool",
                                "one tree, constant model", "one tree, learned model"}
    assert s["likelihood_ratios"]["camera"]["ratio_heldout"] > 1.3
    assert s["source_table_i"]["fused, learned"] == 956
    camera = NoiseModel.load(out / "camera_noise.json")
    assert camera.kind == "learned" and camera.inputs == ("depth",)
    assert camera.sigma([3.5])[0] > 4 * camera.sigma([1.0])[0]  # σ grows with depth
    assert json.loads((out / "sensor_models.json").read_text())["errors"] == s["errors"]
