"""Figures (matplotlib, written as PNG or SVG by the file's suffix): a top-down slice of a map
against ground truth, polar azimuth coverage, recall against distance, occupied voxels in 3D.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

import numpy as np

from octofuse.io.files import write_atomic
from octofuse.eval.metrics import ComparisonReport
from octofuse.grid2d import OCCUPIED, UNKNOWN, Grid
from octofuse.eval.scenes import GroundTruth

_COLOURS = {"unknown": "#ffffff", "free": "#cfe8ff", "true occupied": "#1b9e4b",
            "false occupied": "#d7301f", "missed obstacle": "#fdae61", "solid": "#bdbdbd"}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str | os.PathLike) -> Path:
    p = Path(path)
    fmt = p.suffix.lstrip(".").lower() or "png"
    if fmt not in ("png", "svg"):
        raise ValueError(f"{p}: plots are written as .png or .svg")
    write_atomic(p, lambda tmp: fig.savefig(tmp, format=fmt, dpi=110, bbox_inches="tight"))
    _pyplot().close(fig)
    return p


SLICE_CLASSES = ("unknown", "free", "true occupied", "false occupied", "missed obstacle", "solid")


def slice_classes(grid: Grid, gt: GroundTruth, z: float) -> np.ndarray:
    """Per cell of the horizontal layer holding height z (a 2D grid: its cells, z unused):
    an index into SLICE_CLASSES."""
    if gt.state.ndim == 2:
        g, m = gt.state, grid.state
    else:
        k = int(np.floor(z / gt.resolution)) - gt.index_lo[2]
        if not 0 <= k < gt.state.shape[2]:
            raise ValueError(f"height {z} m is outside the ground truth's grid")
        g, m = gt.state[:, :, k], grid.state[:, :, k]
    out = np.zeros(g.shape, int)
    out[m == 0] = 1
    out[(m == OCCUPIED) & (g == OCCUPIED)] = 2
    out[(m == OCCUPIED) & (g == 0)] = 3
    out[(m != OCCUPIED) & (g == OCCUPIED)] = 4
    out[g == UNKNOWN] = 5
    return out


def plot_slice(grids: Sequence[Grid], gt: GroundTruth, z: float, path, title: str = "") -> Path:
    """Top-down slices at height z, one panel per map: free, unknown, true/false occupied,
    missed obstacles."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    plt = _pyplot()
    cmap = ListedColormap([_COLOURS[n] for n in SLICE_CLASSES])
    fig, axes = plt.subplots(1, len(grids), figsize=(3.6 * len(grids), 3.6), squeeze=False)
    lo = gt.index_lo * gt.resolution
    hi = (gt.index_lo + np.array(gt.state.shape)) * gt.resolution
    for ax, g in zip(axes[0], grids):
        ax.imshow(slice_classes(g, gt, z).T, origin="lower", cmap=cmap, vmin=0, vmax=len(SLICE_CLASSES) - 1,
                  extent=(lo[0], hi[0], lo[1], hi[1]), interpolation="nearest")
        ax.set_title(g.name, fontsize=9)
        ax.set_xlabel("x (m)", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0][0].set_ylabel("y (m)", fontsize=8)
    handles = [Patch(color=_COLOURS[n], label=n) for n in _COLOURS if n != "unknown"]
    fig.legend(handles=handles, loc="lower center", ncol=5, fontsize=7, frameon=False)
    fig.suptitle(title or f"slice at z = {z:.2f} m", fontsize=10)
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


def plot_recall_vs_distance(report: ComparisonReport, path, names: Sequence[str] | None = None) -> Path:
    """Obstacle recall per distance bin, one line per map."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.0, 3.2))
    for r in report.maps:
        if names is not None and r.name not in names:
            continue
        edges = np.array(r.range["bin_edges"])
        rec = np.array([np.nan if v is None else v for v in r.range["recall"]])
        ax.step(edges[:-1], rec, where="post", label=r.name)
    ax.set_xlabel("distance from the sensor (m)")
    ax.set_ylabel("obstacle recall")
    ax.set_ylim(0, 1.02)
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_occupied_3d(maps: dict, path, max_points: int = 20000, seed: int = 0) -> Path:
    """3D scatter of occupied voxel centres, one panel per map (name -> OccupancyMap)."""
    plt = _pyplot()
    rng = np.random.default_rng(seed)
    fig = plt.figure(figsize=(4.0 * len(maps), 4.0))
    for i, (name, m) in enumerate(maps.items(), 1):
        c, _ = m.occupied_voxels()
        if len(c) > max_points:
            c = c[rng.choice(len(c), max_points, replace=False)]
        ax = fig.add_subplot(1, len(maps), i, projection="3d")
        ax.scatter(c[:, 0], c[:, 1], c[:, 2], s=1, c=c[:, 2], cmap="viridis")
        ax.set_title(f"{name}: {len(m.occupied_voxels()[0])} occupied", fontsize=9)
        ax.tick_params(labelsize=6)
    return _save(fig, path)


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
