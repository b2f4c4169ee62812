"""How a map is made: one :class:`MappingConfig` (resolution, the map's and the sensors'
models, ranges, the insertion options, the dataloader and its options, the inputs), read
from and written to YAML. ``octofuse convert`` writes the effective config beside every
map (``OUT.bt.yaml``), so a map says how it was made and ``octofuse convert --config
OUT.bt.yaml -o again.bt`` rebuilds it.

Every key is also a ``convert`` flag (``max_range`` is ``--max-range``); flags win over the
file. Unknown keys are errors naming the key.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

from octofuse.io.files import write_atomic
from octofuse.map import DEPTH_METHODS, OCTOMAP_MODEL, RANGE_MODES

CONFIG_VERSION = 1


@dataclass
class MappingConfig:
    """Everything ``octofuse convert`` needs to build a map (None: the sensor's own value)."""

    # the map: OctoMap's binary Bayes filter
    resolution: float = 0.05
    clamp_min: float = OCTOMAP_MODEL["clamp_min"]
    clamp_max: float = OCTOMAP_MODEL["clamp_max"]
    occupancy_threshold: float = OCTOMAP_MODEL["occupancy_threshold"]
    allow_uninformative_model: bool = False  # accept models that cannot mark anything
    color: bool = False  # a colour map (ColorOcTree): colours of RGB-D frames and PLY clouds
    decay: Optional[float] = None  # seconds: a stamped map (OcTreeStamped), auto_decay this
    # inverse sensor models (probabilities): every sensor, then per kind
    prob_hit: Optional[float] = None
    prob_miss: Optional[float] = None
    camera_model: Optional[list] = None  # [hit, miss] of depth cameras, or a noise-model .json
    laser_model: Optional[list] = None  # [hit, miss] of laser scanners, or a noise-model .json
    # ranges and insertion
    max_range: Optional[float] = None  # caps every sensor's max range, metres
    range_mode: str = "depth"  # depth cameras' ranges: "depth" (z) or "ray" (Euclidean)
    depth_method: str = "exact"
    discretize: bool = False
    pixel_stride: int = 1
    every: int = 1
    limit: Optional[int] = None
    threads: int = 0
    # the dataloader and its options
    dataloader: Optional[str] = None  # None: recognised from each input
    camera: Optional[str] = None  # a camera preset for depth layouts
    intrinsics: Optional[list] = None  # [fx, fy, cx, cy]
    depth_scale: Optional[float] = None
    laser: Optional[str] = None  # a laser preset for logs (max range, codes, mount)
    laser_pose: Optional[list] = None  # [x, y, z, roll, pitch, yaw] of the laser on the robot
    origin: Optional[list] = None  # sensor origin of .ply clouds
    depth_topic: Optional[str] = None
    camera_info_topic: Optional[str] = None
    scan_topic: Optional[str] = None
    cloud_topic: Optional[str] = None
    pose_topic: Optional[str] = None
    fixed_frame: Optional[str] = None
    inputs: list = field(default_factory=list)

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """ValueError naming the first bad key."""
        def number(key, lo=None, hi=None, open_lo=True, open_hi=True, optional=False):
            v = getattr(self, key)
            if v is None and optional:
                return
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{key} must be a finite number, got {v!r}")
            if lo is not None and (v <= lo if open_lo else v < lo):
                raise ValueError(f"{key} must be {'>' if open_lo else '>='} {lo}, got {v}")
            if hi is not None and (v >= hi if open_hi else v > hi):
                raise ValueError(f"{key} must be {'<' if open_hi else '<='} {hi}, got {v}")

        number("resolution", 0)
        for key in ("clamp_min", "clamp_max", "occupancy_threshold"):
            number(key, 0, 1)
        for key in ("prob_hit", "prob_miss"):
            number(key, 0, 1, optional=True)
        number("max_range", 0, optional=True)
        number("depth_scale", 0, optional=True)
        number("decay", 0, 2.0 ** 32, open_lo=False, optional=True)
        if self.color and self.decay is not None:
            raise ValueError("color and decay exclude each other: OctoMap has no tree type "
                             "with colours and time stamps")
        for key, size in (("camera_model", 2), ("laser_model", 2), ("intrinsics", 4),
                          ("laser_pose", 6), ("origin", 3)):
            v = getattr(self, key)
            if v is None:
                continue
            if key.endswith("_model") and isinstance(v, str):
                self.noise_model(key)  # a noise-model file (the range-dependent model)
                continue
            if not isinstance(v, (list, tuple)) or len(v) != size or not all(
                    isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                    for x in v):
                raise ValueError(f"{key} must be {size} finite numbers, got {v!r}")
            setattr(self, key, [float(x) for x in v])
            if key.endswith("_model") and not all(0 < x < 1 for x in getattr(self, key)):
                raise ValueError(f"{key} must be probabilities in (0, 1), got {v}")
        for key, lo in (("pixel_stride", 1), ("every", 1), ("threads", 0)):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ValueError(f"{key} must be a whole number >= {lo}, got {v!r}")
        if self.limit is not None and (isinstance(self.limit, bool)
                                       or not isinstance(self.limit, int) or self.limit < 1):
            raise ValueError(f"limit must be a whole number >= 1, got {self.limit!r}")
        if self.range_mode not in RANGE_MODES:
            raise ValueError(f"range_mode must be one of {RANGE_MODES}, got {self.range_mode!r}")
        if self.depth_method not in DEPTH_METHODS:
            raise ValueError(f"depth_method must be one of {DEPTH_METHODS}, got "
                             f"{self.depth_method!r}")
        if not isinstance(self.allow_uninformative_model, bool):
            raise ValueError("allow_uninformative_model must be true or false, got "
                             f"{self.allow_uninformative_model!r}")
        if not isinstance(self.color, bool):
            raise ValueError(f"color must be true or false, got {self.color!r}")
        if not isinstance(self.discretize, bool):
            raise ValueError(f"discretize must be true or false, got {self.discretize!r}")
        for key in ("dataloader", "camera", "laser", "depth_topic", "camera_info_topic",
                    "scan_topic", "cloud_topic", "pose_topic", "fixed_frame"):
            v = getattr(self, key)
            if v is not None and not isinstance(v, str):
                raise ValueError(f"{key} must be a name, got {v!r}")
        from octofuse.sensors import camera_preset, laser_preset

        for key, lookup in (("camera", camera_preset), ("laser", laser_preset)):
            if getattr(self, key) is not None:
                lookup(getattr(self, key))  # names the known presets when it is none
        if not isinstance(self.inputs, list) or not all(isinstance(i, str) for i in self.inputs):
            raise ValueError(f"inputs must be a list of paths, got {self.inputs!r}")

    # -- the parts -------------------------------------------------------------------------
    def noise_model(self, key: str):
        """The NoiseModel of ``camera_model``/``laser_model`` when it names a .json file
        (read once), else None; ValueError naming the key if the file is not one."""
        from octofuse.noise import NoiseModel

        v = getattr(self, key)
        if not isinstance(v, str):
            return None
        cache = self.__dict__.setdefault("_noise_models", {})
        if v not in cache:
            if not v.lower().endswith(".json"):
                raise ValueError(f"{key} must be [hit, miss] or a noise-model .json, got {v!r}")
            try:
                cache[v] = NoiseModel.load(v)
            except (OSError, ValueError) as e:
                raise ValueError(f"{key}: {e}") from None
        return cache[v]

    def map_model(self) -> dict:
        """Keyword arguments of :class:`~octofuse.OccupancyMap` for the map's filter."""
        return dict(clamp_min=self.clamp_min, clamp_max=self.clamp_max,
                    occupancy_threshold=self.occupancy_threshold,
                    allow_uninformative_model=self.allow_uninformative_model)

    def dataloader_options(self) -> dict:
        """Options for :func:`octofuse.datasets.open_input`."""
        return {"camera": self.camera, "intrinsics": self.intrinsics,
                "depth_scale": self.depth_scale, "scanner": self.laser,
                "laser_pose": self.laser_pose, "origin": self.origin,
                "depth_topic": self.depth_topic, "camera_info_topic": self.camera_info_topic,
                "scan_topic": self.scan_topic, "cloud_topic": self.cloud_topic,
                "pose_topic": self.pose_topic, "fixed_frame": self.fixed_frame,
                "color": self.color or None}

    def replace(self, **changes) -> "MappingConfig":
        return dataclasses.replace(self, **changes)

    # -- files -----------------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {"octofuse_config": CONFIG_VERSION, **dataclasses.asdict(self)}

    def to_yaml(self, notes: Optional[list] = None) -> str:
        import yaml

        d = self.to_dict()
        if notes:
            d["notes"] = list(notes)
        return yaml.safe_dump(d, sort_keys=False, default_flow_style=None)

    def save(self, path: str | os.PathLike, notes: Optional[list] = None) -> Path:
        """Writes the config as YAML atomically (``notes``: what the dataloaders assumed).
        Inputs are written relative to the file's folder, so the pair can move together."""
        folder = Path(path).resolve().parent
        inputs = [os.path.relpath(Path(i).resolve(), folder) for i in self.inputs]
        text = self.replace(inputs=inputs).to_yaml(notes)
        return write_atomic(path, lambda tmp: tmp.write_text(text))

    @classmethod
    def from_dict(cls, d: dict, source: str = "config") -> "MappingConfig":
        if not isinstance(d, dict):
            raise ValueError(f"{source}: a config is a mapping of keys to values")
        version = d.get("octofuse_config", CONFIG_VERSION)
        if version != CONFIG_VERSION:
            raise ValueError(f"{source}: config version {version!r} is not supported (this "
                             f"octofuse reads {CONFIG_VERSION})")
        known = {f.name for f in dataclasses.fields(cls)}
        values = {k: v for k, v in d.items() if k not in ("octofuse_config", "notes")}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"{source}: unknown key {unknown[0]!r}; known: "
                             f"{', '.join(sorted(known))}")
        if isinstance(values.get("inputs"), list):
            values["inputs"] = [str(i) for i in values["inputs"]]
        try:
            return cls(**values)
        except ValueError as e:
            raise ValueError(f"{source}: {e}") from None

    @classmethod
    def load(cls, path: str | os.PathLike) -> "MappingConfig":
        """Reads a YAML config; ValueError naming the file and the problem."""
        import yaml

        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"{p}: no such config file")
        try:
            d = yaml.safe_load(p.read_text(errors="strict"))
        except UnicodeDecodeError:
            raise ValueError(f"{p}: not a text (YAML) file") from None
        except yaml.YAMLError as e:
            where = getattr(e, "problem_mark", None)
            line = f" (line {where.line + 1})" if where is not None else ""
            raise ValueError(f"{p}: not valid YAML{line}") from None
        config = cls.from_dict({} if d is None else d, str(p))
        # inputs are relative to the config's folder (as save writes them)
        config.inputs = [i if Path(i).is_absolute() else os.path.relpath(p.parent / i)
                         for i in config.inputs]
        return config
