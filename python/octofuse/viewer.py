"""Looking at a map: an Open3D window, or a picture rendered off-screen.

Occupied voxels are drawn as boxes (pruned leaves at their own size) coloured by the height
of their centre (viridis: dark blue low, yellow high); free voxels, if asked for, as small
light-blue points; sensor poses as small axes (x red, y green, z blue) joined by a line.

:func:`show` opens the Open3D window (``[sim]`` extra, and a display). :func:`render_png`
draws the same view off-screen with matplotlib (``[plots]`` extra): Open3D's
``OffscreenRenderer`` needs a GPU-backed EGL or Vulkan driver, which headless machines
(CI, servers, containers) usually lack.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from octofuse._extras import require
from octofuse.io.files import write_atomic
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


@dataclass
class View:
    """What a view of a map shows (world frame, metres)."""

    occupied_centers: np.ndarray  # (N, 3)
    occupied_sizes: np.ndarray  # (N,)
    free_centers: Optional[np.ndarray]  # (M, 3) or None
    poses: np.ndarray  # (P, 4, 4) world-from-sensor
    z_range: tuple  # heights the colours span

    @property
    def colours(self) -> np.ndarray:
        return height_colours(self.occupied_centers[:, 2], *self.z_range)

    def limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Corners of everything shown, with a margin of 5% (at least 0.05 m)."""
        parts = [self.occupied_centers - self.occupied_sizes[:, None] / 2,
                 self.occupied_centers + self.occupied_sizes[:, None] / 2, self.poses[:, :3, 3]]
        if self.free_centers is not None:
            parts.append(self.free_centers)
        pts = np.concatenate([p.reshape(-1, 3) for p in parts])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        margin = max(float((hi - lo).max()) * 0.05, 0.05)
        return lo - margin, hi + margin


def view_of(m: OccupancyMap, free: bool = False, poses=None, z_range=None) -> View:
    """The voxels and poses a view of ``m`` shows; ``poses`` is (P, 4, 4) or None; colours
    span ``z_range`` (default: the heights of the occupied voxels)."""
    centers, sizes, _ = m.leaves("occupied")
    free_centers = None
    if free:
        free_centers, _, _ = m.leaves("free")
        if len(free_centers) > MAX_FREE_POINTS:  # keep the window responsive
            pick = np.random.default_rng(0).choice(len(free_centers), MAX_FREE_POINTS, replace=False)
            free_centers = free_centers[np.sort(pick)]
    p = np.zeros((0, 4, 4)) if poses is None else np.asarray(poses, float).reshape(-1, 4, 4)
    if len(centers) == 0 and (free_centers is None or len(free_centers) == 0) and len(p) == 0:
        raise ValueError("the map holds no occupied voxels: nothing to show")
    z = centers[:, 2] if len(centers) else np.zeros(1)
    z_range = (float(z.min()), float(z.max())) if z_range is None else tuple(z_range)
    return View(centers, sizes, free_centers, p, z_range)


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


@dataclass
class Rendering:
    """A picture written by :func:`render_png`, and where the map's voxels are in it."""

    path: Path
    renderer: str
    size_px: tuple  # (width, height)
    voxel_box_px: tuple  # (x0, y0, x1, y1): pixel rows/columns the occupied voxels span


def shared_limits(views: Sequence[View]) -> tuple[np.ndarray, np.ndarray]:
    """Corners holding every view (for panels drawn to the same scale)."""
    corners = [v.limits() for v in views]
    return (np.min([c[0] for c in corners], axis=0), np.max([c[1] for c in corners], axis=0))


def height_colour_bar(fig, axes, z_range, label: str = "voxel height z (m)"):
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import ListedColormap, Normalize

    sm = ScalarMappable(Normalize(*z_range), ListedColormap(height_colours(
        np.linspace(0, 1, 256), 0, 1)))
    return fig.colorbar(sm, ax=axes, shrink=0.6, pad=0.12, label=label)


def draw_view(ax, view: View, limits=None) -> None:
    """Draws a view into a matplotlib 3D axes: voxels as squares sized by the voxel, coloured
    by height, equal scales on the axes (within ``limits``, default the view's), labels."""
    lo, hi = view.limits() if limits is None else limits
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(hi - lo))  # equal scales on the three axes
    if view.free_centers is not None and len(view.free_centers):
        f = view.free_centers
        ax.scatter(f[:, 0], f[:, 1], f[:, 2], s=0.3, color=FREE_COLOUR, alpha=0.25,
                   depthshade=False, linewidths=0)
    c = view.occupied_centers
    if len(c):
        # marker area in points^2 for a voxel's edge, from the axes' size in points
        bbox = ax.get_window_extent().transformed(ax.figure.dpi_scale_trans.inverted())
        edge_pt = 72.0 * min(bbox.width, bbox.height) * 0.75 / float((hi - lo).max())
        ax.scatter(c[:, 0], c[:, 1], c[:, 2], s=(edge_pt * view.occupied_sizes) ** 2,
                   c=view.colours, marker="s", linewidths=0, depthshade=True)
    for pose in view.poses:
        o, scale = pose[:3, 3], float((hi - lo).max()) * 0.06
        for axis, colour in zip(range(3), ("r", "g", "b")):
            d = pose[:3, axis] * scale
            ax.plot([o[0], o[0] + d[0]], [o[1], o[1] + d[1]], [o[2], o[2] + d[2]], colour,
                    linewidth=1.2)
    if len(view.poses) > 1:
        p = view.poses[:, :3, 3]
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color="0.25", linewidth=0.8)
    ax.set_xlabel("x (m)", fontsize=8)
    ax.set_ylabel("y (m)", fontsize=8)
    ax.set_zlabel("z (m)", fontsize=8)
    ax.tick_params(labelsize=6)


def render_png(view: View, path: str | os.PathLike, title: str = "",
               size_px: Sequence[int] = (900, 700), elevation: float = 30.0,
               azimuth: float = -60.0) -> Rendering:
    """Renders the view off-screen into a PNG (matplotlib) and says where the voxels are."""
    matplotlib = require("matplotlib", "rendering a picture")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d import proj3d

    p = Path(path)
    if p.suffix.lower() != ".png":
        raise ValueError(f"{p}: pictures are written as .png")
    dpi = 100
    fig = plt.figure(figsize=(size_px[0] / dpi, size_px[1] / dpi), dpi=dpi)
    ax = fig.add_subplot(projection="3d")
    ax.view_init(elev=elevation, azim=azimuth)
    draw_view(ax, view)
    height_colour_bar(fig, ax, view.z_range)
    if title:
        ax.set_title(title, fontsize=9)
    fig.canvas.draw()
    box = (0, 0, 0, 0)
    if len(view.occupied_centers):
        c = view.occupied_centers
        x, y, _ = proj3d.proj_transform(c[:, 0], c[:, 1], c[:, 2], ax.get_proj())
        px = ax.transData.transform(np.column_stack([x, y]))
        height = fig.canvas.get_width_height()[1]
        box = (int(px[:, 0].min()), int(height - px[:, 1].max()), int(px[:, 0].max()),
               int(height - px[:, 1].min()))
    size = fig.canvas.get_width_height()
    write_atomic(p, lambda tmp: fig.savefig(tmp, format="png", dpi=dpi))
    plt.close(fig)
    return Rendering(p, "matplotlib", size, box)
