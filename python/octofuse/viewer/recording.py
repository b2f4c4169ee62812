"""Maps, runs and experiments logged for the Rerun viewer (``[viz]`` extra: rerun-sdk).

The functions a notebook uses are re-exported by :mod:`octofuse.viewer`::

    import rerun as rr
    from octofuse import viewer

    rr.init("octofuse", spawn=True)          # or rr.save("map.rrd"), rr.notebook_show()
    viewer.log_map(m)                        # map/occupied: one box per occupied leaf
    viewer.log_grid(grid2d.project(m, 0.05, 2.0))
    viewer.log_poses(poses)                  # trajectory: path and axes of each pose

Each takes ``recording=`` (a ``rerun.RecordingStream``; default rerun's global one). The
world is z up, metres. What ``octofuse view --rerun``, ``convert --rerun`` and
``demo --rerun`` log is documented with :func:`log_view`, :class:`RunLog` and
:func:`log_experiment`.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Callable, Optional, TypeVar

import numpy as np

from octofuse._support.extras import require
from octofuse.map import OccupancyMap

#: At most this many snapshots of the growing map in a run's recording (and the last).
MAP_SNAPSHOTS = 20
#: Depth images wider than this are logged at every k-th pixel (k the smallest that fits).
LOG_DEPTH_WIDTH = 320
#: Clouds with more points than this are logged at every k-th point.
LOG_CLOUD_POINTS = 100_000
#: The timeline of a run: the number (from 1) of the inserted frame.
FRAME_TIMELINE = "frame"
#: Where a frustum's image plane is drawn, metres in front of the camera.
FRUSTUM_DEPTH = 0.5

_FREE_RGBA = (158, 202, 242, 60)
_AXIS_RGB = ((230, 40, 40), (40, 180, 40), (40, 90, 230))
T = TypeVar("T")


def _rr():
    return require("rerun", "Rerun logging")


def _entity(*parts: str) -> str:
    return "/".join(p.strip("/") for p in parts if p.strip("/"))


def height_rgb(z, z_range) -> np.ndarray:
    """Viridis colours (N, 3) uint8 of heights ``z`` over ``z_range`` (as the pictures)."""
    from octofuse.viewer import height_colours

    return np.round(height_colours(z, *z_range) * 255).astype(np.uint8)


def robust_z_range(z) -> tuple:
    """The heights colours span: :func:`octofuse.viewer.robust_range` of ``z`` (a few
    stray voxels far up or down do not wash the colours out)."""
    from octofuse.viewer import robust_range

    return robust_range(np.asarray(z, float))


def write_recording(path: str | os.PathLike, log: Callable[["object"], T],
                    application_id: str = "octofuse", blueprint=None) -> T:
    """Writes a recording to ``path`` (.rrd) atomically: ``log(recording)`` logs into it,
    and the file appears complete when it returns (nothing is left if it raises). Returns
    what ``log`` returns."""
    from octofuse._support.files import write_atomic

    rr = _rr()
    p = Path(path)
    if p.suffix.lower() != ".rrd":
        raise ValueError(f"{p}: Rerun recordings are written as .rrd")
    out = {}

    def write(tmp: Path) -> None:
        rec = rr.RecordingStream(application_id)
        rec.save(tmp, default_blueprint=blueprint)
        try:
            _set_up(rec)
            out["value"] = log(rec)
            rec.flush()
        finally:  # the file closed before it is renamed, or removed on a failure
            rec.disconnect()

    write_atomic(p, write)
    return out["value"]


def spawn_viewer(application_id: str = "octofuse"):
    """A recording sent to a Rerun viewer spawned for it (needs a display)."""
    from octofuse.viewer import has_display

    rr = _rr()
    if not has_display():
        raise ValueError("no display to open the Rerun viewer on (DISPLAY is not set): "
                         "write a recording with --rerun FILE.rrd instead")
    rec = rr.RecordingStream(application_id)
    rec.spawn()
    _set_up(rec)
    return rec


def _set_up(rec) -> None:
    rr = _rr()
    rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)


def _log(recording, entity: str, archetype, static: bool = False) -> None:
    rr = _rr()
    if recording is None:
        rr.log(entity, archetype, static=static)
    else:
        recording.log(entity, archetype, static=static)


# -- maps, grids, poses ---------------------------------------------------------------------
def log_map(m: OccupancyMap, entity: str = "map", free: bool = False, colors: str = "auto",
            z_range: Optional[tuple] = None, recording=None, static: bool = True) -> dict:
    """Logs a map: ``ENTITY/occupied`` one box per occupied leaf (pruned leaves at their own
    size), coloured by height (viridis over ``z_range``, default :func:`robust_z_range` of
    the occupied voxels) or by the map's colours; with ``free``, ``ENTITY/free`` one
    translucent box per free leaf. ``colors``: "auto" (the map's own in a colour map, else
    height), "height" or "map". ``static=False`` logs at the recording's current time (a
    growing map). Returns the counts logged: ``{"occupied": N, "free": M}``."""
    rr = _rr()
    if colors not in ("auto", "height", "map"):
        raise ValueError(f"colors must be auto, height or map, got {colors!r}")
    if colors == "map" and not m.color:
        raise ValueError("colors='map' needs a colour map (a ColorOcTree .ot)")
    if m.color and colors != "height":
        centers, sizes, rgb = m.colored_voxels("occupied")
    else:
        centers, sizes, _ = m.leaves("occupied")
        z = centers[:, 2] if len(centers) else np.zeros(1)
        rgb = height_rgb(centers[:, 2], z_range or robust_z_range(z))
    half = np.repeat(sizes[:, None] / 2, 3, axis=1)
    _log(recording, _entity(entity, "occupied"),
         rr.Boxes3D(centers=centers, half_sizes=half, colors=rgb,
                    fill_mode=rr.components.FillMode.Solid), static)
    counts = {"occupied": len(centers)}
    if free:
        fc, fs, _ = m.leaves("free")
        _log(recording, _entity(entity, "free"),
             rr.Boxes3D(centers=fc, half_sizes=np.repeat(fs[:, None] / 2, 3, axis=1),
                        colors=_FREE_RGBA, fill_mode=rr.components.FillMode.Solid), static)
        counts["free"] = len(fc)
    return counts


def log_grid(grid, entity: str = "map/grid2d", z: float = 0.0, recording=None,
             static: bool = True) -> None:
    """Logs a 2D :class:`~octofuse.grid2d.Grid` (a projection) as a grid map lying at height
    ``z``: ROS occupancy values (0 free, 100 occupied, unknown -1), drawn with RViz's
    colours, cell (0, 0) at the grid's origin."""
    from octofuse.grid2d import FREE, OCCUPIED

    rr = _rr()
    if grid.state.ndim != 2:
        raise ValueError(f"grid {grid.name!r} is {grid.state.ndim}D; a grid map is 2D")
    values = np.full(grid.state.shape, 255, np.uint8)  # -1 as a byte: unknown
    values[grid.state == FREE] = 0
    values[grid.state == OCCUPIED] = 100
    rows = np.ascontiguousarray(values.T)  # row j: cells of y index j
    _log(recording, entity, rr.GridMap(
        data=rows.tobytes(), cell_size=float(grid.resolution),
        format=rr.components.ImageFormat(width=rows.shape[1], height=rows.shape[0],
                                         color_model="L", channel_datatype="U8"),
        translation=[float(grid.origin[0]), float(grid.origin[1]), float(z)],
        colormap=rr.components.Colormap.RvizMap), static)


def log_poses(poses, entity: str = "trajectory", axis_length: float = 0.15, recording=None,
              static: bool = True) -> int:
    """Logs world-from-sensor poses (P, 4, 4): ``ENTITY/path`` the line through their
    positions, ``ENTITY/axes`` each pose's x, y, z axes (red, green, blue) ``axis_length``
    long. Returns P."""
    rr = _rr()
    p = np.asarray(poses, float).reshape(-1, 4, 4)
    if len(p) == 0:
        return 0
    if len(p) > 1:
        _log(recording, _entity(entity, "path"),
             rr.LineStrips3D([p[:, :3, 3]], colors=[(60, 60, 60)], radii=[-1.5]), static)
    origins = np.repeat(p[:, :3, 3], 3, axis=0)
    vectors = p[:, :3, :3].transpose(0, 2, 1).reshape(-1, 3) * axis_length  # R's columns
    _log(recording, _entity(entity, "axes"),
         rr.Arrows3D(origins=origins, vectors=vectors, colors=np.tile(_AXIS_RGB, (len(p), 1))),
         static)
    return len(p)


def axis_length_for(m: OccupancyMap) -> float:
    """Pose axes 4 % of the map's largest extent (at least a voxel)."""
    b = m.bounds
    return m.resolution if b is None else max(m.resolution, 0.04 * float((b[1] - b[0]).max()))


# -- octofuse view --rerun ---------------------------------------------------------------
#: The band ``view --rerun`` projects (``octofuse project``'s defaults).
VIEW_BAND = (0.05, 2.0)
#: The most voxels the projection of ``view --rerun`` samples before it works on a
#: coarser copy of the map (each halving of the resolution divides the samples by 4).
VIEW_PROJECTION_SAMPLES = 4_000_000


def projection_for_view(m: OccupancyMap, band=VIEW_BAND):
    """The map projected over ``band`` for a view: :func:`octofuse.grid2d.project` of the map,
    or of its :meth:`~OccupancyMap.coarsen`-ed copy at 2, 4, ... times the resolution when
    the band at full resolution would sample more than VIEW_PROJECTION_SAMPLES voxels.
    Returns the grid, or None with the reason when the band holds no known voxel."""
    from octofuse.grid2d import UNKNOWN, project

    b = m.bounds
    if b is None:
        return None, "the map is empty"
    source, res = m, m.resolution
    layers = max(1, round((band[1] - band[0]) / res))
    columns = float(np.prod(np.ceil((b[1][:2] - b[0][:2]) / res) + 1))
    k = 0
    while columns * layers > VIEW_PROJECTION_SAMPLES and k < 15:
        k += 1
        columns, layers = columns / 4, max(1, layers / 2)
    if k:
        source = m.coarsen(res * 2 ** k)
    try:
        grid = project(source, band[0], band[1], name="grid2d")
    except ValueError as e:
        return None, str(e)
    if not (grid.state != UNKNOWN).any():
        return None, grid.warnings[0] if grid.warnings else "the band holds no known voxel"
    return grid, None


def log_view(m: OccupancyMap, recording, free: bool = False, colors: str = "auto",
             poses=None, band=VIEW_BAND) -> dict:
    """What ``octofuse view --rerun`` logs: the map (:func:`log_map` at ``map``), its
    projection over ``band`` (``map/grid2d``, lying at the band's bottom, see
    :func:`projection_for_view`) and the poses (``trajectory``). Returns the counts and
    notes (``{"occupied", "free", "grid_cells", "poses", "notes"}``)."""
    out = log_map(m, "map", free=free, colors=colors, recording=recording)
    out["notes"] = []
    grid, why = projection_for_view(m, band)
    if grid is None:
        out["notes"].append(f"no 2D projection logged: {why}")
        out["grid_cells"] = 0
    else:
        log_grid(grid, "map/grid2d", z=band[0], recording=recording)
        out["grid_cells"] = int(grid.state.size)
        if grid.resolution != m.resolution:
            out["notes"].append(f"the 2D projection is of the map coarsened to "
                                f"{grid.resolution:g} m (a large map)")
    out["poses"] = 0 if poses is None else log_poses(poses, axis_length=axis_length_for(m),
                                                     recording=recording)
    return out


# -- octofuse convert --rerun ------------------------------------------------------------
def snapshot_every(total_frames: Optional[int], snapshots: int = MAP_SNAPSHOTS) -> Optional[int]:
    """N of the rule: the map is logged after frames 1, 1 + N, 1 + 2N, ... and after the
    last, N = ceil(F / snapshots) for a run of F frames (at most ``snapshots`` + 1 maps);
    None when F is not known (then after frames 1, 2, 4, 8, ...: log2 F + 2 maps)."""
    if total_frames is None:
        return None
    return max(1, math.ceil(total_frames / snapshots))


class RunLog:
    """Logs a mapping run into ``recording`` as it goes, on the timeline ``frame`` (the
    inserted frame's number, from 1); use it as :func:`octofuse.pipeline.build_map`'s
    ``on_capture`` and call :meth:`finish` with the map at the end.

    Per input (``sensors/NAME``, NAME the input's file or folder name) and frame:

    - a depth frame: ``camera`` the camera's pose (Transform3D) and frustum (Pinhole,
      image plane FRUSTUM_DEPTH in front), ``camera/depth`` its depth image (at most
      LOG_DEPTH_WIDTH pixels wide: every k-th pixel of wider images);
    - a laser scan: ``laser`` its pose, ``laser/scan`` line strips through the returns'
      end points (broken where beams have no return);
    - a cloud: ``cloud`` its points (world frame, with their colours; at most
      LOG_CLOUD_POINTS: every k-th point of larger clouds) and ``origin`` its origin;

    ``map/occupied`` the map after the frames of :func:`snapshot_every` and the last; at
    :meth:`finish`, ``sensors/NAME/trajectory`` each input's sensor poses (static).
    """

    def __init__(self, recording, total_frames: Optional[int] = None,
                 snapshots: int = MAP_SNAPSHOTS) -> None:
        self.recording = recording
        self.every = snapshot_every(total_frames, snapshots)
        self.frames = 0
        self.snapshots: list[int] = []  # frames after which the map was logged
        self._last_snapshot = 0
        self._poses: dict[str, list] = {}
        self._names: dict[str, str] = {}
        self._cameras: dict[str, object] = {}

    def _name(self, input_name: str) -> str:
        if input_name not in self._names:
            rr = _rr()
            base = rr.escape_entity_path_part(Path(input_name).name or "input")
            name, i = base, 2
            while name in self._names.values():
                name, i = f"{base}_{i}", i + 1
            self._names[input_name] = name
        return self._names[input_name]

    def _due(self) -> bool:
        n = self.frames
        if self.every is None:
            return n & (n - 1) == 0  # a power of two
        return (n - 1) % self.every == 0

    def __call__(self, input_name: str, capture, m: OccupancyMap) -> None:
        from octofuse.captures import DepthFrame, LaserScan, PointCloud

        rr = _rr()
        self.frames += 1
        rec = self.recording
        rec.set_time(FRAME_TIMELINE, sequence=self.frames)
        base = _entity("sensors", self._name(input_name))
        if isinstance(capture, DepthFrame):
            pose = np.asarray(capture.pose, float)
            self._log_camera(_entity(base, "camera"), capture)
        elif isinstance(capture, LaserScan):
            pose = np.asarray(capture.pose, float)
            rec.log(_entity(base, "laser"), _transform(pose))
            rec.log(_entity(base, "laser", "scan"),
                    rr.LineStrips3D(scan_strips(capture), colors=[(230, 97, 1)], radii=[-1.5]))
        elif isinstance(capture, PointCloud):
            pose = np.eye(4)
            pose[:3, 3] = capture.origin
            pts = np.asarray(capture.points, float)
            step = max(1, math.ceil(len(pts) / LOG_CLOUD_POINTS))
            colors = None if capture.colors is None else np.asarray(capture.colors)[::step]
            rec.log(_entity(base, "cloud"), rr.Points3D(pts[::step], colors=colors,
                                                        radii=[-1.0]))
            rec.log(_entity(base, "origin"), rr.Points3D([capture.origin], radii=[-4.0],
                                                         colors=[(0, 0, 0)]))
        else:
            raise TypeError(f"not a capture: {type(capture).__name__}")
        self._poses.setdefault(base, []).append(pose)
        if self._due():
            self._snapshot(m)

    def _log_camera(self, entity: str, frame) -> None:
        rr = _rr()
        rec = self.recording
        cam = frame.camera
        depth = np.asarray(frame.depth)
        k = max(1, math.ceil(depth.shape[1] / LOG_DEPTH_WIDTH))
        small = depth[::k, ::k]
        rec.log(entity, _transform(np.asarray(frame.pose, float)))
        if self._cameras.get(entity) != (cam, k):  # intrinsics: logged when they change
            self._cameras[entity] = (cam, k)
            rec.log(entity, rr.Pinhole(focal_length=[cam.fx / k, cam.fy / k],
                                       principal_point=[cam.cx / k, cam.cy / k],
                                       width=small.shape[1], height=small.shape[0],
                                       camera_xyz=rr.ViewCoordinates.RDF,
                                       image_plane_distance=FRUSTUM_DEPTH))
        if depth.dtype.kind == "f":  # metres
            image = np.where(np.isfinite(small), small, 0).astype(np.float32)
            meter = 1.0
        else:  # sensor units, depth_scale per metre
            image, meter = np.ascontiguousarray(small), float(cam.depth_scale)
        rec.log(_entity(entity, "depth"), rr.DepthImage(image, meter=meter))

    def _snapshot(self, m: OccupancyMap) -> None:
        self.recording.set_time(FRAME_TIMELINE, sequence=self.frames)
        log_map(m, "map", recording=self.recording, static=False)
        self.snapshots.append(self.frames)
        self._last_snapshot = self.frames

    def finish(self, m: OccupancyMap) -> None:
        """Logs the final map (after the last frame, if not yet) and each input's path."""
        if self.frames and self._last_snapshot != self.frames:
            self._snapshot(m)
        length = axis_length_for(m)
        for base, poses in self._poses.items():
            log_poses(np.stack(poses), _entity(base, "trajectory"), length,
                      recording=self.recording)


def _transform(pose: np.ndarray):
    rr = _rr()
    return rr.Transform3D(translation=pose[:3, 3], mat3x3=pose[:3, :3])


def scan_strips(scan) -> list:
    """A scan's returns as line strips in the laser frame (z = 0): consecutive beams with a
    return joined, a strip broken at every beam without one."""
    scanner = scan.scanner
    r = scanner.no_return(np.asarray(scan.ranges, float))  # no-return codes as +inf
    ok = np.isfinite(r) & (r >= scanner.min_range) & (r < scanner.max_range)
    a = scanner.angles
    pts = np.column_stack([r * np.cos(a), r * np.sin(a), np.zeros_like(r)])
    # runs of beams with a return: [start, end) pairs from the steps of the mask
    steps = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(np.int8), [0]])))
    strips = [pts[[s0, s0]] if s1 - s0 == 1 else pts[s0:s1]
              for s0, s1 in zip(steps[::2], steps[1::2])]
    return strips


# -- octofuse demo --rerun ---------------------------------------------------------------
def fov_outline(sensor, pose: np.ndarray, segments: int = 48) -> np.ndarray:
    """The closed outline (K, 3) of a sensor's horizontal field of view, from min to max
    range, in the horizontal plane of its position (as the slice figure's wedges)."""
    from octofuse.sensors import horizontal_fov_span

    a0, a1 = np.radians(horizontal_fov_span(sensor, pose))
    t = np.linspace(a0, a1, segments)
    o = np.asarray(pose, float)[:3, 3]
    ring = np.column_stack([np.cos(t), np.sin(t), np.zeros_like(t)])
    outer = o + sensor.max_range * ring
    inner = o + sensor.min_range * ring[::-1]
    return np.concatenate([outer, inner, outer[:1]])


def experiment_blueprint(names):
    """The viewer's layout for :func:`log_experiment`: one 3D view per map side by side
    (each with the rig), the scores below."""
    rr = _rr()
    rrb = rr.blueprint
    views = [rrb.Spatial3DView(name=n, origin="/", contents=[f"/{n}/**", "/rig/**"])
             for n in names]
    return rrb.Blueprint(rrb.Vertical(rrb.Horizontal(*views),
                                      rrb.TextDocumentView(origin="/scores", name="scores"),
                                      row_shares=[3, 1]), collapse_panels=True)


def log_experiment(exp, recording) -> dict:
    """What ``octofuse demo --rerun`` logs of a :class:`~octofuse.eval.experiments.
    FusionExperiment`: each map at ``NAME/map`` (camera, laser, fused; one height scale),
    ``rig/SENSOR/fov`` the horizontal field of view of every sensor at every body pose,
    ``rig/trajectory`` the body poses, ``scores`` the comparison table (Markdown). Returns
    the counts of occupied boxes per map."""
    from octofuse.sensors import DepthCamera

    rr = _rr()
    z = np.concatenate([m.leaves("occupied")[0][:, 2] for m in exp.maps.values()])
    z_range = robust_z_range(z if len(z) else np.zeros(1))
    counts = {name: log_map(m, _entity(name, "map"), z_range=z_range,
                            recording=recording)["occupied"] for name, m in exp.maps.items()}
    bodies = np.asarray(exp.body_poses, float).reshape(-1, 4, 4)
    colours = {"camera": (123, 50, 148), "laser": (230, 97, 1)}
    for name, sensor in exp.rig.sensors.items():
        outlines = [fov_outline(sensor, exp.rig.pose_of(name, b)) for b in bodies]
        kind = "camera" if isinstance(sensor, DepthCamera) else "laser"
        recording.log(_entity("rig", name, "fov"),
                      rr.LineStrips3D(outlines, colors=[colours[kind]], radii=[-1.0]),
                      static=True)
    first = next(iter(exp.maps.values()))
    log_poses(bodies, "rig/trajectory", axis_length_for(first), recording=recording)
    recording.log("scores", rr.TextDocument("```\n" + exp.report.table() + "\n```",
                                            media_type=rr.MediaType.MARKDOWN), static=True)
    return counts
