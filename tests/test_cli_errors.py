"""The CLI's promise: every user error is one line ``octofuse: error: ...`` and exit code 2
(argparse's errors too), OS errors in words, no traceback; every option has help."""

import argparse
import subprocess
import sys

import numpy as np
import pytest

from conftest import OCTOFUSE, ROOT
from octofuse.cli import build_parser, main

EXAMPLES = ROOT / "data" / "examples"
SCAN = EXAMPLES / "urg_scan.npz"


def error_line(capsys, *args) -> str:
    """Runs the CLI in-process; asserts exit 2 and one stderr line, returns it."""
    try:
        code = main([str(a) for a in args])
    except SystemExit as e:  # argparse's errors exit from parse_args
        code = e.code
    out, err = capsys.readouterr()
    assert code == 2, (code, out, err)
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("octofuse: error: "), err
    return lines[0]


def test_argparse_errors_are_one_line_without_usage():
    p = subprocess.run(OCTOFUSE + ["convert", "x.npz"], capture_output=True, text=True)
    assert p.returncode == 2 and p.stdout == ""
    assert p.stderr.splitlines() == [
        "octofuse: error: convert: the following arguments are required: -o/--output "
        "(see 'octofuse convert --help')"]


@pytest.mark.parametrize("args, words", [
    (["frobnicate"], "invalid choice: 'frobnicate'"),
    ([], "required: COMMAND"),
    (["convert", SCAN, "-o", "o.bt", "-r", "abc"], "-r/--resolution: not a number: 'abc'"),
    (["convert", SCAN, "-o", "o.bt", "-r", "-1"], "must be > 0"),
    (["convert", SCAN, "-o", "o.bt", "--prob-hit", "1.5"], "--prob-hit: must lie in (0, 1)"),
    (["convert", SCAN, "-o", "o.bt", "--camera-model", "fast"], "expected HIT,MISS or one of"),
    (["demo", "--frames-per-pose", "0"], "must be >= 1"),
    (["info"], "required: MAP"),
    (["view", "m.bt", "--bogus"], "unrecognized arguments: --bogus"),
])
def test_bad_options(capsys, args, words):
    assert words in error_line(capsys, *args)


def test_help_is_unchanged_and_every_option_has_help_and_default(capsys):
    with pytest.raises(SystemExit) as e:
        main(["convert", "--help"])
    assert e.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert text.startswith("usage: octofuse convert") and "default 0.05" in text
    assert "(0.1192)" in text and "xtion_paper (0.95,0.4)" in text
    parser = build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    missing = [f"{name} {a.dest}" for name, sub in commands.choices.items() for a in sub._actions
               if not isinstance(a, argparse._HelpAction) and not a.help]
    assert missing == []
    demo = " ".join(commands.choices["demo"].format_help().split())  # unwrapped
    for words in ("kinect_laser_room, xtion_lab, corridor", "(default: 0)", "seed"):
        assert words in demo
    assert "xtion+patrolbot" in " ".join(commands.choices["simulate"].format_help().split())


def test_os_errors_in_words(capsys, tmp_path):
    (tmp_path / "folder.bt").mkdir()
    assert error_line(capsys, "convert", SCAN, "-o", tmp_path / "folder.bt").endswith(
        "folder.bt: output exists and is a folder")
    assert error_line(capsys, "convert", SCAN, "-o", "/proc/map.bt").endswith(
        "/proc/map.bt: cannot write into /proc")
    assert error_line(capsys, "simulate", "corridor", "-o", "/proc/x/sim").endswith(
        "cannot write into /proc")
    (tmp_path / "file").write_text("x")
    assert error_line(capsys, "demo", "-o", tmp_path / "file").endswith(
        "output exists and is a file, not a folder")
    assert error_line(capsys, "convert", SCAN, "-o", tmp_path / "file" / "m.bt").endswith(
        "file is not a folder")
    assert [p.name for p in tmp_path.iterdir()] != [] and not list(tmp_path.glob(".octofuse*"))


def test_text_file_named_npz(capsys, tmp_path):
    (tmp_path / "notes.npz").write_text("these are my notes\n")
    line = error_line(capsys, "convert", tmp_path / "notes.npz", "-o", tmp_path / "m.bt")
    assert line.endswith("notes.npz: not an .npz (zip) file") and "pickle" not in line


def test_missing_map_file(capsys, tmp_path):
    for args in (["info"], ["export", "-o", tmp_path / "e.ply"], ["view", "--png", tmp_path / "v.png"]):
        line = error_line(capsys, args[0], tmp_path / "nope.bt", *args[1:])
        assert line.endswith("nope.bt: no such map file")


@pytest.mark.parametrize("option, words", [
    (["--prob-hit", "0.5"], "--prob-hit: hit 0.5 <= 0.5: hits never raise a voxel's occupancy"),
    (["--prob-miss", "0.5"], "--prob-miss: miss 0.5 >= 0.5: misses never lower a voxel's "
                             "occupancy"),
    (["--laser-model", "0.3,0.4"], "the model is inverted"),
    (["--camera-model", "0.7,0.6"], "--camera-model: miss 0.6 >= 0.5"),
])
def test_models_that_cannot_mark_anything_are_refused(capsys, tmp_path, option, words):
    line = error_line(capsys, "convert", SCAN, "-o", tmp_path / "m.bt", *option)
    assert words in line and "--allow-uninformative-model" in line
    assert not (tmp_path / "m.bt").exists()


def test_uninformative_model_on_request(capsys, tmp_path):
    assert main(["convert", str(SCAN), "-o", str(tmp_path / "m.ot"), "--prob-hit", "0.5",
                 "--allow-uninformative-model", "--json"]) == 0
    from octofuse import OccupancyMap
    m = OccupancyMap.load(tmp_path / "m.ot")
    centers, _ = m.occupied_voxels()
    assert len(centers) > 0 and np.all(m.occupancy(centers) == 0.5)  # hits added nothing


def test_demo_on_a_mesh_without_trajectory(capsys, tmp_path):
    mesh = tmp_path / "room.ply"  # a triangle mesh is a scene, without trajectories
    mesh.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                    "property float z\nelement face 1\nproperty list uchar int vertex_indices\n"
                    "end_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    line = error_line(capsys, "demo", "--scene", mesh, "-o", tmp_path / "d")
    assert "has no trajectory" in line and "--poses" in line


def test_scan_with_other_beam_count_names_both():
    from octofuse import OccupancyMap
    from octofuse.sensors import URG_04LX
    with pytest.raises(ValueError, match="the scan has 100 beams, but scanner 'urg_04lx' has 682"):
        OccupancyMap(0.1).insert_scan(np.ones(100), scanner=URG_04LX, pose=np.eye(4))


def test_internal_errors_are_one_line_too(capsys, monkeypatch):
    from octofuse.cli import info

    def broken(args):
        raise RuntimeError("something broke")
    monkeypatch.setattr(info, "run", broken)
    assert main(["info", "x.bt"]) == 1
    err = capsys.readouterr().err
    assert err.splitlines() == ["octofuse: internal error: RuntimeError: something broke "
                                "(please report it; OCTOFUSE_TRACEBACK=1 shows where)"]


def test_no_traceback_from_the_process(tmp_path):
    p = subprocess.run([sys.executable, "-m", "octofuse.cli", "demo", "--scene", "atlantis",
                        "-o", str(tmp_path / "d")], capture_output=True, text=True)
    assert p.returncode == 2 and "Traceback" not in p.stderr and len(p.stderr.splitlines()) == 1


@pytest.mark.parametrize("command, output", [("convert", "m.bt"), ("sweep", "t.csv")])
def test_options_are_taken_by_their_whole_names_only(capsys, tmp_path, command, output):
    # argparse's abbreviations read --range as --range-mode (and refused 3 as its choice) and
    # --res as --resolution; convert never had a --range (frontiers' former --max-range)
    for option, value in (("--range", "3"), ("--res", "0.1"), ("--max", "3")):
        line = error_line(capsys, command, SCAN, "-o", tmp_path / output, option, value)
        assert line == (f"octofuse: error: {command}: unrecognized arguments: {option} {value} "
                        f"(see 'octofuse {command} --help')")
    assert list(tmp_path.iterdir()) == []
