"""The MappingConfig: its sections, its files (version 2, and version 1 as convert wrote it
before the sections), its keys' one name in the API, the config and the CLI."""

import dataclasses
import shutil
from pathlib import Path

import pytest
import yaml

from conftest import ROOT
from octofuse.cli import build_parser, main
from octofuse.cli.convert import effective_config
from octofuse.config import (SECTION_OF, SECTIONS, InsertionOptions, MapOptions,
                             MappingConfig)

EXAMPLES = ROOT / "data" / "examples"

# a map's config as convert wrote it before the sections (octofuse_config 1), for
# `convert kinect_sequence.npz urg_sequence.npz -r 0.1 --pixel-stride 2 --depth-method
# projective --max-range 3.5 --camera-model 0.7,0.4 --discretize`
V1_SIDECAR = """\
octofuse_config: 1
resolution: 0.1
clamp_min: 0.1192
clamp_max: 0.971
occupancy_threshold: 0.5
allow_uninformative_model: false
color: false
decay: null
prob_hit: null
prob_miss: null
camera_model: [0.7, 0.4]
laser_model: null
max_range: 3.5
range_mode: depth
depth_method: projective
discretize: true
pixel_stride: 2
every: 1
limit: null
threads: 0
max_frame_steps: 500000000
dataloader: npz
camera: null
intrinsics: null
force_intrinsics: false
depth_scale: null
laser: null
laser_pose: null
origin: null
depth_topic: null
camera_info_topic: null
scan_topic: null
cloud_topic: null
pose_topic: null
fixed_frame: null
inputs: [kinect_sequence.npz, urg_sequence.npz]
notes: ['data/examples/kinect_sequence.npz: read by npz: 3 frame(s), camera
    kinect_v1_160x120 (160x120, fx 144.92 fy 144.853 cx 79.5 cy 59.5, 0.6-4 m, 1000
    units per metre)', 'data/examples/urg_sequence.npz: read by npz: 3
    frame(s), scanner urg_04lx (0.06-4 m)']
map_file: {bytes: 2767, sha256: 43926d1f06584828f72d458887886afb753f72587b56de912263181a2493b72c}
"""
OPTIONS = ["-r", "0.1", "--stride", "2", "--method", "projective", "--max-range", "3.5",
           "--camera-model", "0.7,0.4", "--discretize"]


@pytest.fixture
def inputs(tmp_path):
    names = ("kinect_sequence.npz", "urg_sequence.npz")
    for name in names:
        shutil.copy(EXAMPLES / name, tmp_path / name)
    return [str(tmp_path / name) for name in names]


def convert(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    assert code == 0, err
    return err


def test_every_key_has_one_section_and_the_api_names():
    assert list(SECTIONS) == ["map", "sensors", "insertion", "input"]
    keys = [f.name for cls in SECTIONS.values() for f in dataclasses.fields(cls)]
    assert len(keys) == len(set(keys)) == len(SECTION_OF) == 35  # each name in one section
    assert [SECTION_OF[k] for k in ("resolution", "max_range", "stride", "method", "every")] == [
        "map", "sensors", "insertion", "insertion", "input"]
    assert "pixel_stride" not in SECTION_OF and "depth_method" not in SECTION_OF


def test_a_version_1_file_loads_into_the_sections_and_rebuilds_its_map(tmp_path, inputs,
                                                                        capsys):
    old = tmp_path / "old.bt.yaml"
    old.write_text(V1_SIDECAR)
    config = MappingConfig.load(old)
    assert config.insertion == InsertionOptions(method="projective", discretize=True, stride=2)
    assert config.map == MapOptions(resolution=0.1)
    assert (config.sensors.max_range, config.sensors.camera_model) == (3.5, [0.7, 0.4])
    assert [Path(i).resolve() for i in config.input.inputs] == [
        tmp_path / "kinect_sequence.npz", tmp_path / "urg_sequence.npz"]  # beside the file
    assert config.input.dataloader == "npz"
    # the same map as the options it records, given as flags today
    convert(capsys, "convert", "--config", old, "-o", tmp_path / "again.bt")
    convert(capsys, "convert", *inputs, "-o", tmp_path / "flags.bt", *OPTIONS)
    assert (tmp_path / "again.bt").read_bytes() == (tmp_path / "flags.bt").read_bytes()
    # and what is written beside it is version 2, the same config
    again = yaml.safe_load((tmp_path / "again.bt.yaml").read_text())
    assert again["octofuse_config"] == 2 and again["insertion"]["stride"] == 2
    assert MappingConfig.load(tmp_path / "again.bt.yaml") == config


def test_a_version_2_file_round_trips_and_rebuilds_the_same_bytes(tmp_path, inputs, capsys):
    convert(capsys, "convert", *inputs, "-o", tmp_path / "m.bt", *OPTIONS, "--every", "2",
            "--prob-miss", "0.45", "--laser", "urg_04lx")
    text = (tmp_path / "m.bt.yaml").read_text()
    d = yaml.safe_load(text)
    assert list(d) == ["octofuse_config", "map", "sensors", "insertion", "input", "notes",
                       "map_file"]
    assert d["octofuse_config"] == 2
    assert d["insertion"] == {"method": "projective", "discretize": True, "stride": 2,
                              "threads": 0, "max_frame_steps": 500000000}
    assert d["input"]["inputs"] == ["kinect_sequence.npz", "urg_sequence.npz"]  # beside it
    assert "  stride: 2\n" in text and "camera_model: [0.7, 0.4]\n" in text  # blocks; lists
    config = MappingConfig.load(tmp_path / "m.bt.yaml")
    assert (config.sensors.prob_miss, config.sensors.laser, config.input.every) == (
        0.45, "urg_04lx", 2)
    assert MappingConfig.from_dict(config.to_dict()) == config
    config.save(tmp_path / "saved.yaml")
    assert MappingConfig.load(tmp_path / "saved.yaml") == config
    err = convert(capsys, "convert", "--config", tmp_path / "m.bt.yaml", "-o",
                  tmp_path / "again.bt")
    assert "warning" not in err
    assert (tmp_path / "again.bt").read_bytes() == (tmp_path / "m.bt").read_bytes()


def test_flags_override_the_file_each_in_its_section(tmp_path, inputs):
    old = tmp_path / "old.bt.yaml"
    old.write_text(V1_SIDECAR)
    args = build_parser().parse_args([
        "convert", "--config", str(old), "-o", "x.bt", "--stride", "3", "-r", "0.2",
        "--prob-hit", "0.8", "--every", "2", "--threads", "1", "--occupancy-threshold", "0.6",
        "--intrinsics", "1", "2", "3", "4", "--scan-topic", "/scan"])
    config = effective_config(args)
    assert (config.map.resolution, config.map.occupancy_threshold) == (0.2, 0.6)
    assert (config.sensors.prob_hit, config.sensors.intrinsics) == (0.8, [1.0, 2.0, 3.0, 4.0])
    assert (config.insertion.stride, config.insertion.threads) == (3, 1)
    assert (config.input.every, config.input.scan_topic) == (2, "/scan")
    # the rest is the file's
    assert config.insertion.method == "projective" and config.sensors.max_range == 3.5
    assert config.input.inputs == MappingConfig.load(old).input.inputs
    # flags alone: the defaults and the flags
    args = build_parser().parse_args(["convert", *inputs, "-o", "x.bt", "--limit", "4"])
    assert effective_config(args) == MappingConfig(inputs=inputs, limit=4)


@pytest.mark.parametrize("former, now, value", [
    ("--pixel-stride", "--stride", "2"),
    ("--depth-method", "--method", "projective"),
    ("--hit", "--prob-hit", "0.8"),
    ("--miss", "--prob-miss", "0.3"),
    ("--threshold", "--occupancy-threshold", "0.6"),
])
def test_former_flag_names_still_work_hidden_with_one_warning(capsys, former, now, value):
    parser = build_parser()
    for command in ("convert", "sweep"):
        args = parser.parse_args([command, "x.npz", "-o", "x.bt", former, value])
        assert capsys.readouterr().err == f"octofuse: warning: {former} is now {now}\n"
        assert effective_config(args) == effective_config(
            parser.parse_args([command, "x.npz", "-o", "x.bt", now, value]))
    for command in ("convert", "sweep"):
        with pytest.raises(SystemExit):
            parser.parse_args([command, "--help"])
        shown = " ".join(capsys.readouterr().out.split())  # unwrapped
        assert f"{now} " in shown and f"formerly {former}" in shown
        assert f" {former} " not in shown and f"[{former} " not in shown


def test_frontiers_takes_max_range_and_its_former_range(capsys):
    parser = build_parser()
    args = parser.parse_args(["frontiers", "m.bt", "-o", "f.ply", "--range", "6"])
    assert args.max_range == 6.0
    assert capsys.readouterr().err == "octofuse: warning: --range is now --max-range\n"
    assert parser.parse_args(["frontiers", "m.bt", "-o", "f.ply"]).max_range == 4.0


def test_a_former_flag_with_a_bad_value_is_refused_by_its_name(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["convert", str(EXAMPLES / "urg_scan.npz"), "-o", str(tmp_path / "m.bt"),
              "--pixel-stride", "0"])
    assert e.value.code == 2
    assert capsys.readouterr().err.splitlines()[-1].startswith(
        "octofuse: error: convert: argument --pixel-stride: must be >= 1, got 0")


@pytest.mark.parametrize("text, words", [
    ("octofuse_config: 2\nmaps: {resolution: 0.1}\n",
     "unknown section 'maps'; known: map, sensors, insertion, input"),
    ("octofuse_config: 2\nresolution: 0.1\n",
     "unknown section 'resolution' (it is map.resolution); known: map, sensors"),
    ("map: {max_range: 3}\n", "unknown key 'map.max_range' (it is sensors.max_range); known in "
                              "map: resolution, clamp_min, clamp_max"),
    ("insertion: {pixel_stride: 2}\n", "unknown key 'insertion.pixel_stride' (it is "
                                       "insertion.stride)"),
    ("map: {resolution: 0.1, colour: true}\n", "unknown key 'map.colour'; known in map:"),
    ("sensors: 5\n", "sensors must be a mapping of keys to values, got 5"),
    ("octofuse_config: 1\nresolution: 0.1\nbogus: 2\n", "unknown key 'bogus'; known: "),
    ("pixel_stride: 2\nstride: 3\n", "pixel_stride and stride are one key (stride): give one"),
    ("octofuse_config: 3\n", "config version 3 is not supported (this octofuse reads 1 and 2)"),
    ("map: {resolution: -1}\n", "map.resolution must be > 0, got -1"),
    ("pixel_stride: 0\n", "insertion.stride must be a whole number >= 1, got 0"),
    ("depth_method: fast\n", "insertion.method must be one of ('exact', 'projective')"),
    ("input: {inputs: a.npz}\n", "input.inputs must be a list of paths, got 'a.npz'"),
    ("map: {color: true, decay: 5}\n", "map.color and map.decay exclude each other"),
    ("sensors: {camera_model: [0.7, 1.2]}\n",
     "sensors.camera_model must be probabilities in (0, 1)"),
])
def test_bad_configs_name_the_file_and_the_section_and_key(tmp_path, capsys, text, words):
    path = tmp_path / "run.yaml"
    path.write_text(text)
    with pytest.raises(ValueError) as e:
        MappingConfig.load(path)
    assert str(e.value).startswith(f"{path}: ") and words in str(e.value)
    # the CLI: one line, exit 2
    code = main(["convert", "--config", str(path), "-o", str(tmp_path / "m.bt")])
    [line] = capsys.readouterr().err.splitlines()
    assert code == 2 and line.startswith(f"octofuse: error: {path}: ")


def test_hand_written_files_without_a_version_are_read_by_their_shape(tmp_path):
    flat, nested = tmp_path / "flat.yaml", tmp_path / "nested.yaml"
    flat.write_text("resolution: 0.2\nstride: 2\ndepth_method: projective\n")
    nested.write_text("map: {resolution: 0.2}\ninsertion: {stride: 2, method: projective}\n"
                      "sensors:\n")  # an empty section: its defaults
    assert MappingConfig.load(flat) == MappingConfig.load(nested) == MappingConfig(
        resolution=0.2, stride=2, method="projective")


def test_keys_by_name_in_python_and_read_in_their_sections():
    config = MappingConfig(resolution=0.1, max_range=3.5, stride=2, inputs=["a.npz"])
    assert (config.map.resolution, config.sensors.max_range) == (0.1, 3.5)
    assert (config.insertion.stride, config.input.inputs) == (2, ["a.npz"])
    assert MappingConfig(map=MapOptions(resolution=0.1), stride=2).insertion.stride == 2
    changed = config.replace(stride=3, every=2, map=MapOptions(resolution=0.2))
    assert (changed.insertion.stride, changed.input.every, changed.map.resolution) == (3, 2, 0.2)
    assert config.insertion.stride == 2 and config.map.resolution == 0.1  # a copy
    assert changed.sensors.max_range == 3.5
    with pytest.raises(ValueError, match=r"^insertion.stride must be a whole number >= 1"):
        config.replace(stride=0)
    with pytest.raises(ValueError, match=r"^map.resolution must be > 0"):
        MapOptions(resolution=0)
    # a key read or set where it is not says where it is
    with pytest.raises(AttributeError, match=r"no 'resolution' \(it is map.resolution\)"):
        config.resolution
    with pytest.raises(AttributeError, match=r"no 'inputs' \(it is input.inputs\)"):
        config.inputs = []
    with pytest.raises(TypeError, match=r"unknown key 'pixel_stride' \(it is insertion.stride\)"):
        MappingConfig(pixel_stride=2)
    with pytest.raises(TypeError, match="map must be a MapOptions"):
        MappingConfig(map={"resolution": 0.1})


def test_info_reads_inputs_and_dataloader_of_both_versions(tmp_path, inputs, capsys):
    # (without its map_file record, which another map beside it would not match)
    (tmp_path / "old.bt.yaml").write_text(V1_SIDECAR.split("map_file:")[0])
    convert(capsys, "convert", *inputs, "-o", tmp_path / "new.bt", "-r", "0.1")
    shutil.copy(tmp_path / "new.bt", tmp_path / "old.bt")
    for name in ("old.bt", "new.bt"):
        assert main(["info", str(tmp_path / name)]) == 0
        out = capsys.readouterr().out
        assert f"made by {tmp_path / name}.yaml: 2 input(s), read by npz" in out, out


def test_convert_and_sweep_group_their_flags_by_the_config_sections():
    import argparse

    [sub] = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    for command in ("convert", "sweep"):
        grouped = {}
        for group in sub.choices[command]._action_groups:
            section = group.title.split()[0]
            if section in SECTIONS:
                grouped[section] = {a.dest for a in group._group_actions}
        expected = {section: {k for k, s in SECTION_OF.items() if s == section}
                    for section in SECTIONS}
        expected["input"].remove("inputs")  # the positional INPUT...
        assert grouped == expected
