"""Synthetic 640x480 Kinect frames (fixed seeds): a box room with a few boxes in it, and a
long-ray hall."""

from __future__ import annotations

import numpy as np

from octofuse.sensors import KINECT_V1, BODY_FROM_OPTICAL


def _ray_box(o, d, lo, hi):
    """Entry distance of rays o + t d into the box [lo, hi] (inf where missed)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - o) / d, (hi - o) / d
    tmin = np.nanmax(np.minimum(t1, t2), axis=-1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=-1)
    return np.where((tmax >= np.maximum(tmin, 0)) & (tmin > 0), tmin, np.inf)


def _ray_room_exit(o, d, lo, hi):
    with np.errstate(divide="ignore"):
        t = np.where(d > 0, (hi - o) / d, (lo - o) / d)
    return np.min(np.where(np.isfinite(t), t, np.inf), axis=-1)


def kinect_frame(seed: int = 0, yaw: float = 0.0, x: float = 0.0, y: float = 0.0):
    """(depth (480, 640) metres with 0 holes, world-from-camera pose) in a 6 x 5 x 2.6 m room."""
    boxes = np.random.default_rng(1234).uniform([-2.5, -2, 0], [2.5, 2, 1.2], size=(8, 3))
    return _frame(seed, yaw, x, y, 1.0, np.array([-3.0, -2.5, 0.0]), np.array([3.0, 2.5, 2.6]),
                  [(b, b + [0.5, 0.4, 0.7]) for b in boxes])


def hall_frame(seed: int = 0):
    """A long-ray frame: a 10 x 10 x 5 m hall seen from 2.5 m up, 7 m from the far wall, with
    pillars and crates (most rays 5.5-8 m long; no depth limit applied)."""
    rng = np.random.default_rng(4321)
    pillars = [(np.array([px, py, 0.0]), np.array([px + 0.5, py + 0.5, 5.0]))
               for px, py in rng.uniform([3.0, -4.5], [6.0, 4.0], size=(5, 2))]
    crates = [(b, b + [1.0, 0.8, 1.2]) for b in rng.uniform([3.0, -4.5, 0], [6.0, 4.0, 0], (8, 3))]
    return _frame(seed, 0.0, 0.0, 0.0, 2.5, np.array([-3.0, -5.0, 0.0]),
                  np.array([7.0, 5.0, 5.0]), pillars + crates)


def _frame(seed, yaw, x, y, height, room_lo, room_hi, boxes):
    rng = np.random.default_rng(seed)
    cam = KINECT_V1
    c, s = np.cos(yaw), np.sin(yaw)
    body = np.array([[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, height], [0, 0, 0, 1]])
    pose = body @ BODY_FROM_OPTICAL
    v, u = np.mgrid[0:cam.height, 0:cam.width]
    rays_cam = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones(u.shape)], -1)
    d = rays_cam @ pose[:3, :3].T
    o = pose[:3, 3]
    t = _ray_room_exit(o, d, room_lo, room_hi)
    for lo, hi in boxes:
        t = np.minimum(t, _ray_box(o, d, lo, hi))
    depth = t * 1.0  # z of the unnormalised ray is 1: t is the depth
    depth += rng.normal(size=depth.shape) * cam.noise_k * depth**2
    depth[rng.random(depth.shape) < 0.02] = 0.0
    return depth, pose


def back_project(depth, pose, camera=KINECT_V1):
    v, u = np.nonzero(depth > 0)
    z = depth[v, u]
    pts = np.stack([(u - camera.cx) * z / camera.fx, (v - camera.cy) * z / camera.fy, z], -1)
    return pts @ pose[:3, :3].T + pose[:3, 3]
