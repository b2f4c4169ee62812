"""The octofuse command line, run as the installed entry point in a subprocess."""

import json
import shutil
import subprocess

import numpy as np

from conftest import OCTOFUSE, ROOT, TUM_DIR, URG_LOG, needs_tum, needs_urg
from octofuse import OccupancyMap

EXAMPLES = ROOT / "data" / "examples"


def run(*args, check_exit=0):
    p = subprocess.run(OCTOFUSE + [str(a) for a in args], capture_output=True, text=True, timeout=300)
    assert p.returncode == check_exit, (p.returncode, p.stdout, p.stderr)
    return p


def test_version_and_help():
    assert run("--version").stdout.startswith("octofuse ")
    for cmd in ("convert", "info", "export"):
        assert "usage" in run(cmd, "--help").stdout


def test_convert_every_example_into_one_tree(tmp_path):
    out = tmp_path / "all.bt"
    inputs = sorted(EXAMPLES.glob("*.npz")) + [EXAMPLES / "room_cloud.ply",
                                               EXAMPLES / "corridor_scans.log"]
    p = run("convert", *inputs, "-o", out, "-r", "0.1", "--json")
    summary = json.loads(p.stdout)
    assert summary["frames"] == 1 + 3 + 1 + 3 + 1 + 1 + 5
    assert summary["file_bytes"] == out.stat().st_size and summary["occupied_leaves"] > 0
    m = OccupancyMap.load(out)  # the .bt is the max-likelihood, pruned tree
    info = json.loads(run("info", out, "--json").stdout)
    assert info["nodes"] == m.stats.nodes == summary["nodes"]  # convert counts the file too


def test_convert_equals_the_api(tmp_path):
    out = tmp_path / "seq.ot"
    run("convert", EXAMPLES / "urg_sequence.npz", "-o", out, "-r", "0.05",
        "--laser-model", "xtion_paper")
    from octofuse.datasets.registry import open_input
    m = OccupancyMap(0.05)
    for scan in open_input(EXAMPLES / "urg_sequence.npz"):
        scan.insert_into(m, prob_hit=0.95, prob_miss=0.40)
    assert out.read_bytes() == m.to_bytes("ot")


def test_frame_stride_and_limit(tmp_path):
    p = run("convert", EXAMPLES / "urg_sequence.npz", "-o", tmp_path / "a.bt", "--every", "2",
            "--json")
    assert json.loads(p.stdout)["frames"] == 2
    p = run("convert", EXAMPLES / "urg_sequence.npz", "-o", tmp_path / "a.bt", "--limit", "1",
            "--json")
    assert json.loads(p.stdout)["frames"] == 1


def test_export_ply_opens_in_open3d(tmp_path):
    run("convert", EXAMPLES / "kinect_frame.npz", "-o", tmp_path / "k.bt", "-r", "0.1")
    run("export", tmp_path / "k.bt", "-o", tmp_path / "k.ply")
    from octofuse.io.ply import read_points
    pts = read_points(tmp_path / "k.ply")
    m = OccupancyMap.load(tmp_path / "k.bt")
    assert len(pts) == m.stats.occupied_leaves
    assert np.all(m.classify(pts) == 1)


@needs_tum
def test_convert_tum_frames_and_octomap_tools_open_the_result(tmp_path):
    out = tmp_path / "tum.bt"
    p = run("convert", TUM_DIR, "-o", out, "-r", "0.05", "--limit", "3", "--json")
    s = json.loads(p.stdout)
    assert s["frames"] == 3 and s["occupied_leaves"] > 1000
    if shutil.which("convert_octree"):
        subprocess.run(["convert_octree", str(out), str(tmp_path / "tum.ot")], check=True,
                       capture_output=True)
        theirs = OccupancyMap.load(tmp_path / "tum.ot")
        assert theirs.to_bytes("bt") == out.read_bytes()


@needs_urg
def test_convert_hokuyo_log(tmp_path):
    p = run("convert", URG_LOG, "-o", tmp_path / "urg.bt", "-r", "0.05", "--json")
    s = json.loads(p.stdout)
    assert s["frames"] == 641 and s["occupied_leaves"] > 1000


def error(tmp_path, *args):
    p = run(*args, check_exit=2)
    assert "Traceback" not in p.stderr
    return p.stderr.strip()


def test_user_errors_exit_2_with_one_line_and_no_output(tmp_path):
    out = tmp_path / "o.bt"
    assert "missing.npz" in error(tmp_path, "convert", tmp_path / "missing.npz", "-o", out)
    (tmp_path / "x.xyz").write_text("1 2 3\n")
    assert "no dataloader recognises" in error(tmp_path, "convert", tmp_path / "x.xyz", "-o", out)
    cut = tmp_path / "cut.npz"
    data = (EXAMPLES / "kinect_frame.npz").read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    assert "cut.npz" in error(tmp_path, "convert", cut, "-o", out)
    assert "unknown output format" in error(tmp_path, "convert", EXAMPLES / "urg_scan.npz",
                                            "-o", tmp_path / "o.png")
    assert "-r" in error(tmp_path, "convert", EXAMPLES / "urg_scan.npz", "-o", out, "-r", "-1")
    assert "hit" in error(tmp_path, "convert", EXAMPLES / "urg_scan.npz", "-o", out,
                          "--prob-hit", "1.5")
    (tmp_path / "bad.bt").write_bytes(b"# Octomap OcTree binary file\nres 0.1\nsize 9\ndata\n\x01")
    assert "bad.bt" in error(tmp_path, "info", tmp_path / "bad.bt")
    assert "bad.bt" in error(tmp_path, "export", tmp_path / "bad.bt", "-o", tmp_path / "e.ply")
    assert not out.exists() and not (tmp_path / "e.ply").exists()
    assert [f.name for f in tmp_path.iterdir() if f.name.startswith(".")] == []


def test_never_overwrites_an_input(tmp_path):
    src = tmp_path / "in.bt"
    run("convert", EXAMPLES / "urg_scan.npz", "-o", src)
    before = src.read_bytes()
    assert "overwrite an input" in error(tmp_path, "convert", EXAMPLES / "urg_scan.npz", src,
                                         "-o", src)
    assert src.read_bytes() == before


def test_simulate_is_deterministic_and_converts(tmp_path):
    from octofuse.io.npz import load_npz
    (tmp_path / "poses.txt").write_text("# x y yaw\n1.413 2.517 0.0\n1.413 2.517 0.3\n")
    for out in ("a", "b"):
        run("simulate", "kinect_laser_room", "--poses", tmp_path / "poses.txt", "-o",
            tmp_path / out, "--seed", "5")
    for name in ("camera", "laser"):
        a, b = load_npz(tmp_path / "a" / f"{name}.npz"), load_npz(tmp_path / "b" / f"{name}.npz")
        assert len(a) == 2
        for x, y in zip(a, b):
            np.testing.assert_array_equal(getattr(x, "depth", getattr(x, "ranges", None)),
                                          getattr(y, "depth", getattr(y, "ranges", None)))
    p = run("convert", tmp_path / "a" / "camera.npz", tmp_path / "a" / "laser.npz", "-o",
            tmp_path / "fused.bt", "--json")
    assert json.loads(p.stdout)["frames"] == 4


def test_simulate_errors(tmp_path):
    assert "no such scene" in error(tmp_path, "simulate", "atlantis", "-o", tmp_path / "s")
    (tmp_path / "p.txt").write_text("1 2\n")
    assert "p.txt" in error(tmp_path, "simulate", "corridor", "--poses", tmp_path / "p.txt",
                            "-o", tmp_path / "s")
    assert "no trajectory" in error(tmp_path, "simulate", "corridor", "--trajectory", "x",
                                    "-o", tmp_path / "s")


def test_demo_writes_trees_report_and_plots(tmp_path):
    p = run("demo", "-o", tmp_path / "demo", "-r", "0.1", "--json")
    report = json.loads(p.stdout)
    assert [m["name"] for m in report["maps"]][:3] == ["camera", "laser", "fused"]
    for name in ("camera", "laser", "fused"):
        assert OccupancyMap.load(tmp_path / "demo" / f"{name}.bt").resolution == 0.1
    for fig in ("slice", "azimuth_coverage", "recall_vs_distance", "occupied_3d", "view_camera",
                "view_laser", "view_fused"):
        assert (tmp_path / "demo" / f"{fig}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads((tmp_path / "demo" / "report.json").read_text()) == report


def test_evaluate_scores_saved_maps(tmp_path):
    run("demo", "-o", tmp_path / "d", "-r", "0.1", "--no-plots")
    maps = [tmp_path / "d" / f"{n}.bt" for n in ("camera", "laser", "fused")]
    p = run("evaluate", *maps, "--scene", "kinect_laser_room", "--json", "--reference", "fused",
            "--plots", tmp_path / "figs")
    rows = {m["name"]: m for m in json.loads(p.stdout)["maps"]}
    demo = {m["name"]: m for m in json.loads((tmp_path / "d" / "report.json").read_text())["maps"]}
    for n in rows:
        assert rows[n]["scores"] == demo[n]["scores"]
    assert (tmp_path / "figs" / "slice.png").is_file()
    other = tmp_path / "coarse.bt"
    OccupancyMap(0.2).save(other)
    assert "resolutions" in error(tmp_path, "evaluate", maps[0], other, "--scene", "corridor")


def test_user_mesh_scene_end_to_end(tmp_path):
    import open3d as o3d
    room = o3d.geometry.TriangleMesh.create_box(3.0, 3.0, 1.5)
    room.translate([-1.487, -1.483, 0.011])
    o3d.io.write_triangle_mesh(str(tmp_path / "room.ply"), room)
    (tmp_path / "poses.txt").write_text("0.013 0.017 0.0\n0.013 0.017 1.57\n")
    run("simulate", tmp_path / "room.ply", "--poses", tmp_path / "poses.txt", "-o", tmp_path / "sim")
    run("convert", tmp_path / "sim" / "camera.npz", tmp_path / "sim" / "laser.npz", "-o",
        tmp_path / "fused.bt", "-r", "0.1")
    run("convert", tmp_path / "sim" / "camera.npz", "-o", tmp_path / "camera.bt", "-r", "0.1")
    p = run("evaluate", tmp_path / "fused.bt", tmp_path / "camera.bt", "--scene",
            tmp_path / "room.ply", "--pose", "0.013", "0.017", "0.3", "0", "--bin-deg", "4", "--json")
    fused, camera = json.loads(p.stdout)["maps"]
    assert fused["scores"]["true_positive"] > camera["scores"]["true_positive"] > 100
    h = fused["fov"]["horizontal"]
    # two laser scans, 90 degrees apart, see the walls all around but behind the rig
    assert h["covered_share"] > 0.8 and h["covered_degrees"] >= 300
    # two 57.8-degree views, each rounded out to whole bins and by voxel centres up to a
    # bin beyond either edge
    assert camera["fov"]["horizontal"]["covered_degrees"] <= 2 * (57.8 + 4 * 4)


def test_progress_bar_on_request(tmp_path):
    p = run("convert", EXAMPLES / "urg_sequence.npz", "-o", tmp_path / "p.bt", "--progress")
    last = p.stderr.strip().split("\r")[-1]
    assert "3/3" in last and "frames/s" in last and "#" * 30 in last
