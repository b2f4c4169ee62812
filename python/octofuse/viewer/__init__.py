"""Looking at a map: an Open3D window, a picture rendered off-screen, or a Rerun recording.

Occupied voxels are drawn as boxes (pruned leaves at their own size) coloured by the height
of their centre (viridis: dark blue low, yellow high); free voxels, if asked for, as small
light-blue points; sensor poses as small axes (x red, y green, z blue) joined by a line.

:func:`show` opens the Open3D window (``[sim]`` extra, and a display). :func:`render_png`
draws the view off-screen with matplotlib (``[plots]`` extra; Open3D's
``OffscreenRenderer`` needs a GPU-backed EGL or Vulkan driver, which headless machines
(CI, servers, containers) usually lack): a top-down panel and an oblique one, on the extent
where the bulk of the occupied voxels is (:meth:`View.limits`: a few far hits do not set
it), equal scales, tick labels that never overlap. :func:`log_map`, :func:`log_grid`,
:func:`log_poses` log the same things for the Rerun viewer (``[viz]`` extra; they live in
:mod:`octofuse.viewer.recording`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from octofuse._support.extras import require
from octofuse._support.files import write_atomic
from octofuse.map import OccupancyMap

# viridis at 0, 1/8, ..., 1 (matplotlib's colour map, sampled): the window and the
# pictures colour heights alike without needing matplotlib for the window.
_VIRIDIS = np.array([[0x44, 0x01, 0x54], [0x47, 0x2d, 0x7b], [0x3b, 0x52, 0x8b],
                     [0x2c, 0x72, 0x8e], [0x21, 0x91, 0x8c], [0x28, 0xae, 0x80],
                     [0x5e, 0xc9, 0x62], [0xad, 0xdc, 0x30], [0xfd, 0xe7, 0x25]]) / 255.0
FREE_COLOUR = (0.62, 0.79, 0.95)
MAX_FREE_POINTS = 200_000


def height_colours(z, z_min: float, z_max: float) -> np.ndarray:
    """RGB (N, 3) in [0, 1] for heights ``z``: viridis from ``z_min`` to ``z_max``."""
    t = np.clip((np.asarray(z, float) - z_min) / max(z_max - z_min, 1e-9), 0.0, 1.0)
    x = t * (len(_VIRIDIS) - 1)
    i = np.minimum(np.floor(x).astype(int), len(_VIRIDIS) - 2)
    f = (x - i)[:, None]
    return _VIRIDIS[i] * (1 - f) + _VIRIDIS[i + 1] * f


def robust_range(values, core: float = 0.005, gap: float = 0.1,
                 min_gap: float = 0.0) -> tuple[float, float]:
    """Where the bulk of ``values`` lies: the ``core`` and 1 - ``core`` quantiles, widened
    outwards over every value closer than ``gap`` x (their span), or ``min_gap``, to the
    last one taken. A wall at the edge of a room stays in (its voxels lie close to each
    other); a few far strays (returns at 80 m, outliers) beyond an empty stretch stay out."""
    v = np.sort(np.asarray(values, float).ravel())
    v = v[np.isfinite(v)]
    if len(v) == 0:
        raise ValueError("no finite values")
    i0, i1 = int(np.floor(core * (len(v) - 1))), int(np.ceil((1 - core) * (len(v) - 1)))
    step = max(gap * (v[i1] - v[i0]), min_gap, 1e-9)
    wide = np.flatnonzero(np.diff(v) > step)  # gap k lies between v[k] and v[k + 1]
    below, above = wide[wide < i0], wide[wide >= i1]
    lo = v[below[-1] + 1] if len(below) else v[0]
    hi = v[above[0]] if len(above) else v[-1]
    return float(lo), float(hi)


@dataclass
class View:
    """What a view of a map shows (world frame, metres)."""

    occupied_centers: np.ndarray  # (N, 3)
    occupied_sizes: np.ndarray  # (N,)
    free_centers: Optional[np.ndarray]  # (M, 3) or None
    poses: np.ndarray  # (P, 4, 4) world-from-sensor
    z_range: tuple  # heights the colours span
    free_sizes: Optional[np.ndarray] = None  # (M,)

    @property
    def colours(self) -> np.ndarray:
        return height_colours(self.occupied_centers[:, 2], *self.z_range)

    @property
    def voxel(self) -> float:
        """The finest voxel edge shown (metres)."""
        sizes = [a for a in (self.occupied_sizes, self.free_sizes) if a is not None and len(a)]
        return float(min(a.min() for a in sizes)) if sizes else 0.05

    def limits(self) -> tuple[np.ndarray, np.ndarray]:
        """The box a picture shows: on each axis the :func:`robust_range` of the occupied
        voxels' centres (of the free ones' if none is occupied) and the poses, holding the
        voxels at its ends whole, with a margin of 4 % of its side on each axis (at least a
        voxel). Voxels outside it are not drawn."""
        parts = [self.occupied_centers] if len(self.occupied_centers) else \
            [self.free_centers] if self.free_centers is not None and len(self.free_centers) else []
        parts.append(self.poses[:, :3, 3])
        pts = np.concatenate([p.reshape(-1, 3) for p in parts])
        voxel = self.voxel
        rng = np.array([robust_range(pts[:, i], min_gap=4 * voxel) for i in range(3)])
        lo, hi = rng[:, 0], rng[:, 1]
        sizes = self.occupied_sizes if len(self.occupied_sizes) else self.free_sizes
        half = 0.5 * float(sizes.max()) if sizes is not None and len(sizes) else 0.0
        half = min(half, 0.1 * float((hi - lo).max()) + voxel / 2)
        margin = np.maximum((hi - lo) * 0.04, voxel)
        return lo - half - margin, hi + half + margin


def view_of(m: OccupancyMap, free: bool = False, poses=None, z_range=None) -> View:
    """The voxels and poses a view of ``m`` shows; ``poses`` is (P, 4, 4) or None; colours
    span ``z_range`` (default: the :func:`robust_range` of the occupied voxels' heights)."""
    centers, sizes, _ = m.leaves("occupied")
    free_centers = free_sizes = None
    if free:
        free_centers, free_sizes, _ = m.leaves("free")
        if len(free_centers) > MAX_FREE_POINTS:  # keep the window responsive
            pick = np.sort(np.random.default_rng(0).choice(len(free_centers), MAX_FREE_POINTS,
                                                           replace=False))
            free_centers, free_sizes = free_centers[pick], free_sizes[pick]
    p = np.zeros((0, 4, 4)) if poses is None else np.asarray(poses, float).reshape(-1, 4, 4)
    if len(centers) == 0 and (free_centers is None or len(free_centers) == 0) and len(p) == 0:
        raise ValueError("the map holds no occupied voxels: nothing to show")
    if z_range is None:
        z_range = robust_range(centers[:, 2], min_gap=4 * m.resolution) if len(centers) \
            else (0.0, 1.0)
        if z_range[1] - z_range[0] < m.resolution:  # a flat map: one voxel's span
            mid = 0.5 * (z_range[0] + z_range[1])
            z_range = (mid - m.resolution / 2, mid + m.resolution / 2)
    return View(centers, sizes, free_centers, p, tuple(z_range), free_sizes)


def _box_mesh(o3d, centers: np.ndarray, sizes: np.ndarray, colours: np.ndarray):
    """One TriangleMesh of axis-aligned boxes (8 vertices, 12 triangles each)."""
    corners = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
    faces = np.array([[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
                      [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]])
    v = (centers[:, None, :] + corners[None] * sizes[:, None, None]).reshape(-1, 3)
    t = (faces[None] + 8 * np.arange(len(centers))[:, None, None]).reshape(-1, 3)
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(t))
    mesh.vertex_colors = o3d.utility.Vector3dVector(np.repeat(colours, 8, axis=0))
    mesh.compute_vertex_normals()
    return mesh


def open3d_geometries(view: View) -> list:
    """The Open3D geometries of a view: the voxel boxes, free points, pose axes and path."""
    o3d = require("open3d", "the 3D window")
    out = []
    if len(view.occupied_centers):
        out.append(_box_mesh(o3d, view.occupied_centers, view.occupied_sizes, view.colours))
    if view.free_centers is not None and len(view.free_centers):
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(view.free_centers))
        cloud.paint_uniform_color(FREE_COLOUR)
        out.append(cloud)
    if len(view.poses):
        lo, hi = view.limits()
        size = float((hi - lo).max()) * 0.04
        for pose in view.poses:
            out.append(o3d.geometry.TriangleMesh.create_coordinate_frame(size).transform(pose))
        if len(view.poses) > 1:
            pts = view.poses[:, :3, 3]
            lines = np.stack([np.arange(len(pts) - 1), np.arange(1, len(pts))], axis=1)
            path = o3d.geometry.LineSet(o3d.utility.Vector3dVector(pts),
                                        o3d.utility.Vector2iVector(lines))
            path.paint_uniform_color((0.2, 0.2, 0.2))
            out.append(path)
    return out


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def show(view: View, title: str = "octofuse") -> None:
    """Opens an Open3D window on the view (blocks until it is closed)."""
    geometries = open3d_geometries(view)
    if not has_display():
        raise ValueError("no display to open a window on (DISPLAY is not set): render a "
                         "picture with --png OUT instead")
    o3d = require("open3d", "the 3D window")
    o3d.visualization.draw_geometries(geometries, window_name=title)


# -- pictures (matplotlib) ----------------------------------------------------------------
#: Pictures are drawn at this resolution: a 1200-pixel-wide figure is 8 inches, and its
#: 7-point tick labels stay legible when a README shows it scaled to 800 pixels.
DPI = 150
TICK_PT, LABEL_PT, TITLE_PT = 7, 8, 9
#: Above this many voxels the oblique panel draws the voxels of a coarser grid (2, 4, ...
#: times the finest voxel), so a large map draws in seconds; the top-down panel is exact.
MAX_OBLIQUE_VOXELS = 60_000
#: The top-down panel's cells are at least this many pixels wide, the oblique panel's
#: squares this many points (a thin wall stays visible in a large map).
MIN_CELL_PX = 2.0
MIN_MARKER_PT = 1.3
#: The longer horizontal side of a picture's extent is at most this many times the shorter
#: (a corridor's is widened to it, so its top-down panel stays readable).
MAX_ASPECT = 6.0
ELEVATION, AZIMUTH = 30.0, -60.0


@dataclass
class Panel:
    """Where one panel of a picture is, in pixels (x0, y0, x1, y1; y down from the top)."""

    name: str
    axes_px: tuple
    data_px: tuple  # the box the drawn voxels span; (0, 0, 0, 0) when none is drawn


@dataclass
class Rendering:
    """A picture written by :func:`render_png`, and where its panels and voxels are."""

    path: Path
    renderer: str
    size_px: tuple  # (width, height)
    panels: list  # Panel: "top-down" and "oblique" (of several maps: "NAME top-down", ...)
    hidden: int = 0  # occupied voxels outside the picture's extent (not drawn)
    #: (x0, y0, x1, y1) of every tick label drawn (pixels, y down): none overlaps another
    tick_labels_px: list = field(default_factory=list)

    def panel(self, name: str) -> Panel:
        return next(p for p in self.panels if p.name == name)


def shared_limits(views: Sequence[View]) -> tuple[np.ndarray, np.ndarray]:
    """Corners holding every view's :meth:`View.limits` (for panels drawn to one scale)."""
    corners = [v.limits() for v in views]
    return (np.min([c[0] for c in corners], axis=0), np.max([c[1] for c in corners], axis=0))


def shared_z_range(views: Sequence[View]) -> tuple:
    return (min(v.z_range[0] for v in views), max(v.z_range[1] for v in views))


def _pyplot():
    matplotlib = require("matplotlib", "rendering a picture")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def oblique_shape(extent, elevation: float = ELEVATION, azimuth: float = AZIMUTH) -> float:
    """Height / width of a box of sides ``extent`` (dx, dy, dz) seen from ``elevation`` and
    ``azimuth`` (degrees) in an orthographic projection, as the oblique panel draws it."""
    dx, dy, dz = (float(v) for v in extent)
    phi, theta = np.radians(azimuth), np.radians(elevation)
    width = abs(dx * np.sin(phi)) + abs(dy * np.cos(phi))
    height = (abs(dx * np.cos(phi)) + abs(dy * np.sin(phi))) * np.sin(theta) \
        + dz * np.cos(theta)
    return height / max(width, 1e-9)


def _layout(n: int, extent, elevation: float, azimuth: float, title: bool,
            column_titles: bool):
    """The figure's size and its panels' rectangles (left, bottom, width, height), inches:
    each map's top-down panel (shaped like the extent's x / y) and oblique panel (shaped
    like the projected box, with room for its labels), and the colour bar. One map: the
    panels side by side (above each other for a wide extent); several: a column each,
    top-down above oblique."""
    a = min(max(extent[0] / extent[1], 1 / 6), 6.0)
    left, bottom, gap, right = 0.62, 0.48, 0.5, 0.95
    top = 0.15 + 0.27 * title + 0.2 * column_titles
    w = 3.7 if n == 1 else 2.7
    tw, th = (w, w / a) if a >= 1 / 1.3 else (1.3 * w * a, 1.3 * w)
    ow = w
    oh = float(np.clip(0.84 * w * oblique_shape(extent, elevation, azimuth) + 0.6,
                       0.45 * w, 1.15 * w))
    if n == 1 and a < 1.6:
        body = max(th, oh)
        size = (left + tw + gap + ow + right, bottom + body + top)
        tops = [(left, bottom + (body - th) / 2, tw, th)]
        obliques = [(left + tw + gap * 0.6, bottom + (body - oh) / 2, ow, oh)]
    elif n == 1:  # a wide extent: the top-down panel across the figure, the oblique below
        wide = 2 * w + gap
        tw, th, ow = wide, wide / a, wide
        oh = float(np.clip(0.84 * wide * oblique_shape(extent, elevation, azimuth) + 0.6,
                           0.45 * w, 1.15 * w))
        size = (left + wide + right, bottom + th + gap + oh * 0.9 + top)
        tops = [(left, bottom + oh * 0.9 + gap, tw, th)]
        obliques = [(left, bottom * 0.3, ow, oh)]
    else:
        size = (left + n * w + (n - 1) * gap + right, bottom + th + gap + oh * 0.9 + top)
        tops = [(left + i * (w + gap) + (w - tw) / 2, bottom + oh * 0.9 + gap, tw, th)
                for i in range(n)]
        obliques = [(left + i * (w + gap), bottom * 0.3, ow, oh) for i in range(n)]
    body = size[1] - bottom - top
    bar = (size[0] - right + 0.2, bottom + 0.15 * body, 0.12, 0.7 * body)
    return size, tops, obliques, bar


def _readable(lo: np.ndarray, hi: np.ndarray):
    """The extent widened about its centre where a picture needs it: the shorter horizontal
    side to at least 1 / MAX_ASPECT of the longer."""
    lo, hi = lo.copy(), hi.copy()
    span = hi[:2] - lo[:2]
    short = int(np.argmin(span))
    need = span.max() / MAX_ASPECT
    if span[short] < need:
        mid = 0.5 * (lo[short] + hi[short])
        lo[short], hi[short] = mid - need / 2, mid + need / 2
    return lo, hi


def _rect(fig, rect, size) -> list:
    return [rect[0] / size[0], rect[1] / size[1], rect[2] / size[0], rect[3] / size[1]]


def _locator():
    from matplotlib.ticker import MaxNLocator

    return MaxNLocator(nbins=6, steps=[1, 2, 2.5, 5, 10])


def _set_up_top_down(ax, lo, hi) -> None:
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m)", fontsize=LABEL_PT, labelpad=2)
    ax.set_ylabel("y (m)", fontsize=LABEL_PT, labelpad=2)
    ax.tick_params(labelsize=TICK_PT, pad=2)
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_locator(_locator())


def _set_up_oblique(ax, lo, hi, elevation: float, azimuth: float) -> None:
    ax.view_init(elev=elevation, azim=azimuth)
    ax.set_proj_type("ortho")  # one scale everywhere in the box, as the layout assumes
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(hi - lo))  # equal scales on the three axes
    ax.autoscale(False)
    ax.set_xlabel("x (m)", fontsize=LABEL_PT, labelpad=-4)
    ax.set_ylabel("y (m)", fontsize=LABEL_PT, labelpad=-4)
    ax.tick_params(labelsize=TICK_PT, pad=-2)
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(_locator())
    # The z axis of a flat map is a few pixels long: its heights are read off the colour
    # bar instead of a label floating beside a flat box.
    ax.set_zlabel("")


def _fit_box(ax, lo, hi, fill: float = 0.84) -> None:
    """Zooms a 3D axes (drawn once at zoom 1) so its box, as projected, spans ``fill`` of the
    axes' rectangle's width or height (the rest holds the tick labels): mplot3d's own fit
    leaves a flat box small."""
    from mpl_toolkits.mplot3d import proj3d

    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    x, y, _ = proj3d.proj_transform(corners[:, 0], corners[:, 1], corners[:, 2], ax.get_proj())
    px = ax.transData.transform(np.column_stack([x, y]))
    extent = px.max(axis=0) - px.min(axis=0)
    # mplot3d draws into a square inside the rectangle it was given, and not clipped: the
    # box may take the whole rectangle
    box = ax.get_position(original=True).transformed(ax.figure.transFigure)
    zoom = fill * min(box.width / max(extent[0], 1e-9), box.height / max(extent[1], 1e-9))
    ax.set_box_aspect(tuple(hi - lo), zoom=float(np.clip(zoom, 0.5, 4.0)))


def _label_long_axes(ax, lo, hi, shortest_px: float = 60.0) -> None:
    """Leaves the label off a 3D axis drawn shorter than ``shortest_px`` (a corridor's
    width): it would float away from its few ticks."""
    from mpl_toolkits.mplot3d import proj3d

    for i, axis in enumerate((ax.xaxis, ax.yaxis)):
        ends = np.array([lo, lo])
        ends[1, i] = hi[i]
        x, y, _ = proj3d.proj_transform(ends[:, 0], ends[:, 1], ends[:, 2], ax.get_proj())
        px = ax.transData.transform(np.column_stack([x, y]))
        if np.linalg.norm(px[1] - px[0]) < shortest_px:
            axis.set_label_text("")


def _axes_of(ax) -> list:
    return [ax.xaxis, ax.yaxis] + ([ax.zaxis] if hasattr(ax, "zaxis") else [])


def drawn_tick_labels(axis) -> list:
    """(tick label, value) of the major ticks an axis drew at the last draw: inside its view
    interval, visible and not empty. (Read from the ticks themselves: asking the axis for
    its labels would place a 3D axis's labels the 2D way until the next draw.)"""
    lo, hi = sorted(axis.get_view_interval())
    eps = (hi - lo) * 1e-9
    ticks = axis.majorTicks[:len(axis.get_majorticklocs())]
    return [(t.label1, t.get_loc()) for t in ticks
            if t.get_loc() is not None and lo - eps <= t.get_loc() <= hi + eps
            and t.label1.get_visible() and t.label1.get_text()]


def _overlap(a, b, pad: float) -> bool:
    return (a.x0 < b.x1 + pad and b.x0 < a.x1 + pad and a.y0 < b.y1 + pad
            and b.y0 < a.y1 + pad)


def space_tick_labels(fig, axes, pad_px: float = 2.0, rounds: int = 12) -> None:
    """Thins the ticks of ``axes`` until no two drawn tick labels of the figure overlap
    (boxes ``pad_px`` apart): of two that clash, the axis with more labels (the z axis on
    a tie) takes fewer ticks, and one whose labels cannot thin further loses the clashing
    one. Every clash of a round is settled before the figure is drawn again."""
    from matplotlib.ticker import FixedLocator, MaxNLocator

    for _ in range(rounds):
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        items = [(axis, v, t.get_window_extent(renderer)) for ax in axes
                 for axis in _axes_of(ax) for t, v in drawn_tick_labels(axis)]
        count = {}
        for axis, _, _ in items:
            count[axis] = count.get(axis, 0) + 1
        thin = {}  # axis -> a value whose label clashed
        for i in range(len(items)):
            for j in range(i + 1, len(items)):
                (a1, v1, b1), (a2, v2, b2) = items[i], items[j]
                if a1 in thin or a2 in thin or not _overlap(b1, b2, pad_px):
                    continue
                first = (count[a1], a1.axis_name == "z") > (count[a2], a2.axis_name == "z")
                axis, value = (a1, v1) if first else (a2, v2)
                thin[axis] = value
        if not thin:
            return
        for axis, value in thin.items():
            n = count[axis]
            if n >= 4:
                axis.set_major_locator(MaxNLocator(nbins=n - 2, steps=[1, 2, 2.5, 5, 10]))
            else:
                axis.set_major_locator(FixedLocator([v for _, v in drawn_tick_labels(axis)
                                                     if v != value]))


def _first_ticks(fig, axes) -> None:
    """Tick counts to start from: about one label per 3.5 label widths of the axis's drawn
    length (space_tick_labels then settles what still clashes in fewer rounds)."""
    from matplotlib.ticker import MaxNLocator

    renderer = fig.canvas.get_renderer()
    for ax in axes:
        for axis in _axes_of(ax):
            labels = drawn_tick_labels(axis)
            if len(labels) < 2:
                continue
            boxes = [t.get_window_extent(renderer) for t, _ in labels]
            centres = np.array([[b.x0 + b.x1, b.y0 + b.y1] for b in boxes]) / 2
            length = float(np.linalg.norm(centres[-1] - centres[0])) * len(labels) \
                / (len(labels) - 1)
            step = np.array(centres[-1] - centres[0]) / max(np.linalg.norm(centres[-1] - centres[0]), 1e-9)
            size = max(abs(b.width * step[0]) + abs(b.height * step[1]) for b in boxes)
            bins = int(np.clip(length / (3.5 * size), 1, 6))
            axis.set_major_locator(MaxNLocator(nbins=bins, steps=[1, 2, 2.5, 5, 10]))


def _cells(centers, sizes, values, lo, cell: float, shape: tuple):
    """Per top-down cell of ``cell`` metres from corner ``lo`` (grid ``shape`` (ny, nx)): the
    largest value of the voxels whose footprint covers it (NaN where none does)."""
    out = np.full(shape, np.nan)
    for size in np.unique(sizes):
        sel = sizes == size
        k = min(max(1, int(round(size / cell))), max(shape))
        offsets = ((np.arange(k) + 0.5) / k - 0.5) * size
        n = int(sel.sum())
        x = np.broadcast_to(centers[sel, 0, None, None] + offsets[None, :, None], (n, k, k))
        y = np.broadcast_to(centers[sel, 1, None, None] + offsets[None, None, :], (n, k, k))
        x, y = x.ravel(), y.ravel()
        v = np.repeat(values[sel], k * k)
        ix = np.floor((x - lo[0]) / cell).astype(np.int64)
        iy = np.floor((y - lo[1]) / cell).astype(np.int64)
        inside = (ix >= 0) & (ix < shape[1]) & (iy >= 0) & (iy < shape[0])
        np.fmax.at(out, (iy[inside], ix[inside]), v[inside])
    return out


def _inside(points: np.ndarray, lo, hi) -> np.ndarray:
    return np.all((points >= lo) & (points <= hi), axis=1)


def _height_cmap():
    from matplotlib.colors import ListedColormap

    return ListedColormap(height_colours(np.linspace(0, 1, 256), 0, 1), bad=(0, 0, 0, 0))


def draw_top_down(ax, view: View, lo, hi) -> tuple:
    """The top-down panel: each column's highest occupied voxel coloured by height (cells at
    least MIN_CELL_PX pixels), free columns light blue, the poses' path and headings.
    Returns the pixel box of the occupied cells (display coordinates, y up) or None."""
    from matplotlib.colors import ListedColormap, Normalize

    box = ax.get_window_extent()
    cell = max(view.voxel, MIN_CELL_PX * (hi[0] - lo[0]) / box.width,
               MIN_CELL_PX * (hi[1] - lo[1]) / box.height)
    shape = (int(np.ceil((hi[1] - lo[1]) / cell)), int(np.ceil((hi[0] - lo[0]) / cell)))
    extent = (lo[0], lo[0] + shape[1] * cell, lo[1], lo[1] + shape[0] * cell)
    if view.free_centers is not None and len(view.free_centers):
        free = _cells(view.free_centers, view.free_sizes, np.ones(len(view.free_centers)),
                      lo, cell, shape)
        ax.imshow(free, origin="lower", extent=extent, interpolation="nearest",
                  cmap=ListedColormap([FREE_COLOUR]), vmin=0, vmax=1, zorder=1)
    found = None
    if len(view.occupied_centers):
        img = _cells(view.occupied_centers, view.occupied_sizes, view.occupied_centers[:, 2],
                     lo, cell, shape)
        ax.imshow(img, origin="lower", extent=extent, interpolation="nearest",
                  cmap=_height_cmap(), norm=Normalize(*view.z_range), zorder=2)
        rows, cols = np.nonzero(~np.isnan(img))
        if len(rows):
            corners = np.array([[lo[0] + cols.min() * cell, lo[1] + rows.min() * cell],
                                [lo[0] + (cols.max() + 1) * cell, lo[1] + (rows.max() + 1) * cell]])
            found = ax.transData.transform(corners)
    _draw_poses_top_down(ax, view, lo, hi)
    ax.set_xlim(lo[0], hi[0])  # imshow sets the limits to the raster's
    ax.set_ylim(lo[1], hi[1])
    return found


def _draw_poses_top_down(ax, view: View, lo, hi) -> None:
    """Poses seen from above: each one's x, y, z axes (red, green, blue) as they project
    onto the ground (an upright axis is a point), joined by the path, the first marked."""
    from matplotlib.collections import LineCollection

    p = view.poses[_inside(view.poses[:, :3, 3], lo, hi)] if len(view.poses) else view.poses
    if not len(p):
        return
    xy = p[:, :2, 3]
    if len(p) > 1:
        ax.plot(xy[:, 0], xy[:, 1], color="0.25", linewidth=0.8, zorder=3)
    scale = 0.05 * float((hi[:2] - lo[:2]).max())
    for axis, colour in zip(range(3), ("#d62728", "#2ca02c", "#1f5fd6")):
        ends = xy + p[:, :2, axis] * scale
        ax.add_collection(LineCollection(np.stack([xy, ends], axis=1), colors=colour,
                                         linewidths=1.1, zorder=4))
    ax.plot(xy[:1, 0], xy[:1, 1], marker="o", markersize=3.0, color="black",
            linestyle="none", zorder=5)


def _coarser(centers: np.ndarray, sizes: np.ndarray, voxel: float, most: int):
    """At most ``most`` voxels: above that, one per cell of a grid 2, 4, ... times ``voxel``
    (at the cell's centre, the size of the cell or of its largest leaf)."""
    cell = voxel
    while len(centers) > most:
        cell *= 2
        keys, which = np.unique(np.floor(centers / cell).astype(np.int64), axis=0,
                                return_inverse=True)
        if len(keys) <= most:
            largest = np.full(len(keys), cell)
            np.maximum.at(largest, which.ravel(), sizes)
            return (keys + 0.5) * cell, largest
    return centers, sizes


def _pixels_per_metre(ax, lo, hi) -> float:
    """The scale of a 3D axes' orthographic projection: pixels per metre."""
    from mpl_toolkits.mplot3d import proj3d

    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    x, y, _ = proj3d.proj_transform(corners[:, 0], corners[:, 1], corners[:, 2], ax.get_proj())
    px = ax.transData.transform(np.column_stack([x, y]))
    phi = np.radians(ax.azim)
    metres = abs((hi[0] - lo[0]) * np.sin(phi)) + abs((hi[1] - lo[1]) * np.cos(phi))
    return float(np.ptp(px[:, 0])) / max(metres, 1e-9)


def draw_oblique(ax, view: View, lo, hi) -> Optional[np.ndarray]:
    """The oblique panel: voxels as squares sized by the voxel (at least MIN_MARKER_PT) and
    coloured by height, free voxels as light-blue points, poses as axes (x red, y green,
    z blue) joined by a line. Returns the voxel centres drawn (for their pixel box).
    Unclipped: mplot3d clips to a square inside the panel, and the box may be wider."""
    points_per_metre = _pixels_per_metre(ax, lo, hi) * 72.0 / ax.figure.dpi
    if view.free_centers is not None and len(view.free_centers):
        keep = _inside(view.free_centers, lo, hi)
        f, _ = _coarser(view.free_centers[keep], view.free_sizes[keep], view.voxel,
                        MAX_OBLIQUE_VOXELS)
        ax.scatter(f[:, 0], f[:, 1], f[:, 2], s=0.3, color=FREE_COLOUR, alpha=0.25,
                   depthshade=False, linewidths=0, clip_on=False)
    keep = _inside(view.occupied_centers, lo, hi)
    c, sizes = view.occupied_centers[keep], view.occupied_sizes[keep]
    c, sizes = _coarser(c, sizes, view.voxel, MAX_OBLIQUE_VOXELS)
    if len(c):
        ax.scatter(c[:, 0], c[:, 1], c[:, 2],
                   s=np.maximum(points_per_metre * sizes, MIN_MARKER_PT) ** 2,
                   c=height_colours(c[:, 2], *view.z_range), marker="s", linewidths=0,
                   depthshade=True, clip_on=False)
    p = view.poses[_inside(view.poses[:, :3, 3], lo, hi)] if len(view.poses) else view.poses
    scale = float((hi - lo).max()) * 0.06
    for pose in p:
        o = pose[:3, 3]
        for axis, colour in zip(range(3), ("r", "g", "b")):
            d = pose[:3, axis] * scale
            ax.plot([o[0], o[0] + d[0]], [o[1], o[1] + d[1]], [o[2], o[2] + d[2]], colour,
                    linewidth=1.0, clip_on=False)
    if len(p) > 1:
        ax.plot(p[:, 0, 3], p[:, 1, 3], p[:, 2, 3], color="0.25", linewidth=0.8, clip_on=False)
    return c if len(c) else None


def height_colour_bar(fig, cax, z_range, label: str = "height z (m)"):
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    bar = fig.colorbar(ScalarMappable(Normalize(*z_range), _height_cmap()), cax=cax)
    bar.set_label(label, fontsize=LABEL_PT)
    bar.ax.tick_params(labelsize=TICK_PT)
    bar.ax.yaxis.set_major_locator(_locator())
    return bar


def draw_maps(views: dict, title: str = "", limits=None, z_range=None, size_px=None,
              elevation: float = ELEVATION, azimuth: float = AZIMUTH, titles=None):
    """A figure of one or more views (name -> :class:`View`) on one extent (``limits``,
    default :func:`shared_limits`) and one height scale (``z_range``): per view a top-down
    panel and an oblique one, equal scales on every axis, one colour bar, tick labels that
    do not overlap. ``titles`` (name -> text) head the columns. Returns the figure and two
    functions giving, once it has been drawn, its :class:`Panel` list and its tick labels'
    pixel boxes."""
    from mpl_toolkits.mplot3d import proj3d

    plt = _pyplot()
    lo, hi = shared_limits(list(views.values())) if limits is None else limits
    lo, hi = _readable(np.asarray(lo, float), np.asarray(hi, float))
    z_range = shared_z_range(list(views.values())) if z_range is None else z_range
    size, tops, obliques, bar = _layout(len(views), hi - lo, elevation, azimuth, bool(title),
                                        bool(titles))
    fig = plt.figure(figsize=size if size_px is None else (size_px[0] / DPI, size_px[1] / DPI),
                     dpi=DPI)
    panels = []
    for (name, view), t, o in zip(views.items(), tops, obliques):
        top = fig.add_axes(_rect(fig, t, size))
        _set_up_top_down(top, lo, hi)
        oblique = fig.add_axes(_rect(fig, o, size), projection="3d")
        _set_up_oblique(oblique, lo, hi, elevation, azimuth)
        if titles and name in titles:
            top.set_title(titles[name], fontsize=TITLE_PT, pad=4)
        panels.append((name, view, top, oblique))
    cax = fig.add_axes(_rect(fig, bar, size))
    height_colour_bar(fig, cax, z_range)
    if title:
        fig.suptitle(title, fontsize=TITLE_PT + 1, y=1 - 0.1 / fig.get_size_inches()[1],
                     va="top")
    fig.canvas.draw()  # lays the 3D axes out, for their projections; places the labels
    for _, _, _, oblique in panels:
        _fit_box(oblique, lo, hi)
        _label_long_axes(oblique, lo, hi)
    ticked = [a for _, _, t, o in panels for a in (t, o)] + [cax]
    _first_ticks(fig, ticked)
    space_tick_labels(fig, ticked)
    drawn = []
    for name, view, top, oblique in panels:
        view = View(view.occupied_centers, view.occupied_sizes, view.free_centers, view.poses,
                    tuple(z_range), view.free_sizes)
        drawn.append((top, draw_top_down(top, view, lo, hi), oblique,
                      draw_oblique(oblique, view, lo, hi)))
    height = fig.get_size_inches()[1] * DPI

    def boxes(b) -> tuple:
        return (int(b[0][0]), int(height - b[1][1]), int(np.ceil(b[1][0])),
                int(np.ceil(height - b[0][1])))

    def tick_label_boxes() -> list:
        renderer = fig.canvas.get_renderer()
        return [boxes(((b.x0, b.y0), (b.x1, b.y1))) for ax in fig.axes for axis in _axes_of(ax)
                for b in (t.get_window_extent(renderer) for t, _ in drawn_tick_labels(axis))]

    def panel_boxes() -> list:
        out = []
        for (name, *_), (top, found, oblique, centres) in zip(panels, drawn):
            prefix = "" if len(panels) == 1 else f"{name} "
            e = top.get_window_extent()
            out.append(Panel(prefix + "top-down", boxes(((e.x0, e.y0), (e.x1, e.y1))),
                             (0, 0, 0, 0) if found is None else boxes(found)))
            # the rectangle given to the panel (mplot3d's own box is a square inside it)
            e = oblique.get_position(original=True).transformed(oblique.figure.transFigure)
            data = (0, 0, 0, 0)
            if centres is not None:
                x, y, _ = proj3d.proj_transform(centres[:, 0], centres[:, 1], centres[:, 2],
                                                oblique.get_proj())
                px = oblique.transData.transform(np.column_stack([x, y]))
                data = boxes((px.min(axis=0), px.max(axis=0)))
            out.append(Panel(prefix + "oblique", boxes(((e.x0, e.y0), (e.x1, e.y1))), data))
        return out

    return fig, panel_boxes, tick_label_boxes


def render_png(view: View, path: str | os.PathLike, title: str = "", size_px=None,
               elevation: float = ELEVATION, azimuth: float = AZIMUTH, limits=None,
               z_range=None) -> Rendering:
    """Renders the view off-screen into a PNG (matplotlib, :func:`draw_maps`): a top-down
    and an oblique panel on the view's :meth:`View.limits` (or ``limits``), coloured over
    ``z_range`` (default the view's). ``size_px`` (width, height) fixes the picture's size
    (default: from the extent's shape, about 1200 pixels wide)."""
    p = Path(path)
    if p.suffix.lower() != ".png":
        raise ValueError(f"{p}: pictures are written as .png")
    plt = _pyplot()
    lo, hi = view.limits() if limits is None else limits
    fig, panel_boxes, tick_label_boxes = draw_maps({"map": view}, title, (lo, hi),
                                                   z_range or view.z_range, size_px,
                                                   elevation, azimuth)
    hidden = int((~_inside(view.occupied_centers, lo, hi)).sum())
    try:
        write_atomic(p, lambda tmp: fig.savefig(tmp, format="png", dpi=DPI))
        size = fig.canvas.get_width_height()
        return Rendering(p, "matplotlib", size, panel_boxes(), hidden, tick_label_boxes())
    finally:
        plt.close(fig)


# Rerun: the map, a 2D grid, poses for the Rerun viewer (octofuse.viewer.recording; [viz] extra)
from octofuse.viewer.recording import log_grid, log_map, log_poses  # noqa: E402,F401
