"""Fusion baselines of the source papers, computed cell by cell from single-sensor maps.

- Two-grid fusion (Xtion paper, eqs. 4-5): each sensor builds its own grid with the Bayes
  rule; then ``P'_n = 1 if P_n > T_o else P_n`` (T_o = 0.55) and
  ``P_f = P1'·P2' / (P1'·P2' + (1 − P1')(1 − P2'))``.
- Independent opinion pool: the same product rule on the raw P1, P2.

Unknown cells take the prior P = 0.5 (which leaves the other map's value unchanged); a cell
unknown to both stays unknown (NaN). A cell one map holds certain (P' = 1) is fused to 1
unless the other map holds it exactly 0, which clamped maps never do.
"""

from __future__ import annotations

import numpy as np

from octofuse.grid2d import Grid

TWO_GRID_THRESHOLD = 0.55


def product_rule(p1: np.ndarray, p2: np.ndarray) -> np.ndarray:
    """``P1·P2 / (P1·P2 + (1 − P1)(1 − P2))`` with NaN read as the prior 0.5; NaN where both
    are unknown."""
    a = np.where(np.isnan(p1), 0.5, p1)
    b = np.where(np.isnan(p2), 0.5, p2)
    num = a * b
    den = num + (1 - a) * (1 - b)
    with np.errstate(invalid="ignore", divide="ignore"):
        fused = np.where(den > 0, num / np.where(den > 0, den, 1), 0.5)
    return np.where(np.isnan(p1) & np.isnan(p2), np.nan, fused)


def two_grid_fusion(p1: np.ndarray, p2: np.ndarray, threshold: float = TWO_GRID_THRESHOLD) -> np.ndarray:
    """The Xtion paper's fusion of two occupancy grids (probabilities, NaN unknown)."""
    a = np.where(p1 > threshold, 1.0, p1)
    b = np.where(p2 > threshold, 1.0, p2)
    return product_rule(a, b)


def independent_opinion_pool(p1: np.ndarray, p2: np.ndarray) -> np.ndarray:
    """The independent opinion pool of two occupancy grids."""
    return product_rule(p1, p2)


def fuse(a: Grid, b: Grid, method: str = "two_grid", threshold: float = TWO_GRID_THRESHOLD,
         occupancy_threshold: float = 0.5, name: str | None = None) -> Grid:
    """Fuses two grids on the same cells; ``method`` is "two_grid" or "opinion_pool"."""
    if a.probability.shape != b.probability.shape:
        raise ValueError("the two maps must be sampled on the same cells")
    if method == "two_grid":
        p = two_grid_fusion(a.probability, b.probability, threshold)
    elif method == "opinion_pool":
        p = independent_opinion_pool(a.probability, b.probability)
    else:
        raise ValueError(f"unknown fusion method {method!r}; use 'two_grid' or 'opinion_pool'")
    return Grid.from_probability(name or f"{method}({a.name},{b.name})", p, a.resolution,
                                 a.origin, occupancy_threshold)


def gaussian_fusion(z1, sigma1, z2, sigma2):
    """Fusion of two Gaussian estimates: ``x = (σ2²·z1 + σ1²·z2)/(σ1² + σ2²)`` and
    ``σ² = (σ1⁻² + σ2⁻²)⁻¹``; returns (x, σ)."""
    s1, s2 = np.square(sigma1), np.square(sigma2)
    x = (s2 * np.asarray(z1) + s1 * np.asarray(z2)) / (s1 + s2)
    return x, np.sqrt(1.0 / (1.0 / s1 + 1.0 / s2))
