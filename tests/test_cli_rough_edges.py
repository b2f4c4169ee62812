"""The command line's rough edges: arguments checked before anything is written, presets
refused by name, missing extras named all at once, help that says each default once, the
command's own help for options it does not take, .npz inputs described as the README does,
and the --up axis (the warning the poses give, the projection across it)."""

import argparse
import re
import sys

import numpy as np
import pytest

from conftest import ROOT
from octofuse import OccupancyMap
from octofuse._support.extras import MissingExtraError
from octofuse.cli import build_parser, main

EXAMPLES = ROOT / "data" / "examples"
SCAN = EXAMPLES / "urg_scan.npz"


@pytest.fixture
def without(monkeypatch):
    """Makes ``import NAME`` (and its submodules) fail, as when the extra is not installed."""
    def hide(*names):
        for name in names:
            for mod in [m for m in sys.modules if m == name or m.startswith(name + ".")]:
                monkeypatch.delitem(sys.modules, mod)
            monkeypatch.setitem(sys.modules, name, None)
    return hide


def run_cli(capsys, args):
    try:
        code = main([str(a) for a in args])
    except SystemExit as e:  # argparse's errors exit from parse_args
        code = e.code
    out, err = capsys.readouterr()
    return code, out, err


def small_map(path):
    m = OccupancyMap(0.1)
    m.insert_point_cloud(np.array([[1.0, 0.2, 0.3], [0.5, 1.0, 0.6]]), origin=(0, 0, 0.3))
    m.save(path)
    return path


CASES = [
    (["frontiers", "{map}", "-o", "{out}/f.ply", "--from", "1", "1", "1"],
     "--from needs --min and --max"),
    (["frontiers", "{map}", "-o", "{out}/f.ply", "--min", "0", "0", "0", "--max", "1", "1", "1",
      "--from", "1", "1", "1", "--fov", "0"], "--fov must lie in (0, 360]"),
    (["frontiers", "{map}", "-o", "{out}/f.ply", "--min", "2", "0", "0", "--max", "1", "1", "1"],
     "exceeds --max"),
    (["frontiers", "{map}", "-o", "{out}/f.ply", "--up", "w"], "--up: expected one of x, y"),
    (["crop", "{map}", "--min", "2", "0", "0", "--max", "1", "1", "1", "-o", "{out}/c.bt"],
     "exceeds --max"),
    (["convert", SCAN, "-o", "{out}/m.bt", "--batch", "2"], "--batch needs --scheduler"),
    (["convert", SCAN, "-o", "{out}/m.bt", "--color", "--scheduler", "local:1"],
     "not available with --scheduler"),
    (["convert", SCAN, "-o", "{out}/m.bt", "--camera", "nosuchcam"],
     "--camera: unknown camera preset 'nosuchcam'; known: kinect_v1, tum_freiburg1"),
    (["convert", SCAN, "-o", "{out}/m.bt", "--laser", "nosuchlaser"],
     "--laser: unknown laser preset 'nosuchlaser'; known: patrolbot_laser, sick_lms200"),
    (["convert", SCAN, "-o", "{out}/m.bt", "--prob-hit", "0.5"], "--prob-hit: hit 0.5 <= 0.5"),
    (["sweep", SCAN, "-o", "{out}/t.csv", "--maps", "{out}/maps", "--scene", "{tmp}/no.json"],
     "no.json"),
    (["project", "{map}", "-o", "{out}/m.yaml", "--z-min", "1", "--z-max", "0.5"],
     "z_max (0.5) must be greater than z_min (1.0)"),
    (["project", "{map}", "-o", "{out}/m.yaml", "--max-cells", "10"],
     "more than --max-cells 10 (about 20 bytes a cell); choose a coarser --resolution, "
     "--bounds or a larger --max-cells"),
    (["project", "{map}", "-o", "{out}/m.yaml", "--resolution", "0.15"], "whole multiple"),
    (["export", "{map}", "-o", "{out}/e.ply", "--expand", "--max-voxels", "1"],
     "more than --max-voxels 1"),
    (["merge", "{map}", "-o", "{out}/m.bt"], "merge needs at least two maps"),
    (["view", "{map}", "--png", "{out}/v.png", "--poses", "{tmp}/none.npy"],
     "none.npy: no such poses file"),
    (["demo", "-o", "{out}/demo", "--poses", "{tmp}/none.txt"], "none.txt: no such poses file"),
    (["demo", "-o", "{out}/demo", "--scene", "{tmp}/none.json"], "none.json"),
    (["simulate", "corridor", "-o", "{out}/sim", "--bag", "{map}"], "m.bt: exists already"),
    (["simulate", "corridor", "-o", "{out}/sim", "--dropout", "1.5"], "--dropout must lie"),
    (["evaluate", "{map}", "--scene", "kinect_laser_room", "--reference", "nope", "--plots",
      "{out}/plots"], "--reference 'nope' is none of the maps (m)"),
    (["evaluate", "{map}", "--scene", "kinect_laser_room", "--pose", "0", "0", "nan", "0",
      "--plots", "{out}/plots"], "--pose must be 4 finite numbers"),
    (["info", "{map}", "--free"],
     "info: unrecognized arguments: --free (see 'octofuse info --help')"),
]


@pytest.mark.parametrize("args, words", CASES, ids=[" ".join(map(str, c[0][:1] + c[0][-2:]))
                                                     for c in CASES])
def test_argument_errors_leave_nothing_behind(capsys, tmp_path, args, words):
    """Every command checks its arguments before anything is written: exit 2, one line,
    and no file or folder appears."""
    small_map(tmp_path / "m.bt")
    before = sorted(tmp_path.rglob("*"))
    code, out, err = run_cli(capsys, [str(a).format(tmp=tmp_path, map=tmp_path / "m.bt",
                                                    out=tmp_path / "out") for a in args])
    assert code == 2, (out, err)
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("octofuse: error: "), err
    assert words in lines[0]
    assert sorted(tmp_path.rglob("*")) == before


def test_frontiers_writes_after_every_check(capsys, tmp_path):
    small_map(tmp_path / "m.bt")
    code, out, err = run_cli(capsys, ["frontiers", tmp_path / "m.bt", "-o", tmp_path / "f.ply",
                                      "--min", "-1", "-1", "0", "--max", "2", "2", "1",
                                      "--from", "0", "0", "0.3"])
    assert code == 0, err
    assert (tmp_path / "f.ply").is_file() and "look next: yaw" in out


def test_a_config_file_naming_an_unknown_preset_is_refused(capsys, tmp_path):
    (tmp_path / "run.yaml").write_text(f"camera: nosuchcam\ninputs: [{SCAN}]\n")
    code, _, err = run_cli(capsys, ["convert", "--config", tmp_path / "run.yaml", "-o",
                                    tmp_path / "m.bt"])
    assert code == 2 and "unknown camera preset 'nosuchcam'; known: kinect_v1" in err
    assert not (tmp_path / "m.bt").exists()
    # presets are matched as the sensors module matches them (case, dashes)
    code, out, err = run_cli(capsys, ["convert", SCAN, "-o", tmp_path / "m.bt", "--laser",
                                      "URG-04LX"])
    assert code == 0, err
    assert "laser: urg_04lx" in (tmp_path / "m.bt.yaml").read_text()


def test_help_says_each_default_once():
    parser = build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    twice = []
    for name, sub in commands.choices.items():
        text = " ".join(sub.format_help().split())
        for action in sub._actions:
            if action.default in (None, False, argparse.SUPPRESS) or not action.help:
                continue
            shown = sub._get_formatter()._get_help_string(action) % vars(action)
            if shown.lower().count("default") > 1 or re.search(
                    rf"\({re.escape(str(action.default))}\).*\(default", shown):
                twice.append(f"{name} {action.dest}: {shown}")
        assert "(10000000) (default" not in text
    assert twice == []


def test_open_input_of_an_npz_is_described_as_the_readme_shows():
    from octofuse.datasets import open_input
    frames = open_input(EXAMPLES / "kinect_sequence.npz")
    assert len(frames) == 3 and frames.notes == []
    assert frames.camera == frames[0].camera and frames.camera.width == 160
    assert frames.scanner is None
    scans = open_input(EXAMPLES / "urg_sequence.npz")
    assert scans.camera is None and scans.scanner.name == "urg_04lx"
    cloud = open_input(EXAMPLES / "room_cloud.ply")
    assert cloud.camera is None and cloud.notes == []
    readme = (ROOT / "README.md").read_text()
    assert "print(frames.camera, frames.notes)" in readme


def test_readme_fps_of_the_projective_path_matches_its_speed_section():
    readme = (ROOT / "README.md").read_text()
    low, high = map(int, re.search(r"projective fast path maps 640x480 frames at (\d+)–(\d+) fps",
                                   readme).groups())
    speed = readme[readme.index("## Speed"):]
    tum = re.search(r"(\d+)–(\d+) fps on the real TUM sequence and (\d+) fps on the synthetic", speed)
    figures = [int(v) for v in tum.groups()]
    assert (low, high) == (min(figures), max(figures))


# -- missing extras -----------------------------------------------------------------------
def test_a_missing_scipy_names_the_sensor_models_extra(without):
    without("scipy")
    from octofuse.eval import learned_fusion, point_grids, sensor_models  # import fine
    from octofuse.grid2d import Grid
    like = Grid.from_probability("g", np.zeros((4, 4)), 0.1, (0.0, 0.0))
    calls = [lambda: point_grids.posterior_grid(np.zeros((1, 2)), np.ones(1), like),
             lambda: point_grids.fuse_points(np.zeros((1, 3)), np.ones(1), np.zeros((1, 3)),
                                             np.ones(1)),
             lambda: sensor_models.fit_learned({"range": np.ones(10)}, np.ones(10), np.ones(10)),
             lambda: learned_fusion.run_sensor_model_experiment()]
    for call in calls:
        with pytest.raises(MissingExtraError, match=r"needs scipy: pip install "
                                                    r"'octofuse\[sensor-models\]'$"):
            call()


def test_demo_names_every_missing_extra_at_once(without, capsys, tmp_path):
    without("open3d", "matplotlib", "scipy")
    code, out, err = run_cli(capsys, ["demo", "-o", tmp_path / "demo", "--sensor-models"])
    assert code == 2 and err.splitlines() == [
        "octofuse: error: the demo needs open3d-cpu (the simulator), matplotlib (the figures; "
        "or pass --no-plots) and scipy (--sensor-models): pip install "
        "'octofuse[sim,plots,sensor-models]'"]
    assert not (tmp_path / "demo").exists()
    code, out, err = run_cli(capsys, ["demo", "-o", tmp_path / "demo", "--no-plots"])
    assert err.splitlines() == ["octofuse: error: the demo needs open3d-cpu (the simulator): "
                                "pip install 'octofuse[sim]'"]


# -- the up axis ----------------------------------------------------------------------------
def test_up_rotation_turns_each_axis_upright():
    from octofuse.poses import UP_AXES, nearest_axis, up_rotation, world_up
    for up in UP_AXES:
        r = up_rotation(up)
        e = np.zeros(3)
        e["xyz".index(up[-1])] = -1.0 if up.startswith("-") else 1.0
        np.testing.assert_array_equal(r @ e, [0.0, 0.0, 1.0])
        assert np.linalg.det(r) == 1.0 and nearest_axis(e) == up
    np.testing.assert_array_equal(up_rotation("-y"), [[0, 0, 1], [-1, 0, 0], [0, -1, 0]])
    # cameras (optical frames, y down) level in a y-down world: up is -y
    yaw = [np.array([[np.cos(a), 0, np.sin(a), 0], [0, 1, 0, 0], [-np.sin(a), 0, np.cos(a), 0],
                     [0, 0, 0, 1]]) for a in (0.0, 1.0, 2.5)]
    vector, agreement = world_up(yaw, optical=True)
    np.testing.assert_allclose(vector, [0, -1, 0], atol=1e-12)
    assert agreement == pytest.approx(1.0) and nearest_axis(vector) == "-y"
    vector, _ = world_up(yaw, optical=False)  # the same poses as laser frames: z up... of y
    assert nearest_axis(vector) != "-y"


def seven_scenes_map(tmp_path, capsys):
    """A 7-Scenes-style sequence (the world is the first camera's frame: y down) of a floor
    seen by level cameras, converted: the map and its config."""
    from PIL import Image
    seq = tmp_path / "chess" / "seq-01"
    seq.mkdir(parents=True)
    rows = (np.arange(480)[:, None] - 240.0 + np.zeros((1, 640))) / 585.0  # 7-Scenes' fy, cy
    for i, a in enumerate((0.0, 0.4, -0.4)):
        # level cameras 1.2 m above a floor at world y = +1.2 (y down), a wall 3 m ahead
        pose = np.array([[np.cos(a), 0, np.sin(a), 0], [0, 1, 0, 0],
                         [-np.sin(a), 0, np.cos(a), 0], [0, 0, 0, 1]])
        depth = np.where(rows > 0.4, 1.2 / np.maximum(rows, 1e-3), 3.0)
        Image.fromarray((depth * 1000).astype(np.uint16)).save(seq / f"frame-{i:06d}.depth.png")
        np.savetxt(seq / f"frame-{i:06d}.pose.txt", pose)
    code, _, err = run_cli(capsys, ["convert", tmp_path / "chess", "-o", tmp_path / "chess.bt",
                                    "-r", "0.1"])
    assert code == 0, err
    return tmp_path / "chess.bt"


def test_poses_with_another_up_give_one_warning_naming_the_flag(capsys, tmp_path):
    from octofuse.grid2d import Grid, project
    bt = seven_scenes_map(tmp_path, capsys)
    code, out, err = run_cli(capsys, ["project", bt, "-o", tmp_path / "sideways.yaml"])
    assert code == 0, err
    warnings = [line for line in err.splitlines() if "--up" in line]
    assert warnings == [
        f"octofuse: warning: {bt}: the poses of its inputs ({bt}.yaml) (3 camera frames) say the "
        "world's up is -y, not +z (their mean up vector lies 0 degrees from -y): pass --up -y"]
    # across the world's up the floor is one band: free cells in front of the cameras
    code, out, err = run_cli(capsys, ["project", bt, "-o", tmp_path / "floor.yaml", "--up", "-y",
                                      "--z-min", "-1.5", "--z-max", "0.5"])
    assert code == 0 and "--up" not in err, err
    floor = Grid.load(tmp_path / "floor.yaml")
    np.testing.assert_array_equal(
        floor.state, project(OccupancyMap.load(bt), -1.5, 0.5, up="-y").state)
    assert (floor.state == 1).sum() > 20  # the floor's hits, seen from above
    for command in (["frontiers", bt, "-o", tmp_path / "f.ply", "--min", "-2", "-2", "-1",
                     "--max", "2", "2", "4", "--from", "0", "0", "0"],
                    ["view", bt, "--png", tmp_path / "v.png"]):
        code, out, err = run_cli(capsys, command)
        assert code == 0, err
        assert [line for line in err.splitlines() if "pass --up -y" in line] == [
            warnings[0]], err
    code, out, err = run_cli(capsys, ["view", bt, "--png", tmp_path / "v.png", "--up=-y"])
    assert code == 0 and "--up" not in err


def test_view_turns_the_up_axis_upright():
    from octofuse import viewer
    from octofuse.cli.view import upright
    m = OccupancyMap(0.1)
    m.set_voxels([[0.05, -0.05 - 0.1 * i, 0.05] for i in range(10)], 2.0)  # a pillar along -y
    pose = np.eye(4)
    view = upright(viewer.view_of(m, poses=[pose]), "-y")
    np.testing.assert_allclose(view.z_range, (0.05, 0.95))
    np.testing.assert_allclose(view.occupied_centers[:, :2], np.tile([0.05, -0.05], (10, 1)))
    np.testing.assert_array_equal(view.poses[0][:3, :3], [[0, 0, 1], [-1, 0, 0], [0, -1, 0]])


def test_z_up_inputs_and_unreadable_configs_give_no_warning(capsys, tmp_path):
    inputs = [EXAMPLES / n for n in ("kinect_sequence.npz", "urg_sequence.npz", "room_cloud.ply")]
    code, _, err = run_cli(capsys, ["convert", *inputs, "-o", tmp_path / "m.bt"])
    assert code == 0, err
    code, _, err = run_cli(capsys, ["project", tmp_path / "m.bt", "-o", tmp_path / "m.yaml"])
    assert code == 0 and err == "", err
    # a config naming inputs gone or corrupt says nothing
    (tmp_path / "bad.npz").write_bytes(b"PK\x03\x04 not a zip")
    (tmp_path / "m.bt.yaml").write_text(f"inputs: [{tmp_path}/bad.npz, {tmp_path}/gone.npz]\n")
    code, _, err = run_cli(capsys, ["project", tmp_path / "m.bt", "-o", tmp_path / "m.yaml"])
    assert code == 0 and err == "", err
    (tmp_path / "m.bt.yaml").write_text("inputs: [: not yaml\n")
    code, _, err = run_cli(capsys, ["view", tmp_path / "m.bt", "--png", tmp_path / "v.png"])
    assert code == 0 and err == "", err
