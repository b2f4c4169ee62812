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
import hashlib
import math
import os
import reprlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

from octofuse._support.files import write_atomic, write_together
from octofuse.io.safe_yaml import YamlError, read_yaml
from octofuse.map import DEPTH_METHODS, OCTOMAP_MODEL, RANGE_MODES

CONFIG_VERSION = 1
#: the key of a map's config that records the map file it was written with
MAP_FILE_KEY = "map_file"


def _brief(value) -> str:
    """A value as errors show it: a long list or text is cut (a config may hold anything)."""
    return _BRIEF.repr(value)


_BRIEF = reprlib.Repr()
_BRIEF.maxlist = _BRIEF.maxtuple = _BRIEF.maxdict = 8
_BRIEF.maxstring = _BRIEF.maxother = 80
_BRIEF.maxlevel = 3


def map_file_record(data: bytes) -> dict:
    """What a map's config records of the map file: its size and SHA-256."""
    return {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}


def _file_record(path: Path) -> dict:
    digest = hashlib.sha256()
    size = 0
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
            size += len(block)
    return {"bytes": size, "sha256": digest.hexdigest()}


def sidecar_mismatch(config_path: str | os.PathLike,
                     map_path: Optional[str | os.PathLike] = None) -> Optional[str]:
    """When a map's config (``MAP.bt.yaml``) records a map file other than the one beside
    it (``map_path``, default the config's name less ``.yaml``), one line saying so; else
    None (also when either file is missing, or the config records nothing: older ones)."""
    config_path = Path(config_path)
    if map_path is None:
        if config_path.suffix.lower() not in (".yaml", ".yml"):
            return None
        map_path = config_path.with_suffix("")
    map_path = Path(map_path)
    try:
        d = read_yaml(config_path, errors="replace")
    except (OSError, YamlError):
        return None
    recorded = d.get(MAP_FILE_KEY) if isinstance(d, dict) else None
    if not isinstance(recorded, dict) or not map_path.is_file():
        return None
    try:
        actual = _file_record(map_path)
    except OSError:
        return None
    if recorded.get("bytes") == actual["bytes"] and recorded.get("sha256") == actual["sha256"]:
        return None
    what = (f"{actual['bytes']} bytes, not {recorded.get('bytes')}"
            if recorded.get("bytes") != actual["bytes"] else "another SHA-256")
    return (f"{config_path.name} was written with another {map_path.name} (this one has "
            f"{what}): it may not say how this map was made (a run was stopped between "
            "writing the two, or one was replaced)")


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
    depth_method: str = "exact"  # depth and LiDAR range images: "exact" or "projective"
    discretize: bool = False
    pixel_stride: int = 1
    every: int = 1
    limit: Optional[int] = None
    threads: int = 0
    max_frame_steps: int = 500_000_000  # refuse depth frames estimated to take more
    # the dataloader and its options
    dataloader: Optional[str] = None  # None: recognised from each input
    camera: Optional[str] = None  # a camera preset for depth layouts
    intrinsics: Optional[list] = None  # [fx, fy, cx, cy]
    force_intrinsics: bool = False  # take intrinsics that cannot describe the images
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
                raise ValueError(f"{key} must be a finite number, got {_brief(v)}")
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
                raise ValueError(f"{key} must be {size} finite numbers, got {_brief(v)}")
            setattr(self, key, [float(x) for x in v])
            if key.endswith("_model") and not all(0 < x < 1 for x in getattr(self, key)):
                raise ValueError(f"{key} must be probabilities in (0, 1), got {v}")
        for key, lo in (("pixel_stride", 1), ("every", 1), ("threads", 0),
                        ("max_frame_steps", 1)):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ValueError(f"{key} must be a whole number >= {lo}, got {_brief(v)}")
        if self.limit is not None and (isinstance(self.limit, bool)
                                       or not isinstance(self.limit, int) or self.limit < 1):
            raise ValueError(f"limit must be a whole number >= 1, got {_brief(self.limit)}")
        if self.range_mode not in RANGE_MODES:
            raise ValueError(f"range_mode must be one of {RANGE_MODES}, got "
                             f"{_brief(self.range_mode)}")
        if self.depth_method not in DEPTH_METHODS:
            raise ValueError(f"depth_method must be one of {DEPTH_METHODS}, got "
                             f"{_brief(self.depth_method)}")
        if not isinstance(self.allow_uninformative_model, bool):
            raise ValueError("allow_uninformative_model must be true or false, got "
                             f"{_brief(self.allow_uninformative_model)}")
        if not isinstance(self.color, bool):
            raise ValueError(f"color must be true or false, got {_brief(self.color)}")
        if not isinstance(self.force_intrinsics, bool):
            raise ValueError("force_intrinsics must be true or false, got "
                             f"{_brief(self.force_intrinsics)}")
        if not isinstance(self.discretize, bool):
            raise ValueError(f"discretize must be true or false, got {_brief(self.discretize)}")
        for key in ("dataloader", "camera", "laser", "depth_topic", "camera_info_topic",
                    "scan_topic", "cloud_topic", "pose_topic", "fixed_frame"):
            v = getattr(self, key)
            if v is not None and not isinstance(v, str):
                raise ValueError(f"{key} must be a name, got {_brief(v)}")
        from octofuse.sensors import camera_preset, laser_preset

        for key, lookup in (("camera", camera_preset), ("laser", laser_preset)):
            if getattr(self, key) is not None:
                lookup(getattr(self, key))  # names the known presets when it is none
        if not isinstance(self.inputs, list) or not all(isinstance(i, str) for i in self.inputs):
            raise ValueError(f"inputs must be a list of paths, got {_brief(self.inputs)}")

    # -- the parts -------------------------------------------------------------------------
    def noise_model(self, key: str):
        """The NoiseModel of ``camera_model``/``laser_model`` when it names a .json file
        (read once), else None; ValueError naming the key if the file is not one."""
        from octofuse.sensors.noise import NoiseModel

        v = getattr(self, key)
        if not isinstance(v, str):
            return None
        cache = self.__dict__.setdefault("_noise_models", {})
        if v not in cache:
            if not v.lower().endswith(".json"):
                raise ValueError(f"{key} must be [hit, miss] or a noise-model .json, got "
                                 f"{_brief(v)}")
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
                "force_intrinsics": self.force_intrinsics or None,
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

    def to_yaml(self, notes: Optional[list] = None, map_file: Optional[dict] = None) -> str:
        import yaml

        d = self.to_dict()
        if notes:
            d["notes"] = list(notes)
        if map_file:
            d[MAP_FILE_KEY] = dict(map_file)
        return yaml.safe_dump(d, sort_keys=False, default_flow_style=None)

    def _sidecar_text(self, path, notes, map_file=None) -> str:
        # inputs relative to the file's folder, so that the pair can move together
        folder = Path(path).resolve().parent
        inputs = [os.path.relpath(Path(i).resolve(), folder) for i in self.inputs]
        return self.replace(inputs=inputs).to_yaml(notes, map_file)

    def save(self, path: str | os.PathLike, notes: Optional[list] = None) -> Path:
        """Writes the config as YAML atomically (``notes``: what the dataloaders assumed).
        Inputs are written relative to the file's folder, so the pair can move together."""
        text = self._sidecar_text(path, notes)
        return write_atomic(path, lambda tmp: tmp.write_text(text))

    def save_with_map(self, map_path: str | os.PathLike, data: bytes,
                      notes: Optional[list] = None) -> tuple[Path, Path]:
        """Writes a map's file (``data``: its bytes) and this config beside it
        (``MAP.yaml``, recording the map's size and SHA-256), together: an error leaves
        both as they were (octofuse._support.files.write_together), and a run killed between the
        two renames leaves a pair that :func:`sidecar_mismatch` tells apart. Returns
        (map path, config path)."""
        map_path = Path(map_path)
        config_path = Path(f"{map_path}.yaml")
        text = self._sidecar_text(config_path, notes, map_file_record(data))
        # the config first: a run killed between the renames leaves the new config (which
        # records the new map) beside the old map, a mismatch that is always told
        write_together([(config_path, lambda tmp: tmp.write_text(text)),
                        (map_path, lambda tmp: tmp.write_bytes(data))])
        return map_path, config_path

    @classmethod
    def from_dict(cls, d: dict, source: str = "config") -> "MappingConfig":
        if not isinstance(d, dict):
            raise ValueError(f"{source}: a config is a mapping of keys to values")
        version = d.get("octofuse_config", CONFIG_VERSION)
        if version != CONFIG_VERSION:
            raise ValueError(f"{source}: config version {_brief(version)} is not supported (this "
                             f"octofuse reads {CONFIG_VERSION})")
        known = {f.name for f in dataclasses.fields(cls)}
        values = {k: v for k, v in d.items() if k not in ("octofuse_config", "notes",
                                                           MAP_FILE_KEY)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"{source}: unknown key {_brief(unknown[0])}; known: "
                             f"{', '.join(sorted(known))}")
        if isinstance(values.get("inputs"), list):
            values["inputs"] = [str(i) for i in values["inputs"]]
        try:
            return cls(**values)
        except ValueError as e:
            raise ValueError(f"{source}: {e}") from None

    @classmethod
    def load(cls, path: str | os.PathLike) -> "MappingConfig":
        """Reads a YAML config; ValueError naming the file and the problem (anchors and
        aliases are refused: octofuse.io.safe_yaml)."""
        p = Path(path)
        if not p.exists():
            raise FileNotFoundError(f"{p}: no such config file")
        d = read_yaml(p)
        config = cls.from_dict({} if d is None else d, str(p))
        # inputs are relative to the config's folder (as save writes them)
        config.inputs = [i if Path(i).is_absolute() else os.path.relpath(p.parent / i)
                         for i in config.inputs]
        return config
