"""Occupancy grids from point posteriors (the third source paper's eqs. 13–15), and the
fusion of two sensors' points weighted by their noise models (eqs. 17–20).

- A point A measured at z_A with per-axis σ has the posterior N(x; z_A, diag(σ²)); the chance
  that it lies in cell C is the product over the axes of ``Φ((hi − z)/σ) − Φ((lo − z)/σ)``
  (eqs. 13–14: the integral of the posterior over the cell, a difference of erf values).
- Independent points combine by ``P(A ∪ B) = P(A) + P(B) − P(A)·P(B)`` (eq. 15), i.e.
  ``P = 1 − Π(1 − P_i)`` over the points reaching the cell.
- A cell is occupied when P > 0.5, free when points reach it with P ≤ 0.5, unknown when no
  point reaches it (so the opinion pool reads it as the prior).

Grids come out on octofuse's cell layout (a :class:`~octofuse.eval.scenes.GroundTruth`'s
or another :class:`~octofuse.grid2d.Grid`'s cells, 2D or 3D), so every metric applies.
Each point reaches the cells within ``reach``·σ of it per axis; points are grouped by the
size of that window and processed in vectorised chunks.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from octofuse._support.extras import require
from octofuse.eval.fusion import gaussian_fusion
from octofuse.eval.scenes import GroundTruth
from octofuse.grid2d import FREE, OCCUPIED, UNKNOWN, Grid

MAX_WINDOW = 15  # cells per axis a point may reach


def _layout(like):
    if isinstance(like, GroundTruth):
        return like.resolution, np.asarray(like.index_lo, int), like.state.shape
    if isinstance(like, Grid):
        res = like.resolution
        return res, np.round(np.asarray(like.origin, float) / res).astype(int), like.state.shape
    raise TypeError(f"cell layout from a GroundTruth or a Grid, got {type(like).__name__}")


def posterior_grid(points, sigma, like, name: str = "points", threshold: float = 0.5,
                   reach: float = 3.0, chunk: int = 200000) -> Grid:
    """The grid of eqs. 13–15 from points (N, d) with σ (N, d) per axis or (N,) isotropic,
    on the cells of ``like`` (d = its dimension). See the module docstring."""
    ndtr = require("scipy.special", "posterior grids (octofuse.eval.point_grids)").ndtr
    res, lo_index, shape = _layout(like)
    dim = len(shape)
    p = np.asarray(points, float).reshape(-1, dim) if np.size(points) else np.zeros((0, dim))
    s = np.asarray(sigma, float)
    s = np.broadcast_to(s[:, None] if s.ndim == 1 else s, p.shape).astype(float)
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(s)) and np.all(s > 0)):
        raise ValueError("points must be finite and sigma finite and > 0")
    ncell = int(np.prod(shape))
    log_free = np.zeros(ncell)  # Σ log(1 − P_i)
    reached = np.zeros(ncell, bool)
    start = np.floor((p - reach * s) / res).astype(np.int64)
    stop = np.floor((p + reach * s) / res).astype(np.int64)
    width = np.minimum(np.max(stop - start + 1, axis=1), MAX_WINDOW)
    shape_a = np.array(shape)
    strides = np.array([int(np.prod(shape[i + 1:])) for i in range(dim)])
    for w in np.unique(width):
        sel = np.nonzero(width == w)[0]
        per = max(1, chunk // int(w) ** dim)
        for c0 in range(0, len(sel), per):
            idx = sel[c0:c0 + per]
            pc, sc = p[idx], s[idx]
            # centre the window on the point when it was capped
            first = np.floor(pc / res).astype(np.int64) - (int(w) - 1) // 2
            first = np.where((stop[idx] - start[idx] + 1) <= w, start[idx], first)
            cells = first[:, :, None] + np.arange(w)[None, None, :]  # (n, d, w)
            edges_lo = cells * res
            prob = (ndtr((edges_lo + res - pc[:, :, None]) / sc[:, :, None])
                    - ndtr((edges_lo - pc[:, :, None]) / sc[:, :, None]))  # (n, d, w)
            grid_idx = cells - lo_index[None, :, None]
            inside = (grid_idx >= 0) & (grid_idx < shape_a[None, :, None])
            total = prob[:, 0]
            flat = np.where(inside[:, 0], grid_idx[:, 0] * strides[0], -ncell * 10)
            ok = inside[:, 0]
            for a in range(1, dim):
                total = (total[:, :, None] * prob[:, a][:, None, :]).reshape(len(idx), -1)
                flat = (flat[:, :, None] + (grid_idx[:, a] * strides[a])[:, None, :]).reshape(len(idx), -1)
                ok = (ok[:, :, None] & inside[:, a][:, None, :]).reshape(len(idx), -1)
            total, flat = total[ok], flat[ok]
            keep = total > 1e-12
            total, flat = np.minimum(total[keep], 1 - 1e-15), flat[keep]
            log_free += np.bincount(flat, weights=np.log1p(-total), minlength=ncell)
            reached[flat] = True
    prob = np.where(reached, -np.expm1(log_free), np.nan).reshape(shape)
    state = np.where(~reached.reshape(shape), UNKNOWN,
                     np.where(prob > threshold, OCCUPIED, FREE)).astype(np.int8)
    origin = tuple(float(v) for v in lo_index * res)
    return Grid(name, prob, state, res, origin)


def ray_axis_sigma(points, origins, sigma_along, lateral) -> np.ndarray:
    """Per-axis σ (N, 3) of points measured along rays from ``origins``: the diagonal of
    ``σ_along²·d·dᵀ + lateral²·(I − d·dᵀ)`` (d the unit ray direction, ``lateral`` the beam
    footprint, σ's across the ray)."""
    p = np.asarray(points, float)
    d = p - np.asarray(origins, float)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    sa = np.asarray(sigma_along, float)[:, None]
    la = np.broadcast_to(np.asarray(lateral, float), (len(p),))[:, None]
    return np.sqrt(sa ** 2 * d ** 2 + la ** 2 * (1 - d ** 2))


def fuse_points(p1, s1, p2, s2, gate: float = 3.0):
    """Gaussian fusion of co-located estimates (eqs. 17–20): each point of set 1 is paired
    with its nearest point of set 2 when they are mutual nearest neighbours and their
    distance is within ``gate`` combined σ (per axis, ``|z1 − z2| ≤ gate·sqrt(σ1² + σ2²)``);
    a pair becomes one point ``x = (σ2²z1 + σ1²z2)/(σ1² + σ2²)``, ``σ⁻² = σ1⁻² + σ2⁻²`` per
    axis. Returns (points, σ, pairs): the fused pairs, then the unpaired points of both."""
    cKDTree = require("scipy.spatial", "point fusion (octofuse.eval.point_grids)").cKDTree

    p1, s1, p2, s2 = (np.asarray(a, float) for a in (p1, s1, p2, s2))
    if len(p1) == 0 or len(p2) == 0:
        return np.concatenate([p1, p2]), np.concatenate([s1, s2]), 0
    t2 = cKDTree(p2)
    _, j = t2.query(p1)
    _, i_back = cKDTree(p1).query(p2)
    mutual = i_back[j] == np.arange(len(p1))
    close = np.all(np.abs(p1 - p2[j]) <= gate * np.sqrt(s1 ** 2 + s2[j] ** 2), axis=1)
    pair = mutual & close
    x, s = gaussian_fusion(p1[pair], s1[pair], p2[j[pair]], s2[j[pair]])
    used2 = np.zeros(len(p2), bool)
    used2[j[pair]] = True
    return (np.concatenate([x, p1[~pair], p2[~used2]]),
            np.concatenate([s, s1[~pair], s2[~used2]]), int(pair.sum()))


def camera_points(frame, model=None, stride: int = 4):
    """World points of a depth frame (stride), their origin, the depth σ of each pixel (the
    model's, else the camera's own) and the lateral footprint z/f."""
    from octofuse.sensors.noise import pixel_radius

    cam = frame.camera
    d = np.asarray(frame.depth, float)
    if d.dtype.kind in "iu" or np.asarray(frame.depth).dtype.kind in "iu":
        d = d / cam.depth_scale
    d = d[::stride, ::stride]
    v, u = np.mgrid[0:cam.height:stride, 0:cam.width:stride]
    ok = (d > 0) & (d >= cam.min_range) & (d <= cam.max_range)
    z = d[ok]
    xyz = np.stack([(u[ok] - cam.cx) / cam.fx * z, (v[ok] - cam.cy) / cam.fy * z, z], -1)
    world = xyz @ frame.pose[:3, :3].T + frame.pose[:3, 3]
    rad = pixel_radius(cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy, stride)[ok]
    if model is None:
        sz = cam.depth_sigma(z)
    else:
        sz = model.sigma_of(depth=z, pixel_radius=rad)
    along = sz * np.sqrt(1 + rad ** 2)  # σ of the depth, along the ray
    return world, frame.pose[:3, 3], along, z / cam.fx


def laser_points(scan, model=None):
    """World points of a scan's returns, the origin, each beam's σ and lateral footprint."""
    las = scan.scanner
    r = np.asarray(scan.ranges, float)
    a = las.angles
    ok = np.isfinite(r) & (r >= las.min_range) & (r < las.max_range)
    pts = np.stack([r[ok] * np.cos(a[ok]), r[ok] * np.sin(a[ok]), np.zeros(ok.sum())], -1)
    world = pts @ scan.pose[:3, :3].T + scan.pose[:3, 3]
    if model is None:
        s = las.range_sigma(r[ok])
    else:
        s = model.sigma_of(range=r[ok], bearing=a[ok])
    return world, scan.pose[:3, 3], np.asarray(s, float), r[ok] * las.angle_increment


def points_with_sigma(captures, model=None, stride: int = 4, band: Optional[tuple] = None):
    """All captures' world points (N, 3) and per-axis σ (N, 3) under ``model`` (None: each
    sensor's own noise); with ``band`` = (z_min, z_max) only points whose z lies in it."""
    from octofuse.captures import DepthFrame

    pts, sig = [], []
    for c in captures:
        if isinstance(c, DepthFrame):
            w, o, along, lat = camera_points(c, model, stride)
        else:
            w, o, along, lat = laser_points(c, model)
        if len(w) == 0:
            continue
        s = ray_axis_sigma(w, o, along, lat)
        if band is not None:
            keep = (w[:, 2] >= band[0]) & (w[:, 2] <= band[1])
            w, s = w[keep], s[keep]
        pts.append(w)
        sig.append(s)
    if not pts:
        return np.zeros((0, 3)), np.zeros((0, 3))
    return np.concatenate(pts), np.concatenate(sig)


def grid_error(grid: Grid, gt: GroundTruth) -> int:
    """The source's eq. 29, ``E = Σ_C (s_actual − s_sensor)²`` over the scored cells
    (binary states, unknown read as not occupied) — ``error_count`` of the metrics."""
    scored = gt.state != UNKNOWN
    return int(((grid.state == OCCUPIED) != (gt.state == OCCUPIED))[scored].sum())
