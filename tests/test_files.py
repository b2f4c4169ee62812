"""Files: OctoMap's exact bytes, atomic saves, safe loads, OctoMap's own tools."""

import os
import shutil
import subprocess

import numpy as np
import pytest

from conftest import OCTOMAP_EXAMPLES, room_cloud
from octofuse import MapFileError, OccupancyMap
from octofuse._support.files import write_atomic


@pytest.fixture
def room_map():
    m = OccupancyMap(0.1)
    m.insert_point_cloud(room_cloud(5000, seed=2), (0, 0, 1))
    return m


def test_save_load_round_trip_and_saving_does_not_change_the_map(tmp_path, room_map):
    ot_before = room_map.to_bytes("ot")
    stats_before = room_map.stats
    room_map.save(tmp_path / "m.bt")
    room_map.save(tmp_path / "m.ot")
    assert room_map.to_bytes("ot") == ot_before and room_map.stats == stats_before
    bt = OccupancyMap.load(tmp_path / "m.bt")
    ot = OccupancyMap.load(tmp_path / "m.ot")
    assert ot.to_bytes("ot") == ot_before
    assert bt.to_bytes("bt") == (tmp_path / "m.bt").read_bytes()
    assert bt.resolution == 0.1
    # a .bt keeps max-likelihood states only
    c, _, _ = room_map.leaves()
    assert np.array_equal(bt.classify(c), room_map.classify(c))


def test_unpruned_tree_is_pruned_on_save_like_write_binary(tmp_path):
    m = OccupancyMap(0.1)
    idx = np.stack(np.meshgrid(*[np.arange(2)] * 3, indexing="ij"), -1).reshape(-1, 3)
    pts = (idx + 0.5) * 0.1
    m.set_voxels(pts, np.linspace(1.0, 2.0, 8))  # different log-odds: no prune in memory
    assert m.stats.leaves == 8
    assert OccupancyMap.from_bytes(m.to_bytes("bt")).stats.leaves == 1
    assert m.stats.leaves == 8


@pytest.mark.skipif(not (OCTOMAP_EXAMPLES / "geb079.bt").is_file(),
                    reason="Debian's liboctomap-dev example geb079.bt is not installed")
def test_real_octomap_file_loads_and_saves_identically(tmp_path):
    src = OCTOMAP_EXAMPLES / "geb079.bt"
    m = OccupancyMap.load(src)
    assert m.resolution == pytest.approx(0.08) and m.stats.nodes == 532566
    assert m.to_bytes("bt") == src.read_bytes()


@pytest.mark.skipif(shutil.which("convert_octree") is None,
                    reason="Debian's octomap-tools (convert_octree) is not installed")
def test_octomap_tools_open_our_files(tmp_path, room_map):
    room_map.save(tmp_path / "ours.bt")
    out = tmp_path / "theirs.ot"
    subprocess.run(["convert_octree", str(tmp_path / "ours.bt"), str(out)], check=True,
                   capture_output=True)
    assert out.read_bytes() == OccupancyMap.load(tmp_path / "ours.bt").to_bytes("ot")
    room_map.save(tmp_path / "ours.ot")
    back = tmp_path / "back.bt"
    subprocess.run(["convert_octree", str(tmp_path / "ours.ot"), str(back)], check=True,
                   capture_output=True)
    assert OccupancyMap.load(back).stats.nodes > 0


def test_missing_and_folder_paths(tmp_path):
    with pytest.raises(MapFileError, match="nope.bt: no such map file"):
        OccupancyMap.load(tmp_path / "nope.bt")
    with pytest.raises(MapFileError, match="folder"):
        OccupancyMap.load(tmp_path)


@pytest.mark.parametrize("fmt", ["bt", "ot"])
def test_truncated_files_raise_naming_the_file(tmp_path, room_map, fmt):
    data = room_map.to_bytes(fmt)
    for cut in (10, data.index(b"data\n") + 5, len(data) // 2, len(data) - 1):
        p = tmp_path / f"cut.{fmt}"
        p.write_bytes(data[:cut])
        with pytest.raises(MapFileError, match=f"cut.{fmt}"):
            OccupancyMap.load(p)


@pytest.mark.parametrize("fmt", ["bt", "ot"])
def test_corrupt_data_raises(tmp_path, room_map, fmt):
    data = room_map.to_bytes(fmt)
    start = data.index(b"data\n") + 5
    p = tmp_path / f"bad.{fmt}"
    # every node claiming children: OctoMap's reader would recurse past the tree depth
    p.write_bytes(data[:start] + b"\xff" * (len(data) - start))
    with pytest.raises(MapFileError, match="bad"):
        OccupancyMap.load(p)
    p.write_bytes(data + b"extra")
    with pytest.raises(MapFileError, match="unexpected bytes"):
        OccupancyMap.load(p)
    p.write_bytes(data.replace(b"size ", b"size 1", 1))
    with pytest.raises(MapFileError, match="nodes"):
        OccupancyMap.load(p)


def test_non_octree_files_raise(tmp_path):
    p = tmp_path / "x.bt"
    for content in (b"", b"\x89PNG\r\n\x1a\n" + bytes(100), b"hello\n",
                    b"# Octomap OcTree file\nid ColorOcTree\nsize 1\nres 0.1\ndata\n" + bytes(5),
                    b"# Octomap OcTree binary file\nres -1\nsize 0\ndata\n"):
        p.write_bytes(content)
        with pytest.raises(MapFileError, match="x.bt"):
            OccupancyMap.load(p)


def test_random_bytes_after_a_valid_header_never_crash(tmp_path, room_map):
    rng = np.random.default_rng(0)
    data = room_map.to_bytes("bt")
    start = data.index(b"data\n") + 5
    for _ in range(200):
        body = bytearray(data[start:])
        for i in rng.integers(0, len(body), size=5):
            body[i] = rng.integers(0, 256)
        # 5 random bytes in 32,178 nodes' stream always break its structure: every case is
        # refused by the validator (never handed to OctoMap's reader), none crashes
        with pytest.raises(MapFileError, match="header says 32178 nodes|corrupt tree data"):
            OccupancyMap.from_bytes(data[:start] + bytes(body))


def test_failed_save_leaves_old_file_intact(tmp_path, room_map):
    target = tmp_path / "m.bt"
    target.write_bytes(b"old")

    def fail(tmp):
        tmp.write_bytes(b"half")
        raise OSError("disk full")

    with pytest.raises(OSError):
        write_atomic(target, fail)
    assert target.read_bytes() == b"old"
    assert os.listdir(tmp_path) == ["m.bt"]
    with pytest.raises(ValueError, match="unknown map format"):
        room_map.save(tmp_path / "m.png")
    with pytest.raises(FileNotFoundError):
        room_map.save(tmp_path / "no" / "m.bt")
