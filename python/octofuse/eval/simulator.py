"""Renders realistic depth images and laser scans of a scene (Open3D ``RaycastingScene``).

Depth images: exact pinhole intrinsics, pixels nearer than ``min_range`` or beyond
``max_range`` read 0 (as a Kinect's do), Gaussian depth noise ``sigma = k·z²`` (or the
camera's noise model), seeded random dropout and holes at grazing incidence. Laser scans: the
scanner's beam angles, range noise ``max(floor, fraction·r)`` (or the scanner's noise
model), readings below ``min_range`` NaN (no information),
beams without a hit within ``max_range`` +inf (no return). Same seed, same calls → the same
captures.
"""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

from octofuse.poses import as_pose
from octofuse.captures import DepthFrame, LaserScan
from octofuse.eval.scenes import Scene
from octofuse._support.extras import require
from octofuse.sensors import (KINECT_V1, OS1_64, PATROLBOT_LASER, URG_04LX, VLP_16,
                              XTION_PRO_LIVE, DepthCamera, LaserScanner, LidarScanner, Rig,
                              kinect_laser_rig, mount)


class Simulator:
    """Ray casts against a scene's mesh.

    Args:
        scene: the scene to render.
        seed: seeds every random draw (noise, dropout).
        dropout: share of valid pixels randomly reading 0.
        grazing_deg: pixels whose ray meets the surface at more than this angle from its
            normal read 0 (None: no grazing holes).
        noise: add sensor noise.
    """

    def __init__(self, scene: Scene, seed: int = 0, dropout: float = 0.01,
                 grazing_deg: Optional[float] = 85.0, noise: bool = True) -> None:
        o3d = require("open3d", "the simulator")  # heavy: imported only when simulating

        self.scene = scene
        self.rng = np.random.default_rng(seed)
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"dropout must lie in [0, 1), got {dropout}")
        self.dropout, self.grazing_deg, self.noise = dropout, grazing_deg, noise
        v, t, self.triangle_object = scene.mesh()
        self._o3d = o3d
        self._scene = o3d.t.geometry.RaycastingScene()
        mesh = o3d.t.geometry.TriangleMesh()
        mesh.vertex.positions = o3d.core.Tensor(v.astype(np.float32))
        mesh.triangle.indices = o3d.core.Tensor(t.astype(np.int32))
        self._scene.add_triangles(mesh)

    def cast(self, origins: np.ndarray, directions: np.ndarray):
        """(t_hit in units of the direction's length, normals, object index or -1)."""
        rays = np.concatenate([np.broadcast_to(origins, directions.shape), directions], -1)
        out = self._scene.cast_rays(self._o3d.core.Tensor(rays.astype(np.float32)))
        t = out["t_hit"].numpy().astype(np.float64)
        ids = out["primitive_ids"].numpy().astype(np.int64)
        hit = np.isfinite(t)
        obj = np.full(t.shape, -1)
        obj[hit] = self.triangle_object[ids[hit]]
        return t, out["primitive_normals"].numpy().astype(np.float64), obj

    def depth_image(self, camera: DepthCamera, pose: np.ndarray, return_truth: bool = False):
        """A float32 depth image (H, W) in metres, 0 where nothing was measured.

        With ``return_truth`` also the noiseless depth of the same pixels (float64, 0 where
        the image reads 0): the truth of the camera's noise model's training pairs.
        """
        pose = as_pose(pose)
        v, u = np.mgrid[0:camera.height, 0:camera.width]
        rays_cam = np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy,
                             np.ones(u.shape)], -1)
        d = rays_cam @ pose[:3, :3].T  # z of each camera ray is 1, so t_hit is the depth
        t, normals, _ = self.cast(pose[:3, 3], d)
        depth = np.where(np.isfinite(t), t, 0.0)
        valid = depth > 0
        cos = np.abs(np.sum(normals * d, -1)) / np.linalg.norm(d, axis=-1)
        if self.grazing_deg is not None:
            valid &= cos >= np.cos(np.radians(self.grazing_deg))
        truth = depth
        if self.noise:
            sigma = camera.depth_sigma(
                depth, pixel_radius=np.hypot(rays_cam[..., 0], rays_cam[..., 1]),
                incidence=np.arccos(np.clip(cos, 0.0, 1.0)))
            depth = depth + self.rng.normal(size=depth.shape) * np.nan_to_num(sigma)
        if self.dropout > 0:
            valid &= self.rng.random(depth.shape) >= self.dropout
        valid &= (depth >= camera.min_range) & (depth <= camera.max_range)
        image = np.where(valid, depth, 0.0).astype(np.float32)
        return (image, np.where(valid, truth, 0.0)) if return_truth else image

    def scan(self, scanner, pose: np.ndarray, return_truth: bool = False):
        """Ranges in metres, (beams,) of a 2D :class:`LaserScanner` or the range image
        (rings, columns) of a :class:`LidarScanner`: NaN below min range, +inf without a
        return.

        With ``return_truth`` also the noiseless range of every beam (+inf without a hit).
        """
        pose = as_pose(pose)
        if isinstance(scanner, LidarScanner):
            a = np.broadcast_to(scanner.azimuths, (scanner.rings, scanner.columns))
            d = scanner.directions() @ pose[:3, :3].T
        else:
            a = scanner.angles
            d = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], -1) @ pose[:3, :3].T
        truth, normals, _ = self.cast(pose[:3, 3], d)
        r = truth
        if self.noise:
            cos = np.clip(np.abs(np.sum(normals * d, -1)), 0.0, 1.0)
            sigma = scanner.range_sigma(np.where(np.isfinite(r), r, 0), bearing=a,
                                        incidence=np.arccos(cos))
            r = r + self.rng.normal(size=r.shape) * np.nan_to_num(sigma)
        r = np.where(r > scanner.max_range, np.inf, r)
        r = np.where(r < scanner.min_range, np.nan, r)
        return (r, truth) if return_truth else r

    def capture(self, rig: Rig, body_pose: np.ndarray, timestamp: Optional[float] = None) -> dict:
        """One synchronised capture of every sensor of the rig: name -> capture."""
        out = {}
        for name, sensor in rig.sensors.items():
            pose = rig.pose_of(name, body_pose)
            if isinstance(sensor, DepthCamera):
                out[name] = DepthFrame(self.depth_image(sensor, pose), sensor, pose, timestamp)
            else:
                out[name] = LaserScan(self.scan(sensor, pose), sensor, pose, timestamp)
        return out

    def trajectory(self, rig: Rig, body_poses: Sequence[np.ndarray], rate_hz: float = 10.0) -> dict:
        """Captures along body poses: name -> list of captures (timestamps at rate_hz)."""
        out: dict = {name: [] for name in rig.sensors}
        for i, body in enumerate(body_poses):
            for name, c in self.capture(rig, body, i / rate_hz).items():
                out[name].append(c)
        return out


RIGS = {
    "kinect+urg04lx": lambda: kinect_laser_rig(KINECT_V1, URG_04LX),
    "xtion+urg04lx": lambda: kinect_laser_rig(XTION_PRO_LIVE, URG_04LX),
    "xtion+patrolbot": lambda: kinect_laser_rig(XTION_PRO_LIVE, PATROLBOT_LASER),
    "kinect": lambda: Rig({"camera": KINECT_V1}, {"camera": kinect_laser_rig().mounts["camera"]}),
    "urg04lx": lambda: Rig({"laser": URG_04LX}, {"laser": kinect_laser_rig().mounts["laser"]}),
    # a spinning LiDAR on a robot's mast (1 m up), alone or beside the Kinect
    "vlp16": lambda: Rig({"lidar": VLP_16}, {"lidar": mount(z=1.0)}),
    "os1_64": lambda: Rig({"lidar": OS1_64}, {"lidar": mount(z=1.0)}),
}


def rig_by_name(name: str) -> Rig:
    if name not in RIGS:
        raise ValueError(f"unknown rig {name!r}; known: {', '.join(RIGS)}")
    return RIGS[name]()
