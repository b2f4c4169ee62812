"""Occupancy grids: :class:`Grid` (cells of a 2D or 3D grid with probabilities and states,
what the metrics score and the fusion baselines combine), a tree projected over a height
band into a 2D grid, and 2D grids written as ROS ``map_server`` maps.

Projection rule: the tree is sampled at the centres of its finest voxels whose centres lie
in ``[z_min, z_max]``; a column (cell) is **occupied** if any of them is occupied, **free** if
none is and at least ``min_free_fraction`` of them (and at least one) are free, **unknown**
otherwise. A coarser ``resolution`` (a whole multiple of the tree's) merges k x k columns by
the same rule over all their voxels. Cell probabilities are the maximum over the known
voxels (NaN when none is known).

:class:`IncrementalProjection` keeps such a projection up to date from the map's change
detection, recomputing only the cells whose voxels changed (octomap_server's incremental 2D
map): cell for cell the projection :func:`project` would give.

``map_server`` format: an 8-bit PGM (0 occupied, 254 free, 205 unknown; the first row is the
largest y) and a YAML with ``image``, ``resolution``, ``origin [x, y, yaw]`` (the lower-left
corner of the lower-left cell), ``negate: 0``, ``occupied_thresh: 0.65``,
``free_thresh: 0.196``, ``mode: trinary``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from octofuse.io.files import write_atomic
from octofuse.map import OccupancyMap

UNKNOWN, FREE, OCCUPIED = -1, 0, 1
#: The most voxels project() samples (columns x layers of the band): the estimate is taken
#: first, so a tiny tree whose bounds span the whole key range is refused, not allocated.
MAX_PROJECTION_SAMPLES = 500_000_000
PGM_OCCUPIED, PGM_FREE, PGM_UNKNOWN = 0, 254, 205


@dataclass
class Grid:
    """Cells of a regular 2D or 3D grid: cell ``i`` spans ``[origin + i·resolution,
    origin + (i+1)·resolution)`` along each axis.

    ``probability`` is the occupancy probability (NaN unknown), ``state`` int8 (-1 unknown,
    0 free, 1 occupied); ``name`` labels the grid in reports and plots.
    """

    name: str
    probability: np.ndarray
    state: np.ndarray
    resolution: float
    origin: tuple  # lower corner of cell 0 (x0, y0[, z0]), metres
    #: what the grid's maker noticed (e.g. a projection band holding no known voxel)
    warnings: list = field(default_factory=list)

    @classmethod
    def from_probability(cls, name: str, probability: np.ndarray, resolution: float,
                         origin: tuple, threshold: float = 0.5) -> "Grid":
        """A grid from probabilities: occupied at or above ``threshold``, NaN unknown."""
        p = np.asarray(probability, float)
        state = np.where(np.isnan(p), UNKNOWN, np.where(p >= threshold, OCCUPIED, FREE))
        return cls(name, p, state.astype(np.int8), resolution, tuple(origin))

    def image(self) -> np.ndarray:
        """The map_server image of a 2D grid (rows from the largest y down), uint8."""
        if self.state.ndim != 2:
            raise ValueError(f"grid {self.name!r} is {self.state.ndim}D; map images are 2D")
        img = np.full(self.state.shape, PGM_UNKNOWN, np.uint8)
        img[self.state == OCCUPIED] = PGM_OCCUPIED
        img[self.state == FREE] = PGM_FREE
        return np.ascontiguousarray(img.T[::-1])

    def save(self, yaml_path: str | os.PathLike, png: bool = True, npy: bool = True) -> list:
        """Writes NAME.yaml + NAME.pgm (and NAME.png, NAME.npy with the states) atomically."""
        y = Path(yaml_path)
        if y.suffix not in (".yaml", ".yml"):
            raise ValueError(f"{y}: a map_server map is written as a .yaml file")
        pgm = y.with_suffix(".pgm")
        img = self.image()
        header = f"P5\n# octofuse projected map\n{img.shape[1]} {img.shape[0]}\n255\n".encode()
        write_atomic(pgm, lambda t: t.write_bytes(header + img.tobytes()))
        text = (f"image: {pgm.name}\nresolution: {self.resolution!r}\n"
                f"origin: [{self.origin[0]!r}, {self.origin[1]!r}, 0.0]\nnegate: 0\n"
                f"occupied_thresh: 0.65\nfree_thresh: 0.196\nmode: trinary\n")
        written = [y, pgm]
        if png:
            from PIL import Image

            write_atomic(y.with_suffix(".png"), lambda t: Image.fromarray(img).save(t, format="PNG"))
            written.append(y.with_suffix(".png"))
        if npy:
            write_atomic(y.with_suffix(".npy"), lambda t: np.save(t, self.state))
            written.append(y.with_suffix(".npy"))
        write_atomic(y, lambda t: t.write_text(text))
        return written

    @classmethod
    def load(cls, yaml_path: str | os.PathLike) -> "Grid":
        """Reads a map_server map (trinary PGM thresholds as map_server applies them)."""
        from PIL import Image

        from octofuse.io.safe_yaml import read_yaml

        y = Path(yaml_path)
        meta = read_yaml(y)  # no aliases: a few bytes cannot expand
        with Image.open(y.parent / meta["image"]) as im:
            img = np.asarray(im.convert("L"), dtype=np.float64)
        p = img / 255.0 if meta.get("negate", 0) else (255.0 - img) / 255.0
        state = np.full(img.shape, UNKNOWN, np.int8)
        state[p > meta["occupied_thresh"]] = OCCUPIED
        state[p < meta["free_thresh"]] = FREE
        state = state[::-1].T
        prob = np.where(state == UNKNOWN, np.nan, state.astype(float))
        return cls(y.stem, prob, np.ascontiguousarray(state), float(meta["resolution"]),
                   (float(meta["origin"][0]), float(meta["origin"][1])))


def _merge(state3: np.ndarray, prob3: np.ndarray, min_free_fraction: float):
    """Columns (..., layers) -> cells by the projection rule."""
    occupied = (state3 == OCCUPIED).any(axis=-1)
    free_n = (state3 == FREE).sum(axis=-1)
    layers = state3.shape[-1]
    free = ~occupied & (free_n > 0) & (free_n >= min_free_fraction * layers)
    state = np.where(occupied, OCCUPIED, np.where(free, FREE, UNKNOWN)).astype(np.int8)
    with np.errstate(all="ignore"):
        known = ~np.isnan(prob3)
        prob = np.where(known.any(axis=-1), np.nanmax(np.where(known, prob3, -np.inf), axis=-1), np.nan)
    return state, prob


@dataclass
class _Layout:
    """Where a projection samples: cells of ``k`` x ``k`` finest columns, cell (0, 0) at
    cell index (ix0, iy0), finest layers kz0..kz1 (voxel indices) of the band."""

    r: float
    k: int
    ix0: int
    iy0: int
    nx: int
    ny: int
    kz0: int
    kz1: int

    @property
    def cell(self) -> float:
        return self.r * self.k


def _layout(m: OccupancyMap, z_min: float, z_max: float, resolution: Optional[float],
            bounds: Optional[tuple], min_free_fraction: float, max_samples: int) -> _Layout:
    """Checks a projection's arguments and lays out its cells (see :func:`project`)."""
    for label, v in (("z_min", z_min), ("z_max", z_max)):
        if not math.isfinite(v):
            raise ValueError(f"{label} must be finite, got {v}")
    if bounds is not None and not all(math.isfinite(v) for v in bounds):
        raise ValueError(f"bounds must be finite, got {list(bounds)}")
    if not z_max > z_min:
        raise ValueError(f"z_max ({z_max}) must be greater than z_min ({z_min})")
    if not 0.0 <= min_free_fraction <= 1.0:
        raise ValueError(f"min_free_fraction must lie in [0, 1], got {min_free_fraction}")
    r = m.resolution
    k = 1 if resolution is None else resolution / r
    if resolution is not None and (k < 1 - 1e-9 or abs(k - round(k)) > 1e-6):
        raise ValueError(f"resolution {resolution} must be a whole multiple of the tree's {r}")
    k = int(round(k))
    if bounds is None:
        b = m.bounds
        if b is None:
            raise ValueError("the tree is empty: nothing to project")
        bounds = (b[0][0], b[0][1], b[1][0], b[1][1])
    cell = r * k
    ix0, iy0 = math.floor(bounds[0] / cell), math.floor(bounds[1] / cell)
    ix1, iy1 = math.ceil(bounds[2] / cell), math.ceil(bounds[3] / cell)
    nx, ny = max(ix1 - ix0, 0), max(iy1 - iy0, 0)
    kz0, kz1 = math.ceil(z_min / r - 0.5), math.floor(z_max / r - 0.5)
    if kz1 < kz0:
        raise ValueError(f"no voxel centre lies between z_min {z_min} and z_max {z_max}")
    samples = float(nx) * ny * k * k * (kz1 - kz0 + 1)
    if samples > max_samples:
        raise ValueError(f"projecting {nx}x{ny} cells of {cell:g} m over {kz1 - kz0 + 1} layers "
                         f"samples {samples:.3g} voxels, more than the limit of {max_samples}; "
                         "narrow the band or the bounds (or raise max_samples)")
    return _Layout(r, k, ix0, iy0, nx, ny, kz0, kz1)


def _band_warnings(m: OccupancyMap, state: np.ndarray, z_min: float, z_max: float) -> list:
    b = m.bounds
    if b is not None and not (state != UNKNOWN).any():
        return [f"the band z {z_min:g}..{z_max:g} m holds no known voxel: the map's known "
                f"space spans z {b[0][2]:g}..{b[1][2]:g} m (choose a band inside it)"]
    return []


def project(m: OccupancyMap, z_min: float, z_max: float, resolution: Optional[float] = None,
            bounds: Optional[tuple] = None, min_free_fraction: float = 0.0,
            name: str = "map", max_samples: int = MAX_PROJECTION_SAMPLES) -> Grid:
    """Projects a tree over the band [z_min, z_max] (see the module docstring).

    ``bounds`` = (x_min, y_min, x_max, y_max) in metres (default: the tree's bounds).
    Refuses (ValueError, with the estimate) a projection that would sample more than
    ``max_samples`` voxels (finest columns times the band's layers).
    """
    lay = _layout(m, z_min, z_max, resolution, bounds, min_free_fraction, max_samples)
    r, k, nx, ny, cell = lay.r, lay.k, lay.nx, lay.ny, lay.cell
    ix0, iy0, ix1, iy1 = lay.ix0, lay.iy0, lay.ix0 + nx, lay.iy0 + ny
    zs = (np.arange(lay.kz0, lay.kz1 + 1) + 0.5) * r
    state = np.full((nx, ny), UNKNOWN, np.int8)
    prob = np.full((nx, ny), np.nan)
    fx = (np.arange(ix0 * k, ix1 * k) + 0.5) * r
    fy = (np.arange(iy0 * k, iy1 * k) + 0.5) * r
    rows = max(1, 2_000_000 // max(1, len(fy) * len(zs) * k))
    for start in range(0, nx, rows):
        xs = fx[start * k:(start + rows) * k]
        X, Y, Z = np.meshgrid(xs, fy, zs, indexing="ij")
        pts = np.stack([X.ravel(), Y.ravel(), Z.ravel()], -1)
        s3 = m.classify(pts).reshape(len(xs) // k, k, len(fy) // k, k, len(zs))
        p3 = m.occupancy(pts).reshape(s3.shape)
        s3 = s3.transpose(0, 2, 1, 3, 4).reshape(len(xs) // k, len(fy) // k, -1)
        p3 = p3.transpose(0, 2, 1, 3, 4).reshape(s3.shape)
        st, pr = _merge(s3, p3, min_free_fraction)
        state[start:start + len(st)] = st
        prob[start:start + len(pr)] = pr
    grid = Grid(name, prob, state, cell, (ix0 * cell, iy0 * cell))
    grid.warnings += _band_warnings(m, state, z_min, z_max)
    return grid


class IncrementalProjection:
    """A :func:`project` projection kept up to date: :meth:`update` recomputes only the cells
    holding a voxel of the band updated since the last update, and gives the grid
    :func:`project` would give now, cell for cell (states and probabilities). It reads the
    map's :meth:`~octofuse.OccupancyMap.updated_keys` (which it turns on and consumes: one
    consumer per map); OctoMap's change detection alone, which records changes of state,
    would keep the states exact but not the probabilities.

    Without ``bounds`` the grid follows the tree's bounds as they grow (cells of new space
    start unknown; only changed voxels can make them known). Arguments as :func:`project`.
    """

    def __init__(self, m: OccupancyMap, z_min: float, z_max: float,
                 resolution: Optional[float] = None, bounds: Optional[tuple] = None,
                 min_free_fraction: float = 0.0, name: str = "map",
                 max_samples: int = MAX_PROJECTION_SAMPLES) -> None:
        self.map = m
        self._args = (z_min, z_max, resolution, bounds, min_free_fraction, max_samples)
        self._name = name
        m.update_tracking = True
        m.updated_keys(reset=True)
        self.grid = project(m, z_min, z_max, resolution, bounds, min_free_fraction, name,
                            max_samples)
        self._layout = _layout(m, *self._args)
        #: cells recomputed by the last update
        self.updated_cells = 0

    def update(self) -> Grid:
        """Brings the grid up to date with the map; returns it."""
        z_min, z_max, resolution, bounds, min_free_fraction, max_samples = self._args
        keys = self.map.updated_keys(reset=True)
        old, grid = self._layout, self.grid
        lay = _layout(self.map, *self._args)  # the tree's bounds may have moved
        if (lay.ix0, lay.iy0, lay.nx, lay.ny) != (old.ix0, old.iy0, old.nx, old.ny):
            state = np.full((lay.nx, lay.ny), UNKNOWN, np.int8)
            prob = np.full((lay.nx, lay.ny), np.nan)
            # the overlap of the old and the new cells keeps its values
            x0, y0 = max(lay.ix0, old.ix0), max(lay.iy0, old.iy0)
            x1 = min(lay.ix0 + lay.nx, old.ix0 + old.nx)
            y1 = min(lay.iy0 + lay.ny, old.iy0 + old.ny)
            if x1 > x0 and y1 > y0:
                new_part = np.s_[x0 - lay.ix0:x1 - lay.ix0, y0 - lay.iy0:y1 - lay.iy0]
                old_part = np.s_[x0 - old.ix0:x1 - old.ix0, y0 - old.iy0:y1 - old.iy0]
                state[new_part] = grid.state[old_part]
                prob[new_part] = grid.probability[old_part]
            grid = Grid(self._name, prob, state, lay.cell, (lay.ix0 * lay.cell,
                                                           lay.iy0 * lay.cell))
        voxel = keys.astype(np.int64) - 32768
        voxel = voxel[(voxel[:, 2] >= lay.kz0) & (voxel[:, 2] <= lay.kz1)]
        cells = np.unique(np.stack([voxel[:, 0] // lay.k - lay.ix0,
                                    voxel[:, 1] // lay.k - lay.iy0], -1), axis=0)
        cells = cells[(cells[:, 0] >= 0) & (cells[:, 0] < lay.nx) & (cells[:, 1] >= 0)
                      & (cells[:, 1] < lay.ny)]
        if len(cells):
            st, pr = self._recompute(lay, cells, min_free_fraction)
            grid.state[cells[:, 0], cells[:, 1]] = st
            grid.probability[cells[:, 0], cells[:, 1]] = pr
        grid.warnings = _band_warnings(self.map, grid.state, z_min, z_max)
        self._layout, self.grid, self.updated_cells = lay, grid, len(cells)
        return grid

    def _recompute(self, lay: _Layout, cells: np.ndarray, min_free_fraction: float):
        """The projection rule on the given cells (grid indices (N, 2))."""
        k, r = lay.k, lay.r
        zs = (np.arange(lay.kz0, lay.kz1 + 1) + 0.5) * r
        states, probs = [], []
        per_cell = k * k * len(zs)
        step = max(1, 2_000_000 // per_cell)
        for start in range(0, len(cells), step):
            c = cells[start:start + step]
            # the finest columns' centres, by project()'s formula
            fx = ((c[:, 0] + lay.ix0)[:, None] * k + np.arange(k)[None, :] + 0.5) * r
            fy = ((c[:, 1] + lay.iy0)[:, None] * k + np.arange(k)[None, :] + 0.5) * r
            shape = (len(c), k, k, len(zs))
            X = np.broadcast_to(fx[:, :, None, None], shape)
            Y = np.broadcast_to(fy[:, None, :, None], shape)
            Z = np.broadcast_to(zs[None, None, None, :], shape)
            pts = np.stack([X.ravel(), Y.ravel(), Z.ravel()], -1)
            s3 = self.map.classify(pts).reshape(len(c), per_cell)
            p3 = self.map.occupancy(pts).reshape(len(c), per_cell)
            st, pr = _merge(s3, p3, min_free_fraction)
            states.append(st)
            probs.append(pr)
        return np.concatenate(states), np.concatenate(probs)
