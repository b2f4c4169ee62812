"""Occupancy grids: :class:`Grid` (cells of a 2D or 3D grid with probabilities and states,
what the metrics score and the fusion baselines combine), a tree projected over a height
band into a 2D grid, and 2D grids written as ROS ``map_server`` maps.

Projection rule: a column (cell) of the grid holds the tree's finest voxels whose centres lie
in the band ``[z_min, z_max]``; it is **occupied** if any of them is occupied, **free** if
none is and at least ``min_free_fraction`` of them (and at least one) are free, **unknown**
otherwise. A coarser ``resolution`` (a whole multiple of the tree's) merges k x k columns by
the same rule over all their voxels. Cell probabilities are the maximum over the known
voxels (NaN when none is known). The band runs along the map's +z, or along the axis
``up`` names ("y", "-y", ...; the grid then lies in the frame of
:func:`octofuse.poses.up_rotation`).

The projection visits the tree's leaves in the band (OctoMap's ``begin_leafs_bbx``), tile by
tile, and rasterises them: a pruned leaf covers a square of cells at once, so its time grows
with the leaves in the band and its memory with the grid (``max_cells`` bounds the grid).

:class:`IncrementalProjection` keeps such a projection up to date from the map's change
detection, recomputing only the tiles whose voxels changed (octomap_server's incremental 2D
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

from octofuse._support.files import write_atomic
from octofuse.map import OccupancyMap
from octofuse.poses import up_rotation

UNKNOWN, FREE, OCCUPIED = -1, 0, 1
#: The largest grid project() makes (cells), checked before anything is allocated: a tiny
#: tree whose bounds span the whole key range is refused, not allocated.
DEFAULT_MAX_CELLS = 50_000_000
#: What a projection holds per cell at its peak (states, probabilities, the largest
#: log-odds of a tile, the map_server image), rounded up.
BYTES_PER_CELL = 20
#: Finest columns a side of the tiles project() rasterises one at a time (the leaves of one
#: tile are in memory at once).
TILE_COLUMNS = 1024
KEY_HALF = 32768  # OctoMap's tree_max_val: key = voxel index + KEY_HALF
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



# -- projection ------------------------------------------------------------------------------
@dataclass
class _Layout:
    """Where a projection looks, in the up frame (:func:`octofuse.poses.up_rotation`):
    cells of ``k`` x ``k`` finest columns, cell (0, 0) at cell index (ix0, iy0), finest
    layers kz0..kz1 (voxel indices) of the band; the up frame's axis i is the map's axis
    ``axes[i]`` times ``signs[i]``."""

    r: float
    k: int
    ix0: int
    iy0: int
    nx: int
    ny: int
    kz0: int
    kz1: int
    axes: tuple
    signs: tuple

    @property
    def cell(self) -> float:
        return self.r * self.k

    @property
    def layers(self) -> int:
        """Finest voxels of one cell in the band (k x k columns of the band's layers)."""
        return self.k * self.k * (self.kz1 - self.kz0 + 1)

    def to_up(self, index: np.ndarray) -> np.ndarray:
        """Finest voxel indices (N, 3) of the map -> of the up frame."""
        out = index[:, list(self.axes)]
        for i, s in enumerate(self.signs):
            if s < 0:
                out[:, i] = -out[:, i] - 1
        return out


def _layout(m: OccupancyMap, z_min: float, z_max: float, resolution: Optional[float],
            bounds: Optional[tuple], min_free_fraction: float, max_cells: int,
            up: str) -> _Layout:
    """Checks a projection's arguments and lays out its cells (see :func:`project`)."""
    rotation = up_rotation(up)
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
        lo, hi = rotation @ b[0], rotation @ b[1]  # a signed permutation: corners to corners
        bounds = (min(lo[0], hi[0]), min(lo[1], hi[1]), max(lo[0], hi[0]), max(lo[1], hi[1]))
    cell = r * k
    ix0, iy0 = math.floor(bounds[0] / cell), math.floor(bounds[1] / cell)
    ix1, iy1 = math.ceil(bounds[2] / cell), math.ceil(bounds[3] / cell)
    nx, ny = max(ix1 - ix0, 0), max(iy1 - iy0, 0)
    kz0, kz1 = math.ceil(z_min / r - 0.5), math.floor(z_max / r - 0.5)
    if kz1 < kz0:
        raise ValueError(f"no voxel centre lies between z_min {z_min} and z_max {z_max}")
    if float(nx) * ny > max_cells:
        raise ValueError(f"the projection is a grid of {nx}x{ny} = {float(nx) * ny:.3g} cells "
                         f"of {cell:g} m, more than max_cells {max_cells} (about "
                         f"{BYTES_PER_CELL} bytes a cell); choose a coarser resolution, "
                         "bounds or a larger max_cells")
    axes = tuple(int(np.argmax(np.abs(row))) for row in rotation)
    signs = tuple(int(rotation[i, a]) for i, a in enumerate(axes))
    return _Layout(r, k, ix0, iy0, nx, ny, kz0, kz1, axes, signs)


def _probability(log_odds: np.ndarray) -> np.ndarray:
    """OctoMap's ``probability(log_odds)`` (``1 - 1 / (1 + exp(l))`` in double), as the
    core's ``occupancy`` gives it: computed once per distinct value with the C library's
    exp (numpy's own vectorised exp may differ from it in the last bit)."""
    values = np.unique(log_odds)  # few: sums of the models' log-odds, clamped
    p = np.array([1.0 - 1.0 / (1.0 + math.exp(float(v))) for v in values], float)
    return p[np.searchsorted(values, log_odds)]


def _cells_over_blocks(size: int, base: int, count: int, k: int):
    """Along one axis: blocks of ``size`` >= ``k`` finest columns starting at ``base`` (<= 0)
    against ``count`` cells of ``k`` columns starting at 0. Each cell lies in one or two
    blocks: their indices (first, last) and the columns the cell shares with each (the
    second 0 where it lies in one)."""
    start = np.arange(count, dtype=np.int64) * k
    end = start + k
    first, last = (start - base) // size, (end - 1 - base) // size
    share_first = np.minimum((first + 1) * size + base, end) - start
    share_last = np.where(last > first, end - (last * size + base), 0)
    return first, last, share_first, share_last


def _rasterise(m: OccupancyMap, lay: _Layout, cx0: int, cx1: int, cy0: int, cy1: int,
               min_free_fraction: float):
    """States and probabilities of cells cx0..cx1-1 x cy0..cy1-1 by the projection rule,
    from the tree's leaves in the band over them (OctoMap's ``begin_leafs_bbx``): a pruned
    leaf covers a square of cells at once, so the cost grows with the leaves, not with the
    voxels of the band. Per cell the largest log-odds of its known voxels decides (occupied
    at or above the threshold; probabilities rise with log-odds) and, when
    ``min_free_fraction`` > 0, the count of its free voxels."""
    k, r, ncx, ncy = lay.k, lay.r, cx1 - cx0, cy1 - cy0
    best = np.full((ncx, ncy), -np.inf, np.float32)
    need_free = min_free_fraction > 0
    free_n = np.zeros((ncx, ncy), np.int64) if need_free else None
    threshold = _threshold_log_odds(m)
    origin = np.array([(lay.ix0 + cx0) * k, (lay.iy0 + cy0) * k, lay.kz0], np.int64)
    extent = np.array([ncx * k, ncy * k, lay.kz1 - lay.kz0 + 1], np.int64)
    # the region as a box of the map's finest indices (both ends included)
    lo_up, hi_up = origin, origin + extent - 1
    lo, hi = np.empty(3, np.int64), np.empty(3, np.int64)
    for i, (a, s) in enumerate(zip(lay.axes, lay.signs)):
        lo[a], hi[a] = (lo_up[i], hi_up[i]) if s > 0 else (-hi_up[i] - 1, -lo_up[i] - 1)
    lo, hi = np.maximum(lo, -KEY_HALF), np.minimum(hi, KEY_HALF - 1)  # the key range
    if ncx and ncy and (lo <= hi).all():
        centers, sizes, log_odds = m.leaves_in_box((lo + 0.5) * r, (hi + 0.5) * r)
        n = np.rint(sizes / r).astype(np.int64)
        half = n / 2
        # each leaf's first voxel along the up frame's axes, local to the region
        first = []
        for i, (a, s) in enumerate(zip(lay.axes, lay.signs)):
            f = np.rint(centers[:, a] / r - half).astype(np.int64)
            first.append((f if s > 0 else -f - n) - origin[i])
        fx, fy, fz = first
        za, zb = np.maximum(fz, 0), np.minimum(fz + n, extent[2])
        inside = (za < zb) & (fx < extent[0]) & (fx + n > 0) & (fy < extent[1]) & (fy + n > 0)
        if not inside.all():
            fx, fy, n, za, zb = fx[inside], fy[inside], n[inside], za[inside], zb[inside]
            log_odds = log_odds[inside]
        log_odds = np.asarray(log_odds, np.float32)
        depth = zb - za  # voxels of each leaf's columns in the band
        free = log_odds < threshold
        small = n < k  # within 2 x 2 cells: each of those cells, directly
        if small.any():
            xa, ya = np.maximum(fx[small], 0), np.maximum(fy[small], 0)
            xb = np.minimum(fx[small] + n[small], extent[0])
            yb = np.minimum(fy[small] + n[small], extent[1])
            ia, ja, ib, jb = xa // k, ya // k, (xb - 1) // k, (yb - 1) // k
            corners = ((ia, ja), (ib, ja), (ia, jb), (ib, jb))
            for cell in corners:
                np.maximum.at(best, cell, log_odds[small])
            if need_free:
                share_x = (np.minimum(xb, (ia + 1) * k) - xa, np.where(ib > ia, xb - ib * k, 0))
                share_y = (np.minimum(yb, (ja + 1) * k) - ya, np.where(jb > ja, yb - jb * k, 0))
                f, d = free[small], depth[small]
                for cell, sx, sy in zip(corners, (0, 1, 0, 1), (0, 0, 1, 1)):
                    np.add.at(free_n, (cell[0][f], cell[1][f]),
                              (share_x[sx] * share_y[sy] * d)[f])
        # leaves of a cell or more: per size, onto blocks of that size, then onto the cells
        smallest = 1
        while smallest < k:
            smallest *= 2
        largest = int(n.max(initial=0))
        for size in (smallest << i for i in range(18) if smallest << i <= largest):
            pick = np.flatnonzero(n == size)
            if not len(pick):
                continue
            bases = [int(c[pick[0]] % size) for c in (fx, fy)]  # the blocks' phase
            bases = [b - size if b > 0 else b for b in bases]  # in (-size, 0]
            bx, by = (fx[pick] - bases[0]) // size, (fy[pick] - bases[1]) // size
            over_x = _cells_over_blocks(size, bases[0], ncx, k)
            over_y = _cells_over_blocks(size, bases[1], ncy, k)
            shape = (int(over_x[1][-1]) + 1, int(over_y[1][-1]) + 1)
            pairs = [(i, j) for i in (0, 1) for j in (0, 1)
                     if (i == 0 or over_x[3].any()) and (j == 0 or over_y[3].any())]
            blocks = np.full(shape, -np.inf, np.float32)
            np.maximum.at(blocks, (bx, by), log_odds[pick])
            for i, j in pairs:
                np.maximum(best, blocks[np.ix_(over_x[i], over_y[j])], out=best)
            if need_free:
                f = free[pick]
                w = np.zeros(shape, np.int64)
                np.add.at(w, (bx[f], by[f]), depth[pick][f])
                for i, j in pairs:
                    free_n += (w[np.ix_(over_x[i], over_y[j])] * over_x[2 + i][:, None]
                               * over_y[2 + j][None, :])
    known = best > -np.inf
    occupied = best >= threshold
    free_cell = known & ~occupied
    if need_free:
        free_cell &= (free_n > 0) & (free_n >= min_free_fraction * lay.layers)
    state = np.where(occupied, OCCUPIED, np.where(free_cell, FREE, UNKNOWN)).astype(np.int8)
    prob = np.full(best.shape, np.nan)
    prob[known] = _probability(best[known])
    return state, prob


def _threshold_log_odds(m: OccupancyMap) -> np.float32:
    """OctoMap's ``occ_prob_thres_log``: a voxel is occupied at or above it (float32)."""
    t = m.occupancy_threshold
    return np.float32(math.log(t / (1.0 - t)))


def _tiles(lay: _Layout, columns: int):
    """Cell ranges (cx0, cx1, cy0, cy1) of square tiles of about ``columns`` finest columns
    a side covering the grid."""
    t = max(1, columns // lay.k)
    for cx in range(0, lay.nx, t):
        for cy in range(0, lay.ny, t):
            yield cx, min(cx + t, lay.nx), cy, min(cy + t, lay.ny)


def _band_warnings(m: OccupancyMap, state: np.ndarray, z_min: float, z_max: float,
                   up: str) -> list:
    b = m.bounds
    if b is not None and not (state != UNKNOWN).any():
        rotated = np.sort(np.stack([up_rotation(up) @ b[0], up_rotation(up) @ b[1]]), axis=0)
        axis = "z" if up == "z" else f"{up} (up)"
        return [f"the band {axis} {z_min:g}..{z_max:g} m holds no known voxel: the map's known "
                f"space spans {axis} {rotated[0][2]:g}..{rotated[1][2]:g} m (choose a band "
                "inside it)"]
    return []


def projection_shape(m: OccupancyMap, z_min: float, z_max: float,
                     resolution: Optional[float] = None, bounds: Optional[tuple] = None,
                     min_free_fraction: float = 0.0, max_cells: int = DEFAULT_MAX_CELLS,
                     up: str = "z") -> tuple[int, int]:
    """The (nx, ny) cells :func:`project` would make with these arguments, which it checks
    as project does (ValueError naming the problem), without projecting."""
    lay = _layout(m, z_min, z_max, resolution, bounds, min_free_fraction, max_cells, up)
    return lay.nx, lay.ny


def project(m: OccupancyMap, z_min: float, z_max: float, resolution: Optional[float] = None,
            bounds: Optional[tuple] = None, min_free_fraction: float = 0.0,
            name: str = "map", max_cells: int = DEFAULT_MAX_CELLS, up: str = "z") -> Grid:
    """Projects a tree over the band [z_min, z_max] (see the module docstring).

    ``up`` is the map's axis the band runs along ("x", "y", "z", "-x", "-y", "-z"; the grid
    lies in the frame of :func:`octofuse.poses.up_rotation`); ``bounds`` = (x_min, y_min,
    x_max, y_max) in metres of that frame (default: the tree's bounds). Refuses
    (ValueError, with the size) a grid of more than ``max_cells`` cells. Time grows with the
    leaves in the band, memory with the grid (about ``BYTES_PER_CELL`` bytes a cell).
    """
    lay = _layout(m, z_min, z_max, resolution, bounds, min_free_fraction, max_cells, up)
    state = np.full((lay.nx, lay.ny), UNKNOWN, np.int8)
    prob = np.full((lay.nx, lay.ny), np.nan)
    for cx0, cx1, cy0, cy1 in _tiles(lay, TILE_COLUMNS):
        state[cx0:cx1, cy0:cy1], prob[cx0:cx1, cy0:cy1] = _rasterise(
            m, lay, cx0, cx1, cy0, cy1, min_free_fraction)
    grid = Grid(name, prob, state, lay.cell, (lay.ix0 * lay.cell, lay.iy0 * lay.cell))
    grid.warnings += _band_warnings(m, state, z_min, z_max, up)
    return grid


class IncrementalProjection:
    """A :func:`project` projection kept up to date: :meth:`update` recomputes only the
    tiles of cells holding a voxel of the band updated since the last update, and gives the
    grid :func:`project` would give now, cell for cell (states and probabilities). It reads
    the map's :meth:`~octofuse.OccupancyMap.updated_keys` (which it turns on and consumes:
    one consumer per map); OctoMap's change detection alone, which records changes of state,
    would keep the states exact but not the probabilities.

    Without ``bounds`` the grid follows the tree's bounds as they grow (cells of new space
    start unknown; only changed voxels can make them known). Arguments as :func:`project`.
    """

    #: finest columns a side of the tiles an update recomputes
    TILE_COLUMNS = 128

    def __init__(self, m: OccupancyMap, z_min: float, z_max: float,
                 resolution: Optional[float] = None, bounds: Optional[tuple] = None,
                 min_free_fraction: float = 0.0, name: str = "map",
                 max_cells: int = DEFAULT_MAX_CELLS, up: str = "z") -> None:
        self.map = m
        self._args = (z_min, z_max, resolution, bounds, min_free_fraction, max_cells, up)
        self._name = name
        m.update_tracking = True
        m.updated_keys(reset=True)
        self.grid = project(m, z_min, z_max, resolution, bounds, min_free_fraction, name,
                            max_cells, up)
        self._layout = _layout(m, *self._args)
        #: cells holding a voxel updated before the last update (recomputed, with the rest
        #: of their tiles)
        self.updated_cells = 0

    def update(self) -> Grid:
        """Brings the grid up to date with the map; returns it."""
        z_min, z_max, _, _, min_free_fraction, _, up = self._args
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
        voxel = lay.to_up(keys.astype(np.int64) - KEY_HALF)
        voxel = voxel[(voxel[:, 2] >= lay.kz0) & (voxel[:, 2] <= lay.kz1)]
        cells = np.unique(np.stack([voxel[:, 0] // lay.k - lay.ix0,
                                    voxel[:, 1] // lay.k - lay.iy0], -1), axis=0)
        cells = cells[(cells[:, 0] >= 0) & (cells[:, 0] < lay.nx) & (cells[:, 1] >= 0)
                      & (cells[:, 1] < lay.ny)]
        side = max(1, self.TILE_COLUMNS // lay.k)
        for tx, ty in np.unique(cells // side, axis=0):
            cx0, cy0 = int(tx) * side, int(ty) * side
            cx1, cy1 = min(cx0 + side, lay.nx), min(cy0 + side, lay.ny)
            grid.state[cx0:cx1, cy0:cy1], grid.probability[cx0:cx1, cy0:cy1] = _rasterise(
                self.map, lay, cx0, cx1, cy0, cy1, min_free_fraction)
        grid.warnings = _band_warnings(self.map, grid.state, z_min, z_max, up)
        self._layout, self.grid, self.updated_cells = lay, grid, len(cells)
        return grid
