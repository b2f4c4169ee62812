"""Fuzzing the dataset readers: intrinsics, pose and trajectory files, dataset folders and
configs. Any input gives a result or a CaptureError/ValueError naming the file — never
another exception. A small fixed budget runs in the test suite; scripts/fuzz.sh runs more."""

import os
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fuzz_common import count
from octofuse.captures import CaptureError
from octofuse.config import RENAMED_IN_2, SECTION_OF, SECTIONS, MappingConfig
from octofuse.datasets import open_input
from octofuse.datasets.depth_folder import (read_intrinsics, read_matrix, read_redwood_log,
                                            read_tum_trajectory)

BUDGET = int(os.environ.get("OCTOFUSE_FUZZ_EXAMPLES", "60"))
LONG_RUN = "OCTOFUSE_FUZZ_EXAMPLES" in os.environ
# as fuzz_common.fuzz_settings: reproducible in the test suite, random in long runs (a long
# run that repeats the same derandomised examples each time finds nothing new)
FUZZ = settings(max_examples=BUDGET, deadline=20_000 if LONG_RUN else None,
                derandomize=not LONG_RUN, database=None,
                suppress_health_check=list(HealthCheck))

numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**20, 10**20))
number_text = numbers.map(repr) | st.sampled_from(["nan", "inf", "-inf", "1e999", "0x10", "", "-"])
lines = st.lists(st.lists(number_text, max_size=18).map(" ".join), max_size=12).map("\n".join)
junk = st.one_of(lines, st.text(max_size=300), st.binary(max_size=300).map(
    lambda b: b.decode("latin-1")))


def write(tmp: Path, name: str, text: str) -> Path:
    p = tmp / name
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_bytes(text.encode("utf-8", "surrogateescape"))
    return p


def refused_cleanly(call, path: Path):
    try:
        call()
    except (CaptureError, ValueError) as e:
        assert str(path.name) in str(e) or "intrinsics" in str(e) or path.parent.name in str(e), e


# mappings as JSON/YAML intrinsics hold them, with odd values (inf, 10**400, lists, text)
odd_value = st.one_of(numbers, st.integers(-10**400, 10**400), st.text(max_size=5), st.none(),
                      st.booleans(), st.lists(numbers, max_size=17))
intrinsics_mapping = st.dictionaries(
    st.sampled_from(["fx", "fy", "cx", "cy", "width", "height", "depth_scale", "K",
                     "camera_matrix", "intrinsic_matrix", "data"]),
    st.one_of(odd_value, st.fixed_dictionaries({"data": odd_value})), max_size=8)


def dumped(mapping: dict, name: str) -> str:
    import json

    import yaml

    if name.endswith(".json"):
        return json.dumps(mapping)  # inf/nan as JSON's Infinity/NaN
    return yaml.safe_dump(mapping)


@FUZZ
@given(text=st.one_of(junk, intrinsics_mapping, st.deferred(lambda: laughs)), name=st.sampled_from(
    ["calibration.txt", "K.txt", "camera_intrinsic.json", "intrinsics.yaml",
     "camera-intrinsics.txt"]))
def test_intrinsics_files(tmp_path_factory, text, name):
    count("datasets")
    if isinstance(text, dict):
        text = dumped(text, name)
    path = write(tmp_path_factory.mktemp("k"), name, text)
    try:
        k = read_intrinsics(path)
        assert all(np.isfinite(k[key]) for key in ("fx", "fy", "cx", "cy"))
    except CaptureError as e:
        assert path.name in str(e)


@FUZZ
@given(text=junk)
def test_pose_files(tmp_path_factory, text):
    count("datasets")
    path = write(tmp_path_factory.mktemp("p"), "frame-000000.pose.txt", text)
    try:
        pose = read_matrix(path)
        r = pose[:3, :3]
        assert np.allclose(r.T @ r, np.eye(3), atol=1e-9)
    except CaptureError as e:
        assert path.name in str(e)


@FUZZ
@given(text=junk)
def test_trajectories(tmp_path_factory, text):
    count("datasets")
    tmp = tmp_path_factory.mktemp("t")
    tum = write(tmp, "groundtruth.txt", text)
    log = write(tmp, "trajectory.log", text)
    for path, read in ((tum, read_tum_trajectory), (log, read_redwood_log)):
        try:
            read(path)
        except CaptureError as e:
            assert path.name in str(e)


@FUZZ
@given(text=junk, layout=st.sampled_from(["generic", "tum", "seven_scenes", "redwood", "scannet"]))
def test_dataset_folders_with_bad_metadata(tmp_path_factory, text, layout):
    """A valid depth image beside fuzzed pose/intrinsics/list files."""
    count("datasets")
    from PIL import Image

    tmp = tmp_path_factory.mktemp("d")
    img = np.full((4, 5), 1500, np.uint16)
    if layout == "generic":
        Image.fromarray(img).save(write(tmp, "depth/0.png", ""))
        write(tmp, "poses.txt", text)
        write(tmp, "intrinsics.yaml", "fx: 5\nfy: 5\ncx: 2\ncy: 2\n")
    elif layout == "tum":
        Image.fromarray(img).save(write(tmp, "depth/1.0.png", ""))
        write(tmp, "depth.txt", "1.0 depth/1.0.png\n")
        write(tmp, "groundtruth.txt", text)
    elif layout == "seven_scenes":
        Image.fromarray(img).save(write(tmp, "seq-01/frame-000000.depth.png", ""))
        write(tmp, "seq-01/frame-000000.pose.txt", text)
    elif layout == "redwood":
        Image.fromarray(img).save(write(tmp, "depth/000000.png", ""))
        write(tmp, "trajectory.log", text)
    else:
        Image.fromarray(img).save(write(tmp, "depth/0.png", ""))
        write(tmp, "pose/0.txt", "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n")
        write(tmp, "intrinsic/intrinsic_depth.txt", text)
    try:
        data = open_input(tmp, layout, intrinsics=[5, 5, 2, 2] if layout != "generic" else None)
        for frame in data:
            assert frame.depth.shape == (4, 5)
    except (CaptureError, ValueError) as e:
        assert str(tmp.name) in str(e) or "intrinsics" in str(e) or "camera" in str(e), e


config_keys = st.sampled_from([*SECTION_OF, *SECTIONS, *RENAMED_IN_2, "octofuse_config",
                               "bogus"])
scalars = st.one_of(st.none(), st.booleans(), numbers, st.text(max_size=10),
                    st.lists(numbers, max_size=7))
config_values = st.one_of(scalars, st.dictionaries(config_keys, scalars, max_size=4))  # sections


def _laughs(levels: int, width: int, key: str, flow: bool) -> str:
    """Anchors each referring to the one before ``width`` times ("billion laughs"), the
    last under a config key; 10 levels of 10 expand to 10^10 values."""
    lines = ["l0: &l0 [lol]"]
    for i in range(1, levels):
        refs = [f"*l{i - 1}"] * width
        lines.append(f"l{i}: &l{i} [{', '.join(refs)}]" if flow else
                     f"l{i}: &l{i}\n" + "".join(f"  - {r}\n" for r in refs).rstrip())
    return "\n".join(lines) + f"\n{key}: *l{levels - 1}\n"


def _has_anchors(text: str) -> bool:
    """Whether YAML's own event stream (linear: nothing is expanded) holds an anchor or an
    alias."""
    import yaml

    try:
        return any(isinstance(e, yaml.AliasEvent) or getattr(e, "anchor", None) is not None
                   for e in yaml.parse(text, Loader=yaml.SafeLoader))
    except yaml.YAMLError:
        return False


laughs = st.builds(_laughs, st.integers(1, 10), st.integers(1, 10), config_keys, st.booleans())
alias_junk = st.text(alphabet="&*[]{}:,- \nab01<", max_size=200)


@FUZZ
@given(entries=st.dictionaries(config_keys, config_values, max_size=6),
       text=st.one_of(junk, laughs, alias_junk), use_text=st.booleans())
def test_configs(tmp_path_factory, entries, text, use_text):
    count("datasets")
    import time

    import yaml

    tmp = tmp_path_factory.mktemp("c")
    body = text if use_text else yaml.safe_dump(entries)
    path = write(tmp, "run.yaml", body)
    start = time.perf_counter()
    try:
        MappingConfig.load(path)
        assert not _has_anchors(body)  # anchors and aliases are never taken
    except ValueError as e:
        assert path.name in str(e)
        assert len(str(e)) < 1000  # values are cut where errors show them
    assert time.perf_counter() - start < 1.0  # nothing expands
