"""Argument checks shared by the API: each raises ValueError naming the argument."""

from __future__ import annotations

import math

import numpy as np


def check_probability(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and 0.0 < value < 1.0):
        raise ValueError(f"{name} must lie in (0, 1), got {value}")
    return value


def check_sensor_model(prob_hit: float, prob_miss: float, allow: bool = False) -> None:
    """Refuses an inverse sensor model that cannot mark anything: hits must raise occupancy
    (prob_hit > 0.5) and misses lower it (prob_miss < 0.5), unless ``allow``."""
    if allow:
        return
    problems = []
    if prob_hit <= 0.5:
        problems.append(f"prob_hit {prob_hit} <= 0.5: hits never raise a voxel's occupancy")
    if prob_miss >= 0.5:
        problems.append(f"prob_miss {prob_miss} >= 0.5: misses never lower a voxel's occupancy")
    if prob_hit < prob_miss:
        problems.append("prob_hit < prob_miss: the model is inverted")
    if problems:
        raise ValueError("; ".join(problems) + " (allow_uninformative_model=True inserts "
                         "with it anyway)")


def check_positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be finite and > 0, got {value}")
    return value


def as_points(points, name: str = "points", keep_float32: bool = False) -> np.ndarray:
    """An (N, 3) float64 (or float32, if given so and kept) C-contiguous array."""
    a = np.asarray(points)
    if a.dtype.kind not in "fiu":
        raise ValueError(f"{name} has dtype {a.dtype}, expected a real number type")
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} has shape {a.shape}, expected (N, 3)")
    dtype = np.float32 if keep_float32 and a.dtype == np.float32 else np.float64
    return np.ascontiguousarray(a, dtype=dtype)


def as_vector3(value, name: str) -> np.ndarray:
    a = np.asarray(value, dtype=float) if np.asarray(value).dtype.kind in "fiu" else None
    if a is None or a.shape != (3,):
        raise ValueError(f"{name} must be 3 numbers, got {np.asarray(value).shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a.tolist()}")
    return a
