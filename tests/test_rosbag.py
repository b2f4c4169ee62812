"""ROS bags written with rosbags' own writers read back into the same trees."""

import numpy as np
import pytest

from octofuse.io.bag_writer import write_bag
from octofuse import OccupancyMap
from octofuse.eval import scenes
from octofuse.captures import CaptureError, DepthFrame, LaserScan, PointCloud
from octofuse.datasets.rosbag import RosBag, TransformBuffer
from octofuse.eval.simulator import Simulator, rig_by_name

pytest.importorskip("rosbags")


@pytest.fixture(scope="module")
def sim_run():
    room = scenes.bundled("kinect_laser_room")
    rig = rig_by_name("kinect+urg04lx")
    bodies = room.trajectories["sweep"][:3]
    caps = Simulator(room, seed=2).trajectory(rig, bodies)
    # millimetre depth, as a 16UC1 image carries it
    for f in caps["camera"]:
        f.depth = np.round(f.depth * 1000) / 1000
    return rig, bodies, caps, [100.0 + 0.1 * i for i in range(len(bodies))]


def direct_tree(caps, kinds=("camera", "laser")):
    m = OccupancyMap(0.05)
    for i in range(len(caps["camera"])):
        for k in kinds:
            caps[k][i].insert_into(m)
    return m


@pytest.mark.parametrize("kind", ["ros1", "sqlite3", "mcap"])
def test_bag_equals_direct_insertion(tmp_path, sim_run, kind):
    rig, bodies, caps, stamps = sim_run
    path = tmp_path / ("run.bag" if kind == "ros1" else "run")
    write_bag(path, kind, rig, bodies, caps, stamps)
    bag = RosBag(path)
    assert (bag.depth_topic, bag.scan_topic, bag.fixed_frame) == ("/camera/depth/image_raw", "/scan", "map")
    items = list(bag)
    assert len(items) == 6 == len(bag)
    frames = [c for c in items if isinstance(c, DepthFrame)]
    scans = [c for c in items if isinstance(c, LaserScan)]
    np.testing.assert_allclose(frames[1].pose, caps["camera"][1].pose, atol=1e-6)
    np.testing.assert_allclose(scans[2].pose, caps["laser"][2].pose, atol=1e-6)
    assert frames[0].camera.fx == pytest.approx(caps["camera"][0].camera.fx)
    m = OccupancyMap(0.05)
    for c in items:
        c.insert_into(m)
    assert m.to_bytes("ot") == direct_tree(caps).to_bytes("ot")


def test_windows_of_a_bag_are_its_captures_in_order(tmp_path, sim_run):
    # the camera frame and the scan of each step share one bag time: windows starting
    # between them must skip by count (what a distributed run's tasks read)
    rig, bodies, caps, stamps = sim_run
    path = tmp_path / "run.bag"
    write_bag(path, "ros1", rig, bodies, caps, stamps)
    bag = RosBag(path)
    whole = [(type(c).__name__, c.timestamp, c.pose.tobytes()) for c in bag]
    assert len(set(s for _, s, _ in whole)) == 3  # two captures per bag time
    for start in range(7):
        for stop in range(start, 8):
            part = bag.window(start, stop)
            got = [(type(c).__name__, c.timestamp, c.pose.tobytes()) for c in part]
            assert got == whole[start:stop] and len(part) == len(got)
    assert len(bag.window(2, 5).window(1, 2)) == 1
    [c] = list(bag.window(2, 5).window(1, 2))
    assert (type(c).__name__, c.timestamp) == whole[3][:2]


def test_odometry_topic_and_float_depth_and_clouds(tmp_path, sim_run):
    rig, bodies, caps, stamps = sim_run
    path = tmp_path / "odom.bag"
    write_bag(path, "ros1", rig, bodies, caps, stamps, odom_topic="/odom", depth_encoding="32FC1",
              cloud_from="camera")
    bag = RosBag(path, pose_topic="/odom")
    assert bag.fixed_frame == "odom"
    items = list(bag)
    clouds = [c for c in items if isinstance(c, PointCloud)]
    frames = [c for c in items if isinstance(c, DepthFrame)]
    assert len(clouds) == 3 and frames[0].depth.dtype == np.float32
    np.testing.assert_allclose(clouds[0].origin, caps["camera"][0].pose[:3, 3], atol=1e-6)


def test_interpolated_transforms():
    tf = TransformBuffer()
    tf.add("map", "base", 0.0, [0, 0, 0], [0, 0, 0, 1], static=False)
    s = np.sqrt(0.5)
    tf.add("map", "base", 1.0, [2, 0, 0], [0, 0, s, s], static=False)  # 90 deg about z
    tf.add("base", "laser", 0.0, [1, 0, 0], [0, 0, 0, 1], static=True)
    m = tf.lookup("map", "laser", 0.5)
    np.testing.assert_allclose(m[:3, 3], [1 + np.cos(np.pi / 4), np.sin(np.pi / 4), 0], atol=1e-9)
    with pytest.raises(LookupError, match="not at"):
        tf.lookup("map", "laser", 3.0)
    with pytest.raises(LookupError, match="no transform chain"):
        tf.lookup("map", "camera", 0.5)


def test_bad_bags_name_the_topic_or_frame(tmp_path, sim_run):
    rig, bodies, caps, stamps = sim_run
    path = tmp_path / "ok.bag"
    write_bag(path, "ros1", rig, bodies, caps, stamps)
    with pytest.raises(CaptureError, match="'/scan' holds sensor_msgs/msg/LaserScan"):
        RosBag(path, depth_topic="/scan")
    with pytest.raises(CaptureError, match="no topic '/nope'"):
        RosBag(path, scan_topic="/nope")
    data = path.read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(CaptureError, match="cut.bag"):
        list(RosBag(cut))
    # no transform to the camera's frame: the static transforms are missing
    lost = tmp_path / "lost.bag"
    write_bag(lost, "ros1", rig, bodies, {"laser": caps["laser"]}, stamps)
    bag = RosBag(lost)
    from rosbags.typesys import Stores, get_typestore  # noqa: F401
    bag.tf.edges.pop("laser_frame")
    with pytest.raises(CaptureError, match="'/scan'.*laser_frame"):
        list(bag)


def test_cli_converts_a_bag(tmp_path, sim_run):
    import json
    import subprocess

    from conftest import OCTOFUSE
    rig, bodies, caps, stamps = sim_run
    path = tmp_path / "run"
    write_bag(path, "mcap", rig, bodies, caps, stamps)
    out = tmp_path / "bag.ot"
    p = subprocess.run([*OCTOFUSE, "convert", str(path), "-o", str(out), "--json",
                        "--depth-topic", "/camera/depth/image_raw", "--scan-topic", "/scan"],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["frames"] == 6
    assert out.read_bytes() == direct_tree(caps).to_bytes("ot")
    p = subprocess.run([*OCTOFUSE, "convert", str(path), "-o", str(tmp_path / "x.bt"),
                        "--depth-topic", "/nope"], capture_output=True, text=True)
    assert p.returncode == 2 and "no topic '/nope'" in p.stderr and "Traceback" not in p.stderr


def test_simulate_writes_a_bag_that_converts(tmp_path):
    import subprocess

    from conftest import OCTOFUSE
    for bag in ("run.bag", "run2"):
        p = subprocess.run([*OCTOFUSE, "simulate", "corridor", "-o", str(tmp_path / "sim"), "--bag",
                            str(tmp_path / bag)], capture_output=True, text=True)
        assert p.returncode == 0, p.stderr
        assert len(RosBag(tmp_path / bag)) == 2 * 13
    p = subprocess.run([*OCTOFUSE, "simulate", "corridor", "-o", str(tmp_path / "sim"), "--bag",
                        str(tmp_path / "run.bag")], capture_output=True, text=True)
    assert p.returncode == 2 and "exists" in p.stderr
