"""Golden numbers of the log-odds rule and the range rules of clouds, depth images, scans."""

import math

import numpy as np
import pytest

from octofuse import OccupancyMap

RES = 0.1
# Voxel centres sit at (k + 0.5) * RES; an origin at a centre makes ray counts exact.
ORIGIN = np.array([0.05, 0.05, 0.05])


def logit(p):
    return math.log(p / (1 - p))


def expit(x):
    return 1 / (1 + math.exp(-x))


def line(n):
    """Centres of the n voxels after the origin's along +x."""
    return ORIGIN + np.outer(np.arange(1, n + 1) * RES, [1, 0, 0])


def test_one_ray_clears_to_end_and_marks_end():
    m = OccupancyMap(RES)
    r = m.insert_point_cloud([[1.05, 0.05, 0.05]], ORIGIN)
    assert (r.hits, r.free_voxels, r.occupied_voxels) == (1, 10, 1)
    states = m.classify(np.vstack([ORIGIN, line(11)]))
    assert states.tolist() == [0] * 10 + [1, -1]
    np.testing.assert_allclose(m.occupancy([[1.05, 0.05, 0.05]]), [0.7], rtol=1e-6)
    np.testing.assert_allclose(m.occupancy([ORIGIN]), [0.4], rtol=1e-6)
    assert np.isnan(m.occupancy([[2.05, 0.05, 0.05]]))[0]


def test_bayes_rule_sums_log_odds_and_clamps():
    m = OccupancyMap(RES)
    end = [[1.05, 0.05, 0.05]]
    m.insert_point_cloud(end, ORIGIN)
    m.insert_point_cloud(end, ORIGIN)
    np.testing.assert_allclose(m.occupancy(end), [expit(2 * logit(0.7))], rtol=1e-6)
    for _ in range(10):
        m.insert_point_cloud(end, ORIGIN)
    np.testing.assert_allclose(m.occupancy(end), [0.971], rtol=1e-6)
    np.testing.assert_allclose(m.occupancy([ORIGIN]), [0.1192], rtol=1e-5)


def test_each_voxel_updated_once_per_scan_and_occupied_wins():
    m = OccupancyMap(RES)
    # two points in one voxel, and a longer ray passing through that voxel
    pts = [[0.51, 0.05, 0.05], [0.53, 0.06, 0.04], [1.05, 0.05, 0.05]]
    m.insert_point_cloud(pts, ORIGIN)
    np.testing.assert_allclose(m.occupancy([[0.55, 0.05, 0.05]]), [0.7], rtol=1e-6)
    np.testing.assert_allclose(m.occupancy([[0.35, 0.05, 0.05]]), [0.4], rtol=1e-6)


def test_max_range_cuts_rays_and_marks_nothing():
    m = OccupancyMap(RES)
    r = m.insert_point_cloud([[3.05, 0.05, 0.05]], ORIGIN, max_range=1.0)
    assert (r.hits, r.free_rays, r.occupied_voxels, r.free_voxels) == (0, 1, 0, 10)
    assert m.stats.occupied_leaves == 0
    assert m.classify([[0.95, 0.05, 0.05], [1.05, 0.05, 0.05]]).tolist() == [0, -1]


def test_sensor_model_override_uses_its_log_odds():
    m = OccupancyMap(RES)
    m.insert_point_cloud([[1.05, 0.05, 0.05]], ORIGIN, prob_hit=0.95, prob_miss=0.3)
    np.testing.assert_allclose(m.occupancy([[1.05, 0.05, 0.05]]), [0.95], rtol=1e-6)
    np.testing.assert_allclose(m.occupancy([ORIGIN]), [0.3], rtol=1e-6)


def camera_pose():
    """Optical frame looking along world +x from ORIGIN (z_opt = x, x_opt = -y, y_opt = -z)."""
    pose = np.eye(4)
    pose[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]
    pose[:3, 3] = ORIGIN
    return pose


def test_depth_image_range_rules():
    # 1x5 image, centre column on the optical axis; fx large so rays stay near the axis
    depth = np.array([[0.0, np.nan, 0.3, 1.0, 9.0]])
    m = OccupancyMap(RES)
    r = m.insert_depth_image(depth, 1e6, 1e6, 3.0, 0.0, pose=camera_pose(), min_range=0.5,
                             max_range=2.0)
    assert (r.no_information, r.hits, r.free_rays, r.dropped) == (3, 1, 1, 0)
    # the 1.0 m pixel marks 1.05; the 9.0 m pixel clears to 2.0 m without marking
    assert m.classify([[1.05, 0.05, 0.05], [1.95, 0.05, 0.05], [2.05, 0.05, 0.05]]).tolist() \
        == [1, 0, -1]
    assert m.stats.occupied_leaves == 1


def test_depth_image_equals_back_projected_cloud():
    rng = np.random.default_rng(5)
    h, w, fx, fy, cx, cy = 48, 64, 58.0, 57.5, 31.5, 23.5
    depth = rng.uniform(0.8, 3.0, size=(h, w))
    pose = camera_pose()
    pose[:3, 3] = [0.31, -0.12, 1.04]
    m_img = OccupancyMap(0.05)
    m_img.insert_depth_image(depth, fx, fy, cx, cy, pose=pose, min_range=0.5, max_range=4.0)
    # the same back-projection, in the same operation order as the C++ core
    v, u = np.mgrid[0:h, 0:w]
    x, y, z = (u - cx) * depth / fx, (v - cy) * depth / fy, depth
    r, t = pose[:3, :3], pose[:3, 3]
    world = np.stack([r[i, 0] * x + r[i, 1] * y + r[i, 2] * z + t[i] for i in range(3)], -1)
    m_pts = OccupancyMap(0.05)
    m_pts.insert_point_cloud(world.reshape(-1, 3).astype(np.float32), t)
    assert m_img.to_bytes("ot") == m_pts.to_bytes("ot")


def test_uint16_depth_equals_float_depth_and_stride():
    rng = np.random.default_rng(6)
    raw = rng.integers(3000, 15000, size=(30, 40)).astype(np.uint16)
    raw[::7, ::5] = 0
    args = dict(fx=40.0, fy=40.0, cx=19.5, cy=14.5, pose=camera_pose(), min_range=0.5,
                max_range=4.0)
    a, b = OccupancyMap(0.05), OccupancyMap(0.05)
    ra = a.insert_depth_image(raw, depth_scale=5000, **args)
    b.insert_depth_image(raw.astype(np.float64) / 5000, **args)
    assert a.to_bytes("ot") == b.to_bytes("ot")
    assert ra.no_information == int((raw == 0).sum())
    c = OccupancyMap(0.05)
    rc = c.insert_depth_image(raw, depth_scale=5000, stride=2, **args)
    assert rc.hits + rc.no_information == 15 * 20


def laser_pose():
    pose = np.eye(4)
    pose[:3, 3] = ORIGIN
    return pose


def test_scan_range_rules():
    ranges = np.array([1.0, np.inf, 6.0, np.nan, 0.0, 0.03, -np.inf, 4.0])
    angles = np.zeros(8)
    m = OccupancyMap(RES)
    r = m.insert_scan(ranges, angles=angles, pose=laser_pose(), min_range=0.06, max_range=4.0)
    assert (r.hits, r.free_rays, r.no_information) == (1, 3, 4)
    # a beam without return clears but never marks; the hit at 1 m wins over those clears
    assert m.classify([[1.05, 0.05, 0.05], [3.95, 0.05, 0.05], [4.05, 0.05, 0.05]]).tolist() \
        == [1, 0, -1]


def test_scan_geometry_counter_clockwise_from_x():
    m = OccupancyMap(RES)
    m.insert_scan(np.array([1.0, 1.0]), -math.pi / 2, math.pi, pose=laser_pose(),
                  min_range=0.1, max_range=4.0)
    # -90 deg points to -y, +90 deg to +y (laser frame: y left)
    assert m.classify([[0.05, -0.95, 0.05], [0.05, 1.05, 0.05]]).tolist() == [1, 1]


def test_scan_equals_cloud_of_its_end_points():
    rng = np.random.default_rng(9)
    angles = np.linspace(-2, 2, 300)
    ranges = rng.uniform(0.5, 3.5, size=300)
    pose = laser_pose()
    pose[:3, 3] = [0.2, 0.1, 0.35]
    a = OccupancyMap(0.05)
    a.insert_scan(ranges, angles=angles, pose=pose, min_range=0.06, max_range=4.0)
    pts = np.stack([ranges * np.cos(angles) + 0.2, ranges * np.sin(angles) + 0.1,
                    np.full(300, 0.35)], -1)
    b = OccupancyMap(0.05)
    b.insert_point_cloud(pts.astype(np.float32), pose[:3, 3])
    assert a.to_bytes("ot") == b.to_bytes("ot")


def test_all_inserts_go_into_one_tree():
    m = OccupancyMap(RES)
    m.insert_depth_image(np.array([[1.0]]), 1.0, 1.0, 0.0, 0.0, pose=camera_pose(),
                         min_range=0.5, max_range=4.0)
    pose = laser_pose()
    pose[:3, 3] = [0.05, 0.05, 0.45]
    m.insert_scan(np.array([1.0]), 0.0, 0.1, pose=pose, min_range=0.06, max_range=4.0)
    assert m.classify([[1.05, 0.05, 0.05], [1.05, 0.05, 0.45]]).tolist() == [1, 1]


@pytest.mark.parametrize("kind", ["camera", "scanner"])
def test_sensor_objects_supply_geometry_and_model(kind):
    from octofuse import URG_04LX, KINECT_V1
    m = OccupancyMap(RES)
    if kind == "camera":
        depth = np.zeros((480, 640))
        depth[240, 320] = 1.0
        r = m.insert_depth_image(depth, camera=KINECT_V1.replace(prob_hit=0.9), pose=camera_pose())
    else:
        ranges = np.full(682, np.nan)
        ranges[341] = 1.0
        r = m.insert_scan(ranges, scanner=URG_04LX.replace(prob_hit=0.9), pose=laser_pose())
    assert r.hits == 1
    centers, _ = m.occupied_voxels()
    np.testing.assert_allclose(m.occupancy(centers), [0.9], rtol=1e-6)
