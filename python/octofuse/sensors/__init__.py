"""Sensor models: depth cameras, 2D laser scanners, and rigs that carry them.

Figures are those of the sensors' data sheets (docs/conventions.md); every field can be overridden with
:meth:`DepthCamera.replace` / :meth:`LaserScanner.replace`. Units: metres, radians.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Mapping, Optional, Union

import numpy as np

from octofuse._core import BeamLayout
from octofuse._support.validate import check_probability
from octofuse.sensors.noise import NoiseModel
from octofuse.poses import as_pose, euler_pose, planar_pose


@dataclass(frozen=True)
class DepthCamera:
    """A pinhole depth camera in the optical frame (z forward, x right, y down).

    ``min_range``/``max_range`` bound the measured depth (z), as the sensor reports it.
    Depth noise is ``sigma_z = noise_k * z**2`` (metres), or ``noise(depth, pixel_radius,
    incidence)`` when a :class:`~octofuse.sensors.noise.NoiseModel` is given; ``depth_scale`` is the
    number of uint16 units per metre in the sensor's images (1000 for most, 5000 for TUM).
    """

    name: str
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    min_range: float
    max_range: float
    depth_scale: float = 1000.0
    noise_k: float = 1.6e-3
    prob_hit: float = 0.7
    prob_miss: float = 0.4
    noise: Optional[NoiseModel] = None

    def __post_init__(self) -> None:
        if self.noise is not None and not isinstance(self.noise, NoiseModel):
            raise ValueError(f"{self.name}: noise must be a NoiseModel, got {type(self.noise).__name__}")
        if self.width < 1 or self.height < 1:
            raise ValueError(f"{self.name}: width and height must be >= 1")
        for attr in ("fx", "fy", "depth_scale"):
            value = getattr(self, attr)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{self.name}: {attr} must be finite and > 0, got {value}")
        if not (math.isfinite(self.cx) and math.isfinite(self.cy)):
            raise ValueError(f"{self.name}: cx and cy must be finite, got {self.cx}, {self.cy}")
        if not (0 <= self.min_range < self.max_range and math.isfinite(self.max_range)):
            raise ValueError(
                f"{self.name}: need 0 <= min_range < max_range, got {self.min_range}, {self.max_range}"
            )
        if not (math.isfinite(self.noise_k) and self.noise_k >= 0):
            raise ValueError(f"{self.name}: noise_k must be finite and >= 0")
        check_probability("prob_hit", self.prob_hit)
        check_probability("prob_miss", self.prob_miss)

    @property
    def horizontal_fov_deg(self) -> float:
        """Horizontal field of view across the whole image, degrees."""
        return math.degrees(
            math.atan((self.cx + 0.5) / self.fx) + math.atan((self.width - 0.5 - self.cx) / self.fx)
        )

    @property
    def vertical_fov_deg(self) -> float:
        """Vertical field of view across the whole image, degrees."""
        return math.degrees(
            math.atan((self.cy + 0.5) / self.fy) + math.atan((self.height - 0.5 - self.cy) / self.fy)
        )

    @property
    def intrinsics(self) -> np.ndarray:
        """The 3x3 camera matrix K."""
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1]], dtype=float)

    def depth_sigma(self, depth: np.ndarray | float, pixel_radius=None,
                    incidence=None) -> np.ndarray | float:
        """Standard deviation of a depth measurement at ``depth`` metres: ``noise_k·z²``, or
        the noise model's σ (which may also use the pixel's ``pixel_radius`` and the ray's
        ``incidence``, see :data:`octofuse.sensors.noise.INPUTS`)."""
        if self.noise is None:
            return self.noise_k * np.square(depth)
        return self.noise.sigma_of(depth=depth, pixel_radius=pixel_radius, incidence=incidence)

    def replace(self, **changes) -> "DepthCamera":
        """A copy with the given fields changed."""
        return dataclasses.replace(self, **changes)


class _Scanner:
    """What 2D laser scanners and spinning LiDARs share: no-return codes, range noise, the
    mount on a robot."""

    def _check_common(self) -> None:
        """The checks of the fields every scanner has (noise, mount, ranges, model)."""
        if self.noise is not None and not isinstance(self.noise, NoiseModel):
            raise ValueError(f"{self.name}: noise must be a NoiseModel, got {type(self.noise).__name__}")
        if len(self.mount) != 6 or not all(math.isfinite(float(v)) for v in self.mount):
            raise ValueError(f"{self.name}: mount must be 6 finite numbers (x y z roll pitch "
                             f"yaw), got {self.mount}")
        if not (math.isfinite(self.no_return_tolerance) and self.no_return_tolerance >= 0):
            raise ValueError(f"{self.name}: no_return_tolerance must be finite and >= 0, got "
                             f"{self.no_return_tolerance}")
        if not (0 <= self.min_range < self.max_range and math.isfinite(self.max_range)):
            raise ValueError(
                f"{self.name}: need 0 <= min_range < max_range, got {self.min_range}, {self.max_range}"
            )
        check_probability("prob_hit", self.prob_hit)
        check_probability("prob_miss", self.prob_miss)

    @property
    def mount_pose(self) -> np.ndarray:
        """The 4x4 robot-from-scanner transform of ``mount``."""
        return euler_pose(*(float(v) for v in self.mount))

    def no_return(self, ranges: np.ndarray) -> np.ndarray:
        """``ranges`` with the scanner's no-return codes replaced by +inf: readings from
        ``no_return_tolerance`` below a code to half a millimetre above it (text rounding)."""
        r = np.asarray(ranges)
        if not self.no_return_codes:
            return r
        codes = np.asarray(self.no_return_codes, dtype=float)
        with np.errstate(invalid="ignore"):
            is_code = np.any((r[..., None] >= codes - self.no_return_tolerance)
                             & (r[..., None] < codes + 5e-4), axis=-1)
        return np.where(is_code, np.inf, r).astype(r.dtype, copy=False)

    def range_sigma(self, ranges: np.ndarray | float, bearing=None,
                    incidence=None) -> np.ndarray | float:
        """Standard deviation of a range reading, metres: ``max(floor, fraction·r)``, or the
        noise model's σ (which may also use the beam's ``bearing`` and ``incidence``)."""
        if self.noise is None:
            return np.maximum(self.noise_floor, self.noise_fraction * np.asarray(ranges))
        return self.noise.sigma_of(range=ranges, bearing=bearing, incidence=incidence)

    def replace(self, **changes) -> "_Scanner":
        """A copy with the given fields changed."""
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class LaserScanner(_Scanner):
    """A 2D laser range finder in the laser frame (x forward, y left, z up).

    Beam ``i`` points at ``angle_min + i * angle_increment``, counter-clockwise from +x.
    Range noise: ``sigma = max(noise_floor, noise_fraction * r)``, or ``noise(range, bearing,
    incidence)`` when a :class:`~octofuse.sensors.noise.NoiseModel` is given.
    """

    name: str
    beams: int
    angle_min: float
    angle_increment: float
    min_range: float
    max_range: float
    noise_fraction: float = 0.0
    noise_floor: float = 0.0
    prob_hit: float = 0.7
    prob_miss: float = 0.4
    #: readings (metres) the scanner reports for "no return" (saturation codes): cleared up
    #: to max_range, never marked; readings at or above max_range are no return too
    no_return_codes: tuple = ()
    #: metres below a no-return code that are no return too: loggers that filter or average
    #: write saturated beams a little under the code (SICK logs hold 32.700-32.766 for
    #: 32.767); a real echo that close below a code is lost
    no_return_tolerance: float = 0.1
    #: x, y, z, roll, pitch, yaw (metres, radians) of the scanner on its robot: where logs
    #: that carry only the robot's 2D pose put the scan plane
    mount: tuple = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    noise: Optional[NoiseModel] = None

    def __post_init__(self) -> None:
        self._check_common()
        if self.beams < 1:
            raise ValueError(f"{self.name}: beams must be >= 1")
        if not (math.isfinite(self.angle_increment) and self.angle_increment > 0):
            raise ValueError(f"{self.name}: angle_increment must be finite and > 0")
        if not math.isfinite(self.angle_min):
            raise ValueError(f"{self.name}: angle_min must be finite, got {self.angle_min}")

    @property
    def angles(self) -> np.ndarray:
        """Beam angles, radians."""
        return self.angle_min + np.arange(self.beams) * self.angle_increment

    def layout(self, shape: tuple) -> "BeamLayout":
        """The beam layout of a scan of ``shape`` (this scanner's beam count) for the core."""
        if len(shape) != 1:
            raise ValueError(f"ranges has shape {shape}, expected ({self.beams},) for "
                             f"scanner {self.name!r}")
        if shape[0] != self.beams:
            raise ValueError(f"the scan has {shape[0]} beams, but scanner {self.name!r} "
                             f"has {self.beams}")
        return BeamLayout(azimuth=self.angles)

    @property
    def fov_deg(self) -> float:
        """Angle between the first and the last beam, degrees."""
        return math.degrees((self.beams - 1) * self.angle_increment)

    @property
    def horizontal_fov_deg(self) -> float:
        """Field of view across every beam's whole step, degrees (as a camera's spans its
        pixels): beams × angle_increment; the URG-04LX's 682 steps of 360/1024° give 239.8°,
        its data sheet's 240°."""
        return math.degrees(self.beams * self.angle_increment)


Sensor = Union[DepthCamera, "LaserScanner", "LidarScanner"]


def horizontal_fov_span(sensor: Sensor, pose: np.ndarray) -> tuple[float, float]:
    """The azimuths (degrees, counter-clockwise from world +x) between which a sensor at
    world-from-sensor ``pose`` sees, across its whole horizontal field of view: a camera's
    image edges about its optical axis (z), a laser's beams about its x axis."""
    pose = np.asarray(pose, float)
    if isinstance(sensor, DepthCamera):  # optical frame: z forward, x right
        forward = pose[:3, 2]
        left = math.atan((sensor.cx + 0.5) / sensor.fx)
        right = -math.atan((sensor.width - 0.5 - sensor.cx) / sensor.fx)
    else:  # laser frame: x forward, beams counter-clockwise from angle_min
        forward = pose[:3, 0]
        right = sensor.angle_min - sensor.angle_increment / 2
        left = right + sensor.beams * sensor.angle_increment
    heading = math.atan2(forward[1], forward[0])
    return math.degrees(heading + right), math.degrees(heading + left)


def _camera_for_fov(name: str, hfov_deg: float, vfov_deg: float, **kw) -> DepthCamera:
    fx = 320.0 / math.tan(math.radians(hfov_deg) / 2)
    fy = 240.0 / math.tan(math.radians(vfov_deg) / 2)
    return DepthCamera(name, 640, 480, fx, fy, 319.5, 239.5, **kw)


# The Kinect's depth (IR) camera: 57.8 x 45 degrees, so fx = fy ~ 580 px. (525 px is the
# calibration of the colour camera that depth is often registered to; the TUM presets
# below carry their own registered calibrations.)
KINECT_V1 = _camera_for_fov("kinect_v1", 57.8, 45.0, min_range=0.6, max_range=4.0)
XTION_PRO_LIVE = _camera_for_fov("xtion_pro_live", 58.0, 45.0, min_range=0.8, max_range=3.5)
# The Xtion paper's inverse sensor model.
XTION_PAPER_MODEL = {"prob_hit": 0.95, "prob_miss": 0.40}

# TUM RGB-D benchmark calibrations (depth registered to colour), depth scale 5000.
# Valid depth in the fr1 captures starts at about 0.57 m, hence min_range 0.5.
TUM_FREIBURG1 = DepthCamera("tum_freiburg1", 640, 480, 517.3, 516.5, 318.6, 255.3,
                            min_range=0.5, max_range=4.0, depth_scale=5000.0)
TUM_FREIBURG2 = DepthCamera("tum_freiburg2", 640, 480, 520.9, 521.0, 325.1, 249.7,
                            min_range=0.5, max_range=4.0, depth_scale=5000.0)
TUM_FREIBURG3 = DepthCamera("tum_freiburg3", 640, 480, 535.4, 539.2, 320.1, 247.6,
                            min_range=0.5, max_range=4.0, depth_scale=5000.0)

# URG-04LX: 1024 steps per turn (0.352 deg), 682 beams centred on +x (240 deg).
_URG_STEP = 2 * math.pi / 1024
# Accuracy figures of the data sheets (URG: +-30 mm below 1 m, +-3% above) are read as 3 sigma.
# Mounts: the height at which logs without one put the scan plane (the Kinect paper's rig for
# the URG, a Pioneer-class robot's deck for the others); --laser-pose overrides it.
URG_04LX = LaserScanner("urg_04lx", 682, -340.5 * _URG_STEP, _URG_STEP, min_range=0.06,
                        max_range=4.0, noise_fraction=0.01, noise_floor=0.01,
                        mount=(0.0, 0.0, 0.36, 0.0, 0.0, 0.0))
UTM_30LX = LaserScanner("utm_30lx", 1081, math.radians(-135.0), math.radians(0.25),
                        min_range=0.1, max_range=30.0, noise_fraction=0.0, noise_floor=0.01,
                        mount=(0.0, 0.0, 0.30, 0.0, 0.0, 0.0))
# SICK LMS 200 / 291, the scanners of most CARMEN logs: 181 beams over 180 deg (the 0.5 deg
# modes give 361, which logs carry as their own geometry). They report "no return" as
# saturation values: 8.191 m (8 m mode), 32.767 m (0x7FFF mm) and 81.91 m (80 m mode);
# readings up to 0.1 m below a code (no_return_tolerance) are taken as the code.
_SICK_CODES = (8.191, 32.767, 81.91)
SICK_LMS200 = LaserScanner("sick_lms200", 181, -math.pi / 2, math.pi / 180, min_range=0.01,
                           max_range=80.0, noise_floor=0.01, no_return_codes=_SICK_CODES,
                           mount=(0.0, 0.0, 0.30, 0.0, 0.0, 0.0))
SICK_LMS291 = SICK_LMS200.replace(name="sick_lms291")

# The Xtion paper's robot laser (PatrolBot): 512 readings over 180 degrees. Its range and
# noise are not given there; those of a URG-class scanner are assumed.
PATROLBOT_LASER = LaserScanner("patrolbot_laser", 512, -math.pi / 2, math.pi / 511,
                               min_range=0.06, max_range=5.6, noise_fraction=0.01,
                               noise_floor=0.01, mount=(0.0, 0.0, 0.30, 0.0, 0.0, 0.0))



@dataclass(frozen=True)
class LidarScanner(_Scanner):
    """A spinning multi-beam LiDAR (Velodyne, Ouster) in its sensor frame (x forward, y left,
    z up), whose sweep is a range image of shape ``(rings, columns)``.

    Row ``r`` is the beam at ``elevations[r]`` (radians above the x-y plane; row 0 the
    highest, as Ouster's destaggered images and most range-image tools order them); column
    ``c`` is at azimuth ``azimuth_start + c * 2π / columns`` (counter-clockwise from +x
    about +z). An unorganized cloud of such a scanner goes in as a point cloud with its
    origin instead (:meth:`OccupancyMap.insert_point_cloud`). Range noise as
    :class:`LaserScanner`'s. Readings of 0 (these scanners' "no return") give no
    information; +inf and readings at or beyond ``max_range`` clear up to it.
    """

    name: str
    elevations: tuple
    columns: int
    min_range: float
    max_range: float
    azimuth_start: float = 0.0
    noise_fraction: float = 0.0
    noise_floor: float = 0.0
    prob_hit: float = 0.7
    prob_miss: float = 0.4
    no_return_codes: tuple = ()
    no_return_tolerance: float = 0.1
    mount: tuple = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    noise: Optional[NoiseModel] = None

    def __post_init__(self) -> None:
        self._check_common()
        e = np.asarray(self.elevations, dtype=float)
        if e.ndim != 1 or len(e) < 1 or not np.all(np.isfinite(e)) or np.any(np.abs(e) > math.pi / 2):
            raise ValueError(f"{self.name}: elevations must be finite angles within ±90° (radians)")
        object.__setattr__(self, "elevations", tuple(float(v) for v in e))
        if int(self.columns) != self.columns or self.columns < 1:
            raise ValueError(f"{self.name}: columns must be an integer >= 1")
        if not math.isfinite(self.azimuth_start):
            raise ValueError(f"{self.name}: azimuth_start must be finite")

    @property
    def rings(self) -> int:
        """Rows of the range image: one per beam of the vertical fan."""
        return len(self.elevations)

    @property
    def beams(self) -> int:
        """Readings per sweep, rings x columns."""
        return self.rings * self.columns

    @property
    def azimuths(self) -> np.ndarray:
        """Column azimuths, radians."""
        return self.azimuth_start + np.arange(self.columns) * (2 * math.pi / self.columns)

    @property
    def vertical_fov_deg(self) -> float:
        """Angle between the lowest and the highest beam, degrees."""
        return math.degrees(max(self.elevations) - min(self.elevations))

    def layout(self, shape: tuple) -> BeamLayout:
        """The beam layout of a range image of ``shape`` (rings, columns) for the core."""
        if tuple(shape) != (self.rings, self.columns):
            raise ValueError(f"the range image has shape {tuple(shape)}, but scanner "
                             f"{self.name!r} gives ({self.rings}, {self.columns})")
        return BeamLayout(azimuth=self.azimuths, elevation=self.elevations)

    def directions(self) -> np.ndarray:
        """Unit beam directions (rings, columns, 3) in the sensor frame."""
        e = np.asarray(self.elevations)[:, None]
        a = self.azimuths[None, :]
        return np.stack(np.broadcast_arrays(np.cos(e) * np.cos(a), np.cos(e) * np.sin(a),
                                            np.sin(e)), axis=-1)



def _degrees(values) -> tuple:
    return tuple(math.radians(v) for v in values)


# Published beam layouts (the manufacturers' manuals; docs/conventions.md). Columns: the
# firings per ring in one turn at 10 Hz. Accuracy figures read as 3 sigma, as the lasers'.
# VLP-16 (Puck): 16 beams, -15° to +15° every 2°; 300,000 points/s: 1875 per ring; 100 m;
# +-3 cm.
VLP_16 = LidarScanner("vlp_16", _degrees(range(15, -16, -2)), 1875, min_range=0.5,
                      max_range=100.0, noise_floor=0.01)
# HDL-32E: 32 beams, +10.67° to -30.67° every 4/3°; 695,000 points/s: 2172 per ring; 100 m;
# +-2 cm.
HDL_32E = LidarScanner("hdl_32e", _degrees(10.67 - 4 / 3 * i for i in range(32)), 2172,
                       min_range=1.0, max_range=100.0, noise_floor=0.007)
# HDL-64E (S2, the KITTI scanner): an upper block of 32 beams from +2° to -8.33° every 1/3°
# and a lower block of 32 from -8.83° to -24.33° every 1/2°; 1.33 M points/s: 2083 per ring;
# 120 m; +-2 cm.
HDL_64E = LidarScanner("hdl_64e", _degrees([2.0 - i / 3 for i in range(32)] +
                                           [-8.83 - i / 2 for i in range(32)]), 2083,
                       min_range=0.9, max_range=120.0, noise_floor=0.007)
# Ouster OS1 (Rev 6/7): 45° of uniformly spaced beams (+22.5° to -22.5°), 1024 columns at
# 10 Hz; 0.3 m to 120 m (the range at 80% reflectivity); +-3 cm.
OS1_64 = LidarScanner("os1_64", tuple(np.radians(np.linspace(22.5, -22.5, 64))), 1024,
                      min_range=0.3, max_range=120.0, noise_floor=0.01, azimuth_start=math.pi)
OS1_128 = OS1_64.replace(name="os1_128", elevations=tuple(np.radians(np.linspace(22.5, -22.5, 128))))

PRESETS: dict[str, Sensor] = {
    s.name: s
    for s in (KINECT_V1, XTION_PRO_LIVE, TUM_FREIBURG1, TUM_FREIBURG2, TUM_FREIBURG3, URG_04LX,
              UTM_30LX, SICK_LMS200, SICK_LMS291, PATROLBOT_LASER, VLP_16, HDL_32E, HDL_64E,
              OS1_64, OS1_128)
}


# Rotation taking optical-frame vectors (z forward, x right, y down) to a body frame
# (x forward, y left, z up).
BODY_FROM_OPTICAL = np.array(
    [[0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)


def mount(x: float = 0.0, y: float = 0.0, z: float = 0.0, yaw: float = 0.0,
          optical: bool = False) -> np.ndarray:
    """A body-from-sensor transform: a translation and a yaw (radians) about body z.

    With ``optical=True`` the sensor's frame is an optical camera frame looking along the
    mount's +x.
    """
    t = planar_pose(x, y, yaw, z)
    return t @ BODY_FROM_OPTICAL if optical else t


@dataclass
class Rig:
    """Sensors fixed on one body. ``mounts[name]`` is the body-from-sensor transform."""

    sensors: dict[str, Sensor]
    mounts: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in self.sensors:
            if name not in self.mounts:
                raise ValueError(f"rig sensor {name!r} has no mount")
            self.mounts[name] = as_pose(self.mounts[name], f"mount of {name!r}")

    def pose_of(self, name: str, body_pose: np.ndarray) -> np.ndarray:
        """World-from-sensor pose of sensor ``name`` for a world-from-body pose."""
        if name not in self.sensors:
            raise KeyError(f"rig has no sensor {name!r}; it has {', '.join(self.sensors)}")
        return as_pose(body_pose, "body_pose") @ self.mounts[name]

    def poses(self, body_pose: np.ndarray) -> Mapping[str, np.ndarray]:
        """World-from-sensor poses of every sensor."""
        return {name: self.pose_of(name, body_pose) for name in self.sensors}


def kinect_laser_rig(camera: DepthCamera = KINECT_V1, laser: LaserScanner = URG_04LX,
                     camera_height: float = 0.30, laser_above_camera: float = 0.06) -> Rig:
    """The Kinect paper's rig: a laser scanner on top of the camera, both facing +x."""
    return Rig(
        sensors={"camera": camera, "laser": laser},
        mounts={
            "camera": mount(z=camera_height, optical=True),
            "laser": mount(z=camera_height + laser_above_camera),
        },
    )


def _preset(value, kind, what: str):
    if isinstance(value, kind):
        return value
    key = str(value).lower().replace("-", "_")
    if not isinstance(PRESETS.get(key), kind):
        known = sorted(k for k, v in PRESETS.items() if isinstance(v, kind))
        raise ValueError(f"unknown {what} preset {value!r}; known: {', '.join(known)}")
    return PRESETS[key]


def camera_preset(camera: Union[DepthCamera, str]) -> DepthCamera:
    """A DepthCamera, or the preset of that name."""
    return _preset(camera, DepthCamera, "camera")


def laser_preset(scanner: Union[LaserScanner, str]) -> LaserScanner:
    """A LaserScanner, or the preset of that name."""
    return _preset(scanner, LaserScanner, "laser")


def lidar_preset(scanner: Union[LidarScanner, str]) -> LidarScanner:
    """A LidarScanner, or the preset of that name (vlp_16, hdl_32e, hdl_64e, os1_64, os1_128)."""
    return _preset(scanner, LidarScanner, "LiDAR")


def laser_mount(scanner: LaserScanner, laser_pose=None) -> tuple[np.ndarray, list]:
    """The robot-from-scanner transform for logs with 2D robot poses: ``laser_pose``
    (x, y, z, roll, pitch, yaw) if given, else the scanner's ``mount`` (said in the notes)."""
    if laser_pose is None:
        x, y, z, roll, pitch, yaw = scanner.mount
        note = (f"laser mounted {z:g} m above the robot's origin ({scanner.name}'s default"
                + (f", offset {x:g} {y:g}, roll/pitch/yaw {roll:g} {pitch:g} {yaw:g}"
                   if any((x, y, roll, pitch, yaw)) else "")
                + "); --laser-pose X Y Z ROLL PITCH YAW to change")
        return scanner.mount_pose, [note]
    values = [float(v) for v in laser_pose]
    if len(values) != 6 or not all(math.isfinite(v) for v in values):
        raise ValueError(f"laser_pose must be 6 finite numbers (x y z roll pitch yaw), got "
                         f"{laser_pose}")
    return euler_pose(*values), []
