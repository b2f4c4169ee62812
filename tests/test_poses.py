"""The one pose rule: nearly rigid poses (as real data gives them) are re-orthonormalised,
others refused with the measured deviation."""

import numpy as np
import pytest

from octofuse import OccupancyMap
from octofuse.poses import (ROTATION_TOLERANCE, as_pose, euler_pose, planar_pose,
                            pose_from_quaternion, quaternion_of, rotation_deviation)


def perturbed(deviation_scale, seed=0):
    pose = euler_pose(0.5, -1.0, 1.2, 0.1, -0.2, 0.7)
    noise = np.random.default_rng(seed).normal(size=(3, 3))
    pose[:3, :3] += deviation_scale * noise / np.linalg.norm(noise)
    return pose


def test_tolerance_is_documented_value():
    assert ROTATION_TOLERANCE == 1e-3


def test_nearly_rigid_pose_becomes_the_nearest_rotation():
    raw = perturbed(1e-4)
    assert 1e-4 < rotation_deviation(raw) < 5e-4  # what 7-Scenes' pose files hold
    pose = as_pose(raw)
    assert rotation_deviation(pose) < 1e-14
    assert np.linalg.det(pose[:3, :3]) == pytest.approx(1.0, abs=1e-14)
    u, _, vt = np.linalg.svd(raw[:3, :3])
    np.testing.assert_allclose(pose[:3, :3], u @ vt, atol=1e-14)  # the polar factor
    np.testing.assert_array_equal(pose[:3, 3], raw[:3, 3])


def test_rigid_pose_is_used_exactly_as_given():
    pose = pose_from_quaternion([1, 2, 3], [0.1, -0.3, 0.2, 0.9])
    assert rotation_deviation(pose) < 1e-9
    np.testing.assert_array_equal(as_pose(pose), pose)


def test_pose_beyond_tolerance_is_refused_naming_deviation_and_tolerance():
    raw = perturbed(5e-3)
    dev = rotation_deviation(raw)
    with pytest.raises(ValueError, match=r"frame 7: .*deviates from orthonormal by 0\.00[0-9]+"
                                         r".*tolerance 0\.001"):
        as_pose(raw, "frame 7")
    assert dev > ROTATION_TOLERANCE
    with pytest.raises(ValueError, match="reflection"):
        as_pose(np.diag([-1.0, 1, 1, 1]))


def test_inserts_accept_nearly_rigid_poses_as_their_nearest_rotation():
    raw = perturbed(2e-4, seed=3)
    raw[:3, 3] = [0, 0, 1]
    depth = np.full((12, 16), 2.0)
    args = dict(fx=10.0, fy=10.0, cx=7.5, cy=5.5, min_range=0.5, max_range=4.0)
    a, b = OccupancyMap(0.1), OccupancyMap(0.1)
    a.insert_depth_image(depth, pose=raw, **args)
    b.insert_depth_image(depth, pose=as_pose(raw), **args)
    assert a.to_bytes("ot") == b.to_bytes("ot")
    c = OccupancyMap(0.1)
    c.insert_scan(np.full(5, 1.5), -0.5, 0.25, pose=raw, min_range=0.1, max_range=4.0)
    with pytest.raises(ValueError, match="tolerance"):
        c.insert_scan(np.full(5, 1.5), -0.5, 0.25, pose=perturbed(1e-2), min_range=0.1,
                      max_range=4.0)


def test_builders():
    np.testing.assert_allclose(planar_pose(1, 2, np.pi / 2, 0.3),
                               [[0, -1, 0, 1], [1, 0, 0, 2], [0, 0, 1, 0.3], [0, 0, 0, 1]],
                               atol=1e-15)
    q = np.array([0.1, -0.3, 0.2, 0.9])
    back = quaternion_of(pose_from_quaternion([0, 0, 0], q))
    np.testing.assert_allclose(back, q / np.linalg.norm(q), atol=1e-15)
    np.testing.assert_allclose(euler_pose(0, 0, 0, 0, 0, 0.4), planar_pose(0, 0, 0.4), atol=1e-15)
    with pytest.raises(ValueError, match="quaternion"):
        pose_from_quaternion([0, 0, 0], [0, 0, 0, 0])
    # found by fuzzing: a huge quaternion's norm overflowed (a RuntimeWarning, then NaN)
    np.testing.assert_allclose(pose_from_quaternion([0, 0, 0], [0, 0, 0, 1.34e154]), np.eye(4))
