"""Regenerates the tiny example captures in data/examples/ (one of each format).

    python scripts/make_examples.py

A 4 x 3 x 2.5 m box room with one box in it, seen by a downscaled Kinect (160x120) and a
URG-04LX from a few poses; ranges are exact (no noise) so the examples are reproducible.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from octofuse.captures import DepthFrame, LaserScan, PointCloud
from octofuse.io.npz import save_npz
from octofuse.io.ply import write_ply
from octofuse.sensors import KINECT_V1, URG_04LX, kinect_laser_rig

OUT = Path(__file__).resolve().parents[1] / "data" / "examples"
ROOM_LO, ROOM_HI = np.array([-2.0, -1.5, 0.0]), np.array([2.0, 1.5, 2.5])
BOX_LO, BOX_HI = np.array([1.0, -0.4, 0.0]), np.array([1.4, 0.3, 0.8])
CORRIDOR_END = 4.0  # x of the wall closing the corridor the CARMEN log's robot drives down
CAMERA = KINECT_V1.replace(name="kinect_v1_160x120", width=160, height=120, fx=KINECT_V1.fx / 4,
                           fy=KINECT_V1.fy / 4, cx=79.5, cy=59.5)


def cast(o, d):
    """Distance along unit-free rays d from o to the room's walls or the box."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t_wall = np.where(d > 0, (ROOM_HI - o) / d, (ROOM_LO - o) / d)
        t_wall = np.min(np.where(np.isfinite(t_wall), t_wall, np.inf), axis=-1)
        t1, t2 = (BOX_LO - o) / d, (BOX_HI - o) / d
        tmin = np.nanmax(np.minimum(t1, t2), axis=-1)
        tmax = np.nanmin(np.maximum(t1, t2), axis=-1)
    t_box = np.where((tmax >= tmin) & (tmin > 0), tmin, np.inf)
    return np.minimum(t_wall, t_box)


def planar_pose(x, y, yaw):
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def depth_frame(pose):
    v, u = np.mgrid[0:CAMERA.height, 0:CAMERA.width]
    rays = np.stack([(u - CAMERA.cx) / CAMERA.fx, (v - CAMERA.cy) / CAMERA.fy, np.ones(u.shape)], -1)
    t = cast(pose[:3, 3], rays @ pose[:3, :3].T)  # z of each ray is 1: t is the depth
    depth = np.where((t >= CAMERA.min_range) & (t <= CAMERA.max_range), t, 0.0)
    return np.round(depth * 1000).astype(np.uint16)  # millimetres, depth_scale 1000


def scan(pose):
    a = URG_04LX.angles
    d = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], -1) @ pose[:3, :3].T
    r = cast(pose[:3, 3], d)
    return np.where(r < URG_04LX.max_range, r, np.inf)


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    rig = kinect_laser_rig(camera=CAMERA)
    bodies = [planar_pose(-1.2, 0.0, 0.0), planar_pose(-1.0, 0.3, 0.3), planar_pose(-0.8, -0.3, -0.3)]
    frames = [DepthFrame(depth_frame(rig.pose_of("camera", b)), CAMERA, rig.pose_of("camera", b),
                         float(i) / 10) for i, b in enumerate(bodies)]
    scans = [LaserScan(scan(rig.pose_of("laser", b)), URG_04LX, rig.pose_of("laser", b),
                       float(i) / 10) for i, b in enumerate(bodies)]
    save_npz(OUT / "kinect_frame.npz", frames[0])
    save_npz(OUT / "kinect_sequence.npz", frames)
    save_npz(OUT / "urg_scan.npz", scans[0])
    save_npz(OUT / "urg_sequence.npz", scans)
    f = frames[0]
    v, u = np.nonzero(f.depth)
    z = f.depth[v, u] / 1000.0
    cam_pts = np.stack([(u - CAMERA.cx) * z / CAMERA.fx, (v - CAMERA.cy) * z / CAMERA.fy, z], -1)
    world = cam_pts @ f.pose[:3, :3].T + f.pose[:3, 3]
    save_npz(OUT / "room_cloud.npz", PointCloud(world, f.pose[:3, 3].copy()))
    write_ply(OUT / "room_cloud.ply", world)
    np.savetxt(OUT / "room_cloud.origin.txt", f.pose[:3, 3][None], fmt="%.6f")
    with open(OUT / "corridor_scans.log", "w") as log:
        log.write("# CARMEN log: a robot driving down a corridor 2 m wide, closed at x = "
                  f"{CORRIDOR_END:g} m\n")
        for i in range(5):
            x = 0.5 * i
            ang = -np.pi / 2 + np.arange(181) * np.pi / 180
            # every beam meets a wall: a side wall (y = +-1 m) or the end wall; an open
            # corridor's beams along it would be 28.6 m, 57.3 m long, or no return (which
            # clears the scanner's whole 80 m): a map reaching far past the corridor
            with np.errstate(divide="ignore"):
                side = 1.0 / np.abs(np.sin(ang))
                end = np.where(np.cos(ang) > 1e-12, (CORRIDOR_END - x) / np.cos(ang), np.inf)
            r = np.minimum(side, end)
            ranges = " ".join(f"{v:.3f}" for v in r)
            log.write(f"FLASER 181 {ranges} {x:.3f} 0.000 0.000 {x:.3f} 0.000 0.000 "
                      f"{i:.3f} sim {i:.3f}\n")
    print(f"wrote examples to {OUT}")


if __name__ == "__main__":
    main()
