"""Vectorised queries: leaves, expansion, ray casts, bounds and statistics."""

import numpy as np

from octofuse import OccupancyMap


def filled_block(m, lo, n, log_odds):
    """Sets an n x n x n block of finest voxels starting at voxel index lo."""
    idx = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3) + lo
    m.set_voxels((idx + 0.5) * m.resolution, log_odds)
    return (idx + 0.5) * m.resolution


def test_pruned_block_is_one_leaf_and_expands_to_finest_voxels():
    m = OccupancyMap(0.1)
    centres = filled_block(m, np.array([0, 0, 0]), 4, 2.0)  # an aligned 4^3 block prunes
    c, s, lo = m.leaves()
    assert len(c) == 1 and s[0] == 0.4 and lo[0] == 2.0
    np.testing.assert_allclose(c[0], [0.2, 0.2, 0.2])
    ce, se = m.occupied_voxels(expand=True)
    assert len(ce) == 64 and np.all(se == 0.1)
    order = lambda a: a[np.lexsort(a.T)]  # noqa: E731
    np.testing.assert_allclose(order(ce), order(centres), atol=1e-9)
    assert m.free_voxels()[0].shape == (0, 3)


def test_stats_and_bounds():
    m = OccupancyMap(0.1)
    assert m.bounds is None and m.stats.nodes == 0
    filled_block(m, np.array([0, 0, 0]), 2, 2.0)
    filled_block(m, np.array([10, 0, 0]), 2, -2.0)
    st = m.stats
    assert (st.occupied_leaves, st.free_leaves) == (1, 1)
    np.testing.assert_allclose([st.occupied_volume, st.free_volume], [0.008, 0.008])
    lo, hi = m.bounds
    np.testing.assert_allclose(lo, [0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(hi, [1.2, 0.2, 0.2], atol=1e-6)
    assert st.memory_bytes > 0 and len(m) == st.nodes


def test_cast_ray_batch():
    m = OccupancyMap(0.1)
    m.insert_point_cloud([[2.05, 0.05, 0.05]], [0.05, 0.05, 0.05])
    hit, end = m.cast_ray([0.05, 0.05, 0.05], [[1, 0, 0], [0, 1, 0], [0, 0, 0], [np.nan, 0, 0]])
    assert hit.tolist() == [True, False, False, False]
    np.testing.assert_allclose(end[0], [2.05, 0.05, 0.05], atol=1e-6)
    hit, _ = m.cast_ray([[0.05, 0.05, 0.05]], [[1, 0, 0]], max_range=1.0)
    assert hit.tolist() == [False]


def test_log_odds_update_and_classify_threshold():
    m = OccupancyMap(0.1, occupancy_threshold=0.6)
    p = [[0.05, 0.05, 0.05]]
    m.update_voxels(p, 0.3)  # p = 0.574 < 0.6
    assert m.classify(p).tolist() == [0]
    m.update_voxels(p, 0.3)
    assert m.classify(p).tolist() == [1]
    np.testing.assert_allclose(m.log_odds(p), [0.6], rtol=1e-6)
    m.clear()
    assert m.classify(p).tolist() == [-1]


def test_copy_is_independent():
    m = OccupancyMap(0.1, prob_hit=0.8)
    m.insert_point_cloud([[1.0, 0.0, 0.0]], [0, 0, 0])
    c = m.copy()
    assert c.to_bytes("ot") == m.to_bytes("ot") and c.prob_hit == 0.8
    c.clear()
    assert len(m) > 0
