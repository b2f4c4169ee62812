"""The occupancy map: one OctoMap octree fed by point clouds, depth images and laser scans."""

from __future__ import annotations

import errno
from contextlib import contextmanager
import math
import numbers
import os
import stat
import time as _time
from pathlib import Path
from typing import Optional

import numpy as np

from octofuse import _core
from octofuse._support.validate import (as_points, as_vector3, check_positive, check_probability,
                                check_sensor_model)
from octofuse._support.files import write_bytes_atomic
from octofuse.sensors.noise import NoiseModel, pixel_radius
from octofuse.poses import as_pose
from octofuse.sensors import DepthCamera, LaserScanner

FORMATS = ("bt", "ot")
DEPTH_METHODS = ("exact", "projective")
#: How a depth camera's min/max range is measured: the depth z (the default) or the
#: Euclidean length of the pixel's ray (OctoMap's insertPointCloud convention).
RANGE_MODES = ("depth", "ray")


class MapFileError(ValueError):
    """A tree file that cannot be read: missing, truncated, corrupt or not an octree."""


class MapFileNotFoundError(MapFileError, FileNotFoundError):
    """A map file that does not exist (both a MapFileError and a FileNotFoundError)."""

    def __str__(self) -> str:  # the message, not OSError's "(errno, message)"
        return str(self.args[-1]) if self.args else ""


#: Resolutions accepted (metres): what OctoMap's float keys and rays handle (docs/limits.md).
MIN_RESOLUTION, MAX_RESOLUTION = _core.MIN_RESOLUTION, _core.MAX_RESOLUTION
#: Ray-tracing threads: a request above this is capped to it.
MAX_THREADS = _core.MAX_THREADS
#: Default limit on the voxels a query returns when it expands pruned leaves.
DEFAULT_MAX_VOXELS = int(_core.DEFAULT_MAX_VOXELS)
#: Default limit on the nodes ``crop``/``clear_box`` may create by cutting pruned leaves at
#: the box's faces (docs/limits.md).
DEFAULT_MAX_NODES = int(_core.DEFAULT_MAX_NODES)


# What one insertion did, and the tree's counts: types of the core (see their docstrings).
InsertResult = _core.InsertResult
MapStats = _core.MapStats
# issue 16: what merge() did and what compare() found (types of the core)
MergeResult = _core.MergeResult
Comparison = _core.Comparison
MERGE_MODES = {"add": _core.MergeMode.ADD, "max": _core.MergeMode.MAX}

#: OctoMap's default model: the constructor's defaults, and those of maps read from files.
OCTOMAP_MODEL = dict(prob_hit=_core.DEFAULT_PROB_HIT, prob_miss=_core.DEFAULT_PROB_MISS,
                     clamp_min=_core.DEFAULT_CLAMP_MIN, clamp_max=_core.DEFAULT_CLAMP_MAX,
                     occupancy_threshold=_core.DEFAULT_OCCUPANCY_THRESHOLD)


def _format_of(path: Path, format: Optional[str]) -> str:
    fmt = (format or path.suffix.lstrip(".")).lower()
    if fmt not in FORMATS:
        raise ValueError(f"{path}: unknown map format {fmt!r}; use .bt or .ot")
    return fmt


class OccupancyMap:
    """A probabilistic 3D occupancy map (an OctoMap ``OcTree``) with binary Bayes log-odds
    updates ``L(n|z1:t) = L(n|z1:t-1) + L(n|zt)``, clamped to ``[clamp_min, clamp_max]``.

    Args:
        resolution: edge of the finest voxel, metres.
        prob_hit, prob_miss: the default inverse sensor model (probabilities); each insert
            may override them with its sensor's own.
        clamp_min, clamp_max: clamping bounds (probabilities).
        occupancy_threshold: a voxel with a probability at or above it is occupied.
        threads: threads used to trace rays (0: all cores; capped to ``MAX_THREADS``, 256).
            The tree does not depend on it.
        allow_uninformative_model: accept hit/miss models that cannot mark anything
            (prob_hit <= 0.5, prob_miss >= 0.5, or prob_hit < prob_miss), here and in every
            insert; refused (ValueError) otherwise.
        color: a colour per voxel (OctoMap's ``ColorOcTree``): inserts take ``colors=`` /
            ``rgb=``, ``.ot`` files have the id ``ColorOcTree`` (docs/parity.md).
        stamped: a time stamp per voxel (OctoMap's ``OcTreeStamped``): :attr:`time`,
            :meth:`decay`, :attr:`auto_decay`, :meth:`stamps`. OctoMap has no tree with both.

    Every method is safe to call from several Python threads; long calls release the GIL.
    """

    def __init__(self, resolution: float, *, prob_hit: float = OCTOMAP_MODEL["prob_hit"],
                 prob_miss: float = OCTOMAP_MODEL["prob_miss"],
                 clamp_min: float = OCTOMAP_MODEL["clamp_min"],
                 clamp_max: float = OCTOMAP_MODEL["clamp_max"],
                 occupancy_threshold: float = OCTOMAP_MODEL["occupancy_threshold"],
                 threads: int = 0, allow_uninformative_model: bool = False,
                 color: bool = False, stamped: bool = False) -> None:
        _check_resolution_type(resolution)
        check_positive("resolution", resolution)
        for name, value in (("prob_hit", prob_hit), ("prob_miss", prob_miss),
                            ("clamp_min", clamp_min), ("clamp_max", clamp_max),
                            ("occupancy_threshold", occupancy_threshold)):
            check_probability(name, value)
        check_sensor_model(float(prob_hit), float(prob_miss), allow_uninformative_model)
        self._allow_uninformative = bool(allow_uninformative_model)
        self._model = dict(prob_hit=float(prob_hit), prob_miss=float(prob_miss),
                           clamp_min=float(clamp_min), clamp_max=float(clamp_max),
                           occupancy_threshold=float(occupancy_threshold))
        if color and stamped:
            raise ValueError("a map is color=True or stamped=True, not both: OctoMap has no "
                             "tree type with colours and time stamps")
        kind = (_core.TreeKind.COLOR if color else
                _core.TreeKind.STAMPED if stamped else _core.TreeKind.PLAIN)
        self._map = _core._OccupancyMap(float(resolution), threads=_check_threads(threads),
                                        kind=kind, **self._model)

    # -- model -------------------------------------------------------------------------
    @property
    def resolution(self) -> float:
        return self._map.resolution

    @property
    def prob_hit(self) -> float:
        return self._model["prob_hit"]

    @property
    def prob_miss(self) -> float:
        return self._model["prob_miss"]

    @property
    def clamp_min(self) -> float:
        return self._model["clamp_min"]

    @property
    def clamp_max(self) -> float:
        return self._model["clamp_max"]

    @property
    def occupancy_threshold(self) -> float:
        return self._model["occupancy_threshold"]

    @property
    def model(self) -> dict:
        """The map's sensor model and thresholds, as keyword arguments of the constructor."""
        return dict(self._model)

    @property
    def threads(self) -> int:
        return self._map.threads

    @threads.setter
    def threads(self, value: int) -> None:
        self._map.threads = _check_threads(value)

    @property
    def color(self) -> bool:
        """True for a colour map (OctoMap's ``ColorOcTree``)."""
        return self._map.kind == _core.TreeKind.COLOR

    @property
    def stamped(self) -> bool:
        """True for a map with time stamps (OctoMap's ``OcTreeStamped``)."""
        return self._map.kind == _core.TreeKind.STAMPED

    def __repr__(self) -> str:
        m = self._model
        kind = ", color=True" if self.color else ", stamped=True" if self.stamped else ""
        return (f"OccupancyMap(resolution={self.resolution}, prob_hit={m['prob_hit']}, "
                f"prob_miss={m['prob_miss']}, clamp_min={m['clamp_min']}, "
                f"clamp_max={m['clamp_max']}, occupancy_threshold={m['occupancy_threshold']}"
                f"{kind}, nodes={self._map.stats().nodes})")

    # -- insertion -----------------------------------------------------------------------
    def insert_point_cloud(self, points, origin, *, max_range: Optional[float] = None,
                           discretize: bool = False, prob_hit: Optional[float] = None,
                           prob_miss: Optional[float] = None,
                           model: Optional[NoiseModel] = None, colors=None) -> InsertResult:
        """Inserts world-frame points (N, 3) seen from ``origin`` as one scan, exactly like
        OctoMap's ``insertPointCloud(cloud, origin, max_range, false, discretize)``.

        Free space is cleared along each ray (end voxel excluded), end voxels become
        occupied, a voxel in both is occupied, every voxel is updated once. Rays longer
        than ``max_range`` (metres, Euclidean; None: unlimited) are cut there and only
        clear. Non-finite points and points outside the key range (±2^15·resolution) are
        dropped and counted in ``InsertResult.dropped``, never passed to OctoMap.

        ``model`` (a :class:`~octofuse.sensors.noise.NoiseModel` of the range, evaluated at each
        point's distance from the origin) switches to the range-dependent inverse sensor
        model, as in :meth:`insert_depth_image`.

        ``colors`` (N, 3) uint8, colour maps only: after the occupancy update, each point not
        beyond ``max_range`` integrates its colour into the voxel holding it, in order
        (OctoMap's ``ColorOcTree::integrateNodeColor``; docs/parity.md).
        """
        pts = as_points(points, "points", keep_float32=True)
        o = as_vector3(origin, "origin")
        options = self._options(prob_hit, prob_miss, max_range=_optional_range("max_range",
                                                                              max_range),
                                discretize=discretize)
        sigma = None
        if model is not None:
            with np.errstate(invalid="ignore", over="ignore"):
                r = np.linalg.norm(pts.astype(np.float64) - o, axis=1)
            sigma = _sigma(model, range=np.where(np.isfinite(r), r, 0.0))
        rgb = None if colors is None else self._colors(colors, (pts.shape[0], 3), "colors")
        return self._map.insert_point_cloud(pts, o, options, sigma, rgb)

    def insert_depth_image(self, depth, fx: Optional[float] = None, fy: Optional[float] = None,
                           cx: Optional[float] = None, cy: Optional[float] = None, *, pose,
                           camera: Optional[DepthCamera] = None,
                           min_range: Optional[float] = None, max_range: Optional[float] = None,
                           depth_scale: Optional[float] = None, stride: int = 1,
                           discretize: bool = False, method: str = "exact",
                           range_mode: str = "depth", prob_hit: Optional[float] = None,
                           prob_miss: Optional[float] = None,
                           model: Optional[NoiseModel] = None, rgb=None) -> InsertResult:
        """Inserts one depth image (H, W) as one update.

        ``depth`` is float metres, or integers with ``depth_scale`` units per metre (uint16
        images: TUM 5000, most others 1000). ``pose`` is the 4x4 world-from-camera transform
        of the optical frame (z forward, x right, y down). Intrinsics, ranges, depth scale and
        the hit/miss model come from ``camera`` unless given explicitly. 0, NaN and depths
        below ``min_range`` give no information; depths beyond ``max_range`` clear the
        pixel's ray up to depth ``max_range`` and mark nothing. ``stride`` takes every
        stride-th pixel in both directions.

        ``method="exact"`` traces every pixel's ray (OctoMap's insertPointCloud of the
        back-projected cloud). ``method="projective"`` is the fast path: every voxel of the
        camera's frustum is projected into the image and is free when its centre lies in
        front of the measured depth (``discretize`` does not apply); occupied voxels are the
        same end-point voxels. Same log-odds rule, clamping and one update per voxel.

        ``range_mode`` says what ``min_range``/``max_range`` measure: ``"depth"`` (default) the
        pixel's depth z, as depth cameras specify their range; ``"ray"`` the Euclidean length
        of the pixel's ray, as OctoMap's ``insertPointCloud(cloud, origin, maxrange)`` cuts
        rays — with it the exact path gives native OctoMap's tree of the back-projected cloud,
        byte for byte. The two differ at the image's edges, where rays are longest.

        ``model`` (a :class:`~octofuse.sensors.noise.NoiseModel` of the depth) switches to the
        range-dependent inverse sensor model: each pixel's σ weights its hit and miss
        log-odds by the chance its return lies in the voxel (docs/sensor_models.md);
        ``prob_hit``/``prob_miss`` are then the weights' full values. Default: the constant
        model, byte-identical to OctoMap. The model weighs each ray's evidence, so with
        ``method="projective"`` the rays are traced (the exact integration) for that frame.

        ``rgb`` (H, W, 3) uint8, the colour image aligned with the depth (colour maps only):
        every pixel that marks a hit integrates its colour after the occupancy update, as
        :meth:`insert_point_cloud` does with ``colors``.
        """
        d = np.asarray(depth)
        if d.ndim != 2:
            raise ValueError(f"depth image has shape {d.shape}, expected (H, W)")
        if d.dtype.kind not in "fiu":
            raise ValueError(f"depth image has dtype {d.dtype}, expected float or integer")
        if camera is not None:
            fx = camera.fx if fx is None else fx
            fy = camera.fy if fy is None else fy
            cx = camera.cx if cx is None else cx
            cy = camera.cy if cy is None else cy
            min_range = camera.min_range if min_range is None else min_range
            max_range = camera.max_range if max_range is None else max_range
            prob_hit = camera.prob_hit if prob_hit is None else prob_hit
            prob_miss = camera.prob_miss if prob_miss is None else prob_miss
            if depth_scale is None and d.dtype.kind in "iu":
                depth_scale = camera.depth_scale
            if (d.shape[1], d.shape[0]) != (camera.width, camera.height):
                raise ValueError(f"depth image has shape {d.shape}, but camera {camera.name!r} "
                                 f"is {camera.height}x{camera.width}")
        for name, value in (("fx", fx), ("fy", fy), ("cx", cx), ("cy", cy),
                            ("min_range", min_range), ("max_range", max_range)):
            if value is None:
                raise ValueError(f"{name} is required (or pass camera=)")
        if d.dtype.kind in "iu":
            if depth_scale is None:
                raise ValueError(f"depth_scale is required for {d.dtype} depth images "
                                 "(units per metre: TUM 5000, most others 1000)")
            if d.dtype != np.uint16:
                d = d.astype(np.float64)
        elif depth_scale is None:
            depth_scale = 1.0
        check_positive("depth_scale", depth_scale)
        if int(stride) != stride or stride < 1:
            raise ValueError(f"stride must be an integer >= 1, got {stride}")
        if method not in DEPTH_METHODS:
            raise ValueError(f"method must be one of {DEPTH_METHODS}, got {method!r}")
        if range_mode not in RANGE_MODES:
            raise ValueError(f"range_mode must be one of {RANGE_MODES}, got {range_mode!r}")
        cam = _core.PinholeCamera(float(fx), float(fy), float(cx), float(cy), float(depth_scale))
        options = self._options(
            prob_hit, prob_miss, min_range=float(min_range), max_range=float(max_range),
            discretize=discretize, stride=int(stride),
            method=_core.Method.PROJECTIVE if method == "projective" else _core.Method.EXACT,
            range_mode=_core.RangeMode.RAY if range_mode == "ray" else _core.RangeMode.DEPTH)
        sigma = None
        if model is not None:
            sigma = _depth_sigma(model, d, float(depth_scale), float(fx), float(fy), float(cx),
                                 float(cy))
        colors = None if rgb is None else self._colors(rgb, d.shape + (3,), "rgb")
        return self._map.insert_depth_image(d, cam, as_pose(pose), options, sigma, colors)

    def insert_scan(self, ranges, angle_min: Optional[float] = None,
                    angle_increment: Optional[float] = None, *, pose,
                    scanner=None, angles=None,
                    min_range: Optional[float] = None, max_range: Optional[float] = None,
                    prob_hit: Optional[float] = None,
                    prob_miss: Optional[float] = None,
                    model: Optional[NoiseModel] = None,
                    method: str = "exact") -> InsertResult:
        """Inserts one scan (ranges in metres) as one update: a 2D laser's scan (N,) or a
        spinning LiDAR's range image (rings, columns).

        A 2D laser's beam ``i`` points at ``angles[i]`` or ``angle_min + i *
        angle_increment`` radians, counter-clockwise from +x in the laser frame (x forward,
        y left, z up); a :class:`~octofuse.sensors.LidarScanner`'s ring ``r`` and column
        ``c`` at its elevation ``r`` and azimuth ``c``. ``pose`` is the 4x4 world-from-sensor
        transform. Geometry, ranges and the hit/miss model come from ``scanner`` unless given
        explicitly. NaN, 0, negative values and ranges below ``min_range`` give no
        information; +inf, ranges >= ``max_range`` and the scanner's ``no_return_codes``
        (saturation values) are beams without return, which clear up to ``max_range`` and
        mark nothing.

        ``method="exact"`` traces every beam (OctoMap's insertPointCloud of the end points).
        ``method="projective"`` is the fast path for a LiDAR's range image: every voxel in
        reach of the sweep's rays is projected onto the rings (by its elevation) and columns
        (by its azimuth) and is free when a beam around it crosses it before the beam's end
        voxel, as tracing decides; occupied voxels are the same end-point voxels, so a voxel
        no beam crosses (between far rings, above the top ring) stays unknown, and a beam
        without return clears up to max range. Far from the scanner, where beams are sparser
        than voxels, the rays' parts are traced instead (beyond a radius chosen by estimated
        cost). A sweep that is cheaper to trace throughout (most are: the exact path's dense
        trace costs a few ns a voxel step, a LiDAR's beams are sparse; the environment's
        ``OCTOFUSE_ALWAYS_PROJECT=1`` projects anyway), a 2D laser's scan (one ring) and a
        sweep with ``model`` are traced the exact way; ``InsertResult.projected`` says which
        way a sweep went.

        ``model`` (a :class:`~octofuse.sensors.noise.NoiseModel` of the range) switches to the
        range-dependent inverse sensor model, as in :meth:`insert_depth_image`.
        """
        if method not in DEPTH_METHODS:
            raise ValueError(f"method must be one of {DEPTH_METHODS}, got {method!r}")
        r = np.asarray(ranges)
        if r.dtype.kind != "f":
            raise ValueError(f"ranges has dtype {r.dtype}, expected float metres "
                             "(convert integer millimetres first)")
        layout = None
        if scanner is not None:
            r = scanner.no_return(r)
            if angles is None and angle_min is None:
                layout = scanner.layout(r.shape)
            min_range = scanner.min_range if min_range is None else min_range
            max_range = scanner.max_range if max_range is None else max_range
            prob_hit = scanner.prob_hit if prob_hit is None else prob_hit
            prob_miss = scanner.prob_miss if prob_miss is None else prob_miss
        if layout is None:
            if r.ndim != 1:
                raise ValueError(f"ranges has shape {r.shape}, expected (N,) (a range image "
                                 "(rings, columns) needs scanner=)")
            if angles is None:
                if angle_min is None or angle_increment is None:
                    raise ValueError("give angle_min and angle_increment, angles, or scanner=")
                if not (math.isfinite(float(angle_min)) and
                        math.isfinite(float(angle_increment))):
                    raise ValueError(f"angle_min and angle_increment must be finite, got "
                                     f"{angle_min}, {angle_increment}")
                with np.errstate(all="ignore"):  # overflowing angles are refused below
                    angles = float(angle_min) + np.arange(r.shape[0]) * float(angle_increment)
            a = np.asarray(angles, dtype=np.float64)
            if a.shape != r.shape:
                raise ValueError(f"angles has shape {a.shape}, but ranges has {r.shape}")
            if not np.all(np.isfinite(a)):
                raise ValueError("angles must be finite")
            layout = _core.BeamLayout(azimuth=a)
        for name, value in (("min_range", min_range), ("max_range", max_range)):
            if value is None:
                raise ValueError(f"{name} is required (or pass scanner=)")
        options = self._options(
            prob_hit, prob_miss, min_range=float(min_range), max_range=float(max_range),
            method=_core.Method.PROJECTIVE if method == "projective" else _core.Method.EXACT)
        r = np.ascontiguousarray(r, dtype=np.float32 if r.dtype == np.float32 else np.float64)
        sigma = None
        if model is not None:
            bearing = np.broadcast_to(np.asarray(layout.azimuth), r.shape) if len(
                layout.azimuth) == r.shape[-1] else None
            sigma = _sigma(model, range=np.where(np.isfinite(r), r, 0.0), bearing=bearing)
        return self._map.insert_scan(r, layout, as_pose(pose), options, sigma)

    def _options(self, prob_hit: Optional[float], prob_miss: Optional[float],
                 **fields) -> "_core.InsertOptions":
        """One insert's options, its hit/miss overrides (None: the map's) checked."""
        hit, miss = self._insert_model(prob_hit, prob_miss)
        return _core.InsertOptions(prob_hit=hit, prob_miss=miss, **fields)

    def update_voxels(self, points, log_odds) -> int:
        """Adds log-odds to the finest voxel holding each point (clamped), like OctoMap's
        ``updateNode``; returns how many points were inside the key range. Log-odds must be
        finite (ValueError naming the first that is not)."""
        pts = as_points(points)
        return self._map.update_voxels(pts, _log_odds(log_odds, pts.shape[0]), False)

    def set_voxels(self, points, log_odds) -> int:
        """Sets the log-odds of the finest voxel holding each point (clamped), like
        OctoMap's ``setNodeValue``; returns how many points were inside the key range.
        Log-odds must be finite."""
        pts = as_points(points)
        return self._map.update_voxels(pts, _log_odds(log_odds, pts.shape[0]), True)

    def _insert_model(self, prob_hit: Optional[float], prob_miss: Optional[float]):
        """One insert's hit/miss overrides (None: the map's), checked."""
        hit, miss = _optional_model(prob_hit, prob_miss)
        check_sensor_model(self.prob_hit if hit is None else hit,
                           self.prob_miss if miss is None else miss, self._allow_uninformative)
        return hit, miss

    def clear(self) -> None:
        """Removes every node."""
        self._map.clear()

    def _colors(self, colors, shape: tuple, name: str) -> np.ndarray:
        """Colours as a C-contiguous uint8 array of ``shape``, checked."""
        if not self.color:
            raise ValueError(f"{name}= needs a colour map: OccupancyMap(..., color=True)")
        c = np.asarray(colors)
        if c.shape != shape:
            raise ValueError(f"{name} has shape {c.shape}, expected {shape}")
        if c.dtype != np.uint8:
            if c.dtype.kind not in "iu" or (c.size and (c.min() < 0 or c.max() > 255)):
                raise ValueError(f"{name} has dtype {c.dtype}, expected uint8 (0..255)")
        return np.ascontiguousarray(c, dtype=np.uint8)

    # -- colour, time stamps, change detection (issue 16; docs/parity.md) ------------------
    def colors(self, points) -> np.ndarray:
        """The colour (N, 3) uint8 of the voxel holding each point; white (255, 255, 255),
        OctoMap's "no colour", where it has none or is unknown. Colour maps only."""
        self._need("color")
        return self._map.colors(as_points(points))

    def colored_voxels(self, which: str = "occupied", expand: bool = False,
                       max_voxels: int = DEFAULT_MAX_VOXELS):
        """Leaves with their colours: ``(centers (N,3), sizes (N,), colors (N,3) uint8)``
        (``which``, ``expand``, ``max_voxels`` as in :meth:`leaves`). Colour maps only."""
        self._need("color")
        centers, sizes, _, colors = self._map.colored_leaves(_leaf_filter(which), bool(expand),
                                                             _max_count(max_voxels))
        return centers, sizes, colors

    @property
    def time(self) -> Optional[int]:
        """The time stamp (whole seconds) insertions write, or None (the default): the wall
        clock when each insertion starts. Stamped maps only; recorded data sets its times."""
        self._need("stamped")
        return self._map.time()

    @time.setter
    def time(self, seconds: Optional[float]) -> None:
        self._need("stamped")
        self._map.set_time(None if seconds is None else _seconds("time", seconds))

    @property
    def auto_decay(self) -> Optional[float]:
        """Seconds, or None (the default): after every insertion, :meth:`decay` the voxels
        older than this at the insertion's time, so what moved away fades. Stamped maps."""
        self._need("stamped")
        return self._map.auto_decay

    @auto_decay.setter
    def auto_decay(self, seconds: Optional[float]) -> None:
        self._need("stamped")
        self._map.auto_decay = None if seconds is None else float(_seconds("auto_decay", seconds))

    def decay(self, older_than: float, now: Optional[float] = None) -> int:
        """OctoMap's ``degradeOutdatedNodes(older_than)``: every occupied voxel whose stamp is
        more than ``older_than`` seconds before ``now`` (default: :attr:`time`, else the wall
        clock) gets one miss (the map's ``prob_miss``), keeping its stamp. Returns how many
        leaves. Stamped maps only."""
        self._need("stamped")
        if now is None:
            now = self.time if self.time is not None else int(_time.time())
        return self._map.decay(_seconds("older_than", older_than), _seconds("now", now))

    def stamps(self, points) -> np.ndarray:
        """The time stamp (N,) int64 of the voxel holding each point, -1 where unknown
        (0 for voxels read from a file: OctoMap's .ot holds no stamps). Stamped maps only."""
        self._need("stamped")
        return self._map.stamps(as_points(points))

    @property
    def change_detection(self) -> bool:
        """OctoMap's ``enableChangeDetection``: while True, the map records which finest
        voxels changed (:meth:`changed_keys`). Off by default."""
        return self._map.change_detection

    @change_detection.setter
    def change_detection(self, enable: bool) -> None:
        self._map.change_detection = bool(enable)

    def changed_keys(self, reset: bool = False):
        """The voxels changed since the last :meth:`reset_change_detection`: ``(keys (N, 3)
        uint16, created (N,) bool)``, sorted by key. ``created``: the voxel was unknown;
        otherwise its state (occupied or not) flipped — OctoMap's ``changedKeys``, which drops
        a voxel that flips back. Decay and deleted speckles are recorded too. ``reset``:
        clear the records in the same step (no change in between is lost)."""
        keys, created = self._map.changed_keys(bool(reset))
        order = np.lexsort((keys[:, 2], keys[:, 1], keys[:, 0]))
        return keys[order], created[order]

    def changed_voxels(self, reset: bool = False) -> np.ndarray:
        """Centres (N, 3) of the voxels :meth:`changed_keys` lists, in its order."""
        keys, _ = self.changed_keys(reset)
        return (keys.astype(np.float64) - _core.KEY_OFFSET + 0.5) * self.resolution

    def reset_change_detection(self) -> None:
        """Forgets the recorded changes (OctoMap's ``resetChangeDetection``)."""
        self._map.reset_change_detection()

    @property
    def update_tracking(self) -> bool:
        """While True, the map records every finest voxel an update reaches
        (:meth:`updated_keys`): the changed voxels and those whose value changed without a
        change of state, for consumers of values. Off by default (octofuse's, not OctoMap's)."""
        return self._map.update_tracking

    @update_tracking.setter
    def update_tracking(self, enable: bool) -> None:
        self._map.update_tracking = bool(enable)

    def updated_keys(self, reset: bool = False) -> np.ndarray:
        """Keys (N, 3) uint16, sorted, of the voxels updated since the last reset (``reset``:
        clear the record in the same step)."""
        keys = self._map.updated_keys(bool(reset))
        return keys[np.lexsort((keys[:, 2], keys[:, 1], keys[:, 0]))]

    def delete_speckles(self) -> int:
        """Deletes the :meth:`speckles` (they become unknown), as OctoMap's ``deleteNode``
        does; returns how many (docs/parity.md)."""
        return self._map.delete_speckles()

    def _need(self, kind: str) -> None:
        if not getattr(self, kind):
            what = "a colour map" if kind == "color" else "a stamped map"
            raise ValueError(f"this needs {what}: OccupancyMap(..., {kind}=True)")

    # -- queries -------------------------------------------------------------------------
    def occupancy(self, points) -> np.ndarray:
        """Occupancy probability at each point (N,), NaN where unknown."""
        return self._map.occupancy(as_points(points))

    def log_odds(self, points) -> np.ndarray:
        """Log-odds at each point (N,) float32, NaN where unknown."""
        return self._map.log_odds(as_points(points))

    def classify(self, points) -> np.ndarray:
        """State at each point (N,) int8: -1 unknown, 0 free, 1 occupied."""
        return self._map.classify(as_points(points))

    def cast_ray(self, origins, directions, max_range: Optional[float] = None,
                 ignore_unknown: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Casts rays (OctoMap's ``castRay``) in batch; origins may be one (3,) point.

        Returns ``(hit, end)``: ``hit[i]`` is True where ray i reached an occupied voxel,
        whose centre is ``end[i]``; elsewhere ``end[i]`` is where the ray stopped (an unknown
        voxel, unless ``ignore_unknown``, or ``max_range``). Rays with a zero or non-finite
        direction or origin miss.
        """
        d = as_points(directions, "directions")
        o = np.asarray(origins)
        if o.ndim == 1:
            o = np.broadcast_to(as_vector3(o, "origins"), d.shape)
        o = as_points(o, "origins")
        if o.shape != d.shape:
            raise ValueError(f"origins has shape {o.shape}, directions {d.shape}")
        mr = None if max_range is None else check_positive("max_range", max_range)
        return self._map.cast_rays(o, d, mr, bool(ignore_unknown))

    def leaves(self, which: str = "all", expand: bool = False,
               max_voxels: int = DEFAULT_MAX_VOXELS):
        """Leaf voxels: ``(centers (N,3), sizes (N,), log_odds (N,))``.

        ``which`` is "all", "occupied" or "free"; ``expand`` splits pruned leaves into
        voxels of the finest resolution. Expanding counts the voxels first and raises
        ValueError (with the count) above ``max_voxels`` (default 10 million, ~360 MB):
        one pruned leaf near the root stands for up to 2.8e14 voxels.
        """
        filters = {"all": _core.LeafFilter.ALL, "occupied": _core.LeafFilter.OCCUPIED,
                   "free": _core.LeafFilter.FREE}
        if which not in filters:
            raise ValueError(f"which must be one of {list(filters)}, got {which!r}")
        return self._map.leaves(filters[which], bool(expand), _max_count(max_voxels))

    def leaf_count(self, which: str = "all", expand: bool = False) -> int:
        """How many voxels ``leaves(which, expand)`` returns, without building them."""
        filters = {"all": _core.LeafFilter.ALL, "occupied": _core.LeafFilter.OCCUPIED,
                   "free": _core.LeafFilter.FREE}
        if which not in filters:
            raise ValueError(f"which must be one of {list(filters)}, got {which!r}")
        return int(self._map.leaf_count(filters[which], bool(expand)))

    def occupied_voxels(self, expand: bool = False,
                        max_voxels: int = DEFAULT_MAX_VOXELS) -> tuple[np.ndarray, np.ndarray]:
        """Centres (N,3) and sizes (N,) of occupied leaves (``max_voxels``: see leaves)."""
        centers, sizes, _ = self.leaves("occupied", expand, max_voxels)
        return centers, sizes

    def free_voxels(self, expand: bool = False,
                    max_voxels: int = DEFAULT_MAX_VOXELS) -> tuple[np.ndarray, np.ndarray]:
        """Centres (N,3) and sizes (N,) of free leaves (``max_voxels``: see leaves)."""
        centers, sizes, _ = self.leaves("free", expand, max_voxels)
        return centers, sizes

    @property
    def bounds(self) -> Optional[tuple[np.ndarray, np.ndarray]]:
        """Metric (min, max) corners of the known space, or None for an empty map."""
        b = self._map.bounds()
        return None if b is None else (np.array(b[0]), np.array(b[1]))

    @property
    def stats(self) -> MapStats:
        """Node and leaf counts, memory (OctoMap's ``memoryUsage``) and known volumes."""
        return self._map.stats()

    def voxel_counts(self) -> dict:
        """``{"occupied": N, "free": M}``: voxels of the finest resolution the tree holds
        occupied and free (a pruned leaf counts as the voxels it covers). Unlike node and
        leaf counts, these do not depend on pruning: a saved ``.bt``/``.ot`` has the same."""
        st, cell = self._map.stats(), self.resolution ** 3
        return {"occupied": round(st.occupied_volume / cell), "free": round(st.free_volume / cell)}

    def __len__(self) -> int:
        """Number of nodes of the tree."""
        return self._map.stats().nodes

    # -- files ---------------------------------------------------------------------------
    def to_bytes(self, format: str = "bt") -> bytes:
        """The bytes of a ``.bt`` (what OctoMap's ``writeBinary`` writes: max-likelihood,
        pruned) or ``.ot`` file (OctoMap's ``write``: log-odds). The map is not changed."""
        fmt = format.lower().lstrip(".")
        if fmt == "bt":
            return self._map.binary_bytes()
        if fmt == "ot":
            return self._map.full_bytes()
        raise ValueError(f"unknown map format {format!r}; use 'bt' or 'ot'")

    def save(self, path: str | os.PathLike, format: Optional[str] = None) -> Path:
        """Writes the map atomically to ``path`` (.bt or .ot, from the suffix unless
        ``format`` says). A failed save leaves an existing file intact."""
        p = Path(path)
        return write_bytes_atomic(p, self.to_bytes(_format_of(p, format)))

    @classmethod
    def from_bytes(cls, data: bytes, *, threads: int = 0, **model) -> "OccupancyMap":
        """A map from ``.bt`` or ``.ot`` bytes (or any bytes-like object: bytearray,
        memoryview; recognised by their first line); raises MapFileError if they are not a
        valid tree, TypeError for what is not bytes. The bytes hold the resolution; the map's
        model (clamps, threshold, default hit/miss) is OctoMap's unless given."""
        data = _tree_bytes(data)
        params = dict(OCTOMAP_MODEL)
        unknown = set(model) - set(params)
        if unknown:
            raise TypeError(f"unknown model parameters: {sorted(unknown)}")
        params.update({k: check_probability(k, v) for k, v in model.items()})
        self = cls.__new__(cls)
        self._model = params
        self._allow_uninformative = False
        try:
            self._map = _core._OccupancyMap.from_bytes(data,
                                                       threads=_check_threads(threads), **params)
        except _core.InvalidTreeData as e:
            raise MapFileError(str(e)) from None
        return self

    @classmethod
    def load(cls, path: str | os.PathLike, *, threads: int = 0, **model) -> "OccupancyMap":
        """Reads a ``.bt`` or ``.ot`` file; raises MapFileError naming the file if it is
        missing, a folder, truncated, corrupt or not an OctoMap tree, TypeError if ``path``
        is not a str or os.PathLike."""
        if not isinstance(path, (str, os.PathLike)) or isinstance(os.fspath(path), bytes):
            hint = " (the bytes of a map: OccupancyMap.from_bytes)" if isinstance(
                path, (bytes, bytearray, memoryview)) else ""
            raise TypeError(f"path must be a str or os.PathLike, got {type(path).__name__}"
                            f"{hint}")
        p = Path(path)
        try:
            st = p.stat()
        except FileNotFoundError:
            raise MapFileNotFoundError(errno.ENOENT, f"{p}: no such map file") from None
        except OSError as e:
            raise MapFileError(f"{p}: cannot read the map file ({e.strerror})") from None
        if stat.S_ISDIR(st.st_mode):
            raise MapFileError(f"{p}: is a folder, not a map file")
        if not stat.S_ISREG(st.st_mode):  # a device (/dev/zero), a FIFO, a socket: no end
            raise MapFileError(f"{p}: is not a regular file")
        try:
            with open(p, "rb") as f:
                data = f.read()
        except OSError as e:
            raise MapFileError(f"{p}: cannot read the map file ({e.strerror})") from None
        try:
            return cls.from_bytes(data, threads=threads, **model)
        except MapFileError as e:
            raise MapFileError(f"{p}: {e}") from None

    def copy(self) -> "OccupancyMap":
        """An independent copy with the same log-odds and model."""
        other = OccupancyMap.from_bytes(self.to_bytes("ot"), threads=self.threads, **self._model)
        other._allow_uninformative = self._allow_uninformative
        return other

    def __reduce__(self):
        # pickled as its .ot bytes (exact log-odds and structure): maps travel between
        # processes (multiprocessing, Dask workers) unchanged
        return (_from_pickle, (self.to_bytes("ot"), self.threads, self._model,
                               self._allow_uninformative, self.insert_box))

    # -- issue 14: update sets and shard composition (octofuse.distributed) ---------------
    @contextmanager
    def recording(self):
        """Within the block, inserts do not change the map: each one's update set (the
        voxel keys it changes, each once, and their log-odds changes) is appended, in
        order, to the list the block receives, as ``(keys (N, 3) uint16, log_odds (N,)
        float32)``. An update set does not depend on the map's contents."""
        sets: list = []
        self._map.start_recording()
        try:
            yield sets
        finally:
            sets.extend(self._map.take_recorded())

    def apply_update_set(self, keys, log_odds) -> int:
        """Applies one recorded update set (or a slice of one) as the insert that made it
        would have; returns the number of updates."""
        return self._map.apply_update_set(np.ascontiguousarray(keys, np.uint16),
                                          np.ascontiguousarray(log_odds, np.float32))

    @classmethod
    def compose(cls, parts: list, shard_levels: Optional[int] = None,
                threads: int = 0) -> "OccupancyMap":
        """One map from maps that hold disjoint shards (subtrees ``2**shard_levels`` voxels
        wide; default :func:`shard_levels` of the resolution), e.g. each given its shards'
        slice of every update set: the same tree, node for node, as all the updates applied
        to one map. The parts are left empty."""
        if not parts:
            raise ValueError("compose: no maps given")
        first = parts[0]
        levels = shard_levels_of(first.resolution) if shard_levels is None else int(shard_levels)
        if not 0 <= levels <= 16:
            raise ValueError(f"shard_levels must lie in [0, 16], got {levels}")
        try:
            core = _core._OccupancyMap.compose([p._map for p in parts], levels,
                                               _check_threads(threads))
        except _core.InvalidArgument as e:
            raise ValueError(str(e)) from None
        out = cls.__new__(cls)
        out._model = dict(first._model)
        out._allow_uninformative = first._allow_uninformative
        out._map = core
        return out

    # -- issue 16: regions, maps combined, unknown space, multi-resolution ---------------
    # A box is (min, max), two 3-vectors in metres; a voxel is in it when its key lies
    # between the keys of min and max, both included (OctoMap's bbx rule).
    def clear_box(self, min, max, *, max_nodes: int = DEFAULT_MAX_NODES,
                  max_voxels: int = DEFAULT_MAX_VOXELS) -> int:
        """Sets every known voxel in the box to free at ``clamp_min`` (octomap_server's
        ``clear_bbx`` service; unknown voxels stay unknown, pruned leaves reaching out of the
        box are split so nothing outside changes). Returns how many finest voxels.

        Works on pruned leaves; refuses (ValueError, with the count, before changing
        anything) when cutting leaves at the box's faces would create more than
        ``max_nodes`` nodes, and, while :attr:`change_detection` or :attr:`update_tracking`
        records every voxel, when the box holds more than ``max_voxels`` known voxels."""
        return self._map.clear_box(*_box(min, max), _max_count(max_nodes, "max_nodes"),
                                   _max_count(max_voxels))

    def crop(self, min, max, *, max_nodes: int = DEFAULT_MAX_NODES) -> "OccupancyMap":
        """A new map (same resolution and model) with only this map's voxels in the box.
        Pruned leaves inside the box are copied whole; refuses (ValueError, with the count)
        when cutting leaves at the box's faces would create more than ``max_nodes`` nodes."""
        return self._wrap(self._map.crop(*_box(min, max), _max_count(max_nodes, "max_nodes")))

    def leaves_in_box(self, min, max, which: str = "all"):
        """Leaves overlapping the box, whole (OctoMap's ``begin_leafs_bbx``): ``(centers,
        sizes, log_odds)`` as :meth:`leaves`."""
        return self._map.leaves_in_box(*_box(min, max), _leaf_filter(which))

    def merge(self, other: "OccupancyMap", mode: str = "add", *,
              max_voxels: int = DEFAULT_MAX_VOXELS) -> MergeResult:
        """Merges ``other`` (same frame and resolution) into this map, voxel by voxel at
        the finest resolution. ``mode="add"``: log-odds added and clamped to this map's
        bounds (OctoMap's ``updateNode``; two independent maps fused by the Bayes rule);
        ``"max"``: the larger log-odds (conservative). Voxels unknown here take the other's
        value (clamped).

        The result is the tree OctoMap's per-voxel calls give, computed on pruned leaves (a
        leaf over unknown space is set as one node). While :attr:`change_detection` or
        :attr:`update_tracking` records every voxel, the other map may hold at most
        ``max_voxels`` finest voxels (ValueError, with the count)."""
        if not isinstance(other, OccupancyMap):
            raise TypeError(f"other must be an OccupancyMap, got {type(other).__name__}")
        if mode not in MERGE_MODES:
            raise ValueError(f"mode must be one of {MERGE_MODES}, got {mode!r}")
        _same_resolution(self, other)
        return self._map.merge(other._map, MERGE_MODES[mode], _max_count(max_voxels))

    def compare(self, other: "OccupancyMap") -> Comparison:
        """Compares with ``other`` voxel by voxel at the finest resolution: voxels known in
        both / only one, agreement of states, and OctoMap's ``compare_octrees`` KLD (the sum
        of KL(p_self || p_other) over voxels known in both). Computed on pruned leaves: a
        pair of leaves counts as the voxels they share."""
        if not isinstance(other, OccupancyMap):
            raise TypeError(f"other must be an OccupancyMap, got {type(other).__name__}")
        _same_resolution(self, other)
        return self._map.compare(other._map)

    def unknown_voxels(self, min, max, depth: int = 0, *,
                       max_voxels: int = DEFAULT_MAX_VOXELS) -> np.ndarray:
        """Centres (N, 3) of the unknown voxels in the box, voxels of the tree depth
        ``depth`` (0: the finest; depth 15 is twice the resolution, ...). OctoMap's
        ``getUnknownLeafCenters``, except that it skips the box's min-side layer of voxels
        and this does not. Unknown space is found on the tree's nodes, then counted:
        more than ``max_voxels`` voxels is a ValueError (with the count)."""
        return self._map.unknown_centers(*_box(min, max), _depth(depth), _max_count(max_voxels))

    def frontiers(self, box=None, *, max_voxels: int = DEFAULT_MAX_VOXELS) -> np.ndarray:
        """Centres (N, 3) of the frontier voxels: free finest voxels with at least one
        unknown face neighbour (in ``box=(min, max)`` if given) — where exploring pays.
        Found on the faces of pruned leaves, then counted: more than ``max_voxels`` is a
        ValueError (with the count)."""
        limit = _max_count(max_voxels)
        if box is None:
            return self._map.frontiers(None, None, limit)
        lo, hi = box
        return self._map.frontiers(*_box(lo, hi), limit)

    def speckles(self) -> np.ndarray:
        """Centres (N, 3) of occupied finest voxels without an occupied voxel among their 26
        neighbours (octomap_server's speckle filter, which leaves them out of what it
        publishes; the map keeps them unless :meth:`delete_speckles`)."""
        return self._map.speckles()

    def log_odds_at_depth(self, points, depth: int) -> np.ndarray:
        """Log-odds (N,) of the node at tree depth ``depth`` holding each point (OctoMap's
        ``search(key, depth)``: inner nodes hold their children's maximum), NaN where
        unknown. Depth 16 (or 0) is the finest; each level up doubles the voxel edge."""
        return self._map.log_odds_at_depth(as_points(points), _depth(depth))

    def occupancy_at_depth(self, points, depth: int) -> np.ndarray:
        """Occupancy probability (N,) at tree depth ``depth``, NaN where unknown."""
        lo = self.log_odds_at_depth(points, depth).astype(np.float64)
        return 1.0 - 1.0 / (1.0 + np.exp(lo))

    def classify_at_depth(self, points, depth: int) -> np.ndarray:
        """State (N,) int8 at tree depth ``depth``: -1 unknown, 0 free, 1 occupied
        (OctoMap's ``isNodeOccupied`` on the node ``search(key, depth)`` finds)."""
        lo = self.log_odds_at_depth(points, depth)
        threshold = np.float32(np.log(self.occupancy_threshold / (1 - self.occupancy_threshold)))
        out = np.where(lo >= threshold, 1, 0).astype(np.int8)
        out[np.isnan(lo)] = -1
        return out

    def leaves_at_depth(self, depth: int, which: str = "all"):
        """Leaves of the tree cut at ``depth`` (OctoMap's ``begin_leafs(depth)``): nodes at
        that depth (an inner node holds its children's maximum log-odds) and pruned leaves
        above it: ``(centers, sizes, log_odds)``."""
        return self._map.leaves_at_depth(_depth(depth), _leaf_filter(which))

    def coarsen(self, resolution: float) -> "OccupancyMap":
        """A map at ``resolution`` = this resolution × 2^k whose voxels are this map's nodes
        at depth 16 - k (the maximum of their children: occupied wins, as OctoMap's inner
        nodes), e.g. a 0.2 m map of a 0.05 m one for a planner."""
        check_positive("resolution", resolution)
        ratio = float(resolution) / self.resolution
        k = int(round(np.log2(ratio))) if ratio >= 1 else -1
        if k < 0 or k > 15 or abs(ratio - 2.0 ** k) > 1e-9 * ratio:
            raise ValueError(f"resolution must be this map's ({self.resolution} m) times a "
                             f"power of two (2^0..2^15), got {resolution}")
        return self._wrap(self._map.coarsen(k))

    @property
    def insert_box(self):
        """``(min, max)`` limiting every later insertion to a box, or None (the default).

        OctoMap's bbx-limited insertion, done right: rays are traced in full (a point
        outside the box still clears the part of its ray inside it) and only the voxels in
        the box are updated. (OctoMap 1.9.7's ``useBBXLimit`` drops rays whose end lies
        outside the box, clearing nothing along them.) Not saved with the map."""
        b = self._map.insert_box()
        return None if b is None else (np.array(b[0]), np.array(b[1]))

    @insert_box.setter
    def insert_box(self, box) -> None:
        if box is None:
            self._map.set_insert_box(None, None)
            return
        lo, hi = box
        self._map.set_insert_box(*_box(lo, hi))

    def insert_segmented_cloud(self, ground, nonground, origin, *,
                               min_range: Optional[float] = None,
                               max_range: Optional[float] = None,
                               prob_hit: Optional[float] = None,
                               prob_miss: Optional[float] = None) -> InsertResult:
        """octomap_server's ``insertScan``: ``ground`` points (N, 3) only clear their rays
        (their end voxels are left alone), ``nonground`` points clear their rays and mark
        their end voxels occupied; a non-ground ray longer than ``max_range`` is cut there and
        clears its end voxel too (unlike :meth:`insert_point_cloud`); points nearer than
        ``min_range`` are skipped. One update: each voxel once, occupied wins."""
        g = as_points(ground, "ground")
        ng = as_points(nonground, "nonground")
        o = as_vector3(origin, "origin")
        lo = 0.0 if min_range is None else float(min_range)
        if not (np.isfinite(lo) and lo >= 0):
            raise ValueError(f"min_range must be finite and >= 0, got {min_range}")
        options = self._options(prob_hit, prob_miss, min_range=lo,
                                max_range=_optional_range("max_range", max_range))
        return self._map.insert_segmented_cloud(g, ng, o, options)

    def insert_filtered_cloud(self, points, origin, *, band_min=None, band_max=None,
                              filter_ground: bool = False, ground_distance: float = 0.04,
                              ground_angle: float = 0.15, ground_plane_distance: float = 0.07,
                              min_range: Optional[float] = None,
                              max_range: Optional[float] = None, seed: int = 0,
                              prob_hit: Optional[float] = None,
                              prob_miss: Optional[float] = None) -> InsertResult:
        """octomap_server's cloud pipeline: the height band (``band_min``/``band_max``, its
        ``pointcloud_min/max_x/y/z``), then, with ``filter_ground``, the ground plane
        (``ground_filter/distance``, ``/angle``, ``/plane_distance``; points in a frame with
        the ground at z = 0), then :meth:`insert_segmented_cloud`. Without ground filtering
        every point is non-ground, as in octomap_server."""
        from octofuse.sensors import filters

        pts = as_points(points)
        pts = pts[filters.height_band(pts, band_min, band_max)]
        if filter_ground:
            mask = filters.ground_mask(pts, distance=ground_distance, angle=ground_angle,
                                       plane_distance=ground_plane_distance, seed=seed)
        else:
            mask = np.zeros(len(pts), dtype=bool)
        return self.insert_segmented_cloud(pts[mask], pts[~mask], origin, min_range=min_range,
                                           max_range=max_range, prob_hit=prob_hit,
                                           prob_miss=prob_miss)

    def distances(self, points, box, *, max_distance: float = 2.0, unknown: str = "free",
                  max_voxels: int = DEFAULT_MAX_VOXELS) -> np.ndarray:
        """Euclidean distance (N,) in metres from each point's voxel centre to the nearest
        occupied voxel centre of ``box=(min, max)`` (OctoMap's DynamicEDT3D), capped at about
        ``max_distance`` (the library's cap: a whole number of voxels, >= it); NaN for points
        outside the box. ``unknown`` is "free" or "occupied": how unknown voxels count.
        Obstacles outside the box are not seen: give a box with a margin of max_distance.
        The box may hold at most ``max_voxels`` voxels (~30 bytes each; ValueError)."""
        d, _, _, _ = self._distance_field(box, max_distance, unknown, as_points(points), False,
                                          max_voxels)
        return d

    def distance_grid(self, box, *, max_distance: float = 2.0, unknown: str = "free",
                      max_voxels: int = DEFAULT_MAX_VOXELS):
        """The distance map of ``box=(min, max)`` as ``(grid (nx, ny, nz) float32,
        first_center (3,), max_distance)``: ``grid[i, j, k]`` is the distance at the voxel
        centre ``first_center + (i, j, k) * resolution``; see :meth:`distances`."""
        _, g, first, cap = self._distance_field(box, max_distance, unknown, np.zeros((0, 3)),
                                                True, max_voxels)
        return g, np.array(first), cap

    def _distance_field(self, box, max_distance, unknown, points, grid, max_voxels):
        if not _core.HAS_DISTANCE:
            raise RuntimeError("octofuse was built without libdynamicedt3d (Debian: "
                               "libdynamicedt3d-dev): no distance maps")
        if unknown not in ("free", "occupied"):
            raise ValueError(f"unknown must be 'free' or 'occupied', got {unknown!r}")
        check_positive("max_distance", max_distance)
        lo, hi = box
        return self._map.distance_field(*_box(lo, hi), float(max_distance),
                                        unknown == "occupied", points, bool(grid),
                                        _max_count(max_voxels))

    def _wrap(self, core_map) -> "OccupancyMap":
        out = OccupancyMap.__new__(OccupancyMap)
        out._model = dict(self._model)
        out._allow_uninformative = self._allow_uninformative
        out._map = core_map
        return out


def _check_threads(threads: int) -> int:
    try:
        whole = int(threads) == threads
    except (TypeError, ValueError, OverflowError):
        whole = False
    if not whole or threads < 0:
        raise ValueError(f"threads must be an integer >= 0 (0: all cores), got {threads}")
    return min(int(threads), MAX_THREADS)


def _log_odds(log_odds, n: int) -> np.ndarray:
    """float32 log-odds, one per point: finite values beyond float32's range are clipped
    (the map clamps them anyway); a non-finite one is a ValueError naming it."""
    try:
        lo = np.asarray(log_odds, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"log_odds must be numbers, got {log_odds!r:.60}") from None
    bad = ~np.isfinite(lo)
    if bad.any():
        where = np.argwhere(bad)[0]
        index = tuple(int(i) for i in where)
        at = f" at index {index[0] if len(index) == 1 else index}" if index else ""
        raise ValueError(f"log_odds must be finite, got {lo[tuple(where)]}{at}")
    lo = np.clip(lo, -1e38, 1e38).astype(np.float32)
    try:
        return np.ascontiguousarray(np.broadcast_to(lo, (n,)))
    except ValueError:
        raise ValueError(f"log_odds has shape {lo.shape}: give one value or one per point "
                         f"({n})") from None


def _seconds(name: str, value) -> int:
    """Whole seconds for OctoMap's unsigned 32-bit stamps."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number of seconds, got {value!r}") from None
    if not (math.isfinite(v) and 0 <= v < 2 ** 32):
        raise ValueError(f"{name} must be seconds in [0, 2^32) (OctoMap's stamps), got {value}")
    return int(v)


def _max_count(value, name: str = "max_voxels") -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number >= 0, got {value!r}") from None
    if not v >= 0:
        raise ValueError(f"{name} must be >= 0, got {value}")
    return v


def _check_resolution_type(resolution) -> None:
    """A resolution is a real number of metres: not text ('0.1'), not a bool (True is 1)."""
    if isinstance(resolution, (bool, np.bool_)) or not isinstance(resolution, numbers.Real):
        raise TypeError(f"resolution must be a number of metres, got "
                        f"{type(resolution).__name__} {resolution!r}")


def _tree_bytes(data) -> bytes:
    """The bytes of a tree file from any bytes-like object; TypeError for anything else
    (text, a number, a path), naming it."""
    if isinstance(data, (str, os.PathLike)):
        raise TypeError(f"data must be the bytes of a .bt or .ot file, got "
                        f"{type(data).__name__} (to read a file: OccupancyMap.load(path))")
    try:
        return memoryview(data).tobytes()
    except TypeError:
        raise TypeError(f"data must be the bytes of a .bt or .ot file (bytes-like), got "
                        f"{type(data).__name__}") from None


def _optional_range(name: str, value: Optional[float]) -> Optional[float]:
    if value is None:
        return None
    return check_positive(name, value)


def _sigma(model, **inputs) -> np.ndarray:
    """σ (float32) of every element from the model's inputs."""
    given = {k: v for k, v in inputs.items() if v is not None}
    return np.ascontiguousarray(_check_model(model).sigma_of(**given), np.float32)


def _check_model(model) -> NoiseModel:
    if not isinstance(model, NoiseModel):
        raise TypeError(f"model must be a NoiseModel (octofuse.sensors.noise), got {type(model).__name__}")
    return model


def _depth_sigma(model, depth: np.ndarray, depth_scale: float, fx: float, fy: float,
                 cx: float, cy: float) -> np.ndarray:
    """σ of every pixel's depth (H, W) float32, from the model's inputs."""
    z = depth.astype(np.float64) / depth_scale
    z = np.where(np.isfinite(z) & (z > 0), z, 0.0)
    radius = None
    if "pixel_radius" in _check_model(model).inputs:
        radius = pixel_radius(depth.shape[1], depth.shape[0], fx, fy, cx, cy)
    return np.ascontiguousarray(model.sigma_of(depth=z, pixel_radius=radius), np.float32)


def _optional_model(prob_hit: Optional[float], prob_miss: Optional[float]):
    hit = None if prob_hit is None else check_probability("prob_hit", prob_hit)
    miss = None if prob_miss is None else check_probability("prob_miss", prob_miss)
    return hit, miss


# -- issue 16 helpers --------------------------------------------------------------------
def _box(lo, hi):
    a, b = as_vector3(lo, "box min"), as_vector3(hi, "box max")
    if np.any(a > b):
        raise ValueError(f"box min {a.tolist()} exceeds box max {b.tolist()} on some axis")
    return a, b


def _depth(depth) -> int:
    if int(depth) != depth or not 0 <= depth <= 16:
        raise ValueError(f"depth must be an integer in 0..16 (0 or 16: the finest), got {depth}")
    return int(depth)


def _leaf_filter(which: str):
    filters = {"all": _core.LeafFilter.ALL, "occupied": _core.LeafFilter.OCCUPIED,
               "free": _core.LeafFilter.FREE}
    if which not in filters:
        raise ValueError(f"which must be one of {list(filters)}, got {which!r}")
    return filters[which]


def _same_resolution(a: OccupancyMap, b: OccupancyMap) -> None:
    if abs(a.resolution - b.resolution) > 1e-9 * max(a.resolution, b.resolution):
        raise ValueError(f"the maps have different resolutions ({a.resolution} and "
                         f"{b.resolution} m)")


def shard_levels_of(resolution: float) -> int:
    """Levels below a shard's root at ``resolution``: shards ``2**levels`` voxels, ~1 m wide
    (the unit of the parallel tree update and of distributed runs)."""
    return _core.shard_levels(float(resolution))


def _from_pickle(data, threads, model, allow_uninformative, insert_box):
    m = OccupancyMap.from_bytes(data, threads=threads, **model)
    m._allow_uninformative = allow_uninformative
    if insert_box is not None:
        m.insert_box = insert_box
    return m
