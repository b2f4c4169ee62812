"""The tree update on several threads (cpp/octofuse/tree/sharded_update.cpp): the key space cut
into ~1 m shards updated in parallel gives native OctoMap's serial tree, byte for byte."""

import numpy as np
import pytest

from conftest import room_cloud
from octofuse import OccupancyMap

THREADS = [1, 2, 7]


def mapped(frames, resolution, threads, max_range=None, discretize=False):
    m = OccupancyMap(resolution, threads=threads)
    for points, origin in frames:
        m.insert_point_cloud(np.asarray(points, np.float32), origin, max_range=max_range,
                             discretize=discretize)
    return m


@pytest.mark.parametrize("threads", THREADS)
def test_mapping_run_matches_native_at_every_thread_count(native_reference, threads):
    rng = np.random.default_rng(21)
    frames = []
    for i in range(5):
        origin = np.array([0.25 * i - 0.5, 0.15 * i, 1.0]) + rng.normal(scale=0.02, size=3)
        frames.append((room_cloud(15000, seed=30 + i, origin=origin), origin))
    bt, ot = native_reference(frames, 0.05, max_range=3.0)
    m = mapped(frames, 0.05, threads, max_range=3.0)
    assert m.to_bytes("ot") == ot and m.to_bytes("bt") == bt


def block_cloud(lo, size, resolution):
    """A point at the centre of every voxel of a cube (lo, edge ``size`` metres)."""
    n = int(round(size / resolution))
    idx = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3)
    return np.asarray(lo) + (idx + 0.5) * resolution


@pytest.mark.parametrize("threads", THREADS)
def test_whole_shards_pruned_to_one_leaf_then_expanded(native_reference, threads):
    # at 0.1 m shards are 8 voxels (0.8 m) wide; a 1.6 m cube aligned to them is 8 shards.
    # Repeated hits clamp it: every shard, then their parents, prune to single leaves; rays
    # through the block afterwards expand the pruned nodes above the shards again
    res = 0.1
    block = block_cloud((0.0, 0.0, 0.0), 1.6, res)
    far = (8.05, 0.85, 0.75)
    frames = [(block, far)] * 6
    crossing = room_cloud(6000, seed=5, origin=(0.8, 0.8, 0.8), size=(6.0, 6.0, 6.0))
    frames.append((crossing, (0.8, 0.8, 0.8)))
    frames.append((block[::3], (-3.05, 0.85, 0.85)))
    for n in (6, len(frames)):
        bt, ot = native_reference(frames[:n], res, discretize=True)
        m = mapped(frames[:n], res, threads, discretize=True)
        assert m.to_bytes("ot") == ot and m.to_bytes("bt") == bt
    pruned = mapped(frames[:6], res, threads, discretize=True)
    centres, sizes, _ = pruned.leaves("occupied")
    assert sizes.max() >= 1.6 - 1e-9  # the block is one leaf (or the 8 shards' parent)


@pytest.mark.parametrize("threads", THREADS)
def test_updates_across_shard_borders_and_the_origin(native_reference, threads):
    # points on both sides of shard borders (multiples of 0.8 m at 0.1 m) and of the origin,
    # where the top-level octants meet
    rng = np.random.default_rng(4)
    pts = rng.uniform(-1.7, 1.7, size=(20000, 3))
    pts = np.round(pts / 0.8) * 0.8 + rng.normal(scale=0.06, size=pts.shape)
    frames = [(pts, (0.013, 0.021, 0.017)), (pts[::-2], (0.41, -0.39, 0.02))]
    bt, ot = native_reference(frames, 0.1)
    m = mapped(frames, 0.1, threads)
    assert m.to_bytes("ot") == ot and m.to_bytes("bt") == bt
