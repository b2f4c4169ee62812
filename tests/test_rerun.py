"""Rerun recordings (view/convert/demo --rerun, octofuse.viewer.log_*), read back with
rerun-sdk's own reader: entity paths, box counts, frames, the timeline."""

import math

import numpy as np
import pytest

from conftest import ROOT
from octofuse import OccupancyMap
from octofuse.cli import main

rr = pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402

from octofuse import viewer  # noqa: E402
from octofuse.viewer import recording as rerun_log  # noqa: E402

EXAMPLES = ROOT / "data" / "examples"


def read_rrd(path) -> dict:
    """entity path -> its rows by frame: {"static": bool, "frame": int or None, COMPONENT:
    its instances (a list)} (rerun-sdk's RrdReader; log_time and row ids left out)."""
    out = {}
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        columns = [n for n in batch.schema.names if n not in ("rerun.controls.RowId", "log_time")]
        for i in range(batch.num_rows):
            row = {"static": chunk.is_static, "frame": None}
            row.update({n: batch.column(n)[i].as_py() for n in columns})
            out.setdefault(chunk.entity_path, []).append(row)
    for rows in out.values():
        rows.sort(key=lambda r: -1 if r["frame"] is None else r["frame"])
    return out


def post_on_a_floor() -> OccupancyMap:
    """A 2 m x 2 m floor at z = 0 and a 2 m post at its centre, 0.1 m voxels, and a ray
    that clears some free space."""
    m = OccupancyMap(0.1)
    xs = np.arange(0.05, 2.0, 0.1)
    floor = np.array([(x, y, 0.05) for x in xs for y in xs])
    post = np.array([(1.05, 1.05, z) for z in np.arange(0.15, 2.0, 0.1)])
    m.set_voxels(np.concatenate([floor, post]), 2.0)
    m.insert_point_cloud(np.array([[1.55, 1.55, 1.05]]), origin=(0.25, 0.25, 1.05))
    return m


def test_view_rerun_logs_boxes_projection_and_says_why_no_trajectory(tmp_path, capsys):
    # a map made by convert: the config beside it records inputs, not poses
    bt = tmp_path / "k.bt"
    assert main(["convert", str(EXAMPLES / "kinect_frame.npz"), "-o", str(bt), "-r", "0.1"]) == 0
    capsys.readouterr()
    assert main(["view", str(bt), "--rerun", str(tmp_path / "k.rrd")]) == 0
    out, err = capsys.readouterr()
    assert "no trajectory logged: k.bt.yaml records the config and inputs, not the sensor " \
           "poses" in err
    m = OccupancyMap.load(bt)
    rec = read_rrd(tmp_path / "k.rrd")
    assert set(rec) == {"/", "/__properties", "/map/occupied", "/map/grid2d"}
    (boxes,) = rec["/map/occupied"]
    centers, sizes, _ = m.leaves("occupied")
    assert boxes["static"] and len(boxes["Boxes3D:centers"]) == m.stats.occupied_leaves == len(centers)
    np.testing.assert_allclose(boxes["Boxes3D:centers"], centers, atol=1e-6)
    np.testing.assert_allclose(np.array(boxes["Boxes3D:half_sizes"])[:, 0], sizes / 2, atol=1e-7)
    # height colours: packed RGBA, the highest box yellow, the lowest dark blue-violet
    rgba = np.array(boxes["Boxes3D:colors"], np.uint32)
    top, bottom = rgba[centers[:, 2].argmax()], rgba[centers[:, 2].argmin()]
    assert (top >> 24) > 0xE0 and ((bottom >> 8) & 0xFF) > (bottom >> 24)
    # the projection over 0.05..2 m: octofuse project's grid, cell for cell
    from octofuse.grid2d import project
    grid = project(m, 0.05, 2.0)
    (g,) = rec["/map/grid2d"]
    (fmt,) = g["GridMap:format"]
    assert (fmt["width"], fmt["height"]) == grid.state.shape
    assert g["GridMap:cell_size"] == [pytest.approx(0.1)]
    assert g["GridMap:translation"] == [pytest.approx([*grid.origin, 0.05])]
    values = np.array(g["GridMap:data"][0], np.uint8).reshape(grid.state.shape[::-1]).T
    assert np.array_equal(values == 100, grid.state == 1)
    assert np.array_equal(values == 0, grid.state == 0)
    assert f"{m.stats.occupied_leaves} occupied boxes" in out


def test_view_rerun_free_boxes_and_poses(tmp_path, capsys):
    m = post_on_a_floor()
    m.save(tmp_path / "m.bt")
    (tmp_path / "poses.txt").write_text("0.5 0.5 0.0\n0.6 0.5 0.1\n0.7 0.6 0.2\n")
    assert main(["view", str(tmp_path / "m.bt"), "--rerun", str(tmp_path / "m.rrd"), "--free",
                 "--poses", str(tmp_path / "poses.txt")]) == 0
    out, err = capsys.readouterr()
    assert "trajectory" not in err and "3 poses" in out
    rec = read_rrd(tmp_path / "m.rrd")
    assert len(rec["/map/free"][0]["Boxes3D:centers"]) == m.stats.free_leaves > 0
    assert len(rec["/map/occupied"][0]["Boxes3D:centers"]) == m.stats.occupied_leaves == 420
    (path,) = rec["/trajectory/path"][0]["LineStrips3D:strips"]
    np.testing.assert_allclose(path, [[0.5, 0.5, 0], [0.6, 0.5, 0], [0.7, 0.6, 0]], atol=1e-6)
    axes = rec["/trajectory/axes"][0]
    assert len(axes["Arrows3D:vectors"]) == 9  # x, y, z of each pose


def test_colour_maps_log_their_colours(tmp_path):
    m = OccupancyMap(0.1, color=True)
    pts = np.array([[0.05, 0.05, 0.05], [1.05, 0.05, 0.05], [1.05, 1.05, 0.55]])
    rgb = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255]], np.uint8)
    m.insert_point_cloud(pts, origin=(0.5, 0.5, 1.5), colors=rgb)
    counts = rerun_log.write_recording(tmp_path / "c.rrd", lambda rec: viewer.log_map(m, recording=rec))
    assert counts == {"occupied": 3}
    boxes = read_rrd(tmp_path / "c.rrd")["/map/occupied"][0]
    centers, _, colours = m.colored_voxels("occupied")
    packed = (colours[:, 0].astype(np.uint32) << 24) | (colours[:, 1].astype(np.uint32) << 16) \
        | (colours[:, 2].astype(np.uint32) << 8) | 0xFF
    assert boxes["Boxes3D:colors"] == packed.tolist()
    with pytest.raises(ValueError, match="colour map"):
        viewer.log_map(OccupancyMap(0.1), colors="map")


def test_convert_rerun_is_a_timeline_of_the_run(tmp_path, capsys):
    inputs = [EXAMPLES / "kinect_sequence.npz", EXAMPLES / "urg_sequence.npz",
              EXAMPLES / "room_cloud.ply"]
    assert main(["convert", *map(str, inputs), "-o", str(tmp_path / "run.bt"), "-r", "0.1",
                 "--rerun", str(tmp_path / "run.rrd")]) == 0
    capsys.readouterr()
    rec = read_rrd(tmp_path / "run.rrd")
    cam, laser = "/sensors/kinect_sequence.npz/camera", "/sensors/urg_sequence.npz/laser"
    poses = [r for r in rec[cam] if "Transform3D:translation" in r]
    assert [r["frame"] for r in poses] == [1, 2, 3]
    (pinhole,) = [r for r in rec[cam] if "Pinhole:resolution" in r]
    assert pinhole["Pinhole:resolution"] == [[160, 120]]  # under 320 wide: every pixel
    depth = rec[cam + "/depth"]
    assert [r["frame"] for r in depth] == [1, 2, 3]
    assert all(len(r["DepthImage:buffer"][0]) == 160 * 120 * 2 for r in depth)
    assert [r["frame"] for r in rec[laser + "/scan"]] == [4, 5, 6]
    cloud = rec["/sensors/room_cloud.ply/cloud"]
    assert [r["frame"] for r in cloud] == [7] and len(cloud[0]["Points3D:positions"]) == 19200
    # 7 frames: the map after every one of them (N = ceil(7 / 20) = 1), the last the map
    # saved (the file's tree is pruned further: the same occupied volume in fewer leaves)
    snapshots = rec["/map/occupied"]
    assert [r["frame"] for r in snapshots] == list(range(1, 8))
    saved = OccupancyMap.load(tmp_path / "run.bt")

    def volume(row):
        return float((8 * np.prod(np.array(row["Boxes3D:half_sizes"], float), axis=1)).sum())

    assert volume(snapshots[-1]) == pytest.approx(saved.stats.occupied_volume, rel=1e-6)
    assert volume(snapshots[0]) < 0.5 * saved.stats.occupied_volume
    paths = rec["/sensors/kinect_sequence.npz/trajectory/path"][0]["LineStrips3D:strips"]
    assert len(paths[0]) == 3


def synthetic_scans(count: int):
    from octofuse.captures import LaserScan
    from octofuse.poses import planar_pose
    from octofuse.sensors import URG_04LX

    # a 4 m x 3 m room seen from a line of poses: range to the nearest wall per beam
    for i in range(count):
        x, y = 1.0 + 2.0 * i / count, 1.5
        a = URG_04LX.angles
        c, s = np.cos(a), np.sin(a)
        with np.errstate(divide="ignore"):
            tx = np.where(c > 0, (4 - x) / c, np.where(c < 0, -x / c, np.inf))
            ty = np.where(s > 0, (3 - y) / s, np.where(s < 0, -y / s, np.inf))
        yield LaserScan(np.minimum(tx, ty), URG_04LX, planar_pose(x, y, 0.0))


@pytest.mark.parametrize("total, expected", [
    (45, list(range(1, 46, 3)) + [45]),   # N = ceil(45 / 20) = 3, and the last
    (None, [1, 2, 4, 8, 16, 32, 45]),    # length unknown: powers of two, and the last
])
def test_a_long_run_logs_the_map_a_bounded_number_of_times(tmp_path, total, expected):
    m = OccupancyMap(0.1)

    def run(rec):
        log = rerun_log.RunLog(rec, total)
        for scan in synthetic_scans(45):
            scan.insert_into(m)
            log("room.log", scan, m)
        log.finish(m)
        return log

    log = rerun_log.write_recording(tmp_path / "long.rrd", run)
    assert log.snapshots == expected and log.frames == 45
    assert len(expected) <= rerun_log.MAP_SNAPSHOTS + 1 or total is None
    rec = read_rrd(tmp_path / "long.rrd")
    assert [r["frame"] for r in rec["/map/occupied"]] == expected
    assert [r["frame"] for r in rec["/sensors/room.log/laser/scan"]] == list(range(1, 46))
    assert rerun_log.snapshot_every(1000) == 50 and rerun_log.snapshot_every(3) == 1


def test_scan_strips_break_at_beams_without_a_return():
    from octofuse.captures import LaserScan
    from octofuse.sensors import SICK_LMS200

    r = np.full(181, 2.0)
    r[10:15] = np.inf
    r[100] = 8.191  # a no-return code
    r[101] = 0.0  # below min range
    r[149] = np.inf
    r[150] = 3.0
    r[151:] = np.inf
    strips = rerun_log.scan_strips(LaserScan(r, SICK_LMS200, np.eye(4)))
    assert [len(s) for s in strips] == [10, 85, 47, 2]  # 0..9, 15..99, 102..148, 150 alone
    np.testing.assert_allclose(np.linalg.norm(strips[0], axis=1), 2.0)


def test_write_recording_leaves_nothing_when_logging_fails(tmp_path):
    def fail(rec):
        rec.log("x", rr.Points3D([[0, 0, 0]]))
        raise ValueError("frame 3: bad")

    with pytest.raises(ValueError, match="frame 3"):
        rerun_log.write_recording(tmp_path / "run.rrd", fail)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match=r"\.rrd"):
        rerun_log.write_recording(tmp_path / "run.bt", fail)


@pytest.fixture(scope="module")
def experiment():
    from octofuse.eval.experiments import run_fusion_experiment
    from octofuse.eval.scenes import Scene

    bodies = Scene.load("kinect_laser_room").trajectories["sweep"][:2]
    return run_fusion_experiment("kinect_laser_room", 0.2, poses=bodies)


def test_demo_rerun_logs_the_maps_side_by_side_fields_of_view_and_scores(tmp_path, experiment):
    exp = experiment
    counts = rerun_log.write_recording(tmp_path / "demo.rrd",
                                       lambda rec: rerun_log.log_experiment(exp, rec),
                                       blueprint=rerun_log.experiment_blueprint(exp.maps))
    reader = RrdReader(tmp_path / "demo.rrd")
    assert len(reader.recordings()) == 1 and len(reader.blueprints()) == 1
    rec = read_rrd(tmp_path / "demo.rrd")
    assert {"/camera/map/occupied", "/laser/map/occupied", "/fused/map/occupied",
            "/rig/camera/fov", "/rig/laser/fov", "/rig/trajectory/path", "/scores"} <= set(rec)
    for name, m in exp.maps.items():
        assert counts[name] == len(rec[f"/{name}/map/occupied"][0]["Boxes3D:centers"]) \
            == m.stats.occupied_leaves
    for sensor in ("camera", "laser"):  # one outline per body pose
        assert len(rec[f"/rig/{sensor}/fov"][0]["LineStrips3D:strips"]) == 2
    laser = np.array(rec["/rig/laser/fov"][0]["LineStrips3D:strips"][0])
    pose = exp.rig.pose_of("laser", exp.body_poses[0])
    radius = np.linalg.norm(laser[:, :2] - pose[:2, 3], axis=1)
    assert radius.max() == pytest.approx(4.0, abs=1e-4) and radius.min() == pytest.approx(0.06, abs=1e-4)
    (text,) = rec["/scores"][0]["TextDocument:text"]
    assert "fused" in text and "camera" in text and "recall" in text


def test_cli_refuses_rerun_with_the_scheduler_and_bad_names(tmp_path, capsys):
    npz = str(EXAMPLES / "kinect_frame.npz")
    assert main(["convert", npz, "-o", str(tmp_path / "a.bt"), "--rerun", str(tmp_path / "a.rrd"),
                 "--scheduler", "local:1"]) == 2
    assert "--rerun is not available with --scheduler" in capsys.readouterr().err
    assert main(["convert", npz, "-o", str(tmp_path / "a.bt"), "--rerun", str(tmp_path / "a.txt")]) == 2
    assert "unknown output format '.txt'; use .rrd" in capsys.readouterr().err
    assert not (tmp_path / "a.bt").exists()
    m = post_on_a_floor()
    m.save(tmp_path / "m.bt")
    env_display = pytest.MonkeyPatch()
    env_display.delenv("DISPLAY", raising=False)
    env_display.delenv("WAYLAND_DISPLAY", raising=False)
    try:
        assert main(["view", str(tmp_path / "m.bt"), "--rerun"]) == 2
    finally:
        env_display.undo()
    assert "no display to open the Rerun viewer on" in capsys.readouterr().err


def test_a_large_map_is_projected_coarser(tmp_path):
    m = OccupancyMap(0.05)
    xs = np.arange(0.025, 120.0, 0.05)
    m.set_voxels(np.column_stack([xs, np.full_like(xs, 0.025), np.full_like(xs, 0.525)]), 2.0)
    m.set_voxels(np.column_stack([np.full_like(xs, 0.025), xs, np.full_like(xs, 0.525)]), 2.0)
    grid, why = rerun_log.projection_for_view(m)
    assert why is None
    # 2401 x 2401 columns x 39 layers at 0.05 m (225 million samples); each halving of the
    # resolution divides them by 8: 3.5 million at 0.2 m
    assert grid.resolution == pytest.approx(0.2) and grid.state.shape == (600, 600)
    assert (grid.state == 1).sum() == 600 + 600 - 1
    assert math.isclose(grid.origin[0], 0.0) and math.isclose(grid.origin[1], 0.0)
