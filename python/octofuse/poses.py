"""Poses: 4x4 world-from-sensor transforms, the one rule that accepts them, and the builders
every reader uses (quaternions, planar x-y-yaw poses).

The rule (the C++ core applies the same one, :func:`octofuse._core.rigid_pose`): a pose is
finite, its last row is ``[0, 0, 0, 1]``, and its rotation block ``R`` deviates from
orthonormal by at most ``ROTATION_TOLERANCE`` = 1e-3 in ``‖RᵀR − I‖`` (Frobenius norm), with
no reflection. Real poses are only nearly rigid — tracking systems and text files with 6–8
digits give deviations of ~1e-4, float32 storage ~1e-7 — so such a rotation is replaced by
the nearest rotation (its polar factor, what an SVD gives as ``U Vᵀ``) and used; one within
``ROTATION_EXACT`` = 1e-9 is used exactly as given. Beyond the tolerance the error names the
pose, the measured deviation and the tolerance.
"""

from __future__ import annotations

import math

import numpy as np

from octofuse import _core

ROTATION_TOLERANCE: float = _core.ROTATION_TOLERANCE
ROTATION_EXACT: float = _core.ROTATION_EXACT


def as_pose(pose, name: str = "pose") -> np.ndarray:
    """A rigid 4x4 float64 transform by the rule above, or ValueError naming ``name``."""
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
    try:
        return _core.rigid_pose(a)
    except ValueError as e:
        raise ValueError(f"{name}: {e}") from None


def rotation_deviation(pose) -> float:
    """``‖RᵀR − I‖`` (Frobenius norm) of a 4x4 pose's rotation block."""
    return float(_core.rotation_deviation(np.asarray(pose, dtype=np.float64)))


def pose_from_quaternion(t, q) -> np.ndarray:
    """A 4x4 transform from a translation (3,) and a quaternion (x, y, z, w), normalised."""
    q = np.asarray(q, dtype=float)
    t = np.asarray(t, dtype=float)
    if not np.all(np.isfinite(t)):
        raise ValueError(f"translation {t.tolist()} is not finite")
    largest = float(np.max(np.abs(q))) if q.size == 4 else math.nan
    if not (math.isfinite(largest) and largest > 0):
        raise ValueError(f"quaternion {q.tolist()} is not 4 finite numbers with a direction")
    q = q / largest  # scaled first: the norm of huge or tiny numbers neither overflows nor underflows
    x, y, z, w = q / math.sqrt(float(np.dot(q, q)))
    pose = np.eye(4)
    pose[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    pose[:3, 3] = t
    return pose


def quaternion_of(m) -> np.ndarray:
    """(x, y, z, w) of a rotation matrix, or of a 4x4 pose's rotation (Shepperd's method)."""
    r = np.asarray(m, float)[:3, :3]
    tr = np.trace(r)
    if tr > 0:
        s = 2 * np.sqrt(tr + 1)
        q = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, s / 4]
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2 * np.sqrt(1 + r[i, i] - r[j, j] - r[k, k])
        q = [0.0] * 4
        q[i], q[j], q[k] = s / 4, (r[j, i] + r[i, j]) / s, (r[k, i] + r[i, k]) / s
        q[3] = (r[k, j] - r[j, k]) / s
    return np.array(q)


def planar_pose(x: float, y: float, yaw: float = 0.0, z: float = 0.0) -> np.ndarray:
    """The 4x4 pose at (x, y, z) turned by ``yaw`` radians about +z (a robot's 2D pose)."""
    if not all(math.isfinite(float(v)) for v in (x, y, yaw, z)):
        raise ValueError(f"a planar pose needs finite x, y, yaw, z, got {x}, {y}, {yaw}, {z}")
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0, x], [s, c, 0.0, y], [0.0, 0.0, 1.0, z], [0.0, 0.0, 0.0, 1.0]])


def euler_pose(x: float, y: float, z: float, roll: float, pitch: float, yaw: float) -> np.ndarray:
    """The 4x4 pose at (x, y, z) with rotation ``Rz(yaw) · Ry(pitch) · Rx(roll)`` (radians;
    ROS's fixed-axis roll-pitch-yaw), e.g. a sensor's mounting pose on a robot."""
    if not all(math.isfinite(float(v)) for v in (x, y, z, roll, pitch, yaw)):
        raise ValueError(f"a pose needs finite x, y, z, roll, pitch, yaw, got "
                         f"{x}, {y}, {z}, {roll}, {pitch}, {yaw}")
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr, x],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr, y],
        [-sp, cp * sr, cp * cr, z],
        [0.0, 0.0, 0.0, 1.0],
    ])


# -- the up axis -------------------------------------------------------------------------
#: The axes a map's "up" may be: the world of a tracking system (7-Scenes, KinectFusion: the
#: first camera's frame) often has its up along -y rather than +z.
UP_AXES = ("x", "y", "z", "-x", "-y", "-z")


def up_rotation(up: str = "z") -> np.ndarray:
    """The rotation (3, 3) from map coordinates to the frame whose +z is the map's axis
    ``up``: its x is the axis after ``up``'s (y after x, z after y, x after z), its y the
    one after that, negated with ``up`` when ``up`` is negative, so the frame stays
    right-handed ("y": x, y, z = map z, x, y; "-y": map z, -x, -y). "z" is the identity."""
    if up not in UP_AXES:
        raise ValueError(f"up must be one of {', '.join(UP_AXES)}, got {up!r}")
    a, s = "xyz".index(up[-1]), -1.0 if up.startswith("-") else 1.0
    r = np.zeros((3, 3))
    r[0, (a + 1) % 3], r[1, (a + 2) % 3], r[2, a] = 1.0, s, s
    return r


def world_up(poses, optical) -> tuple[np.ndarray, float]:
    """The world's up as the sensors' poses (P, 4, 4) suggest: the mean of their own up
    vectors (an optical camera frame's -y, x right and y down, where ``optical``, a bool or
    one per pose, says so; otherwise the frame's +z, a laser's or a robot's), normalised.
    Returns (unit vector, agreement): the agreement is the mean's length, 1 when every
    sensor was level the same way, near 0 when they disagree (the estimate then means
    little)."""
    p = np.asarray(poses, float).reshape(-1, 4, 4)
    if not len(p):
        raise ValueError("no poses to estimate the up axis from")
    optical = np.broadcast_to(np.asarray(optical, bool), (len(p),))
    ups = np.where(optical[:, None], -p[:, :3, 1], p[:, :3, 2])
    mean = ups.mean(axis=0)
    length = float(np.linalg.norm(mean))
    return (mean / length if length > 0 else np.array([0.0, 0.0, 1.0])), length


def nearest_axis(v) -> str:
    """The signed axis ("x", ..., "-z") nearest to the direction ``v``."""
    v = np.asarray(v, float)
    a = int(np.argmax(np.abs(v)))
    return ("-" if v[a] < 0 else "") + "xyz"[a]
