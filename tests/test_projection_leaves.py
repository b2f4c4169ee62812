"""The 2D projection by leaves (grid2d.project) against the projection by sampling every
finest voxel of the band (the slow reference below, octofuse's earlier algorithm): the same
cells, states and probabilities, on real and bundled maps, random trees with pruned leaves,
coarser cells, the band's edges, tiles, other up axes; and the grid-size limit."""

import math
import sys
import time

import numpy as np
import pytest

from conftest import OCTOMAP_EXAMPLES, ROOT
from octofuse import OccupancyMap
from octofuse import grid2d
from octofuse.grid2d import FREE, OCCUPIED, UNKNOWN, IncrementalProjection, project
from octofuse.poses import UP_AXES, up_rotation

GEB079 = OCTOMAP_EXAMPLES / "geb079.bt"
needs_geb079 = pytest.mark.skipif(not GEB079.is_file(),
                                  reason=f"OctoMap's example tree not found at {GEB079}")


def reference_project(m, z_min, z_max, resolution=None, bounds=None, min_free_fraction=0.0,
                      up="z"):
    """(state, probability, origin) by sampling the centre of every finest voxel of the
    band (cells x k x k columns x layers): a column is occupied if any sample is, free if
    none is and at least min_free_fraction of them (and one) are free; probability the
    largest of the known samples'."""
    rot = up_rotation(up)
    r = m.resolution
    k = 1 if resolution is None else int(round(resolution / r))
    if bounds is None:
        lo, hi = rot @ m.bounds[0], rot @ m.bounds[1]
        bounds = (min(lo[0], hi[0]), min(lo[1], hi[1]), max(lo[0], hi[0]), max(lo[1], hi[1]))
    cell = r * k
    ix0, iy0 = math.floor(bounds[0] / cell), math.floor(bounds[1] / cell)
    nx = max(math.ceil(bounds[2] / cell) - ix0, 0)
    ny = max(math.ceil(bounds[3] / cell) - iy0, 0)
    kz0, kz1 = math.ceil(z_min / r - 0.5), math.floor(z_max / r - 0.5)
    zs = (np.arange(kz0, kz1 + 1) + 0.5) * r
    fx = (np.arange(ix0 * k, (ix0 + nx) * k) + 0.5) * r
    fy = (np.arange(iy0 * k, (iy0 + ny) * k) + 0.5) * r
    X, Y, Z = np.meshgrid(fx, fy, zs, indexing="ij")
    pts = np.stack([X.ravel(), Y.ravel(), Z.ravel()], -1) @ rot  # up frame -> the map's
    shape = (nx, k, ny, k, len(zs))
    s3 = m.classify(pts).reshape(shape).transpose(0, 2, 1, 3, 4).reshape(nx, ny, -1)
    p3 = m.occupancy(pts).reshape(shape).transpose(0, 2, 1, 3, 4).reshape(nx, ny, -1)
    occupied = (s3 == OCCUPIED).any(-1)
    free_n = (s3 == FREE).sum(-1)
    free = ~occupied & (free_n > 0) & (free_n >= min_free_fraction * s3.shape[-1])
    state = np.where(occupied, OCCUPIED, np.where(free, FREE, UNKNOWN)).astype(np.int8)
    known = ~np.isnan(p3)
    prob = np.full((nx, ny), np.nan)
    any_known = known.any(-1)
    prob[any_known] = np.where(known, p3, -np.inf).max(-1)[any_known]
    return state, prob, (ix0 * cell, iy0 * cell)


def assert_same(m, *args, **kwargs):
    grid = project(m, *args, **kwargs)
    state, prob, origin = reference_project(m, *args, **kwargs)
    assert grid.origin == origin and grid.state.shape == state.shape
    np.testing.assert_array_equal(grid.state, state)
    np.testing.assert_array_equal(grid.probability, prob)  # bit for bit, NaN where unknown
    return grid


def random_tree(seed, resolution=0.1, threshold=0.5):
    """Voxels and pruned blocks (2..16 voxels a side) of random log-odds around the
    threshold, some exactly at it, set into a tree around the origin."""
    rng = np.random.default_rng(seed)
    m = OccupancyMap(resolution, occupancy_threshold=threshold)
    thr = math.log(threshold / (1 - threshold))
    for size in (16, 8, 4, 2):
        corners = rng.integers(-40 // size, 40 // size, size=(6, 3)) * size
        for c in corners:
            g = np.stack(np.meshgrid(*[np.arange(size)] * 3, indexing="ij"), -1).reshape(-1, 3)
            m.set_voxels((c + g + 0.5) * resolution, float(rng.choice([-1.5, -0.3, 0.9, 2.0])))
    points = (rng.integers(-45, 45, size=(3000, 3)) + 0.5) * resolution
    values = rng.choice([-2.0, -0.4, 0.0, 0.4, 1.7, thr, np.float32(thr) + 1e-7], size=3000)
    m.update_voxels(points, values)
    return m


@needs_geb079
@pytest.mark.parametrize("kwargs", [
    dict(z_min=0.05, z_max=2.0),  # the command's default band
    dict(z_min=-0.32, z_max=0.16, resolution=0.24),  # the band's edges on voxel centres
    dict(z_min=0.0, z_max=1.0, resolution=0.16, min_free_fraction=0.3,
         bounds=(-8.0, -7.5, 12.0, 7.5)),
    dict(z_min=0.05, z_max=2.0, min_free_fraction=0.5, bounds=(-3.3, -2.1, 10.05, 5.5)),
    dict(z_min=-2.0, z_max=5.0, up="y", bounds=(-0.4, -8.0, 2.9, 4.0)),
])
def test_real_building_same_cells_as_sampling(kwargs):
    m = OccupancyMap.load(GEB079)  # Freiburg building 079, 0.08 m, 428,144 leaves
    grid = assert_same(m, **kwargs)
    assert (grid.state == OCCUPIED).any() and (grid.state == FREE).any()


def test_bundled_captures_same_cells_as_sampling():
    from octofuse.config import MappingConfig
    from octofuse.pipeline import build_map
    examples = ROOT / "data" / "examples"
    inputs = [str(examples / n) for n in ("kinect_frame.npz", "kinect_sequence.npz",
                                          "room_cloud.ply", "corridor_scans.log",
                                          "urg_sequence.npz")]
    m = build_map(MappingConfig(resolution=0.05, inputs=inputs)).map  # x -2..82 m
    room = (-2.0, -1.6, 4.0, 1.6)
    for kwargs in (dict(z_min=0.05, z_max=2.0, bounds=room),
                   dict(z_min=0.3, z_max=0.45, resolution=0.15),
                   dict(z_min=0.1, z_max=1.0, min_free_fraction=0.25, resolution=0.1,
                        bounds=room)):
        grid = assert_same(m, **kwargs)
        assert (grid.state == OCCUPIED).sum() > 50 and (grid.state == FREE).sum() > 500


@pytest.mark.parametrize("seed", range(6))
def test_random_trees_same_cells_as_sampling(seed):
    threshold = (0.5, 0.7, 0.5, 0.35, 0.5, 0.5)[seed]
    m = random_tree(seed, threshold=threshold)
    rng = np.random.default_rng(100 + seed)
    for k in (1, 2, 3, 5, 8):
        up = UP_AXES[int(rng.integers(len(UP_AXES)))] if seed % 2 else "z"
        z_min = float(rng.choice([-2.0, -0.35, 0.05, 0.25]))  # -0.35, 0.25: on centres
        z_max = z_min + float(rng.choice([0.1, 0.5, 1.55, 3.0]))
        mff = float(rng.choice([0.0, 0.0, 0.3, 1.0]))
        bounds = None if k % 2 else (-3.03, -5.0, 2.51, 1.7)  # cuts leaves and cells
        assert_same(m, z_min, z_max, resolution=0.1 * k, bounds=bounds, min_free_fraction=mff,
                    up=up)


def test_tiles_and_band_beyond_the_tree(monkeypatch):
    m = random_tree(7)
    monkeypatch.setattr(grid2d, "TILE_COLUMNS", 7)  # tile edges cut cells and leaves
    for k in (1, 3):
        assert_same(m, -0.75, 0.85, resolution=0.1 * k, min_free_fraction=0.4)
    # a band partly above the tree, and bounds reaching past OctoMap's key range
    reach = 32768 * 0.1
    g = assert_same(m, 2.0, 9.0, bounds=(reach - 5.0, -3.0, reach + 1.0, -1.0))
    assert (g.state == UNKNOWN).all() and g.warnings


def test_every_up_axis_on_a_room():
    """Walls along z seen from each axis: the projection along up is the reference's."""
    m = random_tree(3)
    for up in UP_AXES:
        grid = assert_same(m, -0.5, 0.5, up=up)
        assert (grid.state != UNKNOWN).sum() > 100


def test_incremental_projection_with_another_up_axis():
    from conftest import room_cloud

    m = OccupancyMap(0.1)
    m.insert_point_cloud(room_cloud(1200, 0, origin=(0.0, 0.0, 1.0)), (0.0, 0.0, 1.0))
    inc = IncrementalProjection(m, -0.5, 0.8, resolution=0.2, up="-y", min_free_fraction=0.2)
    for i, origin in enumerate([(0.5, -0.5, 1.2), (-0.8, 0.9, 0.8)]):
        m.insert_point_cloud(room_cloud(600, i + 1, origin=origin), origin)
        grid = inc.update()
        full = project(m, -0.5, 0.8, resolution=0.2, up="-y", min_free_fraction=0.2)
        assert grid.origin == full.origin
        np.testing.assert_array_equal(grid.state, full.state)
        np.testing.assert_array_equal(grid.probability, full.probability)
        assert inc.updated_cells > 0


def test_max_cells_bounds_the_grid_not_the_band():
    m = OccupancyMap(0.1)
    m.insert_point_cloud(np.array([[2.0, 1.0, 0.5], [-1.0, -2.0, 0.5]]), (0.0, 0.0, 0.5))
    # 32 x 31 cells: a band 2 km tall costs no more than a thin one
    tall = project(m, -1000.0, 1000.0, max_cells=992)
    np.testing.assert_array_equal(tall.state, project(m, 0.4, 0.6).state)
    with pytest.raises(ValueError, match=r"32x31 = 992 cells of 0.1 m, more than max_cells "
                                         r"991 \(about 20 bytes a cell\)"):
        project(m, 0.4, 0.6, max_cells=991)
    far = OccupancyMap(0.1)  # two voxels at the ends of the key range: refused, not allocated
    far.set_voxels([[-3276.75, 0.05, 0.05], [3276.75, 0.05, 0.05]], 2.0)
    with pytest.raises(ValueError, match="more than max_cells"):
        project(far, 0.0, 0.1, bounds=(-3276.8, -3276.8, 3276.8, 3276.8))


def test_a_whole_floor_of_laser_scans_projects_by_its_leaves():
    """A 200 m x 200 m laser map at 0.2 m: the default band, and a band 200 m tall (4e8
    voxels to sample, 1000 layers), take the same leaves and the same time."""
    sys.path.insert(0, str(ROOT / "bench"))
    from projection import building_map
    m = building_map(200.0, 0.2, 25.0)
    start = time.perf_counter()
    grid = project(m, 0.05, 2.0)
    thin = time.perf_counter() - start
    start = time.perf_counter()
    tall = project(m, -100.0, 100.0)
    assert time.perf_counter() - start < 3 * thin + 1.0
    np.testing.assert_array_equal(tall.state, grid.state)
    assert grid.state.shape == (1002, 1002)
    # the walls: 4 x 200 m outer, 6 x 80 m across, 4 x 30 m along (one cell thick or two)
    assert (int((grid.state == OCCUPIED).sum()), int((grid.state == FREE).sum())) == \
        (7751, 962462)
    # cell for cell against sampling where it is cheap: a 40 m x 30 m corner
    assert_same(m, 0.05, 2.0, bounds=(-1.0, 45.0, 39.0, 75.0))
