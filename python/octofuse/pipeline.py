"""One pipeline from inputs to a map: open every input with its dataloader, insert every
capture with the config's models, ranges and options, and report what was done.

``octofuse convert`` is this pipeline plus files; in Python::

    from octofuse.config import MappingConfig
    from octofuse.pipeline import build_map

    result = build_map(MappingConfig(resolution=0.05, intrinsics=[525, 525, 319.5, 239.5]),
                       ["my_recording/"])
    result.map.save("map.bt")
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np
from octofuse.captures import DepthFrame, LaserScan, PointCloud
from octofuse.config import MappingConfig
from octofuse.datasets.registry import Opened, count, open_source
from octofuse.map import InsertResult, OccupancyMap
from octofuse.sensors import DepthCamera, LaserScanner, LidarScanner


class InputError(ValueError):
    """An input that cannot be inserted; the message names the input and the frame."""


@dataclass
class MappingResult:
    map: OccupancyMap
    frames: int = 0
    hits: int = 0
    free_rays: int = 0
    no_information: int = 0
    dropped: int = 0
    seconds: float = 0.0
    #: per input one line: what read it (dataloader, sensor, frames) and every default it
    #: fell back to; then notes of the run
    notes: list = field(default_factory=list)
    dataloaders: list = field(default_factory=list)  #: the dataloader of each input

    def dataloader(self) -> Optional[str]:
        """The dataloader that read every input, or None when they differ."""
        return self.dataloaders[0] if len(set(self.dataloaders)) == 1 else None

    def totals(self) -> dict:
        return {"frames": self.frames, "hits": self.hits, "free_rays": self.free_rays,
                "no_information": self.no_information, "dropped": self.dropped}


def _sensor_model(config: MappingConfig, capture) -> dict:
    model = {}
    key = "camera_model" if isinstance(capture, DepthFrame) else \
        "laser_model" if isinstance(capture, LaserScan) else None
    kind_model = getattr(config.sensors, key) if key else None
    if isinstance(kind_model, str):  # a noise-model file: the range-dependent model
        model = {"model": config.sensors.noise_model(key)}
    elif kind_model:
        model = {"prob_hit": kind_model[0], "prob_miss": kind_model[1]}
    if config.sensors.prob_hit is not None:
        model["prob_hit"] = config.sensors.prob_hit
    if config.sensors.prob_miss is not None:
        model["prob_miss"] = config.sensors.prob_miss
    return model


def _capped(config: MappingConfig, sensor) -> float:
    cap = config.sensors.max_range
    max_range = sensor.max_range if cap is None else min(sensor.max_range, cap)
    if max_range <= sensor.min_range:
        raise ValueError(f"sensors.max_range {cap} is not above {sensor.name}'s min range "
                         f"{sensor.min_range}")
    return max_range


def depth_frame_steps(frame: DepthFrame, resolution: float, max_range: float, stride: int = 1,
                      range_mode: str = "depth", bound: Optional[float] = None) -> float:
    """The voxel steps a depth frame's insertion takes, estimated: the summed length of the
    rays of its pixels with information (every ``stride``-th), each cut at ``max_range``
    (of the depth or of the ray, by ``range_mode``), over ``resolution``.

    With ``bound``, a cheap upper estimate (every pixel's ray as long as the longest) is
    returned when it is within the bound, the summed rays only when it is not."""
    cam = frame.camera
    height, width = np.shape(frame.depth)
    pixels = -(-height // stride) * -(-width // stride)
    # the longest ray per unit of depth: at the image's corner farthest from (cx, cy)
    du = max(cam.cx + 0.5, width - 0.5 - cam.cx) / cam.fx
    dv = max(cam.cy + 0.5, height - 0.5 - cam.cy) / cam.fy
    longest = max_range if range_mode == "ray" else max_range * math.sqrt(1 + du * du + dv * dv)
    upper = pixels * longest / resolution
    if bound is not None and upper <= bound:
        return upper
    depth = np.asarray(frame.depth)[::stride, ::stride]
    z = depth / cam.depth_scale if depth.dtype.kind in "iu" else depth.astype(np.float64)
    u = (np.arange(0, width, stride) - cam.cx) / cam.fx
    v = (np.arange(0, height, stride) - cam.cy) / cam.fy
    per_depth = np.sqrt(1 + u[None, :] ** 2 + v[:, None] ** 2)  # ray length per metre of z
    with np.errstate(invalid="ignore"):
        if range_mode == "ray":
            ray = z * per_depth
            length = np.where(ray >= cam.min_range, np.minimum(ray, max_range), 0.0)
        else:
            length = np.where(z >= cam.min_range, np.minimum(z, max_range) * per_depth, 0.0)
    length = np.where(np.isfinite(length) & (z > 0), length, 0.0)
    return float(length.sum()) / resolution


def _check_frame_work(config: MappingConfig, frame: DepthFrame, max_range: float) -> None:
    resolution, limit = config.map.resolution, config.insertion.max_frame_steps
    steps = depth_frame_steps(frame, resolution, max_range, config.insertion.stride,
                              config.sensors.range_mode, bound=limit)
    if steps > limit:
        cam = frame.camera
        raise ValueError(f"~{steps:.2g} voxel steps (rays over resolution {resolution:g}), "
                         f"above insertion.max_frame_steps {limit:.2g}: check the intrinsics "
                         f"(fx {cam.fx:g}, fy {cam.fy:g}), or take a pixel stride, a shorter "
                         "max range or a coarser resolution")


def insert_capture(m: OccupancyMap, capture, config: MappingConfig) -> InsertResult:
    """Inserts one capture with the config's models, ranges and options. A depth frame
    whose insertion would take more than the config's ``insertion.max_frame_steps`` voxel steps
    (:func:`depth_frame_steps`) is refused (ValueError) before any work is done."""
    model = _sensor_model(config, capture)
    if isinstance(capture, DepthFrame):
        max_range = _capped(config, capture.camera)
        _check_frame_work(config, capture, max_range)
        insertion = config.insertion
        return capture.insert_into(m, max_range=max_range,
                                   stride=insertion.stride, discretize=insertion.discretize,
                                   method=insertion.method, range_mode=config.sensors.range_mode,
                                   **model)
    if isinstance(capture, LaserScan):
        # a LiDAR's range image takes the insertion method too (a 2D scan is always traced)
        method = {"method": config.insertion.method} if isinstance(capture.scanner,
                                                                   LidarScanner) else {}
        return capture.insert_into(m, max_range=_capped(config, capture.scanner), **method,
                                   **model)
    if isinstance(capture, PointCloud):
        caps = [r for r in (capture.max_range, config.sensors.max_range) if r is not None]
        return capture.insert_into(m, max_range=min(caps) if caps else None,
                                   discretize=config.insertion.discretize, **model)
    raise TypeError(f"not a capture: {type(capture).__name__}")


def open_inputs(config: MappingConfig, inputs: Sequence[str]) -> list:
    """(name, :class:`~octofuse.datasets.registry.Opened`) of every input, opened by its
    dataloader."""
    options = config.dataloader_options()
    return [(str(name), open_source(name, config.input.dataloader, **options)) for name in inputs]


def describe_sensor(sensor) -> str:
    """A camera's, laser scanner's or LiDAR's name and the figures that shape its map."""
    if isinstance(sensor, DepthCamera):
        return (f"camera {sensor.name} ({sensor.width}x{sensor.height}, fx {sensor.fx:g} "
                f"fy {sensor.fy:g} cx {sensor.cx:g} cy {sensor.cy:g}, "
                f"{sensor.min_range:g}-{sensor.max_range:g} m, {sensor.depth_scale:g} "
                "units per metre)")
    if isinstance(sensor, LaserScanner):
        return (f"scanner {sensor.name} ({sensor.min_range:g}-{sensor.max_range:g} m"
                f"{_no_return(sensor)})")
    if isinstance(sensor, LidarScanner):
        top, bottom = (math.degrees(e) for e in (sensor.elevations[0], sensor.elevations[-1]))
        start = math.degrees(sensor.azimuth_start)
        return (f"LiDAR {sensor.name} ({sensor.rings} rings x {sensor.columns} columns, "
                f"elevations {top:.4g}° to {bottom:.4g}°, "
                + (f"column 0 at azimuth {start:.4g}°, " if start else "")
                + f"{sensor.min_range:g}-{sensor.max_range:g} m{_no_return(sensor)})")
    return str(sensor)


def _no_return(scanner) -> str:
    """A scanner's no-return codes as describe_sensor says them ("" without codes)."""
    codes = "/".join(f"{c:g}" for c in scanner.no_return_codes)
    return (f", no return at {codes} m and {scanner.no_return_tolerance:g} m below"
            if codes else "")


def describe_captures(captures) -> str:
    """What an input's captures come from: the source's camera or scanner, else the
    sensors of the captures it holds (files of captures), else the topics it reads (bags),
    else its kind."""
    for attr in ("camera", "scanner"):
        sensor = getattr(captures, attr, None)
        if isinstance(sensor, (DepthCamera, LaserScanner, LidarScanner)):
            return describe_sensor(sensor)
    if isinstance(captures, (list, tuple)):
        seen: dict = {}
        for c in captures:
            sensor = getattr(c, "camera", None) or getattr(c, "scanner", None)
            key = describe_sensor(sensor) if sensor is not None else "point cloud"
            seen.setdefault(key, None)
        return " + ".join(seen) or "no captures"
    topics = [f"{kind} {getattr(captures, f'{kind}_topic')}"  # a bag: the topics it reads
              for kind in ("depth", "scan", "cloud") if getattr(captures, f"{kind}_topic", None)]
    return "topics " + ", ".join(topics) if topics else type(captures).__name__


def survey(name: str, opened: Opened) -> dict:
    """What :func:`input_line` says of an opened input, but the frames inserted."""
    return {"dataloader": opened.dataloader,
            "read": opened.path.name if opened.path != Path(name) else None,
            "total": count(opened.captures), "sensor": describe_captures(opened.captures),
            "notes": [*opened.notes, *getattr(opened.captures, "notes", [])]}


def input_line(name: str, inserted: int, dataloader: str, read: Optional[str],
               total: Optional[int], sensor: str, notes: Sequence[str]) -> str:
    """The one line that says how an input was read: its dataloader (and the file it read,
    for a folder of one file), the frames inserted, the sensor, and every default the
    dataloader fell back to (``notes``)."""
    frames = f"{inserted} frame(s)" if total is None or total == inserted else \
        f"{inserted} of {total} frame(s)"
    what = f" ({read})" if read else ""
    return "; ".join([f"{name}: read by {dataloader}{what}: {frames}, {sensor}", *notes])


def frame_total(config: MappingConfig, sources: list) -> Optional[int]:
    """How many frames the run will insert, when the sources know their lengths."""
    counts = [count(s.captures) for _, s in sources]
    if any(c is None for c in counts):
        return None
    every, limit = config.input.every, config.input.limit
    total = -(-sum(counts) // every)
    return min(total, limit) if limit else total


def build_map(config: MappingConfig, inputs: Optional[Sequence[str]] = None,
              sources: Optional[list] = None,
              on_frame: Optional[Callable[[str], None]] = None,
              on_capture: Optional[Callable[[str, object, OccupancyMap], None]] = None
              ) -> MappingResult:
    """Builds one map from ``inputs`` (default: the config's) by the config.

    ``sources`` (from :func:`open_inputs`) may be given instead, ``on_frame(input name)`` is
    called after each inserted frame, ``on_capture(input, capture, map)`` too, with the
    capture and the map it was inserted into (e.g. :class:`octofuse.viewer.recording.RunLog`).
    Bad frames raise InputError naming input and frame.
    """
    if sources is None:
        sources = open_inputs(config, config.input.inputs if inputs is None else inputs)
    m = OccupancyMap(config.map.resolution, threads=config.insertion.threads,
                     color=config.map.color, stamped=config.map.decay is not None,
                     **config.map_model())
    result = MappingResult(m)
    if m.stamped:
        m.auto_decay = config.map.decay
        unstamped = 0
    result.dataloaders = [opened.dataloader for _, opened in sources]
    inserted = [0] * len(sources)
    start = time.perf_counter()
    frame_index = 0
    for source, (name, opened) in enumerate(sources):
        for capture in opened.captures:
            frame_index += 1
            if (frame_index - 1) % config.input.every:
                continue
            if config.input.limit and result.frames >= config.input.limit:
                break
            if m.stamped:
                # the capture's own time (whole seconds, as OcTreeStamped keeps them), else
                # its place in the run, one second apart
                stamp = getattr(capture, "timestamp", None)
                if stamp is None or not 0 <= stamp < 2 ** 32:
                    unstamped += 1
                    stamp = frame_index
                m.time = stamp
            try:
                r = insert_capture(m, capture, config)
            except ValueError as e:
                raise InputError(f"{name}: frame {frame_index}: {e}") from None
            result.frames += 1
            inserted[source] += 1
            result.hits += r.hits
            result.free_rays += r.free_rays
            result.no_information += r.no_information
            result.dropped += r.dropped
            if on_capture is not None:
                on_capture(name, capture, m)
            if on_frame is not None:
                on_frame(Path(name).name)
    result.seconds = time.perf_counter() - start
    result.notes = [input_line(name, n, **survey(name, opened))
                    for (name, opened), n in zip(sources, inserted)]
    if m.stamped and unstamped:
        result.notes.append(f"decay: {unstamped} frame(s) without a timestamp stamped by their "
                            "number in the run (1 s apart)")
    return result
