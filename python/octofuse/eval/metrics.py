"""Scoring maps against ground truth, on the same evaluation cells for every map.

A map to score is a :class:`~octofuse.grid2d.Grid`: occupancy probabilities and states on the cells of a
:class:`~octofuse.scenes.GroundTruth` grid. :func:`grid_of` samples an
:class:`~octofuse.OccupancyMap` (its own states, OctoMap's ``isNodeOccupied``); the fusion
baselines produce GridMaps directly. Choices made where the papers leave one (docs/metrics.md):

- Cells inside solids (ground truth -1) are never scored; "scored cells" are the rest.
- Precision/recall count map-occupied cells against ground-truth occupied ones; a map's
  unknown cell is neither a true nor a false positive.
- The cell-state error ``E = Σ (s_true − s_map)²`` uses binary states, unknown read as 0
  (not occupied), as in the papers' grids initialised to P = 0.5 < T; ``error_known`` counts
  mismatches on the cells the map knows.
- Obstacles for field-of-view and range coverage are ground-truth occupied cells in a height
  band (default 0.05–2.0 m above the floor: the floor is not an obstacle).
- A cell belongs to the angular bin of its centre, for the ground truth and the maps alike.
  Bins narrower than a voxel seen from the viewpoint (0.1 m at 1.5 m spans 3.8°) leave bins
  between voxel centres empty in both, which under-counts covered degrees: choose
  ``bin_deg`` no narrower than that (the share of covered bins is unaffected in expectation).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from typing import Optional, Sequence

import numpy as np

from octofuse.eval.scenes import GroundTruth
from octofuse.grid2d import FREE, OCCUPIED, UNKNOWN, Grid, project
from octofuse.map import OccupancyMap
from octofuse.poses import as_pose

#: The most bins an angular (field-of-view) or range coverage may have: every bin is a
#: list entry of the report (and its JSON), so 0.01 degrees is the narrowest angular bin.
MAX_COVERAGE_BINS = 36_000


def check_bins(name: str, width: float, span: float, unit: str) -> None:
    if not (math.isfinite(width) and width > 0):
        raise ValueError(f"{name} must be finite and > 0, got {width}")
    bins = span / width
    if bins > MAX_COVERAGE_BINS:
        raise ValueError(f"{name} {width:g} gives {bins:.3g} bins over {span:g} {unit}, more than "
                         f"the limit of {MAX_COVERAGE_BINS}; use {name} >= "
                         f"{span / MAX_COVERAGE_BINS:g}")

def grid_of(m: OccupancyMap, gt: GroundTruth, name: str = "map") -> Grid:
    """Samples a map at the centre of every ground-truth cell."""
    if not math.isclose(m.resolution, gt.resolution, rel_tol=1e-9):
        raise ValueError(f"map resolution {m.resolution} differs from the ground truth's "
                         f"{gt.resolution}: score maps at the resolution they were built at")
    centers = gt.centers()
    shape = gt.state.shape
    return Grid(name, m.occupancy(centers).reshape(shape), m.classify(centers).reshape(shape),
                gt.resolution, tuple(gt.index_lo * gt.resolution))


def project_on(m: OccupancyMap, gt2d: GroundTruth, z_min: float, z_max: float,
               name: str = "map", min_free_fraction: float = 0.0) -> Grid:
    """A tree projected over [z_min, z_max] onto the cells of a 2D ground truth (same
    resolution or a whole multiple of the tree's)."""
    r = gt2d.resolution
    lo = gt2d.index_lo * r
    hi = (gt2d.index_lo + np.array(gt2d.state.shape)) * r
    return project(m, z_min, z_max, r if not math.isclose(r, m.resolution) else None,
                   (lo[0] + 1e-9, lo[1] + 1e-9, hi[0] - 1e-9, hi[1] - 1e-9), min_free_fraction,
                   name)


def _ratio(a: int, b: int) -> Optional[float]:
    return a / b if b else None


def confusion(grid: Grid, gt: GroundTruth) -> dict:
    scored = gt.state != UNKNOWN
    g_occ, g_free = gt.state == OCCUPIED, gt.state == FREE
    m_occ, m_free = grid.state == OCCUPIED, grid.state == FREE
    m_known = grid.state != UNKNOWN
    tp = int((m_occ & g_occ).sum())
    fp = int((m_occ & g_free).sum())
    return {
        "scored_cells": int(scored.sum()), "gt_occupied": int(g_occ.sum()),
        "gt_free": int(g_free.sum()), "map_occupied": int((m_occ & scored).sum()),
        "map_free": int((m_free & scored).sum()), "true_positive": tp, "false_positive": fp,
        "false_negative": int(g_occ.sum()) - tp, "free_correct": int((m_free & g_free).sum()),
        "known": int((m_known & scored).sum()),
        "error_count": int(((m_occ.astype(int) - g_occ.astype(int)) ** 2)[scored].sum()),
        "error_known": int((m_known & scored & (m_occ != g_occ)).sum()),
    }


def occupancy_scores(grid: Grid, gt: GroundTruth) -> dict:
    """Occupied precision, recall, F1, free recall, known fraction, the error count."""
    c = confusion(grid, gt)
    precision = _ratio(c["true_positive"], c["true_positive"] + c["false_positive"])
    recall = _ratio(c["true_positive"], c["gt_occupied"])
    f1 = (2 * precision * recall / (precision + recall)
          if precision and recall else (0.0 if precision is not None and recall is not None else None))
    return {**c, "precision": precision, "recall": recall, "f1": f1,
            "free_recall": _ratio(c["free_correct"], c["gt_free"]),
            "known_fraction": _ratio(c["known"], c["scored_cells"])}


def kl_divergence(a: Grid, b: Grid, gt: Optional[GroundTruth] = None) -> dict:
    """KL divergence of b from a over the cells both know (like OctoMap's compare_octrees:
    the Bernoulli KL of each cell's occupancy), with the counts known to one map only."""
    ka, kb = ~np.isnan(a.probability), ~np.isnan(b.probability)
    if gt is not None:
        scored = gt.state != UNKNOWN
        ka, kb = ka & scored, kb & scored
    both = ka & kb
    p, q = a.probability[both], b.probability[both]
    q = np.clip(q, 1e-12, 1 - 1e-12)
    p = np.clip(p, 1e-12, 1 - 1e-12)
    kl = p * np.log(p / q) + (1 - p) * np.log((1 - p) / (1 - q))
    return {"kl_sum": float(kl.sum()), "kl_mean": float(kl.mean()) if kl.size else None,
            "cells_both": int(both.sum()), "only_first": int((ka & ~kb).sum()),
            "only_second": int((kb & ~ka).sum())}


def _obstacles(gt: GroundTruth, origin, z_band):
    """Occupied ground-truth cells (in the height band, for 3D grids) and their offsets from
    ``origin``; 2D grids (projected over a band already) use x and y only."""
    idx = np.argwhere(gt.state == OCCUPIED)
    c = (idx + gt.index_lo + 0.5) * gt.resolution
    if c.shape[1] == 3:
        keep = (c[:, 2] >= z_band[0]) & (c[:, 2] <= z_band[1])
        idx, c = idx[keep], c[keep]
    return idx, c - np.asarray(origin, float)[: c.shape[1]]


def _wrap_deg(a):
    return (a + 180.0) % 360.0 - 180.0


@dataclass
class Coverage:
    """Angular coverage: bins (degrees) that hold obstacles, and those the map detected."""

    bin_deg: float
    bin_edges: list
    obstacle_bins: list  # bool per bin
    covered_bins: list  # bool per bin
    obstacle_degrees: float
    covered_degrees: float
    covered_share: Optional[float]


def _angular_coverage(angles, detected, bin_deg, lo, hi) -> Coverage:
    check_bins("bin_deg", bin_deg, hi - lo, "degrees")
    edges = np.arange(lo, hi + 1e-9, bin_deg)
    which = np.clip(np.digitize(angles, edges) - 1, 0, len(edges) - 2)
    has = np.bincount(which, minlength=len(edges) - 1) > 0
    got = np.bincount(which[detected], minlength=len(edges) - 1) > 0
    has_n, got_n = int(has.sum()), int((got & has).sum())
    return Coverage(bin_deg, edges.tolist(), has.tolist(), (got & has).tolist(),
                    has_n * bin_deg, got_n * bin_deg, _ratio(got_n, has_n))


def fov_coverage(grid: Grid, gt: GroundTruth, pose: np.ndarray, bin_deg: float = 1.0,
                 z_band=(0.05, 2.0), max_distance: Optional[float] = None) -> dict:
    """Horizontal and vertical field-of-view coverage seen from ``pose`` (a 4x4 world pose
    whose x axis, projected on the floor, is the heading; for an optical camera frame pass
    the rig's body pose).

    Azimuth: angle of each obstacle cell's centre from the heading, counter-clockwise,
    [-180, 180). Elevation: angle above the horizontal plane of the pose, [-90, 90]. A bin is
    covered when the map holds a correctly occupied cell in it.
    """
    pose = np.asarray(pose, float)
    idx, rel = _obstacles(gt, pose[:3, 3], z_band)
    if max_distance is not None:
        keep = np.linalg.norm(rel, axis=1) <= max_distance
        idx, rel = idx[keep], rel[keep]
    detected = grid.state[tuple(idx.T)] == OCCUPIED
    heading = math.degrees(math.atan2(pose[1, 0], pose[0, 0]))
    az = _wrap_deg(np.degrees(np.arctan2(rel[:, 1], rel[:, 0])) - heading)
    horizontal = _angular_coverage(az, detected, bin_deg, -180.0, 180.0)
    if rel.shape[1] < 3:  # a 2D grid has no elevation
        return {"horizontal": horizontal, "vertical": None}
    el = np.degrees(np.arctan2(rel[:, 2], np.hypot(rel[:, 0], rel[:, 1])))
    vertical = _angular_coverage(el, detected, bin_deg, -90.0, 90.0)
    return {"horizontal": horizontal, "vertical": vertical}


def range_coverage(grid: Grid, gt: GroundTruth, origin, bin_m: float = 0.1,
                   max_distance: float = 5.0, z_band=(0.05, 2.0), heading_pose=None,
                   half_angle_deg: Optional[float] = None) -> dict:
    """Obstacle recall by distance from ``origin`` (bins from 0), the nearest correctly
    detected obstacle, and (optionally) only obstacles within ``half_angle_deg`` of the
    heading of ``heading_pose``."""
    idx, rel = _obstacles(gt, origin, z_band)
    if half_angle_deg is not None and heading_pose is not None:
        hp = np.asarray(heading_pose, float)
        heading = math.degrees(math.atan2(hp[1, 0], hp[0, 0]))
        az = _wrap_deg(np.degrees(np.arctan2(rel[:, 1], rel[:, 0])) - heading)
        keep = np.abs(az) <= half_angle_deg
        idx, rel = idx[keep], rel[keep]
    dist = np.linalg.norm(rel, axis=1)
    detected = grid.state[tuple(idx.T)] == OCCUPIED
    check_bins("bin_m", bin_m, max_distance, "m")
    edges = np.arange(0.0, max_distance + 1e-9, bin_m)
    which = np.digitize(dist, edges) - 1
    inside = (which >= 0) & (which < len(edges) - 1)
    n = np.bincount(which[inside], minlength=len(edges) - 1)
    got = np.bincount(which[inside & detected], minlength=len(edges) - 1)
    recall = [float(g / t) if t else None for g, t in zip(got, n)]
    return {"bin_edges": edges.tolist(), "obstacles": n.tolist(), "detected": got.tolist(),
            "recall": recall,
            "nearest_detected": float(dist[detected].min()) if detected.any() else None,
            "nearest_obstacle": float(dist.min()) if len(dist) else None}


def object_detection(grid: Grid, gt: GroundTruth, names: Optional[Sequence[str]] = None) -> dict:
    """Per named object: its ground-truth occupied cells, how many the map holds occupied,
    and whether it was detected (at least one)."""
    out = {}
    for i, name in enumerate(gt.object_names):
        if names is not None and name not in names:
            continue
        mask = gt.label == i
        total = int(mask.sum())
        hit = int((mask & (grid.state == OCCUPIED)).sum())
        out[name] = {"cells": total, "detected_cells": hit, "recall": _ratio(hit, total),
                     "detected": hit > 0}
    return out


def occupied_coordinates(grid: Grid, gt: GroundTruth) -> np.ndarray:
    """Cell coordinates (in cell units) of a map's occupied scored cells."""
    return (np.argwhere((grid.state == OCCUPIED) & (gt.state != UNKNOWN)) + gt.index_lo).astype(float)


def mahalanobis(points: np.ndarray, reference: np.ndarray) -> dict:
    """Mahalanobis distances of ``points`` to the distribution of ``reference`` (both (N, d),
    in cell units): ``d = sqrt((y − x̄)ᵀ C⁻¹ (y − x̄))`` with x̄ the mean and C the sample
    covariance (1/(n−1)) of the reference; their mean and variance (the Xtion paper's
    Table 2)."""
    x = np.asarray(reference, float)
    y = np.asarray(points, float)
    if len(x) < x.shape[1] + 1 or len(y) == 0:
        return {"mean": None, "variance": None, "count": int(len(y))}
    mean = x.mean(axis=0)
    cov = np.cov(x, rowvar=False, ddof=1)
    inv = np.linalg.pinv(cov)
    diff = y - mean
    d = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", diff, inv, diff), 0))
    return {"mean": float(d.mean()), "variance": float(d.var(ddof=1)) if len(d) > 1 else 0.0,
            "count": int(len(y))}


@dataclass
class MapReport:
    name: str
    scores: dict
    fov: dict = field(default_factory=dict)
    range: dict = field(default_factory=dict)
    objects: dict = field(default_factory=dict)
    mahalanobis: dict = field(default_factory=dict)


OCCUPIED_SCORED_NOTE = ("occupied_scored: voxels the map holds occupied among the scored cells "
                        "(the evaluation box, outside solids); `octofuse info` counts the "
                        "whole tree (docs/metrics.md)")


@dataclass
class ComparisonReport:
    """All metrics of several maps on one scene; prints as a table, serialises to JSON."""

    scene: str
    resolution: float
    maps: list
    reference: Optional[str] = None
    notes: list = field(default_factory=list)  # printed under the table

    def row(self, r: MapReport) -> dict:
        s = r.scores
        h = r.fov.get("horizontal") if r.fov else None
        v = r.fov.get("vertical") if r.fov else None
        return {
            "map": r.name, "occupied_scored": s["map_occupied"], "precision": s["precision"],
            "recall": s["recall"], "f1": s["f1"], "free_recall": s["free_recall"],
            "known": s["known_fraction"], "error": s["error_count"],
            "fov_h_deg": h.covered_degrees if h else None,
            "fov_v_deg": v.covered_degrees if v else None,
            "nearest_m": r.range.get("nearest_detected") if r.range else None,
            "maha_mean": r.mahalanobis.get("mean") if r.mahalanobis else None,
            "maha_var": r.mahalanobis.get("variance") if r.mahalanobis else None,
        }

    def table(self) -> str:
        rows = [self.row(r) for r in self.maps]
        cols = list(rows[0]) if rows else []

        def fmt(v):
            if v is None:
                return "-"
            if isinstance(v, float):
                return f"{v:.3f}" if abs(v) < 100 else f"{v:.1f}"
            return str(v)

        cells = [[fmt(r[c]) for c in cols] for r in rows]
        widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(cols)]
        lines = [f"scene {self.scene}, resolution {self.resolution} m"
                 + (f", Mahalanobis against {self.reference}" if self.reference else "")]
        lines.append("  ".join(c.rjust(w) for c, w in zip(cols, widths)))
        lines += ["  ".join(v.rjust(w) for v, w in zip(row, widths)) for row in cells]
        detected = [(r.name, {k: v["detected"] for k, v in r.objects.items()})
                    for r in self.maps if r.objects]
        if detected:
            names = list(detected[0][1])
            width = max(len(n) for n, _ in detected)
            lines.append("objects detected (at least one voxel occupied):")
            lines += [f"{n:>{width}}: " + (", ".join(o for o in names if d[o]) or "none")
                      for n, d in detected]
        lines.append(OCCUPIED_SCORED_NOTE)
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines)

    def to_dict(self) -> dict:
        def plain(o):
            if isinstance(o, Coverage):
                return asdict(o)
            if isinstance(o, dict):
                return {k: plain(v) for k, v in o.items()}
            if isinstance(o, (list, tuple)):
                return [plain(v) for v in o]
            if isinstance(o, (np.floating, np.integer)):
                return o.item()
            return o

        return {"scene": self.scene, "resolution": self.resolution, "reference": self.reference,
                "maps": [plain(asdict(r)) | {"fov": plain(r.fov)} for r in self.maps],
                "notes": list(self.notes)}

    def to_json(self, **kw) -> str:
        return json.dumps(self.to_dict(), **kw)

    def __str__(self) -> str:
        return self.table()


def compare(grids: Sequence[Grid], gt: GroundTruth, scene_name: str, pose: np.ndarray,
            origin=None, reference: Optional[str] = None, bin_deg: float = 1.0,
            range_bin: float = 0.1, z_band=(0.05, 2.0), objects: Optional[Sequence[str]] = None,
            fov_max_distance: Optional[float] = None) -> ComparisonReport:
    """Scores every grid on the same cells: occupancy scores, FOV coverage from ``pose``,
    range coverage from ``origin`` (default the pose's position), object detection and,
    with ``reference`` (a grid's name), Mahalanobis distances of each map's occupied cells
    to the reference map's."""
    pose = as_pose(pose, "the viewpoint pose")
    check_bins("bin_deg", bin_deg, 360.0, "degrees")
    check_bins("range_bin", range_bin, 5.0, "m")
    origin = pose[:3, 3] if origin is None else np.asarray(origin, float)
    if not (origin.shape == (3,) and np.all(np.isfinite(origin))):
        raise ValueError(f"origin must be 3 finite numbers, got {origin.tolist()}")
    ref = next((g for g in grids if g.name == reference), None) if reference else None
    if reference and ref is None:
        raise ValueError(f"no map called {reference!r} to compare against")
    ref_xyz = occupied_coordinates(ref, gt) if ref is not None else None
    reports = []
    for g in grids:
        maha = mahalanobis(occupied_coordinates(g, gt), ref_xyz) if ref is not None else {}
        reports.append(MapReport(
            g.name, occupancy_scores(g, gt),
            fov_coverage(g, gt, pose, bin_deg, z_band, fov_max_distance),
            range_coverage(g, gt, origin, range_bin, z_band=z_band),
            object_detection(g, gt, objects), maha))
    return ComparisonReport(scene_name, gt.resolution, reports, reference)
