"""Argument checks shared by the API: each raises ValueError naming the argument."""

from __future__ import annotations

import math

import numpy as np


def check_probability(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and 0.0 < value < 1.0):
        raise ValueError(f"{name} must lie in (0, 1), got {value}")
    return value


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


def as_pose(pose, name: str = "pose", tolerance: float = 1e-5) -> np.ndarray:
    """A rigid 4x4 float64 transform, or ValueError saying what is wrong with it."""
    a = np.asarray(pose)
    if a.dtype.kind not in "fiu":
        raise ValueError(f"{name} has dtype {a.dtype}, expected real numbers")
    if a.shape != (4, 4):
        raise ValueError(f"{name} has shape {a.shape}, expected (4, 4)")
    a = np.array(a, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} has non-finite entries")
    if not np.array_equal(a[3], [0.0, 0.0, 0.0, 1.0]):
        raise ValueError(f"{name} is not rigid: its last row is {a[3].tolist()}, not [0, 0, 0, 1]")
    r = a[:3, :3]
    if not np.allclose(r @ r.T, np.eye(3), atol=tolerance) or np.linalg.det(r) < 0:
        raise ValueError(f"{name} is not rigid: its rotation block is not a rotation")
    return a
