"""Projecting trees to 2D grids, map_server files, and the Xtion paper's 2D comparison."""

import numpy as np
import pytest
import yaml
from PIL import Image

from octofuse import OccupancyMap
from octofuse.eval.fusion import fuse
from octofuse.eval.metrics import compare, occupancy_scores, project_on
from octofuse.eval.scenes import project_ground_truth
from octofuse.grid2d import Grid, project

R = 0.1


def box_room():
    """Floor free at z 0.05, walls (a 1 m x 0.8 m ring) occupied from z 0.05 to 0.45, the
    interior free up to 0.45; one interior column left unknown."""
    m = OccupancyMap(R)
    occ, free = [], []
    for ix in range(10):
        for iy in range(8):
            wall = ix in (0, 9) or iy in (0, 7)
            if (ix, iy) == (4, 4):
                continue
            for iz in range(0, 5):
                (occ if wall else free).append(((ix + 0.5) * R, (iy + 0.5) * R, (iz + 0.5) * R))
    m.set_voxels(np.array(occ), 2.0)
    m.set_voxels(np.array(free), -2.0)
    return m


def expected():
    e = np.zeros((10, 8), np.int8)
    e[[0, 9], :] = 1
    e[:, [0, 7]] = 1
    e[4, 4] = -1
    return e


def test_box_room_projects_to_the_exact_grid():
    g = project(box_room(), 0.1, 0.4)
    assert g.resolution == R and g.origin == (0.0, 0.0)
    np.testing.assert_array_equal(g.state, expected())
    # above the band nothing is known
    assert (project(box_room(), 0.6, 1.0, bounds=(0, 0, 1.0, 0.8)).state == -1).all()


def test_coarser_resolution_and_free_fraction():
    g = project(box_room(), 0.1, 0.4, resolution=0.2)
    assert g.state.shape == (5, 4)
    assert g.state[0, 0] == 1 and g.state[2, 2] == 0  # (4,4) unknown is merged with free cells
    with pytest.raises(ValueError, match="multiple"):
        project(box_room(), 0.1, 0.4, resolution=0.15)
    half = project(box_room(), 0.05, 0.95, min_free_fraction=0.6, bounds=(0, 0, 1.0, 0.8))
    assert (half.state[1:9, 1:7][np.array(expected()[1:9, 1:7]) == 0] == -1).all()


def test_map_server_files_round_trip(tmp_path):
    g = project(box_room(), 0.1, 0.4)
    g.origin = (-1.25, 2.5)
    written = g.save(tmp_path / "room.yaml")
    assert [p.suffix for p in written] == [".yaml", ".pgm", ".png", ".npy"]
    meta = yaml.safe_load((tmp_path / "room.yaml").read_text())
    assert meta == {"image": "room.pgm", "resolution": 0.1, "origin": [-1.25, 2.5, 0.0],
                    "negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196,
                    "mode": "trinary"}
    pgm = np.asarray(Image.open(tmp_path / "room.pgm"))
    np.testing.assert_array_equal(pgm, g.image())
    np.testing.assert_array_equal(np.asarray(Image.open(tmp_path / "room.png")), pgm)
    # the first image row is the largest y: the top-left pixel is cell (0, ny - 1)
    assert pgm[0, 0] == 0 and pgm[4 - 4 + 3, 4] == 205
    back = Grid.load(tmp_path / "room.yaml")
    np.testing.assert_array_equal(back.state, g.state)
    assert (back.resolution, back.origin) == (0.1, (-1.25, 2.5))
    np.testing.assert_array_equal(np.load(tmp_path / "room.npy"), g.state)


def test_cli_project(tmp_path):
    import subprocess

    from conftest import OCTOFUSE
    box_room().save(tmp_path / "room.bt")
    p = subprocess.run([*OCTOFUSE, "project", str(tmp_path / "room.bt"), "-o",
                        str(tmp_path / "m.yaml"), "--z-min", "0.1", "--z-max", "0.4"],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    np.testing.assert_array_equal(Grid.load(tmp_path / "m.yaml").state, expected())
    p = subprocess.run([*OCTOFUSE, "project", str(tmp_path / "room.bt"), "-o",
                        str(tmp_path / "m.yaml"), "--z-min", "1", "--z-max", "0.4"],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "z_max" in p.stderr


def test_two_grid_fusion_and_metrics_on_2d_grids():
    from octofuse.eval.experiments import run_fusion_experiment
    exp = run_fusion_experiment("kinect_laser_room", resolution=0.05, seed=0)
    band = (0.05, 1.0)
    gt2 = project_ground_truth(exp.ground_truth, *band)
    grids = [project_on(exp.maps[n], gt2, *band, name=n) for n in ("camera", "laser", "fused")]
    grids.append(fuse(grids[0], grids[1], "two_grid", name="two_grid"))
    report = compare(grids, gt2, "kinect_laser_room", exp.view_pose, reference="fused")
    rows = {r.name: r for r in report.maps}
    assert rows["fused"].fov["horizontal"].covered_degrees >= rows["camera"].fov["horizontal"].covered_degrees
    assert rows["fused"].fov["vertical"] is None
    assert rows["camera"].mahalanobis["count"] == rows["camera"].scores["map_occupied"]
    assert rows["laser"].objects["near_obstacle"]["detected"]
    scores = {g.name: occupancy_scores(g, gt2) for g in grids}
    assert scores["fused"]["recall"] > scores["camera"]["recall"]
    assert scores["fused"]["recall"] >= scores["laser"]["recall"]
    assert scores["two_grid"]["map_occupied"] >= scores["laser"]["map_occupied"]


# ---- issue 16 item 7: the incremental projection ------------------------------------------
def test_incremental_projection_equals_full_projection_cell_for_cell():
    from conftest import room_cloud
    from octofuse.grid2d import IncrementalProjection, project

    m = OccupancyMap(0.1, stamped=True)
    m.time = 0
    m.insert_point_cloud(room_cloud(1500, 0, origin=(0.0, 0.0, 1.0)), (0.0, 0.0, 1.0))
    for resolution, bounds in ((None, None), (0.3, None), (None, (-1.0, -1.5, 1.2, 2.0))):
        inc = IncrementalProjection(m, 0.3, 1.6, resolution=resolution, bounds=bounds,
                                    min_free_fraction=0.25)
        total, first_shape = inc.grid.state.size, inc.grid.state.shape
        for i, origin in enumerate([(0.5, -0.5, 1.2), (-0.8, 0.9, 0.8), (1.5, 2.0, 1.0)]):
            # a view from elsewhere (the last one also beyond the room: the tree grows), then
            # decay
            m.time = i + 1
            far = np.array([[3.5, 3.0 + 0.1 * j, 1.0] for j in range(5)]) if i == 2 else \
                np.zeros((0, 3))
            m.insert_point_cloud(np.vstack([room_cloud(800, i + 1, origin=origin), far]), origin)
            m.decay(older_than=0)
            grid = inc.update()
            full = project(m, 0.3, 1.6, resolution=resolution, bounds=bounds,
                           min_free_fraction=0.25)
            assert grid.origin == full.origin and grid.resolution == full.resolution
            np.testing.assert_array_equal(grid.state, full.state)
            np.testing.assert_array_equal(grid.probability, full.probability)
            assert 0 < inc.updated_cells < max(total, grid.state.size)
        assert inc.update().state.shape == full.state.shape and inc.updated_cells == 0
        if bounds is None and resolution is None:  # the far points grew the tree and grid
            assert full.state.shape[0] > first_shape[0] and full.state.shape[1] > first_shape[1]
    # speckles deleted become unknown cells
    m.update_voxels([[4.05, -4.05, 1.05]], [3.0])
    inc = IncrementalProjection(m, 0.3, 1.6)
    cell = tuple(np.floor((np.array([4.05, -4.05]) - inc.grid.origin) / 0.1).astype(int))
    assert inc.grid.state[cell] == 1
    assert m.delete_speckles() >= 1
    grid = inc.update()
    np.testing.assert_array_equal(grid.state, project(m, 0.3, 1.6).state)
