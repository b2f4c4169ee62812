"""Figures (matplotlib, written as PNG or SVG by the file's suffix): a top-down slice of a map
against ground truth, polar azimuth coverage, recall against distance, occupied voxels in 3D.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from octofuse._support.extras import require
from octofuse._support.files import write_atomic
from octofuse.eval.metrics import ComparisonReport
from octofuse.grid2d import OCCUPIED, UNKNOWN, Grid
from octofuse.eval.scenes import GroundTruth

_COLOURS = {"unknown": "#ffffff", "free": "#cfe8ff", "true occupied": "#1b9e4b",
            "false occupied": "#d7301f", "missed obstacle": "#fdae61", "solid": "#bdbdbd"}


def _pyplot():
    matplotlib = require("matplotlib", "plots")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str | os.PathLike, tight: bool = True) -> Path:
    """Writes the figure (closing it) as PNG or SVG by the suffix; ``tight`` crops it to
    what is drawn, else it keeps its own size and resolution (a laid-out picture)."""
    p = Path(path)
    fmt = p.suffix.lstrip(".").lower() or "png"
    try:
        if fmt not in ("png", "svg"):
            raise ValueError(f"{p}: plots are written as .png or .svg")
        options = dict(dpi=110, bbox_inches="tight") if tight else dict(dpi=fig.dpi)
        write_atomic(p, lambda tmp: fig.savefig(tmp, format=fmt, **options))
    finally:
        _pyplot().close(fig)
    return p


SLICE_CLASSES = ("unknown", "free", "true occupied", "false occupied", "missed obstacle", "solid")


def _layer(gt: GroundTruth, z) -> Optional[int]:
    """The index of the horizontal layer holding height z (None for a 2D ground truth)."""
    if gt.state.ndim == 2:
        return None
    k = int(np.floor(z / gt.resolution)) - gt.index_lo[2]
    if not 0 <= k < gt.state.shape[2]:
        raise ValueError(f"height {z} m is outside the ground truth's grid")
    return k


def slice_classes(grid: Grid, gt: GroundTruth, z: Optional[float]) -> np.ndarray:
    """Per cell of the horizontal layer holding height z (of a 2D grid: per cell; z is then
    ignored): an index into SLICE_CLASSES."""
    k = _layer(gt, z)
    g, m = (gt.state, grid.state) if k is None else (gt.state[:, :, k], grid.state[:, :, k])
    out = np.zeros(g.shape, int)
    out[m == 0] = 1
    out[(m == OCCUPIED) & (g == OCCUPIED)] = 2
    out[(m == OCCUPIED) & (g == 0)] = 3
    out[(m != OCCUPIED) & (g == OCCUPIED)] = 4
    out[g == UNKNOWN] = 5
    return out


def fov_coverage(sensor, poses, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Per point of the grid ``xs`` x ``ys`` (shape (len(ys), len(xs))): whether it lies in
    the sensor's horizontal field of view, from min to max range, at any of the
    world-from-sensor ``poses`` (the union of its wedges)."""
    from octofuse.sensors import horizontal_fov_span

    X, Y = np.meshgrid(xs, ys)
    seen = np.zeros(X.shape, bool)
    for pose in np.asarray(poses, float).reshape(-1, 4, 4):
        a0, a1 = horizontal_fov_span(sensor, pose)
        dx, dy = X - pose[0, 3], Y - pose[1, 3]
        r = np.hypot(dx, dy)
        turn = (np.degrees(np.arctan2(dy, dx)) - a0) % 360.0
        seen |= (r >= sensor.min_range) & (r <= sensor.max_range) & (turn <= a1 - a0)
    return seen


def sensor_fields(rig, body_poses, lo, hi, cells: int = 500) -> list:
    """Per sensor of the rig: (name, sensor, xs, ys, coverage) of its horizontal field of
    view at every body pose (:func:`fov_coverage` on a grid of about ``cells`` steps over
    the box ``lo``..``hi``), to outline on top-down plots."""
    bodies = np.asarray(body_poses, float).reshape(-1, 4, 4)
    step = float(max(np.asarray(hi) - np.asarray(lo))) / cells
    xs, ys = np.arange(lo[0], hi[0] + step, step), np.arange(lo[1], hi[1] + step, step)
    return [(name, sensor, xs, ys,
             fov_coverage(sensor, [rig.pose_of(name, b) for b in bodies], xs, ys))
            for name, sensor in rig.sensors.items()]


def _draw_sensor_fields(ax, fields, body_poses) -> list:
    """The outline of each sensor's field of view (min to max range; the camera's blind
    zone below min range stays outside) at every body pose, their union along a trajectory;
    the trajectory, its first pose marked. Returns legend handles."""
    from matplotlib.patches import Patch

    from octofuse.sensors import DepthCamera

    bodies = np.asarray(body_poses, float).reshape(-1, 4, 4)
    handles = []
    for name, sensor, xs, ys, seen in fields:
        colour, style = ("#7b3294", "--") if isinstance(sensor, DepthCamera) else ("#e66101", ":")
        if seen.any():
            ax.contour(xs, ys, seen.astype(float), levels=[0.5], colors=[colour],
                       linestyles=[style], linewidths=0.9)
        along = " along the trajectory" if len(bodies) > 1 else ""
        handles.append(Patch(fill=False, edgecolor=colour, linestyle=style,
                             label=f"{name} field of view{along} "
                                   f"({sensor.horizontal_fov_deg:.0f}°, "
                                   f"{sensor.min_range:g}–{sensor.max_range:g} m)"))
    xy = bodies[:, :2, 3]
    if len(bodies) > 1:
        (path,) = ax.plot(xy[:, 0], xy[:, 1], color="black", linewidth=0.8, marker="o",
                          markersize=1.6, label=f"trajectory ({len(bodies)} poses)")
        handles.append(path)
    ax.plot(*xy[0], marker="o", markersize=3.5, color="black", linestyle="none")
    return handles


def _object_labels(ax, gt: GroundTruth, k: Optional[int],
                   names: Sequence[str] | None = None) -> None:
    """Names of the objects cut by layer k (of a 2D grid: all), at the middle of their cells
    there."""
    layer = gt.label if k is None else gt.label[:, :, k]
    for i, name in enumerate(gt.object_names):
        if names is not None and name not in names:
            continue
        cells = np.argwhere(layer == i)
        if len(cells) == 0 or name.startswith(("wall", "floor", "ceiling")):
            continue
        x, y = (cells.mean(axis=0) + gt.index_lo[:2] + 0.5) * gt.resolution
        ax.annotate(name, (x, y), fontsize=5.5, ha="center", va="bottom",
                    xytext=(0, 4), textcoords="offset points", color="0.15")


def plot_slice(grids: Sequence[Grid], gt: GroundTruth, z: Optional[float], path, title: str = "",
               rig=None, body_pose=None, label_objects: bool = True) -> Path:
    """Top-down slices at height z, one panel per map: free, unknown, true/false occupied,
    missed obstacles (of 2D grids, such as projections over a band: the grids themselves, z
    ignored); with ``rig`` and ``body_pose`` (one (4, 4) world-from-body pose or a
    trajectory (F, 4, 4)), the trajectory and the outline of its sensors' horizontal fields
    of view (min to max range) at every pose on every panel; the named objects cut by the
    slice labelled (walls and floor excepted)."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    plt = _pyplot()
    cmap = ListedColormap([_COLOURS[n] for n in SLICE_CLASSES])
    fig, axes = plt.subplots(1, len(grids), figsize=(3.6 * len(grids), 3.6), squeeze=False)
    lo = gt.index_lo[:2] * gt.resolution
    hi = (gt.index_lo[:2] + np.array(gt.state.shape[:2])) * gt.resolution
    fields = sensor_fields(rig, body_pose, lo, hi) if rig is not None else []
    for ax, g in zip(axes[0], grids):
        ax.imshow(slice_classes(g, gt, z).T, origin="lower", cmap=cmap, vmin=0, vmax=len(SLICE_CLASSES) - 1,
                  extent=(lo[0], hi[0], lo[1], hi[1]), interpolation="nearest")
        ax.set_title(g.name, fontsize=9)
        ax.set_xlabel("x (m)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        legend = _draw_sensor_fields(ax, fields, body_pose) if rig is not None else []
        if label_objects:
            _object_labels(ax, gt, _layer(gt, z))
    axes[0][0].set_ylabel("y (m)", fontsize=8)
    handles = [Patch(color=_COLOURS[n], label=n) for n in _COLOURS if n != "unknown"]
    handles += legend
    rows = 1 if len(handles) <= 7 else 2
    fig.legend(handles=handles, loc="lower center", ncol=-(-len(handles) // rows), fontsize=7,
               frameon=False, bbox_to_anchor=(0.5, -0.06 * rows))
    fig.suptitle(title or ("2D grids" if z is None else f"slice at z = {z:.2f} m"), fontsize=10)
    return _save(fig, path)


def plot_azimuth_coverage(report: ComparisonReport, path, names: Sequence[str] | None = None) -> Path:
    """Polar plot: per map, the azimuth bins in which obstacles were detected."""
    plt = _pyplot()
    fig = plt.figure(figsize=(4.6, 4.6))
    ax = fig.add_subplot(projection="polar")
    maps = [r for r in report.maps if names is None or r.name in names]
    for i, r in enumerate(maps):
        h = r.fov["horizontal"]
        edges = np.radians(h.bin_edges)
        covered = np.array(h.covered_bins)
        radius = 1.0 + i
        ax.bar(edges[:-1][covered], np.full(covered.sum(), 0.8), width=np.radians(h.bin_deg),
               bottom=radius - 0.4, align="edge",
               label=f"{r.name}: {h.covered_degrees:.0f}°", alpha=0.8)
    ax.set_theta_zero_location("N")  # the heading points up
    ax.set_yticks([])
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, -0.25), fontsize=8, ncol=2, frameon=False)
    ax.set_title("azimuth coverage (heading up, counter-clockwise)", fontsize=9)
    return _save(fig, path)


# Line styles for maps drawn over each other: wide and light first, narrow and dark last, so a
# line lying on another still shows (the fused tree equals the camera's beyond its min range).
_LINES = [dict(linewidth=4.5, alpha=0.45, linestyle="-"), dict(linewidth=2.0, linestyle="--"),
          dict(linewidth=1.2, linestyle=":"), dict(linewidth=1.0, linestyle="-.")]


def plot_recall_vs_distance(report: ComparisonReport, path, names: Sequence[str] | None = None) -> Path:
    """Obstacle recall per distance bin, one line per map (styles that stay apart where the
    lines coincide)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.0, 3.2))
    maps = [r for r in report.maps if names is None or r.name in names]
    # the map with the most detections underneath, drawn widest
    maps.sort(key=lambda r: -sum(r.range["detected"]))
    for i, r in enumerate(maps):
        edges = np.array(r.range["bin_edges"])
        rec = np.array([np.nan if v is None else v for v in r.range["recall"]])
        ax.step(edges[:-1], rec, where="post", label=r.name, **_LINES[i % len(_LINES)])
    ax.set_xlabel("distance from the sensor (m)")
    ax.set_ylabel("obstacle recall")
    ax.set_ylim(0, 1.02)
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_occupied_3d(maps: dict, path, poses=None, title: str = "") -> Path:
    """Occupied voxels, one column per map (name -> OccupancyMap): top-down above, oblique
    below (:func:`octofuse.viewer.draw_maps`), on one extent (where the maps' occupied voxels
    are) and one height scale; ``poses`` (P, 4, 4), if given, drawn in each."""
    from octofuse.viewer import draw_maps, shared_limits, shared_z_range, view_of

    views = {name: view_of(m, poses=poses) for name, m in maps.items()}
    titles = {name: f"{name}: {maps[name].voxel_counts()['occupied']} occupied voxels"
              for name in maps}
    fig, _, _ = draw_maps(views, title, shared_limits(list(views.values())),
                       shared_z_range(list(views.values())), titles=titles)
    return _save(fig, path, tight=False)  # the layout already holds every label


def plot_sigma_curves(reports: Sequence, path: str | os.PathLike, truths: dict | None = None,
                      bins: int = 25) -> Path:
    """σ against the first input of each fit (one panel per FitReport): the data's RMS
    residual per bin (points), the learned and the rigid model, and a known σ if given
    (``truths[name]`` a function of the input)."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(reports), figsize=(4.6 * len(reports), 3.6), squeeze=False)
    for ax, rep in zip(axes[0], reports):
        name = rep.learned.inputs[0]
        x = rep.samples.inputs[name]
        r = rep.samples.z - rep.samples.x
        lo, hi = np.quantile(x, [0.01, 0.99])
        edges = np.linspace(lo, hi, bins + 1)
        which = np.digitize(x, edges) - 1
        centres, rms = [], []
        for b in range(bins):
            sel = which == b
            if sel.sum() >= 20:
                centres.append(0.5 * (edges[b] + edges[b + 1]))
                rms.append(np.sqrt(np.mean(r[sel] ** 2)))
        q = np.linspace(lo, hi, 200)
        cols = {n: np.full_like(q, np.median(rep.samples.inputs[n])) for n in rep.learned.inputs}
        cols[name] = q
        ax.plot(centres, 1000 * np.array(rms), "o", ms=3.5, color="#636363", label="data (RMS per bin)")
        ax.plot(q, 1000 * rep.learned.sigma_of(**cols), color="#d7301f", label="learned σ")
        ax.plot(q, 1000 * rep.rigid.sigma_of(**cols), "--", color="#2b8cbe", label="rigid σ")
        if truths and rep.name in truths:
            ax.plot(q, 1000 * np.asarray(truths[rep.name](q)), ":", color="#1b9e4b", lw=2,
                    label="simulator's σ")
        ax.set_xlabel(f"{name} (m)" if name in ("depth", "range") else name)
        ax.set_ylabel("σ (mm)")
        ax.set_title(rep.name, fontsize=9)
        ax.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)
