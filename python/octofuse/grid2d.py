"""Occupancy grids: :class:`Grid` (cells of a 2D or 3D grid with probabilities and states,
what the metrics score and the fusion baselines combine), a tree projected over a height
band into a 2D grid, and 2D grids written as ROS ``map_server`` maps.

Projection rule: the tree is sampled at the centres of its finest voxels whose centres lie
in ``[z_min, z_max]``; a column (cell) is **occupied** if any of them is occupied, **free** if
none is and at least ``min_free_fraction`` of them (and at least one) are free, **unknown**
otherwise. A coarser ``resolution`` (a whole multiple of the tree's) merges k x k columns by
the same rule over all their voxels. Cell probabilities are the maximum over the known
voxels (NaN when none is known).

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
        import yaml
        from PIL import Image

        y = Path(yaml_path)
        meta = yaml.safe_load(y.read_text())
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


def project(m: OccupancyMap, z_min: float, z_max: float, resolution: Optional[float] = None,
            bounds: Optional[tuple] = None, min_free_fraction: float = 0.0,
            name: str = "map", max_samples: int = MAX_PROJECTION_SAMPLES) -> Grid:
    """Projects a tree over the band [z_min, z_max] (see the module docstring).

    ``bounds`` = (x_min, y_min, x_max, y_max) in metres (default: the tree's bounds).
    Refuses (ValueError, with the estimate) a projection that would sample more than
    ``max_samples`` voxels (finest columns times the band's layers).
    """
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
    zs = (np.arange(kz0, kz1 + 1) + 0.5) * r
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
    b = m.bounds
    if b is not None and not (state != UNKNOWN).any():
        grid.warnings.append(
            f"the band z {z_min:g}..{z_max:g} m holds no known voxel: the map's known space "
            f"spans z {b[0][2]:g}..{b[1][2]:g} m (choose a band inside it)")
    return grid
