"""octofuse view --png: an off-screen picture that shows the map, coloured by height."""



import numpy as np
import pytest
from PIL import Image

from conftest import OCTOFUSE
from octofuse import OccupancyMap
from octofuse.viewer import _VIRIDIS, height_colours, render_png, view_of

pytest.importorskip("matplotlib")


def post_on_a_floor() -> OccupancyMap:
    """A 2 m x 2 m floor at z = 0 and a 2 m post at its centre, 0.1 m voxels."""
    m = OccupancyMap(0.1)
    xs = np.arange(0.05, 2.0, 0.1)
    floor = np.array([(x, y, 0.05) for x in xs for y in xs])
    post = np.array([(1.05, 1.05, z) for z in np.arange(0.15, 2.0, 0.1)])
    m.set_voxels(np.concatenate([floor, post]), 2.0)
    return m


def viridis_height(rgb: np.ndarray):
    """Per pixel (N, 3 in 0..1): the height fraction of the nearest viridis colour, and the
    distance to it."""
    ramp = height_colours(np.linspace(0, 1, 32), 0, 1)
    best, nearest = np.full(len(rgb), np.inf), np.zeros(len(rgb))
    for i, colour in enumerate(ramp):
        d = np.linalg.norm(rgb - colour, axis=1)
        nearest = np.where(d < best, i / 31.0, nearest)
        best = np.minimum(best, d)
    return nearest, best


def test_render_shows_the_map_coloured_by_height(tmp_path):
    m = post_on_a_floor()
    r = render_png(view_of(m), tmp_path / "v.png", "post")
    with Image.open(r.path) as picture:
        img = np.asarray(picture.convert("RGB"), float) / 255.0
    assert img.shape == (r.size_px[1], r.size_px[0], 3) and r.renderer == "matplotlib"
    # the oblique panel: colours vary with height, the post's top (high in the picture)
    # yellow, the floor dark blue, a pixel's height fraction growing up the picture
    x0, y0, x1, y1 = r.panel("oblique").data_px
    assert 0 <= x0 < x1 <= r.size_px[0] and 0 <= y0 < y1 <= r.size_px[1]
    assert (x1 - x0) * (y1 - y0) > 200 * 150
    box = img[y0:y1, x0:x1].reshape(-1, 3)[::3]  # every third pixel is plenty
    rows = np.repeat(np.arange(y0, y1), x1 - x0)[::3]
    t, dist = viridis_height(box)
    voxel = dist < 0.12  # drawn voxels, not the white background, grey panes or black text
    assert voxel.mean() > 0.15
    high, low = voxel & (t > 0.8), voxel & (t < 0.2)
    assert high.sum() > 20 and low.sum() > 300
    assert rows[high].mean() < rows[low].mean() - 50
    assert np.corrcoef(t[voxel], -rows[voxel])[0, 1] > 0.3
    # the top-down panel: the floor dark blue all over, the post's column yellow amid it
    tx0, ty0, tx1, ty1 = r.panel("top-down").data_px
    top = img[ty0:ty1, tx0:tx1]
    t_top, d_top = viridis_height(top.reshape(-1, 3))
    assert (d_top < 0.12).mean() > 0.95 and np.median(t_top) < 0.1
    # the post's column, x = y = 1.0..1.1 m of the floor's 0..2 m
    px, py = int((tx1 - tx0) * 1.05 / 2.0), int((ty1 - ty0) * (1 - 1.05 / 2.0))
    assert viridis_height(top[py - 2:py + 2, px - 2:px + 2].reshape(-1, 3))[0].min() > 0.9
    # outside the two panels' voxels and the colour bar, hardly any voxel colours
    outside = img.copy()
    outside[y0:y1, x0:x1] = 1.0
    outside[ty0:ty1, tx0:tx1] = 1.0
    outside[:, int(0.88 * r.size_px[0]):] = 1.0  # the colour bar
    _, d_out = viridis_height(outside.reshape(-1, 3)[::13])
    assert (d_out < 0.12).mean() < 0.01


def test_colour_map_ends():
    c = height_colours(np.array([0.0, 1.0, 2.0, -5.0]), 0.0, 2.0)
    np.testing.assert_allclose(c[[0, 2, 3]], _VIRIDIS[[0, -1, 0]])
    np.testing.assert_allclose(c[1], _VIRIDIS[4])


def test_cli_view_png_with_free_voxels_and_poses(tmp_path):
    import subprocess
    m = post_on_a_floor()
    m.insert_point_cloud(np.array([[1.5, 1.5, 1.0]]), origin=(0.5, 0.5, 1.0))
    m.save(tmp_path / "m.bt")
    (tmp_path / "poses.txt").write_text("0.5 0.5 0.0\n0.6 0.5 0.1\n")
    p = subprocess.run(OCTOFUSE + ["view", str(tmp_path / "m.bt"), "--png", str(tmp_path / "m.png"),
                                   "--free", "--poses", str(tmp_path / "poses.txt")],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert "2 poses" in p.stdout and "free" in p.stdout
    with Image.open(tmp_path / "m.png") as img:
        assert 1200 <= img.size[0] <= 1500 and 500 <= img.size[1] <= 800
    p = subprocess.run(OCTOFUSE + ["view", str(tmp_path / "m.bt")], capture_output=True,
                       text=True, env={"PATH": "/usr/bin:/bin"})
    assert p.returncode == 2 and "no display" in p.stderr and "--png" in p.stderr


def test_open3d_geometries_of_a_view():
    pytest.importorskip("open3d")
    from octofuse.viewer import open3d_geometries
    m = post_on_a_floor()
    poses = np.stack([np.eye(4), np.eye(4)])
    poses[1, 0, 3] = 1.0
    geoms = open3d_geometries(view_of(m, free=False, poses=poses))
    mesh = geoms[0]
    n = m.stats.occupied_leaves
    assert len(mesh.vertices) == 8 * n and len(mesh.triangles) == 12 * n
    colours = np.asarray(mesh.vertex_colors)
    z = np.asarray(mesh.vertices)[:, 2]
    assert colours[z.argmax()][0] > 0.9 and colours[z.argmin()][2] > 0.3  # yellow top, blue floor
    assert len(geoms) == 1 + 2 + 1  # voxels, two pose axes, the path between them

