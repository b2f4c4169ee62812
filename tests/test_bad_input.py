"""Bad input gives a ValueError naming the argument, never a crash or a hang."""

import numpy as np
import pytest

from octofuse import OccupancyMap

POSE = np.eye(4)


@pytest.mark.parametrize("kwargs, match", [
    (dict(resolution=0), "resolution"),
    (dict(resolution=-0.1), "resolution"),
    (dict(resolution=float("nan")), "resolution"),
    (dict(resolution=0.1, prob_hit=1.0), "prob_hit"),
    (dict(resolution=0.1, prob_miss=0.0), "prob_miss"),
    (dict(resolution=0.1, clamp_min=0.9, clamp_max=0.8), "clamp_min"),
    (dict(resolution=0.1, occupancy_threshold=1.5), "occupancy_threshold"),
    (dict(resolution=0.1, threads=-1), "threads"),
])
def test_bad_construction(kwargs, match):
    with pytest.raises(ValueError, match=match):
        OccupancyMap(**kwargs)


@pytest.mark.parametrize("points, match", [
    (np.zeros((5, 2)), r"points has shape \(5, 2\)"),
    (np.zeros(3), r"points has shape \(3,\)"),
    (np.array([["a", "b", "c"]]), "points has dtype"),
    (np.zeros((2, 3), dtype=complex), "points has dtype"),
])
def test_bad_points(points, match):
    with pytest.raises(ValueError, match=match):
        OccupancyMap(0.1).insert_point_cloud(points, (0, 0, 0))


def test_bad_origin_and_range():
    m = OccupancyMap(0.1)
    with pytest.raises(ValueError, match="origin"):
        m.insert_point_cloud(np.ones((1, 3)), (0, 0))
    with pytest.raises(ValueError, match="origin"):
        m.insert_point_cloud(np.ones((1, 3)), (np.nan, 0, 0))
    with pytest.raises(ValueError, match="origin"):
        m.insert_point_cloud(np.ones((1, 3)), (1e6, 0, 0))  # outside the key range
    with pytest.raises(ValueError, match="max_range"):
        m.insert_point_cloud(np.ones((1, 3)), (0, 0, 0), max_range=-1)
    with pytest.raises(ValueError, match="prob_hit"):
        m.insert_point_cloud(np.ones((1, 3)), (0, 0, 0), prob_hit=2)


def test_non_finite_and_out_of_range_points_are_dropped_and_counted():
    m = OccupancyMap(0.1)
    pts = np.array([[1, 0, 0], [np.nan, 0, 0], [np.inf, 1, 1], [0, 1e7, 0], [0, 0, 1]], float)
    r = m.insert_point_cloud(pts, (0, 0, 0))
    assert (r.hits, r.dropped) == (2, 3)
    ref = OccupancyMap(0.1)
    ref.insert_point_cloud(pts[[0, 4]], (0, 0, 0))
    assert m.to_bytes("ot") == ref.to_bytes("ot")


def test_ray_longer_than_octomap_key_ray_is_dropped_not_overflowed():
    # inside the key range at 1 cm (±327 m) but > 100000 voxel steps: OctoMap's KeyRay
    # would write past its buffer
    m = OccupancyMap(0.01)
    r = m.insert_point_cloud([[300.0, 300.0, 300.0], [1.0, 0, 0]], (-300.0, -300.0, -300.0))
    assert (r.hits, r.dropped) == (1, 1)  # the long ray dropped, the 1 m one inserted
    r = m.insert_point_cloud([[300.0, 300.0, 300.0]], (-300.0, -300.0, -300.0), max_range=5.0)
    assert (r.free_rays, r.dropped) == (1, 0)


@pytest.mark.parametrize("pose, match", [
    (np.eye(3), r"pose has shape \(3, 3\)"),
    (np.diag([1, 1, 1, 2.0]), "last row"),
    (np.diag([2, 1, 1, 1.0]), "not rigid"),
    (np.diag([-1, 1, 1, 1.0]), "not rigid"),
    (np.full((4, 4), np.nan), "non-finite"),
])
def test_bad_poses(pose, match):
    m = OccupancyMap(0.1)
    with pytest.raises(ValueError, match=match):
        m.insert_depth_image(np.ones((2, 2)), 1, 1, 1, 1, pose=pose, min_range=0.5, max_range=4)
    with pytest.raises(ValueError, match=match):
        m.insert_scan(np.ones(3), 0, 0.1, pose=pose, min_range=0.1, max_range=4)


def test_bad_depth_images():
    m = OccupancyMap(0.1)
    args = dict(fx=1, fy=1, cx=1, cy=1, pose=POSE, min_range=0.5, max_range=4)
    with pytest.raises(ValueError, match=r"depth image has shape \(480,\), expected \(H, W\)"):
        m.insert_depth_image(np.ones(480), **args)
    with pytest.raises(ValueError, match="depth_scale is required"):
        m.insert_depth_image(np.ones((2, 2), np.uint16), **args)
    with pytest.raises(ValueError, match="min_range"):
        m.insert_depth_image(np.ones((2, 2)), **{**args, "min_range": 5})
    with pytest.raises(ValueError, match="fx"):
        m.insert_depth_image(np.ones((2, 2)), **{**args, "fx": 0})
    with pytest.raises(ValueError, match="stride"):
        m.insert_depth_image(np.ones((2, 2)), **args, stride=0)
    with pytest.raises(ValueError, match="fx is required"):
        m.insert_depth_image(np.ones((2, 2)), pose=POSE, min_range=0.5, max_range=4)


def test_bad_scans():
    m = OccupancyMap(0.1)
    with pytest.raises(ValueError, match="ranges has dtype"):
        m.insert_scan(np.ones(3, int), 0, 0.1, pose=POSE, min_range=0.1, max_range=4)
    with pytest.raises(ValueError, match="angles has shape"):
        m.insert_scan(np.ones(3), angles=np.ones(4), pose=POSE, min_range=0.1, max_range=4)
    with pytest.raises(ValueError, match="angles must be finite"):
        m.insert_scan(np.ones(3), angles=[0, np.nan, 1], pose=POSE, min_range=0.1, max_range=4)
    with pytest.raises(ValueError, match="min_range"):
        m.insert_scan(np.ones(3), 0, 0.1, pose=POSE, min_range=4, max_range=4)


def test_bad_queries():
    m = OccupancyMap(0.1)
    with pytest.raises(ValueError, match="points has shape"):
        m.occupancy(np.zeros((2, 4)))
    with pytest.raises(ValueError, match="which"):
        m.leaves("maybe")
    with pytest.raises(ValueError, match="format"):
        m.to_bytes("png")


def test_depth_image_must_match_its_camera():
    from octofuse import KINECT_V1
    m = OccupancyMap(0.1)
    with pytest.raises(ValueError, match=r"camera 'kinect_v1' is 480x640"):
        m.insert_depth_image(np.ones((240, 320)), camera=KINECT_V1, pose=POSE, stride=2)
