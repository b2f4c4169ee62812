"""``.ply`` point clouds: read with Open3D, written as binary little-endian PLY.

A ``.ply`` capture is a world-frame cloud; its sensor origin comes from the ``origin``
argument or from a sidecar ``NAME.origin.txt`` beside ``NAME.ply`` holding three numbers.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Optional

import numpy as np

from octofuse.io.files import write_atomic
from octofuse._extras import require
from octofuse._validate import as_points, as_vector3
from octofuse.captures import CaptureError, PointCloud


def sidecar_path(path: Path) -> Path:
    return path.with_name(path.stem + ".origin.txt")


_PLY_TYPES = {"char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2,
              "int16": 2, "uint16": 2, "int": 4, "uint": 4, "int32": 4, "uint32": 4,
              "float": 4, "float32": 4, "double": 8, "float64": 8}


def check_ply(path: Path) -> None:
    """Checks the header and that the vertex data is all there (Open3D returns garbage
    for a truncated file rather than failing)."""
    with open(path, "rb") as f:
        data = f.read()
    if not (data.startswith(b"ply\n") or data.startswith(b"ply\r\n")):
        raise CaptureError(f"{path}: not a PLY file (it does not start with 'ply')")
    end = data.find(b"end_header")
    if end < 0:
        raise CaptureError(f"{path}: truncated PLY header (no end_header)")
    body = data[data.index(b"\n", end) + 1:] if b"\n" in data[end:] else b""
    fmt, elements = None, []
    for line in data[:end].decode("ascii", "replace").splitlines()[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and len(words) >= 2:
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3 and words[2].isdigit():
            elements.append([words[1], int(words[2]), [], False])
        elif words[0] == "property" and elements and len(words) >= 3:
            types = words[2:4] if words[1] == "list" else words[1:2]
            if len(words) != (5 if words[1] == "list" else 3) or any(t not in _PLY_TYPES for t in types):
                raise CaptureError(f"{path}: bad PLY property line {line.strip()[:60]!r}")
            if words[1] == "list":
                elements[-1][3] = True
            else:
                elements[-1][2].append((words[2], words[1]))
        else:
            raise CaptureError(f"{path}: bad PLY header line {line.strip()[:60]!r}")
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise CaptureError(f"{path}: unknown PLY format {fmt!r}")
    vertex = next((e for e in elements if e[0] == "vertex"), None)
    if vertex is None or vertex[1] == 0:
        raise CaptureError(f"{path}: no points (no vertex element)")
    names = [n for n, _ in vertex[2]]
    if not {"x", "y", "z"} <= set(names):
        raise CaptureError(f"{path}: vertices have no x, y, z properties")
    if fmt == "ascii":
        if len(body.split(b"\n")) < vertex[1]:
            raise CaptureError(f"{path}: truncated PLY data ({vertex[1]} vertices announced)")
        return
    needed = 0
    for name, n, props, has_list in elements:
        if has_list:
            break  # sizes of list elements are not known in advance
        needed += n * sum(_PLY_TYPES[t] for _, t in props)
        if name == "vertex":
            break
    if len(body) < needed:
        raise CaptureError(f"{path}: truncated PLY data ({len(body)} of {needed} bytes)")


def read_points(path: str | os.PathLike) -> np.ndarray:
    """The (N, 3) float64 vertices of a ``.ply`` file (any PLY variant Open3D reads)."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such point cloud file")
    check_ply(p)
    o3d = require("open3d", "reading .ply clouds")  # heavy: imported only when a PLY is read

    cloud = o3d.io.read_point_cloud(str(p), format="ply")
    points = np.asarray(cloud.points)
    if len(points) == 0 or not np.all(np.isfinite(points)):
        raise CaptureError(f"{p}: no points could be read (truncated or corrupt PLY?)")
    return points.copy()


def load_ply(path: str | os.PathLike, origin=None) -> PointCloud:
    """A world-frame cloud from ``path``, with its origin from ``origin`` or the sidecar."""
    p = Path(path)
    points = read_points(p)
    if origin is None:
        side = sidecar_path(p)
        if not side.is_file():
            raise CaptureError(f"{p}: no sensor origin: pass one, or write x y z into {side.name}")
        try:
            origin = np.loadtxt(side, dtype=float).reshape(-1)
            origin = as_vector3(origin, "origin")
        except ValueError as e:
            raise CaptureError(f"{side}: {e}") from None
    return PointCloud(points, as_vector3(origin, "origin"))


def write_ply(path: str | os.PathLike, points, values: Optional[np.ndarray] = None,
              value_name: str = "value") -> Path:
    """Writes (N, 3) points (and an optional float property per point) atomically."""
    pts = as_points(points).astype("<f4")
    dtype = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if values is not None:
        dtype.append((value_name, "<f4"))
    rows = np.empty(len(pts), dtype=dtype)
    rows["x"], rows["y"], rows["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {len(pts)}",
              "property float x", "property float y", "property float z"]
    if values is not None:
        rows[value_name] = np.asarray(values, dtype="<f4")
        header.append(f"property float {value_name}")
    header.append("end_header")
    data = ("\n".join(header) + "\n").encode() + rows.tobytes()
    return write_atomic(path, lambda tmp: tmp.write_bytes(data))
