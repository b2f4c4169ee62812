"""The ``.npz`` capture format.

An ``.npz`` capture holds ``octofuse_format`` (the format version, 1) and ``kind``, one of:

========================  ==========================================================
kind                      keys (``?``: optional)
========================  ==========================================================
``depth_frame``           depth (H,W) float metres or uint16, fx, fy, cx, cy,
                          depth_scale (units per metre), pose (4,4), sensor (name),
                          min_range, max_range, timestamp?, prob_hit?, prob_miss?
``depth_sequence``        as depth_frame with depth (F,H,W), poses (F,4,4), timestamps? (F,)
``laser_scan``            ranges (N,) metres, angle_min, angle_increment, pose (4,4),
                          sensor, min_range, max_range, timestamp?, prob_hit?, prob_miss?
``scan_sequence``         as laser_scan with ranges (F,N), poses (F,4,4), timestamps? (F,)
``lidar_scan``            a spinning LiDAR's range image: ranges (R,C) metres, elevations
                          (R,) radians (row 0 the highest), azimuth_start (column 0's
                          azimuth; the columns cover 360°), pose (4,4), sensor, min_range,
                          max_range, timestamp?, prob_hit?, prob_miss?
``lidar_sequence``        as lidar_scan with ranges (F,R,C), poses (F,4,4), timestamps? (F,)
``point_cloud``           points (N,3) and origin (3,) (points in the world frame), or
                          points in the sensor frame and pose (4,4); timestamp?
========================  ==========================================================

Poses are world-from-sensor (camera: optical frame; laser: x forward, y left, z up).
"""

from __future__ import annotations

import math
import os
import tokenize
import zipfile
import zlib
from pathlib import Path
from typing import Sequence, Union

import numpy as np

from octofuse._support.validate import as_points, as_vector3
from octofuse.poses import as_pose
from octofuse.captures import Capture, CaptureError, DepthFrame, LaserScan, PointCloud
from octofuse._support.files import write_atomic
from octofuse.sensors import PRESETS, DepthCamera, LaserScanner, LidarScanner

FORMAT_VERSION = 1

#: The most bytes the arrays of one ``.npz`` capture may hold, uncompressed (checked from
#: the zip directory and the arrays' headers before anything is read).
MAX_CAPTURE_BYTES = 4 * 2**30
# zip compression methods Python reads (numpy writes stored and deflate)
_COMPRESSIONS = {zipfile.ZIP_STORED: "stored", zipfile.ZIP_DEFLATED: "deflate",
                 zipfile.ZIP_BZIP2: "bzip2", zipfile.ZIP_LZMA: "lzma"}


def read_arrays(path: Path, keys=None) -> dict:
    """The arrays of an ``.npz`` file (only those named in ``keys``, if given), read without
    numpy's loader: every member's size is checked against the zip directory and its array
    header before it is read (a header may claim 10^12 elements), object arrays and
    compression methods Python cannot read are refused. Raises ValueError (or
    zipfile.BadZipFile, zlib.error, OSError)."""
    arrays = {}
    with zipfile.ZipFile(path) as zf:
        infos = zf.infolist()
        total = 0
        for info in infos:
            if info.compress_type not in _COMPRESSIONS:
                raise ValueError(f"member {info.filename!r} uses zip compression method "
                                 f"{info.compress_type}, which is not supported "
                                 f"({', '.join(_COMPRESSIONS.values())} are)")
            if info.flag_bits & 0x1:
                raise ValueError(f"member {info.filename!r} is encrypted")
            if not info.filename.endswith(".npy"):
                raise ValueError(f"member {info.filename!r} is not a .npy array")
            total += info.file_size
        if total > MAX_CAPTURE_BYTES:
            raise ValueError(f"its arrays hold {total} bytes uncompressed, more than the limit "
                             f"of {MAX_CAPTURE_BYTES} (octofuse.io.npz.MAX_CAPTURE_BYTES)")
        for info in infos:
            key = info.filename[:-4]
            if keys is not None and key not in keys:
                continue
            if key in arrays:
                raise ValueError(f"key {key!r} appears twice")
            with zf.open(info) as f:
                version = np.lib.format.read_magic(f)
                if version not in ((1, 0), (2, 0)):
                    raise ValueError(f"'{key}': .npy format version {version} is not supported")
                try:
                    read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                                   else np.lib.format.read_array_header_2_0)
                    shape, fortran, dtype = read_header(f)
                except (SyntaxError, tokenize.TokenError) as e:  # numpy parses it as Python
                    raise ValueError(f"'{key}' has a corrupt .npy header ({e})") from None
                if dtype.hasobject:
                    raise ValueError(f"'{key}' holds Python objects ({dtype}), not numbers or text")
                count = math.prod(int(n) for n in shape)
                nbytes = count * dtype.itemsize
                held = info.file_size - f.tell()
                if nbytes != held:
                    raise ValueError(f"'{key}' claims shape {tuple(shape)} of {dtype} "
                                     f"({nbytes} bytes) but holds {held} bytes")
                if nbytes:
                    data = _read_exactly(f, nbytes)
                    if len(data) != nbytes:
                        raise ValueError(f"'{key}' is truncated ({len(data)} of {nbytes} bytes)")
                    arr = np.frombuffer(data, dtype, count)
                else:
                    arr = np.empty(count, dtype)
                arrays[key] = arr.reshape(shape, order="F" if fortran else "C")
    return arrays


def _read_exactly(f, nbytes: int, chunk: int = 1 << 24) -> bytearray:
    """Up to ``nbytes`` from ``f``, in a buffer that grows only as the data arrives: a
    200-byte member whose directory and header both claim 4 GiB (deflate cannot be checked
    against the file's size) must not allocate 4 GiB before it turns out truncated."""
    data = bytearray()
    while len(data) < nbytes:
        part = f.read(min(chunk, nbytes - len(data)))
        if not part:
            break
        data += part
    return data


def _number(z, key: str) -> float:
    """One finite real number of the capture, or ValueError naming the key."""
    a = np.asarray(z[key])
    if a.size != 1 or a.ndim > 1:
        raise ValueError(f"'{key}' must be one number, got an array of shape {a.shape}")
    if a.dtype.kind not in "fiub":
        raise ValueError(f"'{key}' must be a number, got {a.dtype}")
    v = float(a.reshape(()))
    if not math.isfinite(v):
        raise ValueError(f"'{key}' must be finite, got {v}")
    return v


def _text(z, key: str) -> str:
    a = np.asarray(z[key])
    if a.size != 1 or a.ndim > 1 or a.dtype.kind not in "US":
        raise ValueError(f"'{key}' must be one text value, got {a.dtype} of shape {a.shape}")
    v = a.reshape(()).item()
    return v.decode("utf-8", "replace") if isinstance(v, bytes) else str(v)


def _array(z, key: str, kinds: str = "fiu") -> np.ndarray:
    a = np.asarray(z[key])
    if a.dtype.kind not in kinds:
        raise ValueError(f"'{key}' has dtype {a.dtype}, expected real numbers")
    return a


_COMMON = {"octofuse_format", "kind"}
_KEYS = {
    "depth_frame": ({"depth", "fx", "fy", "cx", "cy", "depth_scale", "pose", "sensor",
                     "min_range", "max_range"}, {"timestamp", "prob_hit", "prob_miss"}),
    "depth_sequence": ({"depth", "fx", "fy", "cx", "cy", "depth_scale", "poses", "sensor",
                        "min_range", "max_range"}, {"timestamps", "prob_hit", "prob_miss"}),
    "laser_scan": ({"ranges", "angle_min", "angle_increment", "pose", "sensor", "min_range",
                    "max_range"}, {"timestamp", "prob_hit", "prob_miss"}),
    "scan_sequence": ({"ranges", "angle_min", "angle_increment", "poses", "sensor",
                       "min_range", "max_range"}, {"timestamps", "prob_hit", "prob_miss"}),
    "lidar_scan": ({"ranges", "elevations", "azimuth_start", "pose", "sensor", "min_range",
                    "max_range"}, {"timestamp", "prob_hit", "prob_miss"}),
    "lidar_sequence": ({"ranges", "elevations", "azimuth_start", "poses", "sensor", "min_range",
                        "max_range"}, {"timestamps", "prob_hit", "prob_miss"}),
    "point_cloud": ({"points"}, {"origin", "pose", "timestamp"}),
}


def _sensor_model(sensor_name: str, z) -> dict:
    """prob_hit/prob_miss: from the file, else the preset of that name, else OctoMap's."""
    base = PRESETS.get(sensor_name)
    out = {}
    for key in ("prob_hit", "prob_miss"):
        if key in z:
            out[key] = _number(z, key)
        elif base is not None:
            out[key] = getattr(base, key)
    return out


def _camera(z, depth_shape) -> DepthCamera:
    name = _text(z, "sensor")
    base = PRESETS.get(name)
    extra = {"noise_k": base.noise_k} if isinstance(base, DepthCamera) else {}
    return DepthCamera(name, int(depth_shape[-1]), int(depth_shape[-2]), _number(z, "fx"),
                       _number(z, "fy"), _number(z, "cx"), _number(z, "cy"),
                       min_range=_number(z, "min_range"), max_range=_number(z, "max_range"),
                       depth_scale=_number(z, "depth_scale"), **extra, **_sensor_model(name, z))


def _preset_scanner_fields(name: str, kind: type) -> dict:
    """What a file does not hold of a scanner: the noise, no-return codes and mount of the
    preset ``name`` when it is a ``kind`` (LaserScanner, LidarScanner), else none."""
    base = PRESETS.get(name)
    if not isinstance(base, kind):
        return {}
    return {key: getattr(base, key) for key in ("noise_fraction", "noise_floor",
                                                "no_return_codes", "no_return_tolerance",
                                                "mount")}


def _scanner(z, beams: int) -> LaserScanner:
    name = _text(z, "sensor")
    extra = _preset_scanner_fields(name, LaserScanner)
    return LaserScanner(name, beams, _number(z, "angle_min"), _number(z, "angle_increment"),
                        min_range=_number(z, "min_range"), max_range=_number(z, "max_range"),
                        **extra, **_sensor_model(name, z))


def _lidar(z, shape) -> LidarScanner:
    name = _text(z, "sensor")
    extra = _preset_scanner_fields(name, LidarScanner)
    elevations = _array(z, "elevations").astype(float).reshape(-1)
    if len(elevations) != shape[-2]:
        raise ValueError(f"'elevations' has {len(elevations)} values, but the range image "
                         f"has {shape[-2]} rows")
    return LidarScanner(name, tuple(elevations), int(shape[-1]),
                        min_range=_number(z, "min_range"), max_range=_number(z, "max_range"),
                        azimuth_start=_number(z, "azimuth_start"), **extra,
                        **_sensor_model(name, z))


def _timestamps(z, key: str, n: int):
    if key not in z:
        return [None] * n
    t = _array(z, key, "fiu").astype(float).reshape(-1)
    if len(t) != n:
        raise ValueError(f"'{key}' has {len(t)} entries for {n} frames")
    if not np.all(np.isfinite(t)):
        raise ValueError(f"'{key}' must be finite")
    return t.tolist()


def _poses(z, n: int) -> np.ndarray:
    poses = _array(z, "poses")
    if poses.shape != (n, 4, 4):
        raise ValueError(f"'poses' has shape {poses.shape}, expected ({n}, 4, 4)")
    return np.stack([as_pose(p, f"poses[{i}]") for i, p in enumerate(poses)])


def _read(z: dict) -> list[Capture]:
    for key in ("octofuse_format", "kind"):
        if key not in z:
            raise ValueError(f"missing key '{key}': not an octofuse capture")
    version = _number(z, "octofuse_format")
    if version != FORMAT_VERSION:
        raise ValueError(f"format version {version:g} is not supported (this octofuse reads "
                         f"{FORMAT_VERSION})")
    kind = _text(z, "kind")
    if kind not in _KEYS:
        raise ValueError(f"unknown capture kind {kind!r}; known: {', '.join(_KEYS)}")
    required, optional = _KEYS[kind]
    present = set(z)
    for key in sorted(required - present):
        raise ValueError(f"missing key '{key}' for a {kind} capture")
    for key in sorted(present - required - optional - _COMMON):
        raise ValueError(f"unknown key '{key}' in a {kind} capture")

    if kind == "depth_frame":
        depth = _array(z, "depth")
        if depth.ndim != 2:
            raise ValueError(f"'depth' has shape {depth.shape}, expected (H, W)")
        t = _number(z, "timestamp") if "timestamp" in z else None
        return [DepthFrame(depth, _camera(z, depth.shape), as_pose(z["pose"]), t)]
    if kind == "depth_sequence":
        depth = _array(z, "depth")
        if depth.ndim != 3:
            raise ValueError(f"'depth' has shape {depth.shape}, expected (F, H, W)")
        camera, poses = _camera(z, depth.shape), _poses(z, len(depth))
        ts = _timestamps(z, "timestamps", len(depth))
        return [DepthFrame(depth[i], camera, poses[i], ts[i]) for i in range(len(depth))]
    if kind == "laser_scan":
        ranges = _array(z, "ranges").astype(float)
        if ranges.ndim != 1:
            raise ValueError(f"'ranges' has shape {ranges.shape}, expected (N,)")
        t = _number(z, "timestamp") if "timestamp" in z else None
        return [LaserScan(ranges, _scanner(z, len(ranges)), as_pose(z["pose"]), t)]
    if kind == "scan_sequence":
        ranges = _array(z, "ranges").astype(float)
        if ranges.ndim != 2:
            raise ValueError(f"'ranges' has shape {ranges.shape}, expected (F, N)")
        scanner, poses = _scanner(z, ranges.shape[1]), _poses(z, len(ranges))
        ts = _timestamps(z, "timestamps", len(ranges))
        return [LaserScan(ranges[i], scanner, poses[i], ts[i]) for i in range(len(ranges))]
    if kind in ("lidar_scan", "lidar_sequence"):
        ranges = _array(z, "ranges").astype(float)
        rows = 2 if kind == "lidar_scan" else 3
        if ranges.ndim != rows or 0 in ranges.shape:
            raise ValueError(f"'ranges' has shape {ranges.shape}, expected "
                             f"{'(R, C)' if rows == 2 else '(F, R, C)'}")
        scanner = _lidar(z, ranges.shape)
        if kind == "lidar_scan":
            t = _number(z, "timestamp") if "timestamp" in z else None
            return [LaserScan(ranges, scanner, as_pose(z["pose"]), t)]
        poses, ts = _poses(z, len(ranges)), _timestamps(z, "timestamps", len(ranges))
        return [LaserScan(ranges[i], scanner, poses[i], ts[i]) for i in range(len(ranges))]
    # point_cloud
    points = as_points(z["points"], "'points'")
    t = _number(z, "timestamp") if "timestamp" in z else None
    if ("origin" in z) == ("pose" in z):
        raise ValueError("a point_cloud capture needs exactly one of 'origin' and 'pose'")
    if "origin" in z:
        return [PointCloud(points, as_vector3(z["origin"], "'origin'"), t)]
    pose = as_pose(z["pose"])
    with np.errstate(all="ignore"):  # overflowing points become inf: dropped on insert
        world = points @ pose[:3, :3].T + pose[:3, 3]
    return [PointCloud(world, pose[:3, 3].copy(), t)]


def load_npz(path: str | os.PathLike) -> list[Capture]:
    """Reads an ``.npz`` capture (one frame or a sequence) into a list of captures."""
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such capture file")
    if not p.is_file():
        raise CaptureError(f"{p}: not a regular file")
    with open(p, "rb") as f:
        if f.read(4) not in (b"PK\x03\x04", b"PK\x05\x06"):  # numpy would suggest pickles
            raise CaptureError(f"{p}: not an .npz (zip) file")
    try:
        return _read(read_arrays(p))
    except (ValueError, TypeError, KeyError, OSError, EOFError, OverflowError,
            zipfile.BadZipFile, zlib.error, NotImplementedError) as e:
        reason = str(e) or type(e).__name__
        raise CaptureError(f"{p}: {reason}") from None


def _camera_keys(camera: DepthCamera) -> dict:
    return dict(fx=camera.fx, fy=camera.fy, cx=camera.cx, cy=camera.cy,
                depth_scale=camera.depth_scale, sensor=camera.name, min_range=camera.min_range,
                max_range=camera.max_range, prob_hit=camera.prob_hit,
                prob_miss=camera.prob_miss)


def _scanner_keys(scanner) -> dict:
    common = dict(sensor=scanner.name, min_range=scanner.min_range, max_range=scanner.max_range,
                  prob_hit=scanner.prob_hit, prob_miss=scanner.prob_miss)
    if isinstance(scanner, LidarScanner):
        return dict(elevations=np.asarray(scanner.elevations),
                    azimuth_start=scanner.azimuth_start, **common)
    return dict(angle_min=scanner.angle_min, angle_increment=scanner.angle_increment, **common)


def capture_arrays(captures: Sequence[Capture]) -> dict:
    """The ``.npz`` keys of one capture, or of a sequence of captures of one sensor."""
    if not captures:
        raise ValueError("no captures to write")
    first = captures[0]
    if any(type(c) is not type(first) for c in captures):
        raise ValueError("a sequence holds captures of one kind only")
    head = {"octofuse_format": FORMAT_VERSION}
    stamps = [c.timestamp for c in captures]
    if len(captures) == 1:
        extra = {} if first.timestamp is None else {"timestamp": first.timestamp}
        if isinstance(first, DepthFrame):
            return {**head, "kind": "depth_frame", "depth": first.depth, "pose": first.pose,
                    **_camera_keys(first.camera), **extra}
        if isinstance(first, LaserScan):
            kind = "lidar_scan" if isinstance(first.scanner, LidarScanner) else "laser_scan"
            return {**head, "kind": kind, "ranges": first.ranges, "pose": first.pose,
                    **_scanner_keys(first.scanner), **extra}
        return {**head, "kind": "point_cloud", "points": first.points, "origin": first.origin,
                **extra}
    extra = {} if None in stamps else {"timestamps": np.array(stamps, dtype=float)}
    poses = np.stack([c.pose for c in captures]) if not isinstance(first, PointCloud) else None
    if isinstance(first, DepthFrame):
        return {**head, "kind": "depth_sequence", "depth": np.stack([c.depth for c in captures]),
                "poses": poses, **_camera_keys(first.camera), **extra}
    if isinstance(first, LaserScan):
        kind = "lidar_sequence" if isinstance(first.scanner, LidarScanner) else "scan_sequence"
        return {**head, "kind": kind,
                "ranges": np.stack([c.ranges for c in captures]), "poses": poses,
                **_scanner_keys(first.scanner), **extra}
    raise ValueError("point clouds are written one per file")


def save_npz(path: str | os.PathLike, captures: Union[Capture, Sequence[Capture]]) -> Path:
    """Writes one capture, or a sequence of one sensor's captures, to ``path`` atomically."""
    items = [captures] if isinstance(captures, (DepthFrame, LaserScan, PointCloud)) else list(captures)
    arrays = capture_arrays(items)

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)

    return write_atomic(path, write)

