"""Inputs that cannot run away: YAML without anchors and aliases (a few hundred bytes no
longer expand into gigabytes), error lines of at most 300 characters, intrinsics that
cannot describe their images refused, depth frames whose work is estimated before they
are inserted, and laser logs that are not regular files said so."""

import math
import os
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT
from octofuse.captures import CaptureError, DepthFrame
from octofuse.cli import main
from octofuse.config import MappingConfig
from octofuse.datasets import open_input
from octofuse.datasets.depth_folder import MAX_FIELD_OF_VIEW_DEG, check_intrinsics
from octofuse.io import safe_yaml
from octofuse.io.safe_yaml import YamlError, parse_yaml, read_yaml
from octofuse.pipeline import InputError, build_map, depth_frame_steps
from octofuse.sensors import DepthCamera

EXAMPLES = ROOT / "data" / "examples"


def cli(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def laughs(levels: int = 9) -> str:
    """The billion laughs: each level an anchored list of ten aliases of the one before."""
    lines = ['a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for prev, name in zip("abcdefghij", "bcdefghijk"[:levels - 1]):
        lines.append(f"{name}: &{name} [" + ",".join([f"*{prev}"] * 10) + "]")
    return "\n".join(lines) + f"\ninputs: *{'abcdefghij'[levels - 1]}\n"


# -- YAML ----------------------------------------------------------------------------------

def test_a_billion_laughs_config_is_refused_at_once(tmp_path, capsys):
    path = tmp_path / "laughs.yaml"
    path.write_text(laughs())
    assert 350 < path.stat().st_size < 450  # 10^9 strings once expanded
    start = time.perf_counter()
    code, _, err = cli(capsys, "convert", "--config", path, "-o", tmp_path / "m.bt")
    assert time.perf_counter() - start < 1.0
    assert code == 2
    assert err.splitlines() == [f"octofuse: error: {path}: line 1: an anchor (&a): anchors "
                                "and aliases are not accepted"]
    assert not (tmp_path / "m.bt").exists()


def test_an_alias_without_an_anchor_of_its_own_line_is_refused_where_it_stands():
    with pytest.raises(YamlError, match=r"run.yaml: line 2: an anchor \(&r\)"):
        parse_yaml("inputs: []\nresolution: &r 0.1\nclamp_min: 0.2\n", "run.yaml")
    # an alias of an undefined anchor is not YAML either
    with pytest.raises(YamlError, match=r"run.yaml: line 1: an alias \(\*r\)"):
        parse_yaml("resolution: *r\n", "run.yaml")
    assert parse_yaml("a: [1, {b: 2}]\n", "x") == {"a": [1, {"b": 2}]}


def test_yaml_nesting_and_size_are_bounded(tmp_path, monkeypatch):
    deep = "[" * (safe_yaml.MAX_DEPTH + 1) + "]" * (safe_yaml.MAX_DEPTH + 1)
    with pytest.raises(YamlError, match=r"deep.yaml: line 1: nested more than 64 deep"):
        parse_yaml(deep, "deep.yaml")
    assert parse_yaml("[" * 64 + "]" * 64, "ok") is not None
    big = tmp_path / "big.yaml"
    big.write_text("inputs: []\n" + "# padding\n" * 20)
    monkeypatch.setattr(safe_yaml, "MAX_YAML_BYTES", 100)
    with pytest.raises(YamlError, match=r"big.yaml: 211 bytes, more than a YAML file octofuse "
                                        r"reads \(100 bytes\)"):
        read_yaml(big)
    with pytest.raises(YamlError, match="/dev/zero: is not a regular file"):
        MappingConfig.load("/dev/zero")
    with pytest.raises(YamlError, match="is a folder"):
        MappingConfig.load(tmp_path)


def test_every_yaml_reader_refuses_aliases(tmp_path, capsys):
    from octofuse.datasets.depth_folder import read_intrinsics
    from octofuse.grid2d import Grid

    k = tmp_path / "intrinsics.yaml"
    k.write_text("f: &f 525\nfx: *f\nfy: *f\ncx: 319.5\ncy: 239.5\n")
    with pytest.raises(CaptureError, match=r"intrinsics.yaml: line 1: an anchor \(&f\)"):
        read_intrinsics(k)
    grid = tmp_path / "map.yaml"
    grid.write_text("image: map.pgm\nresolution: &r 0.05\norigin: [0, 0, 0]\n")
    with pytest.raises(YamlError, match=r"map.yaml: line 2: an anchor \(&r\)"):
        Grid.load(grid)
    # a map's config with aliases: info still prints the map, and says the config is not read
    assert cli(capsys, "convert", EXAMPLES / "urg_scan.npz", "-o", tmp_path / "m.bt")[0] == 0
    (tmp_path / "m.bt.yaml").write_text(laughs(3))
    code, out, err = cli(capsys, "info", tmp_path / "m.bt")
    assert code == 0 and "m.bt.yaml (not readable YAML): 0 input(s)" in out


def test_error_lines_are_one_line_of_at_most_300_characters_naming_the_file(tmp_path, capsys):
    long_list = tmp_path / "long.yaml"
    long_list.write_text("intrinsics: [" + ", ".join(["1"] * 20000) + "]\n")
    code, _, err = cli(capsys, "convert", "--config", long_list, "-o", tmp_path / "m.bt")
    [line] = err.splitlines()
    assert code == 2 and len(line) <= 300
    assert line.startswith(f"octofuse: error: {long_list}: sensors.intrinsics must be 4 finite "
                           "numbers, got [1, 1, 1, 1, 1, 1, 1, 1, ...]")
    # the Python error is short too (values are cut where they are shown)
    with pytest.raises(ValueError) as e:
        MappingConfig.load(long_list)
    assert len(str(e.value)) < 200
    # whatever the message, the CLI prints its start (the file) and its end (the reason)
    from octofuse.cli.common import MAX_LINE, fail

    fail("/data/" + "x" * 1000 + ".bt: cannot write (No space left on device)")
    [line] = capsys.readouterr().err.splitlines()
    assert len(line) == MAX_LINE and line.startswith("octofuse: error: /data/xxx")
    assert line.endswith("xxx.bt: cannot write (No space left on device)")


# -- intrinsics ----------------------------------------------------------------------------

def depth_folder(root: Path, intrinsics_text: str, frames: int = 2) -> Path:
    from PIL import Image

    (root / "depth").mkdir(parents=True)
    for i in range(frames):
        Image.fromarray(np.full((480, 640), 2000, np.uint16)).save(root / "depth" / f"{i}.png")
    (root / "poses.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1\n" * frames)
    (root / "intrinsics.txt").write_text(intrinsics_text)
    return root


IDENTITY_4X4 = "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n"


def test_a_4x4_identity_read_as_a_camera_matrix_is_refused_naming_the_file(tmp_path, capsys):
    rec = depth_folder(tmp_path / "rec", IDENTITY_4X4)
    with pytest.raises(CaptureError, match=r"rec/intrinsics.txt: fx 1 puts the image's edge "
                                           r"89.9° off the optical axis"):
        open_input(rec)
    start = time.perf_counter()
    code, _, err = cli(capsys, "convert", rec, "-o", tmp_path / "m.bt")
    assert time.perf_counter() - start < 2.0
    assert code == 2
    assert err.splitlines() == [
        "octofuse: error: rec/intrinsics.txt: fx 1 puts the image's edge 89.9° off the "
        "optical axis (a field of view above 160°: not the camera's intrinsics in pixels?); "
        "--force-intrinsics inserts with them anyway"]
    # forced, the frame's work estimate stops it before any insertion
    start = time.perf_counter()
    code, _, err = cli(capsys, "convert", rec, "--force-intrinsics", "-o", tmp_path / "m.bt")
    assert time.perf_counter() - start < 2.0
    assert code == 2
    assert err.splitlines()[-1] == (
        f"octofuse: error: {rec}: frame 1: ~5.3e+09 voxel steps (rays over resolution 0.05), "
        "above insertion.max_frame_steps 5e+08: check the intrinsics (fx 1, fy 1), or take a "
        "pixel stride, a shorter max range or a coarser resolution")
    assert not (tmp_path / "m.bt").exists()


def test_the_field_of_view_bound_and_the_principal_point(tmp_path):
    # 80° off the axis at the edge: fx = 320 / tan(80°) = 56.42 for a 640-pixel image
    edge = 320 / math.tan(math.radians(MAX_FIELD_OF_VIEW_DEG / 2))
    check_intrinsics(edge + 0.05, 500, 319.5, 239.5, 640, 480, "cam")
    with pytest.raises(CaptureError, match=r"cam: fx 56.3746 puts the image's edge 80.0°"):
        check_intrinsics(edge - 0.05, 500, 319.5, 239.5, 640, 480, "cam")
    with pytest.raises(CaptureError, match=r"cam: cy 481 lies outside the 640x480 image "
                                           r"\(0..480\)"):
        check_intrinsics(525, 525, 319.5, 481, 640, 480, "cam")
    with pytest.raises(CaptureError, match=r"cam: cx -1 lies outside"):
        check_intrinsics(525, 525, -1, 240, 640, 480, "cam")
    rec = depth_folder(tmp_path / "rec", "525 525 319.5 239.5\n", frames=1)
    assert open_input(rec).camera.fx == 525
    with pytest.raises(CaptureError, match=r"rec: the given intrinsics: cx 700 lies outside"):
        open_input(rec, intrinsics=[525, 525, 700, 240])
    forced = open_input(rec, intrinsics=[525, 525, 700, 240], force_intrinsics=True)
    assert forced.camera.cx == 700
    config = MappingConfig.from_dict({"force_intrinsics": True, "inputs": [str(rec)]})
    assert config.dataloader_options()["force_intrinsics"] is True


# -- a depth frame's work ------------------------------------------------------------------

def summed_rays(depth_m, camera, resolution, max_range, stride=1):
    """Each pixel's ray, one by one: depth z (cut at max_range) times its length per metre."""
    total = 0.0
    for v in range(0, depth_m.shape[0], stride):
        for u in range(0, depth_m.shape[1], stride):
            z = depth_m[v, u]
            if not (np.isfinite(z) and z > 0 and z >= camera.min_range):
                continue
            x, y = (u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy
            total += min(z, max_range) * math.sqrt(1 + x * x + y * y)
    return total / resolution


def test_the_frame_work_estimate_sums_each_pixels_ray():
    camera = DepthCamera("c", 8, 6, 4.0, 5.0, 3.5, 2.5, min_range=0.2, max_range=3.0,
                         depth_scale=1000.0)
    rng = np.random.default_rng(3)
    depth = rng.integers(0, 5000, size=(6, 8)).astype(np.uint16)
    depth[0, 0], depth[1, 1] = 0, 100  # no return, below the min range
    frame = DepthFrame(depth, camera, np.eye(4))
    for stride in (1, 2, 3):
        steps = depth_frame_steps(frame, 0.05, 3.0, stride)
        assert steps == pytest.approx(summed_rays(depth / 1000.0, camera, 0.05, 3.0, stride))
    # below the bound, the cheap upper estimate (every ray as long as the longest)
    upper = depth_frame_steps(frame, 0.05, 3.0, bound=1e12)
    corner = math.sqrt(1 + (4.0 / 4.0) ** 2 + (3.0 / 5.0) ** 2)
    assert upper == pytest.approx(48 * 3.0 * corner / 0.05)
    assert upper >= depth_frame_steps(frame, 0.05, 3.0)


def test_a_frame_above_max_frame_steps_is_refused_before_insertion():
    npz = EXAMPLES / "kinect_frame.npz"
    [frame] = open_input(npz)
    steps = depth_frame_steps(frame, 0.05, frame.camera.max_range)
    assert steps == pytest.approx(972404.19)  # 640x480 pixels' rays over 5 cm
    ok = build_map(MappingConfig(resolution=0.05, inputs=[str(npz)],
                                 max_frame_steps=math.ceil(steps)))
    assert ok.frames == 1 and ok.hits > 0
    with pytest.raises(InputError, match=r"kinect_frame.npz: frame 1: ~.* voxel steps \(rays "
                                         r"over resolution 0.05\), above "
                                         r"insertion.max_frame_steps 9.7e\+05: "):
        build_map(MappingConfig(resolution=0.05, inputs=[str(npz)],
                                max_frame_steps=math.floor(steps) - 1))
    with pytest.raises(ValueError, match="max_frame_steps must be a whole number >= 1"):
        MappingConfig(max_frame_steps=0)


@pytest.mark.parametrize("example, max_range, sensor", [
    ("kinect_frame.npz", "0.3", "kinect_v1_160x120's min range 0.6"),
    ("urg_scan.npz", "0.03", "urg_04lx's min range 0.06"),
])
def test_a_max_range_below_the_sensors_min_range_is_named_by_its_section(
        capsys, tmp_path, example, max_range, sensor):
    npz = EXAMPLES / example
    words = f"{npz}: frame 1: sensors.max_range {max_range} is not above {sensor}"
    with pytest.raises(InputError) as e:
        build_map(MappingConfig(inputs=[str(npz)], max_range=float(max_range)))
    assert str(e.value) == words
    code, _, err = cli(capsys, "convert", npz, "-o", tmp_path / "m.bt", "--max-range", max_range)
    assert code == 2 and err.splitlines() == [f"octofuse: error: {words}"]
    assert list(tmp_path.iterdir()) == []


# -- laser logs ----------------------------------------------------------------------------

@pytest.mark.parametrize("loader, what", [("hokuyo", "laser log"), ("carmen", "CARMEN log")])
def test_a_laser_log_that_is_not_a_regular_file_says_so(tmp_path, capsys, loader, what):
    code, _, err = cli(capsys, "convert", "/dev/zero", "--dataloader", loader,
                       "-o", tmp_path / "m.bt")
    assert code == 2 and err.splitlines() == [
        f"octofuse: error: /dev/zero: exists but is not a regular file (a {what} is one)"]
    code, _, err = cli(capsys, "convert", tmp_path, "--dataloader", loader,
                       "-o", tmp_path / "m.bt")
    assert code == 2 and err.splitlines() == [
        f"octofuse: error: {tmp_path}: is a folder, not a {what}"]
    if os.path.exists("/nonexistent.dat"):
        pytest.skip("/nonexistent.dat exists")
    code, _, err = cli(capsys, "convert", "/nonexistent.dat", "--dataloader", loader,
                       "-o", tmp_path / "m.bt")
    assert code == 2 and "no such" in err
