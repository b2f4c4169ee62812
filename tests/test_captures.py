"""The .npz capture format, .ply clouds and the real datasets."""

import numpy as np
import pytest

from conftest import ROOT, TUM_DIR, URG_LOG, needs_tum, needs_urg
from octofuse import OccupancyMap
from octofuse.captures import CaptureError, DepthFrame, LaserScan, PointCloud
from octofuse.io.npz import load_npz, save_npz
from octofuse.datasets import CarmenLog, HokuyoLog, TumRgbd
from octofuse.poses import pose_from_quaternion
from octofuse.datasets.registry import open_input
from octofuse.io.ply import load_ply, write_ply
from octofuse.sensors import KINECT_V1, URG_04LX

EXAMPLES = ROOT / "data" / "examples"


@pytest.mark.parametrize("name, kind, n", [
    ("kinect_frame.npz", DepthFrame, 1), ("kinect_sequence.npz", DepthFrame, 3),
    ("urg_scan.npz", LaserScan, 1), ("urg_sequence.npz", LaserScan, 3),
    ("room_cloud.npz", PointCloud, 1), ("room_cloud.ply", PointCloud, 1),
    ("corridor_scans.log", LaserScan, 5),
])
def test_bundled_examples_open(name, kind, n):
    captures = list(open_input(EXAMPLES / name))
    assert len(captures) == n and all(isinstance(c, kind) for c in captures)
    m = OccupancyMap(0.1)
    for c in captures:
        assert c.insert_into(m).hits > 0


def test_npz_round_trip_keeps_every_field(tmp_path):
    rng = np.random.default_rng(0)
    frames = [DepthFrame(rng.uniform(0.5, 3, (4, 5)), KINECT_V1.replace(width=5, height=4),
                         np.eye(4), 1.5 + i) for i in range(2)]
    save_npz(tmp_path / "seq.npz", frames)
    back = load_npz(tmp_path / "seq.npz")
    assert [f.timestamp for f in back] == [1.5, 2.5]
    np.testing.assert_array_equal(back[1].depth, frames[1].depth)
    assert back[0].camera == frames[0].camera
    scan = LaserScan(np.ones(682), URG_04LX.replace(prob_hit=0.9), np.eye(4))
    save_npz(tmp_path / "scan.npz", scan)
    (s,) = load_npz(tmp_path / "scan.npz")
    assert s.scanner == scan.scanner and s.timestamp is None


def test_npz_scanners_take_what_the_file_does_not_hold_from_their_preset(tmp_path):
    from octofuse.sensors import OS1_64, SICK_LMS200

    lidar = OS1_64.replace(columns=8, no_return_codes=(150.0,), mount=(0, 0, 1.8, 0, 0, 0))
    for scanner, ranges, same in [
            (SICK_LMS200, np.ones(181), SICK_LMS200),
            (lidar, np.ones((64, 8)), lidar.replace(no_return_codes=(), mount=OS1_64.mount)),
            # a name of no preset (or of one of the other kind): the fields' defaults
            (SICK_LMS200.replace(name="mine", noise_floor=0.5), np.ones(181),
             SICK_LMS200.replace(name="mine", noise_floor=0.0, no_return_codes=(),
                                 mount=(0,) * 6)),
            (OS1_64.replace(name="sick_lms200", columns=8), np.ones((64, 8)),
             OS1_64.replace(name="sick_lms200", columns=8, noise_floor=0.0))]:
        save_npz(tmp_path / "scan.npz", LaserScan(ranges, scanner, np.eye(4)))
        (back,) = load_npz(tmp_path / "scan.npz")
        assert back.scanner == same, scanner.name


def test_point_cloud_with_sensor_frame_pose(tmp_path):
    pose = np.eye(4)
    pose[:3, 3] = [1, 2, 3]
    np.savez(tmp_path / "c.npz", octofuse_format=1, kind="point_cloud",
             points=np.array([[1.0, 0, 0]]), pose=pose)
    (c,) = load_npz(tmp_path / "c.npz")
    np.testing.assert_allclose(c.points, [[2, 2, 3]])
    np.testing.assert_allclose(c.origin, [1, 2, 3])


@pytest.mark.parametrize("keys, match", [
    (dict(kind="point_cloud", points=np.ones((1, 3)), origin=np.zeros(3)), "missing key 'octofuse_format'"),
    (dict(octofuse_format=2, kind="point_cloud", points=np.ones((1, 3)), origin=np.zeros(3)), "version 2"),
    (dict(octofuse_format=1, kind="mesh"), "unknown capture kind 'mesh'"),
    (dict(octofuse_format=1, kind="point_cloud", origin=np.zeros(3)), "missing key 'points'"),
    (dict(octofuse_format=1, kind="point_cloud", points=np.ones((1, 3)), origin=np.zeros(3),
          colour=1), "unknown key 'colour'"),
    (dict(octofuse_format=1, kind="point_cloud", points=np.ones((1, 2)), origin=np.zeros(3)), "points"),
    (dict(octofuse_format=1, kind="laser_scan", ranges=np.ones(3), angle_min=0, angle_increment=0.1,
          pose=np.eye(3), sensor="x", min_range=0.1, max_range=4), "pose has shape"),
])
def test_bad_npz_names_file_and_key(tmp_path, keys, match):
    p = tmp_path / "bad.npz"
    np.savez(p, **keys)
    with pytest.raises(CaptureError, match=match) as e:
        load_npz(p)
    assert "bad.npz" in str(e.value)


def test_truncated_and_non_npz_files(tmp_path):
    data = (EXAMPLES / "kinect_frame.npz").read_bytes()
    p = tmp_path / "cut.npz"
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(CaptureError, match="cut.npz"):
        load_npz(p)
    p.write_bytes(b"not a zip")
    with pytest.raises(CaptureError, match="cut.npz"):
        load_npz(p)
    with pytest.raises(FileNotFoundError, match="none.npz"):
        load_npz(tmp_path / "none.npz")


def test_ply_origin_from_option_or_sidecar(tmp_path):
    write_ply(tmp_path / "c.ply", [[1.0, 2.0, 3.0], [2.0, 2.0, 2.0]])
    with pytest.raises(CaptureError, match="no sensor origin"):
        load_ply(tmp_path / "c.ply")
    c = load_ply(tmp_path / "c.ply", origin=[0, 0, 0])
    np.testing.assert_allclose(c.points, [[1, 2, 3], [2, 2, 2]])
    (tmp_path / "c.origin.txt").write_text("0.5 0 1\n")
    np.testing.assert_allclose(load_ply(tmp_path / "c.ply").origin, [0.5, 0, 1])
    (tmp_path / "bad.ply").write_bytes(b"hello")
    with pytest.raises(CaptureError, match="not a PLY"):
        load_ply(tmp_path / "bad.ply", origin=[0, 0, 0])
    data = (tmp_path / "c.ply").read_bytes()
    (tmp_path / "cut.ply").write_bytes(data[: data.index(b"end_header") + 11])
    with pytest.raises(CaptureError, match="truncated PLY data"):
        load_ply(tmp_path / "cut.ply", origin=[0, 0, 0])


def test_quaternion_pose():
    # 90 degrees about z
    pose = pose_from_quaternion([1, 2, 3], [0, 0, np.sqrt(0.5), np.sqrt(0.5)])
    np.testing.assert_allclose(pose[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(pose[:3, 3], [1, 2, 3])


@needs_tum
def test_tum_frames_land_on_the_captured_surfaces():
    ds = TumRgbd(TUM_DIR)
    assert ds.camera.name == "tum_freiburg1" and len(ds) + ds.skipped == 37
    frames = list(ds)
    f = frames[0]
    assert f.depth.shape == (480, 640) and f.depth.dtype == np.uint16
    m = OccupancyMap(0.05)
    r = f.insert_into(m)
    assert 0.70 < (r.hits + r.free_rays) / f.depth.size < 0.80  # ~75% valid pixels
    # every back-projected pixel lies in an occupied voxel (or a voxel that became free
    # where a nearer pixel's ray passed): most must be occupied
    v, u = np.nonzero(f.depth)
    z = f.depth[v, u] / 5000.0
    c = ds.camera
    pts = np.stack([(u - c.cx) * z / c.fx, (v - c.cy) * z / c.fy, z], -1)
    world = pts @ f.pose[:3, :3].T + f.pose[:3, 3]
    states = m.classify(world)
    assert (states == 1).mean() > 0.95
    assert (states == -1).sum() == 0


@needs_tum
def test_tum_association_rejects_far_poses(tmp_path):
    (tmp_path / "depth").mkdir()
    src = sorted((TUM_DIR / "depth").iterdir())[0]
    (tmp_path / "depth" / src.name).write_bytes(src.read_bytes())
    (tmp_path / "depth.txt").write_text(f"# x\n100.0 depth/{src.name}\n200.0 depth/{src.name}\n")
    (tmp_path / "groundtruth.txt").write_text("100.015 0 0 0 0 0 0 1\n199.9 0 0 0 0 0 0 1\n")
    ds = TumRgbd(tmp_path)
    assert (len(ds), ds.skipped) == (1, 1)


@needs_urg
def test_hokuyo_log_scans_and_odometry():
    log = HokuyoLog(URG_LOG)
    assert len(log) == 641
    scans = list(log)
    assert scans[0].ranges.shape == (682,)
    assert 0.5 < (log.ranges_mm == 0).mean() < 0.6  # the dataset's README: about 55%
    assert np.isnan(scans[0].ranges).sum() == (log.ranges_mm[0] == 0).sum()
    expected = np.eye(4)
    expected[2, 3] = 0.36  # the URG preset's mount: the scan plane 0.36 m up
    np.testing.assert_allclose(scans[0].pose, expected)
    travelled = np.linalg.norm(np.diff(log.poses[:, :2, 3], axis=0), axis=1).sum()
    assert 30.0 < travelled < 60.0  # the robot drives a ~45 m loop
    m = OccupancyMap(0.05)
    for s in scans[:50]:
        s.insert_into(m)
    assert m.stats.occupied_leaves > 100


def test_carmen_robotlaser_line(tmp_path):
    ranges = " ".join(["2.0"] * 5)
    line = (f"ROBOTLASER1 0 -1.0 2.0 0.5 4.0 0.01 0 5 {ranges} 0 1.0 2.0 0.5 1.0 2.0 0.5 "
            "0 0 0 0 0 12.5 host 12.5\n")
    (tmp_path / "a.log").write_text("PARAM x y\n" + line)
    (s,) = list(CarmenLog(tmp_path / "a.log"))
    assert s.scanner.beams == 5 and s.scanner.angle_min == -1.0 and s.timestamp == 12.5
    np.testing.assert_allclose(s.pose[:3, 3], [1, 2, 0.3])  # SICK preset mount: 0.30 m
    (tmp_path / "b.log").write_text("FLASER 3 1 2\n")
    with pytest.raises(CaptureError, match="b.log:1"):
        CarmenLog(tmp_path / "b.log")


def test_corrupt_inputs_found_by_fuzzing(tmp_path):
    # binary junk in a text log
    (tmp_path / "junk.dat").write_bytes(b"\xff\xfe" + bytes(range(256)) * 20)
    with pytest.raises(CaptureError, match="junk.dat"):
        HokuyoLog(tmp_path / "junk.dat")
    # flipped bytes inside a compressed array
    data = bytearray((EXAMPLES / "urg_sequence.npz").read_bytes())
    for i in range(200, len(data) - 200, 97):
        data[i] ^= 0x5A
    (tmp_path / "flipped.npz").write_bytes(bytes(data))
    with pytest.raises(CaptureError, match="flipped.npz"):
        load_npz(tmp_path / "flipped.npz")
    # a corrupt property type in a PLY header (Open3D would print raw bytes and read garbage)
    ply = (EXAMPLES / "room_cloud.ply").read_bytes().replace(b"property float x", b"property \xffloat x", 1)
    (tmp_path / "bad.ply").write_bytes(ply)
    with pytest.raises(CaptureError, match="bad PLY property"):
        load_ply(tmp_path / "bad.ply", origin=[0, 0, 0])
