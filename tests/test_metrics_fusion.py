"""Metrics on hand-made maps of known content, the fusion baselines' formulas, and the
Kinect + laser experiment on the simulated kinect_laser_room."""

import json
import math

import numpy as np
import pytest

from octofuse import OccupancyMap
from octofuse.eval.experiments import run_fusion_experiment
from octofuse.eval.fusion import fuse, gaussian_fusion, independent_opinion_pool, two_grid_fusion
from octofuse.grid2d import Grid
from octofuse.eval.metrics import (fov_coverage, grid_of,
                              kl_divergence, mahalanobis, object_detection, occupancy_scores,
                              range_coverage)
from octofuse.eval.scenes import Box, Scene, SceneObject, voxelize

RES = 0.1


@pytest.fixture(scope="module")
def two_boxes():
    scene = Scene("t", [SceneObject("a", "box", [Box((0.513, 0.017, 0.011), (0.813, 0.317, 0.311))]),
                        SceneObject("b", "box", [Box((-0.787, -0.383, 0.011), (-0.487, -0.083, 0.311))])],
                  Box((-1.0, -1.0, 0.0), (1.0, 1.0, 0.5)))
    return scene, voxelize(scene, RES)


def map_of(gt, states):
    """A tree holding `states` (-1/0/1 per ground-truth cell)."""
    m = OccupancyMap(RES)
    c = gt.centers()
    s = states.reshape(-1)
    m.set_voxels(c[s == 1], 2.0)
    m.set_voxels(c[s == 0], -2.0)
    return m


def test_map_equal_to_ground_truth_scores_perfectly(two_boxes):
    _, gt = two_boxes
    g = grid_of(map_of(gt, gt.state), gt)
    s = occupancy_scores(g, gt)
    assert (s["precision"], s["recall"], s["f1"], s["free_recall"]) == (1.0, 1.0, 1.0, 1.0)
    assert s["error_count"] == 0 and s["known_fraction"] == 1.0


def test_missing_object_drops_recall_by_its_voxels(two_boxes):
    _, gt = two_boxes
    states = gt.state.copy()
    b = gt.object_mask("b")
    states[b] = -1
    g = grid_of(map_of(gt, states), gt)
    s = occupancy_scores(g, gt)
    n_occ, n_b = int(gt.occupied.sum()), int(b.sum())
    assert s["recall"] == pytest.approx((n_occ - n_b) / n_occ)
    assert s["precision"] == 1.0 and s["error_count"] == n_b and s["error_known"] == 0
    det = object_detection(g, gt)
    assert det["a"]["detected"] and not det["b"]["detected"] and det["b"]["cells"] == n_b


def test_false_positives_count_in_precision_and_error(two_boxes):
    _, gt = two_boxes
    states = gt.state.copy()
    free = np.argwhere(gt.free)[:7]
    states[tuple(free.T)] = 1
    s = occupancy_scores(grid_of(map_of(gt, states), gt), gt)
    n_occ = int(gt.occupied.sum())
    assert s["false_positive"] == 7 and s["error_count"] == 7
    assert s["precision"] == pytest.approx(n_occ / (n_occ + 7))


def test_resolution_mismatch_is_refused(two_boxes):
    _, gt = two_boxes
    with pytest.raises(ValueError, match="resolution"):
        grid_of(OccupancyMap(0.05), gt)


def test_fov_and_range_coverage_of_one_object(two_boxes):
    _, gt = two_boxes
    states = gt.state.copy()
    states[gt.object_mask("b")] = -1  # only box a (ahead, to the left) is mapped
    g = grid_of(map_of(gt, states), gt)
    pose = np.eye(4)
    pose[:3, 3] = [0.0, 0.0, 0.15]
    f = fov_coverage(g, gt, pose, z_band=(0.0, 1.0))
    h = f["horizontal"]
    # box a spans azimuths atan2(y, x) of its cells' centres, box b lies behind-right
    assert 0 < h.covered_degrees < h.obstacle_degrees
    edges = np.array(h.bin_edges)
    covered = edges[:-1][np.array(h.covered_bins)]
    assert covered.min() >= 0 and covered.max() < 45
    r = range_coverage(g, gt, pose[:3, 3], z_band=(0.0, 1.0))
    a_cells = gt.centers(gt.object_mask("a"))
    assert r["nearest_detected"] == pytest.approx(np.linalg.norm(a_cells - pose[:3, 3], axis=1).min())


def test_two_grid_fusion_and_opinion_pool_formulas():
    p1 = np.array([0.6, 0.52, 0.7, np.nan, np.nan, 0.3])
    p2 = np.array([0.2, 0.40, 0.7, 0.8, np.nan, 0.3])
    tg = two_grid_fusion(p1, p2, 0.55)
    assert tg[0] == 1.0  # P1' = 1 wins
    assert tg[1] == pytest.approx(0.52 * 0.4 / (0.52 * 0.4 + 0.48 * 0.6))
    assert tg[2] == 1.0 and tg[3] == 1.0 and np.isnan(tg[4])
    op = independent_opinion_pool(p1, p2)
    assert op[2] == pytest.approx(0.49 / (0.49 + 0.09))
    assert op[3] == pytest.approx(0.8) and op[5] == pytest.approx(0.09 / (0.09 + 0.49))
    g = fuse(Grid.from_probability("a", p1, 0.1, (0.0,)), Grid.from_probability("b", p2, 0.1, (0.0,)),
             "opinion_pool")
    assert g.state.tolist() == [0, 0, 1, 1, -1, 0]
    with pytest.raises(ValueError, match="method"):
        fuse(g, g, "average")


def test_gaussian_fusion():
    x, s = gaussian_fusion(1.0, 0.1, 2.0, 0.2)
    assert x == pytest.approx((0.04 * 1 + 0.01 * 2) / 0.05)
    assert s == pytest.approx(math.sqrt(1 / (100 + 25)))


def test_mahalanobis_of_known_points():
    ref = np.array([[0, 0], [2, 0], [0, 2], [2, 2]], float)  # mean (1, 1), cov 4/3 I
    d = mahalanobis(np.array([[1, 1], [3, 1]], float), ref)
    assert d["mean"] == pytest.approx(math.sqrt(3) / 2)
    assert d["variance"] == pytest.approx(np.var([0, math.sqrt(3)], ddof=1))
    # against itself: the squared distances sum to (n - 1) * dimensions, exactly
    pts = np.random.default_rng(0).normal(size=(50, 3)) * [1, 2, 3]
    from octofuse.eval.metrics import mahalanobis as m
    diff = pts - pts.mean(0)
    inv = np.linalg.inv(np.cov(pts, rowvar=False))
    assert np.einsum("ij,jk,ik->i", diff, inv, diff).sum() == pytest.approx(49 * 3)
    assert m(pts, pts)["count"] == 50


def test_kl_divergence():
    a = Grid.from_probability("a", np.array([0.7, 0.4, np.nan]), 0.1, (0.0,))
    b = Grid.from_probability("b", np.array([0.7, 0.6, 0.5]), 0.1, (0.0,))
    k = kl_divergence(a, b)
    assert k["cells_both"] == 2 and k["only_second"] == 1
    assert k["kl_sum"] == pytest.approx(0.4 * math.log(0.4 / 0.6) + 0.6 * math.log(0.6 / 0.4))


@pytest.fixture(scope="module")
def kinect_room():
    return run_fusion_experiment("kinect_laser_room", resolution=0.05, seed=0)


def test_fusion_widens_the_field_of_view(kinect_room):
    rows = {r.name: r for r in kinect_room.report.maps}
    h = {n: rows[n].fov["horizontal"].covered_degrees for n in ("camera", "laser", "fused")}
    assert h["fused"] >= h["laser"] and h["fused"] >= h["camera"]
    assert h["camera"] <= 57.8 + 1.0
    assert h["fused"] > h["camera"] + 90


def test_near_obstacle_found_by_laser_and_fused_not_camera(kinect_room):
    rows = {r.name: r for r in kinect_room.report.maps}
    assert rows["laser"].objects["near_obstacle"]["detected"]
    assert rows["fused"].objects["near_obstacle"]["detected"]
    assert not rows["camera"].objects["near_obstacle"]["detected"]
    assert rows["fused"].range["nearest_detected"] < 0.45 < 0.6 < rows["camera"].range["nearest_detected"]


def test_fused_recall_beats_each_sensor(kinect_room):
    rec = {r.name: r.scores["recall"] for r in kinect_room.report.maps}
    assert rec["fused"] > rec["camera"] and rec["fused"] > rec["laser"]
    report = json.loads(kinect_room.report.to_json())
    assert [m["name"] for m in report["maps"]] == ["camera", "laser", "fused", "two_grid",
                                                    "opinion_pool"]
    assert report["maps"][0]["mahalanobis"]["count"] == report["maps"][0]["scores"]["map_occupied"]
