"""How a map is made: one :class:`MappingConfig`, read from and written to YAML.
``octofuse convert`` writes the effective config beside every map (``OUT.bt.yaml``), so a
map says how it was made and ``octofuse convert --config OUT.bt.yaml -o again.bt`` rebuilds
it.

The config is in sections, one per concern, each a small options class:

- ``map`` (:class:`MapOptions`): the map's filter and its tree kind;
- ``sensors`` (:class:`SensorOptions`): the sensors' models and ranges, and what describes
  the sensors where the inputs do not (presets, intrinsics, the laser's mount);
- ``insertion`` (:class:`InsertionOptions`): how rays are inserted;
- ``input`` (:class:`InputOptions`): what is read (inputs, dataloader, frames, ROS topics).

A key's name is unique across the sections and is the name of the same option in the API
(``stride``, ``method``, ``max_range`` as in :meth:`OccupancyMap.insert_depth_image
<octofuse.OccupancyMap.insert_depth_image>`) and of its ``convert`` flag (``--max-range``);
flags win over the file. So ``MappingConfig(resolution=0.1, max_range=3.5)`` and
``config.replace(stride=2)`` take keys by name, and every key is read in its section
(``config.map.resolution``).

Files are version 2 (``octofuse_config: 2``, the sections). Version 1 files (flat keys, with
``pixel_stride`` and ``depth_method`` for ``stride`` and ``method``) are read too; a file
without ``octofuse_config`` is version 2 when it has sections, else version 1. Unknown
sections and keys are errors naming them (``section.key``), as are bad values.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import reprlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar, Optional

from octofuse._support.files import write_atomic, write_together
from octofuse.io.safe_yaml import YamlError, read_yaml
from octofuse.map import DEPTH_METHODS, OCTOMAP_MODEL, RANGE_MODES

CONFIG_VERSION = 2
#: version 1's names of keys renamed in version 2 (one name per option: the API's)
RENAMED_IN_2 = {"pixel_stride": "stride", "depth_method": "method"}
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


# -- checks: each names the key as section.key ----------------------------------------------

def _number(options, key, lo=None, hi=None, open_lo=True, open_hi=True, optional=False):
    v = getattr(options, key)
    if v is None and optional:
        return
    name = options.name_of(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {_brief(v)}")
    if lo is not None and (v <= lo if open_lo else v < lo):
        raise ValueError(f"{name} must be {'>' if open_lo else '>='} {lo}, got {v}")
    if hi is not None and (v >= hi if open_hi else v > hi):
        raise ValueError(f"{name} must be {'<' if open_hi else '<='} {hi}, got {v}")


def _whole(options, key, lo, optional=False):
    v = getattr(options, key)
    if v is None and optional:
        return
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        raise ValueError(f"{options.name_of(key)} must be a whole number >= {lo}, got "
                         f"{_brief(v)}")


def _flag(options, key):
    v = getattr(options, key)
    if not isinstance(v, bool):
        raise ValueError(f"{options.name_of(key)} must be true or false, got {_brief(v)}")


def _names(options, *keys):
    for key in keys:
        v = getattr(options, key)
        if v is not None and not isinstance(v, str):
            raise ValueError(f"{options.name_of(key)} must be a name, got {_brief(v)}")


def _choice(options, key, choices):
    v = getattr(options, key)
    if v not in choices:
        raise ValueError(f"{options.name_of(key)} must be one of {choices}, got {_brief(v)}")


def _numbers(options, key, size):
    """``size`` finite numbers (or None), kept as floats."""
    v = getattr(options, key)
    if v is None:
        return
    if not isinstance(v, (list, tuple)) or len(v) != size or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
            for x in v):
        raise ValueError(f"{options.name_of(key)} must be {size} finite numbers, got "
                         f"{_brief(v)}")
    setattr(options, key, [float(x) for x in v])


class _Section:
    """What the sections share: checked when made, errors naming ``section.key``."""

    SECTION: ClassVar[str]

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """ValueError naming the first bad key."""

    @classmethod
    def name_of(cls, key: str) -> str:
        return f"{cls.SECTION}.{key}"


@dataclass
class MapOptions(_Section):
    """The map: OctoMap's binary Bayes filter, and the kind of tree."""

    SECTION: ClassVar[str] = "map"

    resolution: float = 0.05  # metres
    clamp_min: float = OCTOMAP_MODEL["clamp_min"]
    clamp_max: float = OCTOMAP_MODEL["clamp_max"]
    occupancy_threshold: float = OCTOMAP_MODEL["occupancy_threshold"]
    color: bool = False  # a colour map (ColorOcTree): colours of RGB-D frames and PLY clouds
    decay: Optional[float] = None  # seconds: a stamped map (OcTreeStamped), auto_decay this

    def validate(self) -> None:
        _number(self, "resolution", 0)
        for key in ("clamp_min", "clamp_max", "occupancy_threshold"):
            _number(self, key, 0, 1)
        _number(self, "decay", 0, 2.0 ** 32, open_lo=False, optional=True)
        _flag(self, "color")
        if self.color and self.decay is not None:
            raise ValueError("map.color and map.decay exclude each other: OctoMap has no tree "
                             "type with colours and time stamps")


@dataclass
class SensorOptions(_Section):
    """The sensors (None: each sensor's own value): their inverse sensor models, their
    ranges, and what describes them where the inputs do not."""

    SECTION: ClassVar[str] = "sensors"

    # inverse sensor models (probabilities): every sensor, then per kind
    prob_hit: Optional[float] = None
    prob_miss: Optional[float] = None
    camera_model: Optional[list] = None  # [hit, miss] of depth cameras, or a noise-model .json
    laser_model: Optional[list] = None  # [hit, miss] of laser scanners, or a noise-model .json
    allow_uninformative_model: bool = False  # accept models that cannot mark anything
    # ranges
    max_range: Optional[float] = None  # caps every sensor's max range, metres
    range_mode: str = "depth"  # depth cameras' ranges: "depth" (z) or "ray" (Euclidean)
    # the sensors, for inputs that do not say
    camera: Optional[str] = None  # a camera preset for depth layouts
    intrinsics: Optional[list] = None  # [fx, fy, cx, cy]
    force_intrinsics: bool = False  # take intrinsics that cannot describe the images
    depth_scale: Optional[float] = None  # depth units per metre
    laser: Optional[str] = None  # a laser preset for logs (max range, codes, mount)
    laser_pose: Optional[list] = None  # [x, y, z, roll, pitch, yaw] of the laser on the robot
    origin: Optional[list] = None  # sensor origin of .ply clouds

    def validate(self) -> None:
        for key in ("prob_hit", "prob_miss"):
            _number(self, key, 0, 1, optional=True)
        for key in ("camera_model", "laser_model"):
            if isinstance(getattr(self, key), str):
                self.noise_model(key)  # a noise-model file (the range-dependent model)
                continue
            _numbers(self, key, 2)
            v = getattr(self, key)
            if v is not None and not all(0 < x < 1 for x in v):
                raise ValueError(f"{self.name_of(key)} must be probabilities in (0, 1), got {v}")
        _flag(self, "allow_uninformative_model")
        _number(self, "max_range", 0, optional=True)
        _choice(self, "range_mode", RANGE_MODES)
        _names(self, "camera", "laser")
        from octofuse.sensors import camera_preset, laser_preset

        for key, lookup in (("camera", camera_preset), ("laser", laser_preset)):
            if getattr(self, key) is not None:
                try:
                    lookup(getattr(self, key))  # names the known presets when it is none
                except ValueError as e:
                    raise ValueError(f"{self.name_of(key)}: {e}") from None
        _numbers(self, "intrinsics", 4)
        _flag(self, "force_intrinsics")
        _number(self, "depth_scale", 0, optional=True)
        _numbers(self, "laser_pose", 6)
        _numbers(self, "origin", 3)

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
                raise ValueError(f"{self.name_of(key)} must be [hit, miss] or a noise-model "
                                 f".json, got {_brief(v)}")
            try:
                cache[v] = NoiseModel.load(v)
            except (OSError, ValueError) as e:
                raise ValueError(f"{self.name_of(key)}: {e}") from None
        return cache[v]


@dataclass
class InsertionOptions(_Section):
    """How rays are inserted (the options of OccupancyMap's insert methods)."""

    SECTION: ClassVar[str] = "insertion"

    method: str = "exact"  # depth and LiDAR range images: trace every ray, or projective
    discretize: bool = False  # one ray per end voxel
    stride: int = 1  # depth images: every Nth pixel
    threads: int = 0  # ray-tracing threads (0: all cores)
    max_frame_steps: int = 500_000_000  # refuse depth frames estimated to take more

    def validate(self) -> None:
        _choice(self, "method", DEPTH_METHODS)
        _flag(self, "discretize")
        _whole(self, "stride", 1)
        _whole(self, "threads", 0)
        _whole(self, "max_frame_steps", 1)


@dataclass
class InputOptions(_Section):
    """What is read: the inputs, by which dataloader, which frames, and bags' topics."""

    SECTION: ClassVar[str] = "input"

    inputs: list = field(default_factory=list)
    dataloader: Optional[str] = None  # None: recognised from each input
    every: int = 1  # every Nth frame
    limit: Optional[int] = None  # at most this many frames in all
    depth_topic: Optional[str] = None
    camera_info_topic: Optional[str] = None
    scan_topic: Optional[str] = None
    cloud_topic: Optional[str] = None
    pose_topic: Optional[str] = None
    fixed_frame: Optional[str] = None

    def validate(self) -> None:
        if not isinstance(self.inputs, list) or not all(isinstance(i, str) for i in self.inputs):
            raise ValueError(f"input.inputs must be a list of paths, got {_brief(self.inputs)}")
        _names(self, "dataloader", "depth_topic", "camera_info_topic", "scan_topic",
               "cloud_topic", "pose_topic", "fixed_frame")
        _whole(self, "every", 1)
        _whole(self, "limit", 1, optional=True)


#: the sections, in the order files list them
SECTIONS = {cls.SECTION: cls for cls in (MapOptions, SensorOptions, InsertionOptions,
                                          InputOptions)}
#: every key's section (a key's name is unique across the sections)
SECTION_OF = {f.name: name for name, cls in SECTIONS.items() for f in dataclasses.fields(cls)}
#: a map's config's keys that record the run (not options): read, and passed over
_RECORDS = ("octofuse_config", "notes", MAP_FILE_KEY)


def _hint(key) -> str:
    """Where ``key`` lives, when it is a key of some section (or was, in version 1)."""
    new = RENAMED_IN_2.get(key, key)
    return f" (it is {SECTION_OF[new]}.{new})" if new in SECTION_OF else ""


def _check_layout(d: dict, version: int) -> None:
    """ValueError naming the first unknown section or key of a config's dict."""
    if version == 1:
        seen = {}
        for key in d:
            new = RENAMED_IN_2.get(key, key)
            if new not in SECTION_OF:
                raise ValueError(f"unknown key {_brief(key)}; known: "
                                 f"{', '.join(sorted(SECTION_OF))}")
            if new in seen:
                raise ValueError(f"{seen[new]} and {key} are one key ({new}): give one")
            seen[new] = key
        return
    for name, keys in d.items():
        if name not in SECTIONS:
            raise ValueError(f"unknown section {_brief(name)}{_hint(name)}; known: "
                             f"{', '.join(SECTIONS)}")
        if keys is not None and not isinstance(keys, dict):
            raise ValueError(f"{name} must be a mapping of keys to values, got {_brief(keys)}")
        for key in keys or {}:
            if SECTION_OF.get(key) != name:
                known = ", ".join(f.name for f in dataclasses.fields(SECTIONS[name]))
                raise ValueError(f"unknown key {_brief(f'{name}.{key}')}{_hint(key)}; known "
                                 f"in {name}: {known}")


def flat_keys(d: dict) -> dict:
    """A config's dict as keys by name (version 2's sections opened, version 1's old names
    renamed), unchecked: for readers that take what a map's config says without making one
    (``octofuse info``), and for :meth:`MappingConfig.from_dict` once checked."""
    keys = {}
    for name, value in d.items():
        if name in _RECORDS:
            continue
        if name in SECTIONS:
            keys.update(value if isinstance(value, dict) else {})
        else:
            keys[RENAMED_IN_2.get(name, name)] = value
    return keys


@dataclass(init=False)
class MappingConfig:
    """Everything ``octofuse convert`` needs to build a map, in sections (see the module)."""

    map: MapOptions
    sensors: SensorOptions
    insertion: InsertionOptions
    input: InputOptions

    def __init__(self, map: Optional[MapOptions] = None, sensors: Optional[SensorOptions] = None,
                 insertion: Optional[InsertionOptions] = None,
                 input: Optional[InputOptions] = None, **keys) -> None:
        """The sections (None: their defaults), and over them any key by its name
        (``resolution=0.1`` sets ``map.resolution``); ValueError naming a bad value."""
        given = {"map": map, "sensors": sensors, "insertion": insertion, "input": input}
        changes = {name: {} for name in SECTIONS}
        for key, value in keys.items():
            if key not in SECTION_OF:
                raise TypeError(f"MappingConfig got an unknown key {key!r}{_hint(key)}")
            changes[SECTION_OF[key]][key] = value
        for name, cls in SECTIONS.items():
            section = given[name]
            if section is None:
                section = cls(**changes[name])
            elif isinstance(section, cls):
                section = dataclasses.replace(section, **changes[name])  # a copy, checked
            else:
                raise TypeError(f"MappingConfig's {name} must be a {cls.__name__}, got "
                                f"{type(section).__name__}")
            object.__setattr__(self, name, section)

    def __setattr__(self, name: str, value) -> None:
        if name not in SECTIONS:  # a key set here would be passed over: it lives in a section
            raise AttributeError(f"MappingConfig has no {name!r}{_hint(name)}")
        object.__setattr__(self, name, value)

    def __getattr__(self, name: str):  # only for names that are not attributes
        raise AttributeError(f"MappingConfig has no {name!r}{_hint(name)}")

    # -- the parts -------------------------------------------------------------------------
    def map_model(self) -> dict:
        """Keyword arguments of :class:`~octofuse.OccupancyMap` for the map's filter."""
        return dict(clamp_min=self.map.clamp_min, clamp_max=self.map.clamp_max,
                    occupancy_threshold=self.map.occupancy_threshold,
                    allow_uninformative_model=self.sensors.allow_uninformative_model)

    def dataloader_options(self) -> dict:
        """Options for :func:`octofuse.datasets.open_input`."""
        s, i = self.sensors, self.input
        return {"camera": s.camera, "intrinsics": s.intrinsics,
                "force_intrinsics": s.force_intrinsics or None,
                "depth_scale": s.depth_scale, "scanner": s.laser,
                "laser_pose": s.laser_pose, "origin": s.origin,
                "depth_topic": i.depth_topic, "camera_info_topic": i.camera_info_topic,
                "scan_topic": i.scan_topic, "cloud_topic": i.cloud_topic,
                "pose_topic": i.pose_topic, "fixed_frame": i.fixed_frame,
                "color": self.map.color or None}

    def replace(self, **changes) -> "MappingConfig":
        """A copy with ``changes``: sections, or keys by their names (``stride=2``)."""
        sections = {name: changes.pop(name, getattr(self, name)) for name in SECTIONS}
        return MappingConfig(**sections, **changes)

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
        class Dumper(yaml.SafeDumper):  # sections as blocks; lists of numbers on one line
            def represent_dict(self, data):
                return self.represent_mapping("tag:yaml.org,2002:map", data, flow_style=False)

        Dumper.add_representer(dict, Dumper.represent_dict)
        return yaml.dump(d, Dumper=Dumper, sort_keys=False, default_flow_style=None)

    def _sidecar_text(self, path, notes, map_file=None) -> str:
        # inputs relative to the file's folder, so that the pair can move together
        folder = Path(path).resolve().parent
        inputs = [os.path.relpath(Path(i).resolve(), folder) for i in self.input.inputs]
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
        """A config from its dict (as :meth:`to_dict` gives it, or version 1's flat one);
        ValueError naming ``source`` and the first unknown section or key, or bad value."""
        if not isinstance(d, dict):
            raise ValueError(f"{source}: a config is a mapping of keys to values")
        version = d.get("octofuse_config", 2 if any(k in SECTIONS for k in d) else 1)
        if isinstance(version, bool) or version not in (1, 2):
            raise ValueError(f"{source}: config version {_brief(version)} is not supported (this "
                             f"octofuse reads 1 and {CONFIG_VERSION})")
        try:
            _check_layout({k: v for k, v in d.items() if k not in _RECORDS}, version)
            keys = flat_keys(d)
            if isinstance(keys.get("inputs"), list):
                keys["inputs"] = [str(i) for i in keys["inputs"]]
            return cls(**keys)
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
        config.input.inputs = [i if Path(i).is_absolute() else os.path.relpath(p.parent / i)
                               for i in config.input.inputs]
        return config
