"""Ground-truth voxelisation, scene files, and the depth/laser simulator."""

import json
import math

import numpy as np
import pytest

from conftest import ROOT
from octofuse.eval import scenes
from octofuse.eval.scenes import Box, Cylinder, Scene, SceneObject, voxelize
from octofuse.sensors import KINECT_V1, URG_04LX, BODY_FROM_OPTICAL
from octofuse.eval.simulator import Simulator, rig_by_name

EVAL = Box((-1.0, -1.0, -1.0), (2.0, 2.0, 2.0))


def one_box_scene(*solids):
    return Scene("t", [SceneObject("thing", "box", list(solids))], EVAL)


def test_box_voxel_counts_are_exact():
    gt = voxelize(one_box_scene(Box((0.013, 0.017, 0.011), (1.013, 0.617, 0.411))), 0.1)
    assert gt.state.shape == (30, 30, 30)
    # overlapping voxels 11 x 7 x 5, wholly inside 9 x 5 x 3
    assert int(gt.occupied.sum()) == 11 * 7 * 5 - 9 * 5 * 3
    assert int((gt.state == -1).sum()) == 9 * 5 * 3
    assert int(gt.free.sum()) == 30 ** 3 - 11 * 7 * 5
    assert int(gt.object_mask("thing").sum()) == 250


def test_faces_shared_by_touching_solids_are_not_surfaces():
    split = one_box_scene(Box((0.013, 0.017, 0.011), (0.513, 0.617, 0.411)),
                          Box((0.513, 0.017, 0.011), (1.013, 0.617, 0.411)))
    whole = one_box_scene(Box((0.013, 0.017, 0.011), (1.013, 0.617, 0.411)))
    assert np.array_equal(voxelize(split, 0.1).state, voxelize(whole, 0.1).state)


def test_cylinder_voxels():
    gt = voxelize(one_box_scene(Cylinder((0.513, 0.517), 0.3, 0.011, 0.811)), 0.05)
    c = gt.centers(gt.occupied)
    r = np.hypot(c[:, 0] - 0.513, c[:, 1] - 0.517)
    assert r.max() < 0.3 + 0.05 * math.sqrt(0.5) and (gt.state == -1).sum() > 0
    free = gt.centers(gt.free)
    rf = np.hypot(free[:, 0] - 0.513, free[:, 1] - 0.517)
    inside_z = (free[:, 2] > 0.011) & (free[:, 2] < 0.811)
    assert rf[inside_z].min() > 0.3 - 0.05 * math.sqrt(0.5)


def test_bundled_scenes_round_trip_and_open_in_open3d(tmp_path):
    import open3d as o3d
    for name in scenes.BUILDERS:
        s = scenes.bundled(name)
        path = s.save(tmp_path)
        back = Scene.load(path)
        assert back.to_json() == s.to_json()
        assert json.loads(path.read_text()) == json.loads((ROOT / "data" / "scenes" / f"{name}.json").read_text())
        mesh = o3d.io.read_triangle_mesh(str(path.with_suffix(".ply")))
        assert len(mesh.triangles) == len(s.mesh()[1])


def test_bundled_scene_layouts():
    room = scenes.bundled("kinect_laser_room")
    lo, hi = room.object("near_obstacle").solids[0].bounds()
    camera = room.trajectories["start"][0] @ rig_by_name("kinect+urg04lx").mounts["camera"]
    assert lo[0] - camera[0, 3] == pytest.approx(0.38)
    laser_z = (room.trajectories["start"][0] @ rig_by_name("kinect+urg04lx").mounts["laser"])[2, 3]
    assert lo[2] < laser_z < hi[2]
    lab = scenes.bundled("xtion_lab")
    inner_x = lab.object("wall_east").solids[0].bounds()[0][0] - lab.object("wall_west").solids[0].bounds()[1][0]
    inner_y = lab.object("wall_north").solids[0].bounds()[0][1] - lab.object("wall_south").solids[0].bounds()[1][1]
    assert (inner_x, inner_y) == (pytest.approx(5.0), pytest.approx(7.06))
    yaw = np.degrees(np.arctan2(lab.trajectories["door_view"][0][1, 0], lab.trajectories["door_view"][0][0, 0]))
    assert yaw == pytest.approx(45.0)


def plane_scene(x):
    wall = SceneObject("wall", "wall", [Box((x, -5.0, -5.0), (x + 0.2, 5.0, 5.0))])
    return Scene("plane", [wall], EVAL)


def camera_facing_x():
    return BODY_FROM_OPTICAL.copy()


def test_depth_of_a_plane_back_projects_onto_it():
    sim = Simulator(plane_scene(2.013), noise=False, dropout=0.0, grazing_deg=None)
    depth = sim.depth_image(KINECT_V1, camera_facing_x())
    assert depth.shape == (480, 640) and np.all(depth > 0)
    # the optical axis is world +x: depth is the distance to the plane for every pixel
    np.testing.assert_allclose(depth, 2.013, atol=1e-3)


def test_pixels_out_of_range_read_zero():
    near = Simulator(plane_scene(0.4), noise=False, dropout=0.0)
    assert np.all(near.depth_image(KINECT_V1, camera_facing_x()) == 0)
    far = Simulator(plane_scene(4.5), noise=False, dropout=0.0)
    assert np.all(far.depth_image(KINECT_V1, camera_facing_x()) == 0)


def test_scan_in_a_box_returns_analytic_ranges():
    walls = [Box((-3.0, -3.0, -1.0), (-1.5, 3.0, 1.0)), Box((2.0, -3.0, -1.0), (3.0, 3.0, 1.0)),
             Box((-3.0, -3.0, -1.0), (3.0, -1.2, 1.0)), Box((-3.0, 1.3, -1.0), (3.0, 3.0, 1.0))]
    sim = Simulator(Scene("box", [SceneObject("walls", "wall", walls)], EVAL), noise=False)
    r = sim.scan(URG_04LX, np.eye(4))
    a = URG_04LX.angles
    c, s = np.cos(a), np.sin(a)
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, 2.0 / c, -1.5 / c)
        ty = np.where(s > 0, 1.3 / s, -1.2 / s)
    expected = np.minimum(np.abs(tx), np.abs(ty))
    expected = np.where(expected > URG_04LX.max_range, np.inf, expected)
    np.testing.assert_allclose(r, expected, rtol=1e-5)


def test_near_obstacle_missing_from_camera_present_in_laser():
    room = scenes.bundled("kinect_laser_room")
    rig = rig_by_name("kinect+urg04lx")
    c = Simulator(room, seed=1).capture(rig, room.trajectories["start"][0])
    lo, hi = room.object("near_obstacle").solids[0].bounds()
    frame = c["camera"]
    v, u = np.nonzero(frame.depth)
    z = frame.depth[v, u]
    cam = frame.camera
    pts = np.stack([(u - cam.cx) * z / cam.fx, (v - cam.cy) * z / cam.fy, z], -1)
    world = pts @ frame.pose[:3, :3].T + frame.pose[:3, 3]
    near = np.all((world > lo - 0.05) & (world < hi + 0.05), axis=1)
    assert near.sum() == 0
    scan = c["laser"]
    ends = scan.pose[:3, 3] + np.stack([np.cos(URG_04LX.angles), np.sin(URG_04LX.angles), 0 * URG_04LX.angles], -1) * np.where(np.isfinite(scan.ranges), scan.ranges, 0)[:, None]
    on_obstacle = np.all((ends > lo - 0.05) & (ends < hi + 0.05), axis=1) & np.isfinite(scan.ranges)
    assert on_obstacle.sum() >= 10


def test_same_seed_same_captures():
    room = scenes.bundled("corridor")
    rig = rig_by_name("kinect+urg04lx")
    poses = room.trajectories["drive"][:2]
    a = Simulator(room, seed=3).trajectory(rig, poses)
    b = Simulator(room, seed=3).trajectory(rig, poses)
    c = Simulator(room, seed=4).trajectory(rig, poses)
    for name in ("camera", "laser"):
        for x, y, z in zip(a[name], b[name], c[name]):
            da = x.depth if name == "camera" else x.ranges
            db = y.depth if name == "camera" else y.ranges
            dc = z.depth if name == "camera" else z.ranges
            np.testing.assert_array_equal(da, db)
            assert not np.array_equal(np.nan_to_num(da), np.nan_to_num(dc))


def test_user_mesh_scene_ground_truth_and_simulation(tmp_path):
    import open3d as o3d
    from octofuse.eval.scenes import Surface
    # an open box (a room shell) 2 x 2 x 1 m, off the voxel grid
    box = o3d.geometry.TriangleMesh.create_box(2.0, 2.0, 1.0)
    box.translate([0.013, 0.017, 0.011])
    o3d.io.write_triangle_mesh(str(tmp_path / "shell.ply"), box)
    scene = Scene.load(tmp_path / "shell.ply")
    assert isinstance(scene.objects[0].solids[0], Surface)
    gt = voxelize(scene, 0.1)
    # the six faces' voxels: the 21 x 21 x 11 cells the box overlaps minus the 19 x 19 x 9 inside
    assert int(gt.occupied.sum()) == 21 * 21 * 11 - 19 * 19 * 9
    assert (gt.state == -1).sum() == 0  # a surface has no inside: the rest is free
    path = Scene.save(scene, tmp_path / "saved")
    assert Scene.load(path).to_json() == scene.to_json()
    pose = BODY_FROM_OPTICAL.copy()
    pose[:3, 3] = [1.0, 1.0, 0.5]
    depth = Simulator(scene, noise=False, dropout=0.0).depth_image(KINECT_V1, pose)
    np.testing.assert_allclose(depth[240, 320], 2.013 - 1.0, atol=1e-3)
