"""``.ply`` point clouds: read by a strict PLY parser, written as binary little-endian PLY.

A ``.ply`` capture is a world-frame cloud; its sensor origin comes from the ``origin``
argument or from a sidecar ``NAME.origin.txt`` beside ``NAME.ply`` holding three numbers.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Optional

import numpy as np

from octofuse._support.files import write_atomic
from octofuse._support.validate import as_points, as_vector3
from octofuse.captures import CaptureError, PointCloud, read_capture_bytes


def sidecar_path(path: Path) -> Path:
    return path.with_name(path.stem + ".origin.txt")


_PLY_TYPES = {"char": "i1", "uchar": "u1", "int8": "i1", "uint8": "u1", "short": "i2",
              "ushort": "u2", "int16": "i2", "uint16": "u2", "int": "i4", "uint": "u4",
              "int32": "i4", "uint32": "u4", "float": "f4", "float32": "f4", "double": "f8",
              "float64": "f8"}
#: Vertex colour properties read with the points (as PCL, Open3D and CloudCompare write them)
COLOR_PROPERTIES = ("red", "green", "blue")
_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}


class _Element:
    def __init__(self, name: str, count: int) -> None:
        self.name, self.count = name, count
        self.properties: list = []  # (name, type) or (name, (count type, item type))

    @property
    def has_lists(self) -> bool:
        return any(isinstance(t, tuple) for _, t in self.properties)


def _shown(line: bytes) -> str:
    text = line.strip()[:60].decode("ascii", "backslashreplace")
    return "'" + "".join(c if c.isprintable() else f"\\x{ord(c):02x}" for c in text) + "'"


def _parse_header(data: bytes, path: Path):
    if not (data.startswith(b"ply\n") or data.startswith(b"ply\r\n")):
        raise CaptureError(f"{path}: not a PLY file (it does not start with 'ply')")
    end = data.find(b"end_header")
    if end < 0:
        raise CaptureError(f"{path}: truncated PLY header (no end_header)")
    newline = data.find(b"\n", end)
    body_start = len(data) if newline < 0 else newline + 1
    if data[end + len(b"end_header"):body_start].strip():
        raise CaptureError(f"{path}: bad PLY header line {_shown(data[end:body_start])}")
    fmt, elements = None, []
    for line in data[:end].split(b"\n")[1:]:
        words = line.split()
        if not words or words[0] in (b"comment", b"obj_info"):
            continue
        try:
            words = [w.decode("ascii") for w in words]
        except UnicodeDecodeError:
            kind = "property" if words[0] == b"property" else "header"
            raise CaptureError(f"{path}: bad PLY {kind} line {_shown(line)}") from None
        if words[0] == "format" and len(words) == 3 and fmt is None:
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3 and words[2].isdigit():
            elements.append(_Element(words[1], int(words[2])))
        elif words[0] == "property" and elements:
            if len(words) < 3:
                raise CaptureError(f"{path}: bad PLY property line {_shown(line)}")
            if len(words) == 5 and words[1] == "list" and words[2] in _PLY_TYPES \
                    and words[3] in _PLY_TYPES and _PLY_TYPES[words[2]][0] in "iu":
                elements[-1].properties.append((words[4], (_PLY_TYPES[words[2]],
                                                           _PLY_TYPES[words[3]])))
            elif len(words) == 3 and words[1] != "list" and words[1] in _PLY_TYPES:
                elements[-1].properties.append((words[2], _PLY_TYPES[words[1]]))
            else:
                raise CaptureError(f"{path}: bad PLY property line {_shown(line)}")
        else:
            raise CaptureError(f"{path}: bad PLY header line {_shown(line)}")
    if fmt not in _FORMATS:
        raise CaptureError(f"{path}: unknown PLY format {fmt!r}")
    for e in elements:
        if not e.properties and e.count:
            raise CaptureError(f"{path}: PLY element {e.name!r} has no properties")
        names = [n for n, _ in e.properties]
        if len(set(names)) != len(names):
            raise CaptureError(f"{path}: PLY element {e.name!r} repeats a property name")
    vertex = [e for e in elements if e.name == "vertex"]
    if len(vertex) != 1 or vertex[0].count == 0:
        raise CaptureError(f"{path}: no points (no vertex element)")
    props = dict(vertex[0].properties)
    if not {"x", "y", "z"} <= set(props) or any(isinstance(props[a], tuple) for a in "xyz"):
        raise CaptureError(f"{path}: vertices have no x, y, z properties")
    if any(isinstance(props.get(c), tuple) for c in COLOR_PROPERTIES):
        raise CaptureError(f"{path}: a vertex colour property is a list")
    return fmt, elements, body_start


def _binary_element(data: bytes, pos: int, e: _Element, order: str, path: Path, want=()):
    """One element's rows from ``pos``: (an (N, len(want)) float64 array of the scalar
    properties named in ``want``, or None if ``want`` is empty; the position after it)."""
    remaining = len(data) - pos
    if not e.has_lists:
        # fields by index: property names only need to be unique among themselves
        dtype = np.dtype([(f"p{i}", order + t) for i, (_, t) in enumerate(e.properties)])
        nbytes = e.count * dtype.itemsize
        if nbytes > remaining:
            raise CaptureError(f"{path}: truncated PLY data ({remaining} of {nbytes} bytes for "
                               f"{e.count} {e.name} rows)")
        rows = np.frombuffer(data, dtype, e.count, pos)
        return _columns(rows, e, want), pos + nbytes
    # elements with lists (faces, or vertices with a list property): rows of varying size,
    # walked one by one; every count is checked against the bytes left before anything is
    # allocated
    if e.count > remaining:
        raise CaptureError(f"{path}: truncated PLY data ({e.count} {e.name} rows announced, "
                           f"{remaining} bytes left)")
    uniform = _uniform_rows(data, pos, e, order)
    if uniform is not None:
        rows, end = uniform
        return _columns(rows, e, want), end
    wanted = {n: k for k, n in enumerate(want)}
    values = np.empty((e.count, len(want))) if want else None
    for r in range(e.count):
        for name, t in e.properties:
            if isinstance(t, tuple):
                size = np.dtype(t[0]).itemsize
                if pos + size > len(data):
                    raise CaptureError(f"{path}: truncated PLY data in element {e.name!r}")
                n = int(np.frombuffer(data, order + t[0], 1, pos)[0])
                pos += size
                need = n * np.dtype(t[1]).itemsize
                if n < 0 or pos + need > len(data):
                    raise CaptureError(f"{path}: PLY list {e.name}.{name} claims {n} entries, "
                                       f"more than the {len(data) - pos} bytes left")
                pos += need
            else:
                size = np.dtype(t).itemsize
                if pos + size > len(data):
                    raise CaptureError(f"{path}: truncated PLY data in element {e.name!r}")
                if name in wanted:
                    with np.errstate(invalid="ignore"):  # (as in _columns)
                        values[r, wanted[name]] = np.frombuffer(data, order + t, 1, pos)[0]
                pos += size
    return values, pos


def _columns(rows: np.ndarray, e: _Element, want):
    """The scalar properties named in ``want`` of structured ``rows`` (fields p0, p1, ...
    by property index), as an (N, len(want)) float64 array; None if ``want`` is empty."""
    if not want:
        return None
    index = {n: i for i, (n, _) in enumerate(e.properties)}
    with np.errstate(invalid="ignore"):  # a signalling NaN becomes a quiet one, dropped later
        return np.stack([rows[f"p{index[n]}"].astype(np.float64) for n in want], -1)


def _uniform_rows(data: bytes, pos: int, e: _Element, order: str):
    """(The rows, the end) of a list element whose rows all have the first row's list
    lengths (faces that are all triangles), read at once; None if they do not. Fields are
    named by property index (p0, n1/l1 for a list's count and items)."""
    fields, at = [], pos
    for i, (name, t) in enumerate(e.properties):
        if isinstance(t, tuple):
            size = np.dtype(t[0]).itemsize
            if at + size > len(data):
                return None
            n = int(np.frombuffer(data, order + t[0], 1, at)[0])
            if n < 0 or at + size + n * np.dtype(t[1]).itemsize > len(data):
                return None  # the row-by-row walk says what is wrong
            fields.append((f"n{i}", order + t[0]))
            if n > 0:
                fields.append((f"l{i}", order + t[1], (n,)))
            at += size + n * np.dtype(t[1]).itemsize
        else:
            fields.append((f"p{i}", order + t))
            at += np.dtype(t).itemsize
    dtype = np.dtype(fields)
    if pos + e.count * dtype.itemsize > len(data):
        return None
    rows = np.frombuffer(data, dtype, e.count, pos)
    first = rows[:1]
    for i, (name, t) in enumerate(e.properties):
        if isinstance(t, tuple) and not np.all(rows[f"n{i}"] == first[f"n{i}"]):
            return None
    return rows, pos + e.count * dtype.itemsize


def _ascii_element(lines: list, start: int, e: _Element, path: Path, want=()):
    """One element's rows from line ``start``: (an (N, len(want)) float64 array of the
    scalar properties named in ``want``, or None if ``want`` is empty; the next line)."""
    if start + e.count > len(lines):
        raise CaptureError(f"{path}: truncated PLY data ({e.count} {e.name} rows announced, "
                           f"{len(lines) - start} lines left)")
    rows = lines[start:start + e.count]
    if not e.has_lists:
        k = len(e.properties)
        bad = next((i for i, line in enumerate(rows) if len(line) != k), None)
        if bad is not None:
            raise CaptureError(f"{path}: PLY {e.name} row {bad + 1} has {len(rows[bad])} values, "
                               f"expected {k}")
        try:
            values = np.array([w for line in rows for w in line], dtype=np.float64)
        except ValueError:
            word = next(w for line in rows for w in line if not _is_number(w))
            raise CaptureError(f"{path}: PLY {e.name} data holds {_shown(word)}, not a "
                               "number") from None
        if not want:
            return None, start + e.count
        names = [n for n, _ in e.properties]
        return values.reshape(e.count, k)[:, [names.index(a) for a in want]], start + e.count
    wanted = {n: k for k, n in enumerate(want)}
    values = np.empty((e.count, len(want))) if want else None
    for i, line in enumerate(rows):
        j = 0
        for name, t in e.properties:
            if j >= len(line):
                raise CaptureError(f"{path}: PLY {e.name} row {i + 1} is too short")
            if isinstance(t, tuple):
                if not line[j].isdigit():
                    raise CaptureError(f"{path}: PLY {e.name} row {i + 1}: list count "
                                       f"{_shown(line[j])} is not a whole number")
                j += 1 + int(line[j])
            else:
                if name in wanted and _is_number(line[j]):
                    values[i, wanted[name]] = float(line[j])
                j += 1
        if j != len(line):
            raise CaptureError(f"{path}: PLY {e.name} row {i + 1} has {len(line)} values, "
                               f"its properties take {j}")
        if not all(_is_number(w) for w in line):
            raise CaptureError(f"{path}: PLY {e.name} row {i + 1} holds a value that is not "
                               "a number")
    return values, start + e.count


def _is_number(word: bytes) -> bool:
    try:
        float(word)
        return True
    except ValueError:
        return False


def read_points(path: str | os.PathLike) -> np.ndarray:
    """The (N, 3) float64 vertices of a ``.ply`` file (ascii or binary, either byte order).

    The whole file is parsed: every element's rows must be complete and well formed, and
    nothing may follow the last one; anything else is a CaptureError naming the file.
    """
    return read_colored_points(path)[0]


def _vertex_columns(e: _Element) -> tuple:
    """The properties read of an element: a vertex's x, y, z and its colour ones."""
    if e.name != "vertex":
        return ()
    return ("x", "y", "z") + tuple(n for n, _ in e.properties if n in COLOR_PROPERTIES)


def _color_columns(values: np.ndarray, e: _Element, want: tuple) -> dict:
    """name -> (values, the property's dtype kind) of the colour columns in ``values``."""
    types = dict(e.properties)
    return {n: (values[:, 3 + k], np.dtype(types[n]).kind) for k, n in enumerate(want[3:])}


def _vertex_colors(columns: dict, count: int, path: Path) -> Optional[np.ndarray]:
    """The vertices' ``red green blue`` as (N, 3) uint8, or None without them: integer
    properties must hold 0..255, float ones 0..1 (scaled by 255 and rounded)."""
    present = [c for c in COLOR_PROPERTIES if c in columns]
    if not present:
        return None
    if len(present) != 3:
        raise CaptureError(f"{path}: vertices have {', '.join(present)} but not all of "
                           f"{', '.join(COLOR_PROPERTIES)}")
    out = np.empty((count, 3), np.uint8)
    for i, name in enumerate(COLOR_PROPERTIES):
        values, kind = columns[name]
        v = np.asarray(values, np.float64)
        if kind in "iu":
            bad = ~((v >= 0) & (v <= 255) & (v == np.round(v)))
        else:
            bad = ~((v >= 0) & (v <= 1))
            v = np.round(v * 255)
        if bad.any():
            j = int(np.argmax(bad))
            raise CaptureError(f"{path}: vertex {j + 1} has {name} {float(values[j]):g}, "
                               f"outside {'0..255' if kind in 'iu' else '0..1'}")
        out[:, i] = v
    return out


def read_colored_points(path: str | os.PathLike) -> tuple[np.ndarray, Optional[np.ndarray]]:
    """:func:`read_points` and the vertices' colours, (N, 3) uint8 or None when the file has
    no ``red green blue`` properties."""
    p = Path(path)
    data = read_capture_bytes(p)
    fmt, elements, body_start = _parse_header(data, p)
    vertex, columns = None, {}
    if _FORMATS[fmt] is None:
        lines = [line.split() for line in data[body_start:].split(b"\n")]
        while lines and not lines[-1]:
            lines.pop()
        if any(not line for line in lines):
            raise CaptureError(f"{p}: blank line inside the PLY data")
        pos = 0
        for e in elements:
            want = _vertex_columns(e)
            values, pos = _ascii_element(lines, pos, e, p, want)
            if e.name == "vertex":
                vertex, columns = values[:, :3], _color_columns(values, e, want)
        if pos != len(lines):
            raise CaptureError(f"{p}: {len(lines) - pos} lines after the PLY data's last element")
    else:
        pos = body_start
        for e in elements:
            want = _vertex_columns(e)
            values, pos = _binary_element(data, pos, e, _FORMATS[fmt], p, want)
            if e.name == "vertex":
                vertex, columns = values[:, :3], _color_columns(values, e, want)
        if pos != len(data):
            raise CaptureError(f"{p}: {len(data) - pos} bytes after the PLY data's last element")
    bad = ~np.all(np.isfinite(vertex), axis=1)
    if bad.any():
        raise CaptureError(f"{p}: vertex {int(np.argmax(bad)) + 1} has a non-finite coordinate")
    return np.ascontiguousarray(vertex), _vertex_colors(columns, len(vertex), p)


def load_ply(path: str | os.PathLike, origin=None) -> PointCloud:
    """A world-frame cloud from ``path``, with its origin from ``origin`` or the sidecar."""
    p = Path(path)
    points, colors = read_colored_points(p)
    if origin is None:
        side = sidecar_path(p)
        if not side.is_file():
            raise CaptureError(f"{p}: no sensor origin: pass one, or write x y z into {side.name}")
        try:
            words = side.read_bytes().split()
            origin = as_vector3(np.array([float(w) for w in words]), "origin")
        except (ValueError, OSError) as e:
            reason = e.strerror if isinstance(e, OSError) else e
            raise CaptureError(f"{side}: expected three numbers x y z ({reason})") from None
    return PointCloud(points, as_vector3(origin, "origin"), colors=colors)


def write_ply(path: str | os.PathLike, points, values: Optional[np.ndarray] = None,
              value_name: str = "value", colors: Optional[np.ndarray] = None) -> Path:
    """Writes (N, 3) points (and an optional float property per point, and colours (N, 3)
    uint8 as ``uchar red green blue``) atomically."""
    pts = as_points(points).astype("<f4")
    dtype = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if values is not None:
        dtype.append((value_name, "<f4"))
    if colors is not None:
        dtype += [(c, "u1") for c in COLOR_PROPERTIES]
    rows = np.empty(len(pts), dtype=dtype)
    rows["x"], rows["y"], rows["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {len(pts)}",
              "property float x", "property float y", "property float z"]
    if values is not None:
        rows[value_name] = np.asarray(values, dtype="<f4")
        header.append(f"property float {value_name}")
    if colors is not None:
        c = np.asarray(colors)
        if c.shape != (len(pts), 3) or c.dtype != np.uint8:
            raise ValueError(f"colors must be ({len(pts)}, 3) uint8, got {c.shape} {c.dtype}")
        for i, name in enumerate(COLOR_PROPERTIES):
            rows[name] = c[:, i]
            header.append(f"property uchar {name}")
    header.append("end_header")
    data = ("\n".join(header) + "\n").encode() + rows.tobytes()
    return write_atomic(path, lambda tmp: tmp.write_bytes(data))
