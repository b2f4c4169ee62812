"""Pictures that read at any size (view --png, the demo's figures): the extent is where the
bulk of the occupied voxels is, the data fills the panels, no two tick labels overlap."""

import math

import numpy as np
import pytest
from PIL import Image

from conftest import ROOT
from octofuse import OccupancyMap
from octofuse.config import MappingConfig
from octofuse.pipeline import build_map
from octofuse.sensors import URG_04LX, LaserScanner, horizontal_fov_span

pytest.importorskip("matplotlib")
from octofuse import viewer  # noqa: E402

EXAMPLES = ROOT / "data" / "examples"


def example_map(*names, resolution=0.05) -> OccupancyMap:
    return build_map(MappingConfig(resolution=resolution), [str(EXAMPLES / n) for n in names]).map


# -- a 200 m building seen by a laser -------------------------------------------------------
WALLS = [  # (x0, y0, x1, y1): outer walls with a door in the south and the east wall
    (0, 0, 90, 0), (96, 0, 200, 0), (200, 0, 200, 50), (200, 56, 200, 120),
    (200, 120, 0, 120), (0, 120, 0, 0), (100, 0, 100, 80)]  # and an inner wall
POSES = [(20, 60), (60, 30), (60, 100), (140, 90), (180, 30), (150, 15), (120, 60)]
LONG_LASER = LaserScanner("long_range", 1440, -math.pi, 2 * math.pi / 1440, min_range=0.1,
                          max_range=80.0)


def ranges_to_walls(x: float, y: float) -> np.ndarray:
    """Per beam of LONG_LASER at (x, y), heading +x: the distance to the nearest wall."""
    a = LONG_LASER.angles
    d = np.stack([np.cos(a), np.sin(a)], -1)
    best = np.full(len(a), np.inf)
    for x0, y0, x1, y1 in WALLS:
        e = np.array([x1 - x0, y1 - y0], float)
        w = np.array([x0 - x, y0 - y], float)
        den = d[:, 0] * (-e[1]) - d[:, 1] * (-e[0])
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (w[0] * (-e[1]) - w[1] * (-e[0])) / den
            s = (d[:, 0] * w[1] - d[:, 1] * w[0]) / den
        hit = (np.abs(den) > 1e-12) & (t > 0) & (s >= 0) & (s <= 1)
        best = np.where(hit & (t < best), t, best)
    return best


@pytest.fixture(scope="module")
def building() -> OccupancyMap:
    """The building at 0.2 m: walls hit within 80 m, free rays to 80 m (out through the
    doors too), and three stray hits 300 m away."""
    from octofuse.poses import planar_pose

    m = OccupancyMap(0.2)
    for x, y in POSES:
        pose = planar_pose(x, y, 0.0)
        pose[2, 3] = 0.5
        m.insert_scan(ranges_to_walls(x, y), scanner=LONG_LASER, pose=pose)
    m.set_voxels(np.array([[300.1, 300.1, 0.5], [310.1, 305.1, 0.5], [-290.1, 320.1, 0.5]]), 2.0)
    return m


def rendered(tmp_path, m: OccupancyMap, free=False, poses=None, name="m.png"):
    view = viewer.view_of(m, free=free, poses=poses)
    r = viewer.render_png(view, tmp_path / name, "test")
    with Image.open(r.path) as picture:
        img = np.asarray(picture.convert("RGB"), float) / 255.0
    return view, r, img


def voxel_pixels(img: np.ndarray, box) -> tuple:
    """The pixel box (x0, y0, x1, y1) of voxel-coloured pixels inside ``box``, and their
    count: viridis is saturated and never light (white background, black text, grey
    panes, light-blue free space are none of them)."""
    x0, y0, x1, y1 = box
    part = img[y0:y1, x0:x1]
    voxel = (part.max(axis=2) - part.min(axis=2) > 0.15) & (part.min(axis=2) < 0.5)
    rows, cols = np.nonzero(voxel)
    if len(rows) == 0:
        return None, 0
    return (x0 + cols.min(), y0 + rows.min(), x0 + cols.max() + 1, y0 + rows.max() + 1), len(rows)


def fill(data, axes) -> tuple:
    return ((data[2] - data[0]) / (axes[2] - axes[0]), (data[3] - data[1]) / (axes[3] - axes[1]))


def assert_apart(boxes, size) -> None:
    """No two of the pixel boxes (x0, y0, x1, y1) overlap, and all lie in the picture."""
    for i, a in enumerate(boxes):
        assert 0 <= a[0] < a[2] <= size[0] and 0 <= a[1] < a[3] <= size[1], a
        for b in boxes[i + 1:]:
            assert a[2] <= b[0] or b[2] <= a[0] or a[3] <= b[1] or b[3] <= a[1], (a, b)


def test_robust_range_keeps_edge_walls_and_drops_far_strays():
    rng = np.random.default_rng(0)
    floor = rng.uniform(0, 5, 2000)
    wall = np.full(5, 5.02)  # 0.25 % of the values: beyond the 99.5 % quantile, still kept
    strays = np.array([80.0, 81.0, -60.0])
    lo, hi = viewer.robust_range(np.concatenate([floor, wall, strays]))
    assert lo == pytest.approx(floor.min()) and hi == pytest.approx(5.02)
    assert viewer.robust_range(np.full(10, 0.35)) == (0.35, 0.35)


@pytest.mark.parametrize("names, resolution, hidden", [
    (("kinect_sequence.npz",), 0.05, 0),        # a small room, 3 depth frames
    (("urg_sequence.npz",), 0.05, 0),           # a flat laser map: z one voxel thick
    (("corridor_scans.log",), 0.1, 0),          # long and narrow
    # all together (the corridor closed at x = 4 m: no far hits to leave out)
    (("kinect_sequence.npz", "urg_sequence.npz", "room_cloud.ply", "corridor_scans.log"), 0.1,
     0),
])
def test_example_maps_fill_their_panels(tmp_path, names, resolution, hidden):
    m = example_map(*names, resolution=resolution)
    view, r, img = rendered(tmp_path, m)
    top = r.panel("top-down")
    data, count = voxel_pixels(img, top.axes_px)
    assert count > 100
    fx, fy = fill(data, top.axes_px)
    lo, hi = view.limits()
    span = hi[:2] - lo[:2]
    # the data fill the panel along its longer side; across, as far as the extent's shape
    # lets (a corridor's width is widened to a sixth of its length)
    long_fill, short_fill = (fx, fy) if span[0] >= span[1] else (fy, fx)
    assert long_fill > 0.88, (fx, fy)
    assert short_fill > 0.85 * min(1.0, 6 * span.min() / span.max()), (fx, fy)
    oblique = r.panel("oblique")
    ox, oy = fill(oblique.data_px, oblique.axes_px)
    assert max(ox, oy) > 0.55, (ox, oy)
    assert r.hidden == hidden
    assert 1000 <= r.size_px[0] <= 1700 and 450 <= r.size_px[1] <= 1450  # README-sized
    assert len(r.tick_labels_px) >= 12
    assert_apart(r.tick_labels_px, r.size_px)


def test_a_200_m_building_with_far_hits_and_free_rays(tmp_path, building):
    # the walls set the extent: 200 m x 120 m and 4 % margins, not the strays 300 m away
    # nor the free rays running 80 m out of the doors
    assert viewer.view_of(building).limits()[0][:2] == pytest.approx([-8.1, -4.9], abs=0.3)
    view, r, img = rendered(tmp_path, building, free=True)
    lo, hi = view.limits()
    np.testing.assert_allclose(lo[:2], [-8.1, -4.9], atol=0.3)
    np.testing.assert_allclose(hi[:2], [208.1, 124.9], atol=0.3)
    assert r.hidden == 3
    data, count = voxel_pixels(img, r.panel("top-down").axes_px)
    fx, fy = fill(data, r.panel("top-down").axes_px)
    assert fx > 0.9 and fy > 0.9, (fx, fy)
    assert_apart(r.tick_labels_px, r.size_px)


def test_flat_map_z_ticks_do_not_overlap(tmp_path):
    m = example_map("urg_sequence.npz", resolution=0.1)
    view = viewer.view_of(m)
    fig, _, tick_labels = viewer.draw_maps({"map": view})
    try:
        fig.canvas.draw()
        assert_apart(tick_labels(), fig.canvas.get_width_height())
        oblique = next(ax for ax in fig.axes if ax.name == "3d")
        assert 1 <= len(viewer.drawn_tick_labels(oblique.zaxis)) <= 2  # a 0.3 m z axis
        assert len(viewer.drawn_tick_labels(oblique.xaxis)) >= 3
    finally:
        fig.clf()


def test_several_maps_share_extent_and_height_scale_without_stray_labels():
    maps = {"camera": example_map("kinect_frame.npz", resolution=0.1),
            "laser": example_map("urg_scan.npz", resolution=0.1),
            "fused": example_map("kinect_frame.npz", "urg_scan.npz", resolution=0.1)}
    views = {n: viewer.view_of(m) for n, m in maps.items()}
    fig, _, tick_labels = viewer.draw_maps(views, "examples", titles={n: n for n in maps})
    try:
        fig.canvas.draw()
        assert_apart(tick_labels(), fig.canvas.get_width_height())
        tops = [ax for ax in fig.axes if ax.name == "rectilinear" and ax.get_title()]
        obliques = [ax for ax in fig.axes if ax.name == "3d"]
        assert len(tops) == len(obliques) == 3
        for axes in (tops, obliques):
            assert len({(ax.get_xlim(), ax.get_ylim()) for ax in axes}) == 1
        assert len({ax.get_zlim() for ax in obliques}) == 1
        # nothing between the last panel and the colour bar: no panel's labels reach it,
        # and the 3D panels carry no z label (the colour bar gives the heights)
        renderer = fig.canvas.get_renderer()
        bar = fig.axes[-1].get_window_extent(renderer)
        for ax in tops + obliques:
            assert not ax.get_tightbbox(renderer).overlaps(bar)
        assert all(ax.get_zlabel() == "" for ax in obliques)
        title = fig.get_suptitle() and fig._suptitle.get_window_extent(renderer)
        for ax in tops:
            assert not ax.title.get_window_extent(renderer).overlaps(title)
    finally:
        fig.clf()


def test_laser_field_of_view_spans_every_beam():
    assert URG_04LX.horizontal_fov_deg == pytest.approx(682 * 360 / 1024)
    assert f"{URG_04LX.horizontal_fov_deg:.0f}" == "240"
    a0, a1 = horizontal_fov_span(URG_04LX, np.eye(4))
    assert a0 == pytest.approx(-a1) and a1 - a0 == pytest.approx(239.765625)


def test_slice_draws_the_trajectory_and_every_poses_field_of_view():
    from matplotlib.figure import Figure

    from octofuse.eval import plots
    from octofuse.poses import planar_pose
    from octofuse.sensors import kinect_laser_rig

    rig = kinect_laser_rig()
    bodies = np.stack([planar_pose(0.0, 0.0, 0.0), planar_pose(3.0, 0.0, np.pi / 2)])
    lo, hi = np.array([-5.0, -5.0]), np.array([8.0, 8.0])
    fields = {name: (xs, ys, seen) for name, _, xs, ys, seen in
              plots.sensor_fields(rig, bodies, lo, hi)}
    xs, ys, seen = fields["camera"]

    def at(x, y):
        return seen[np.argmin(np.abs(ys - y)), np.argmin(np.abs(xs - x))]

    # ahead of the first pose (+x), ahead of the second (+y from (3, 0)), behind both
    assert at(2.0, 0.0) and at(3.0, 2.0) and not at(-2.0, 0.0) and not at(3.0, -2.0)
    assert not at(0.3, 0.0)  # inside the camera's min range
    ax = Figure().add_subplot()
    handles = plots._draw_sensor_fields(ax, plots.sensor_fields(rig, bodies, lo, hi), bodies)
    labels = [h.get_label() for h in handles]
    assert labels == ["camera field of view along the trajectory (58°, 0.6–4 m)",
                      "laser field of view along the trajectory (240°, 0.06–4 m)",
                      "trajectory (2 poses)"]
    assert len(ax.collections) == 2  # one outline (contour) per sensor
