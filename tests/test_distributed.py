"""Distributed runs (octofuse.distributed): update sets recorded apart from the map, cut by
shard into groups, applied per group and composed give the serial tree byte for byte — in
one process and on a LocalCluster of 2 worker processes."""

import pickle
import subprocess
from pathlib import Path

import numpy as np
import pytest

from conftest import OCTOFUSE, ROOT, room_cloud
from octofuse import OccupancyMap
from octofuse.config import MappingConfig
from octofuse.map import shard_levels_of
from octofuse.pipeline import InputError, build_map

distributed_mod = pytest.importorskip("distributed", reason="needs octofuse[distributed]")
from octofuse import distributed  # noqa: E402

EXAMPLES = ROOT / "data" / "examples"
TUM = ROOT.parent / "shared" / "data" / "tum_fr1_xyz"


def block_cloud(lo, size, resolution):
    n = int(round(size / resolution))
    idx = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3)
    return np.asarray(lo) + (idx + 0.5) * resolution


def frames_crossing_shards():
    # a block that prunes whole shards (and their parents) to one leaf, then rays that
    # expand it again; points around shard borders and the origin (test_sharded_update's)
    res = 0.1
    block = block_cloud((0.0, 0.0, 0.0), 1.6, res)
    frames = [(block, (8.05, 0.85, 0.75))] * 6
    frames.append((room_cloud(6000, seed=5, origin=(0.8, 0.8, 0.8), size=(6.0, 6.0, 6.0)),
                   (0.8, 0.8, 0.8)))
    frames.append((block[::3], (-3.05, 0.85, 0.85)))
    rng = np.random.default_rng(4)
    pts = rng.uniform(-1.7, 1.7, size=(8000, 3))
    pts = np.round(pts / 0.8) * 0.8 + rng.normal(scale=0.06, size=pts.shape)
    frames.append((pts, (0.013, 0.021, 0.017)))
    return res, frames


def insert_all(m, frames):
    for points, origin in frames:
        m.insert_point_cloud(np.asarray(points, np.float32), origin, discretize=True)


def recorded(res, frames):
    m = OccupancyMap(res, threads=2)
    with m.recording() as sets:
        insert_all(m, frames)
    assert len(m) == 0  # recording leaves the map alone
    return sets


@pytest.mark.parametrize("groups", [1, 2, 3, 7])
def test_group_maps_composed_equal_the_serial_and_native_tree(native_reference, groups):
    res, frames = frames_crossing_shards()
    bt, ot = native_reference(frames, res, discretize=True)
    levels = shard_levels_of(res)
    parts = [OccupancyMap(res, threads=1) for _ in range(groups)]
    for keys, log_odds in recorded(res, frames):
        g = distributed.shard_groups(keys, levels, groups)
        for i, part in enumerate(parts):
            part.apply_update_set(keys[g == i], log_odds[g == i])
    composed = OccupancyMap.compose(parts)
    assert composed.to_bytes("ot") == ot and composed.to_bytes("bt") == bt
    assert all(len(p) == 0 for p in parts)  # the parts' nodes moved
    assert composed.stats.nodes == OccupancyMap.from_bytes(ot).stats.nodes > 1000


def test_update_sets_do_not_depend_on_the_map():
    res, frames = frames_crossing_shards()
    empty = recorded(res, frames[:3])
    m = OccupancyMap(res)
    insert_all(m, frames[3:])
    before = m.to_bytes("ot")
    with m.recording() as sets:
        insert_all(m, frames[:3])
    assert m.to_bytes("ot") == before
    assert len(sets) == len(empty) == 3
    for (k1, v1), (k2, v2) in zip(sets, empty):  # the same set (the order is the threads')
        o1, o2 = np.lexsort(k1.T), np.lexsort(k2.T)
        assert np.array_equal(k1[o1], k2[o2]) and np.array_equal(v1[o1], v2[o2])
    # applied in order they give what the inserts give
    applied = OccupancyMap(res)
    for keys, log_odds in empty:
        applied.apply_update_set(keys, log_odds)
    direct = OccupancyMap(res)
    insert_all(direct, frames[:3])
    assert applied.to_bytes("ot") == direct.to_bytes("ot")


def test_compose_refuses_overlapping_or_mismatched_maps_and_changes_nothing():
    res, frames = frames_crossing_shards()
    a, b = OccupancyMap(res), OccupancyMap(res)
    insert_all(a, frames[:2])
    insert_all(b, frames[1:3])
    before = a.to_bytes("ot"), b.to_bytes("ot")
    with pytest.raises(ValueError, match="two maps hold nodes of the same shard"):
        OccupancyMap.compose([a, b])
    assert (a.to_bytes("ot"), b.to_bytes("ot")) == before
    with pytest.raises(ValueError, match="differ in resolution or model"):
        OccupancyMap.compose([a, OccupancyMap(0.2)])
    with pytest.raises(ValueError, match="given twice"):
        OccupancyMap.compose([a, a])
    assert OccupancyMap.compose([a]).to_bytes("ot") == before[0]


def test_maps_pickle_with_their_bytes_model_and_box():
    m = OccupancyMap(0.1, clamp_max=0.9, occupancy_threshold=0.6)
    m.insert_box = ((-1, -1, -1), (1, 1, 1))
    insert_all(m, frames_crossing_shards()[1][:2])
    back = pickle.loads(pickle.dumps(m))
    assert back.to_bytes("ot") == m.to_bytes("ot") and back.model == m.model
    assert np.allclose(back.insert_box[0], m.insert_box[0])


def test_the_plan_takes_the_frames_build_map_takes():
    config = MappingConfig(every=2, limit=4)
    windows = distributed.plan(config, [("a", 5), ("b", 4)], batch=2)
    taken = [(w.input, local) for w in windows for local in w.take]
    # global frames 1..9: every 2nd (1, 3, 5, 7), then the limit
    assert taken == [("a", 0), ("a", 2), ("a", 4), ("b", 1)]
    assert [(w.start, w.stop, w.first) for w in windows] == [(0, 3, 1), (4, 5, 5), (1, 2, 7)]


@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           dashboard_address=":0")
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


def test_local_cluster_builds_the_serial_map_of_mixed_inputs(client):
    inputs = [str(EXAMPLES / "kinect_sequence.npz"), str(EXAMPLES / "urg_sequence.npz"),
              str(EXAMPLES / "corridor_scans.log")]
    for config in (MappingConfig(resolution=0.05, inputs=inputs),
                   MappingConfig(resolution=0.1, inputs=inputs, every=2, limit=4,
                                 camera_model=[0.75, 0.35])):
        serial = build_map(config)
        run = distributed.build_map(config, None, client, batch=2, groups=5)
        assert run.map.to_bytes("ot") == serial.map.to_bytes("ot")
        assert run.map.to_bytes("bt") == serial.map.to_bytes("bt")
        assert run.totals() == serial.totals() and run.notes == serial.notes


@pytest.mark.skipif(not TUM.is_dir(), reason="../shared/data/tum_fr1_xyz is absent")
def test_local_cluster_on_a_real_tum_sequence(client):
    config = MappingConfig(resolution=0.1, inputs=[str(TUM)], every=3)
    serial = build_map(config)
    run = distributed.build_map(config, None, client, batch=3)
    assert run.frames == serial.frames == 13
    assert run.map.to_bytes("bt") == serial.map.to_bytes("bt")


def test_a_bad_frame_names_its_input_and_frame(client, tmp_path):
    config = MappingConfig(resolution=0.05, inputs=[str(EXAMPLES / "kinect_sequence.npz")],
                           max_range=0.3)  # below the Kinect's min range
    with pytest.raises(InputError, match=r"kinect_sequence.npz: frame 1: sensors.max_range 0.3 "):
        distributed.build_map(config, None, client)


def test_convert_with_a_local_scheduler_writes_the_same_bytes(tmp_path):
    src = str(EXAMPLES / "kinect_sequence.npz")
    serial, dist = tmp_path / "serial.bt", tmp_path / "dist.bt"
    subprocess.run([*OCTOFUSE, "convert", src, "-o", str(serial)], check=True,
                   capture_output=True)
    subprocess.run([*OCTOFUSE, "convert", src, "-o", str(dist), "--scheduler", "local:2",
                    "--batch", "1"], check=True, capture_output=True)
    assert dist.read_bytes() == serial.read_bytes()
    bad = subprocess.run([*OCTOFUSE, "convert", src, "-o", str(dist), "--scheduler", "local:0"],
                         capture_output=True, text=True)
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines() == [
        "octofuse: error: scheduler 'local:0': local:N needs N workers, 1 to 256"]


def test_sweep_table_rows_are_the_maps_and_scores_of_each_combination(tmp_path, client):
    from octofuse.eval.metrics import grid_of, occupancy_scores
    from octofuse.eval.scenes import Scene, voxelize

    src = str(EXAMPLES / "kinect_sequence.npz")
    base = MappingConfig(inputs=[src])
    rows = distributed.sweep(base, [src], client, resolutions=[0.1, 0.2],
                             camera_models=[[0.7, 0.4], [0.9, 0.2]],
                             scene="kinect_laser_room", maps_dir=str(tmp_path))
    assert [(r["resolution"], r["camera_model"]) for r in rows] == [
        (0.1, "0.7,0.4"), (0.1, "0.9,0.2"), (0.2, "0.7,0.4"), (0.2, "0.9,0.2")]
    for r in rows:
        config = base.replace(resolution=r["resolution"],
                              camera_model=[float(v) for v in r["camera_model"].split(",")])
        m = build_map(config).map
        assert Path(r["output"]).read_bytes() == m.to_bytes("bt")
        gt = voxelize(Scene.load("kinect_laser_room"), r["resolution"])
        scores = occupancy_scores(grid_of(m, gt), gt)
        assert r["precision"] == scores["precision"] and r["recall"] == scores["recall"]
        assert r["frames"] == 3 and r["occupied"] == m.voxel_counts()["occupied"]


def test_sweep_command_writes_the_table_and_refuses_bad_options(tmp_path):
    import json

    src = str(EXAMPLES / "urg_sequence.npz")
    table = tmp_path / "t.json"
    run = subprocess.run([*OCTOFUSE, "sweep", src, "-r", "0.1", "0.2", "--laser-model",
                          "0.7,0.4", "-o", str(table), "--scheduler", "local:1"],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    rows = json.loads(table.read_text())
    assert [(r["resolution"], r["laser_model"], r["frames"]) for r in rows] == [
        (0.1, "0.7,0.4", 3), (0.2, "0.7,0.4", 3)]
    for r in rows:
        m = build_map(MappingConfig(resolution=r["resolution"], inputs=[src],
                                    laser_model=[0.7, 0.4])).map
        assert (r["occupied"], r["free"]) == (m.voxel_counts()["occupied"],
                                              m.voxel_counts()["free"])
    assert run.stdout.splitlines()[0] == f"wrote {table}: 2 maps"
    bad = subprocess.run([*OCTOFUSE, "sweep", src, "-o", str(tmp_path / "t.txt")],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.strip().splitlines() == [
        f"octofuse: error: {tmp_path / 't.txt'}: unknown output format '.txt'; use .csv or .json"]
