"""The fusion experiment of the source papers, end to end: simulate a rig in a scene, build
camera-only, laser-only and fused trees (one tree, each sensor with its own model), fuse
the single-sensor maps with the papers' baselines, and score everything on one ground truth.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from octofuse.eval.fusion import fuse
from octofuse.map import OccupancyMap
from octofuse.sensors.noise import NoiseModel
from octofuse.eval.metrics import ComparisonReport, Grid, compare, grid_of
from octofuse.eval.scenes import GroundTruth, Scene, voxelize
from octofuse.sensors import DepthCamera, Rig
from octofuse.eval.simulator import Simulator, rig_by_name


@dataclass
class FusionExperiment:
    scene: Scene
    rig: Rig
    ground_truth: GroundTruth
    maps: dict  # name -> OccupancyMap (camera, laser, fused)
    grids: list  # GridMaps scored, trees first, then the baselines
    report: ComparisonReport
    view_pose: np.ndarray  # heading of the rig, at the camera's position
    body_pose: np.ndarray  # the first body pose of the trajectory
    timings: dict = field(default_factory=dict)
    body_poses: Optional[np.ndarray] = None  # (F, 4, 4): every body pose of the run

    def save_maps(self, folder) -> list:
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        return [m.save(folder / f"{name}.bt") for name, m in self.maps.items()]


def view_pose(rig: Rig, body_pose: np.ndarray) -> np.ndarray:
    """The body's heading placed at the first camera's position (else the first sensor's):
    the viewpoint azimuths, elevations and distances are measured from."""
    name = next((n for n, s in rig.sensors.items() if isinstance(s, DepthCamera)),
                next(iter(rig.sensors)))
    view = np.array(body_pose, float)
    view[:3, 3] = rig.pose_of(name, body_pose)[:3, 3]
    return view


def run_fusion_experiment(scene: str | Scene = "kinect_laser_room", resolution: float = 0.05,
                          trajectory: Optional[str] = None, frames_per_pose: int = 1,
                          seed: int = 0, rig: Optional[str] = None,
                          camera_model: Optional[tuple] = None,
                          laser_model: Optional[tuple] = None,
                          two_grid_threshold: float = 0.55, threads: int = 0,
                          noise: bool = True, poses: Optional[np.ndarray] = None,
                          allow_uninformative_model: bool = False) -> FusionExperiment:
    """Runs the experiment along the scene's ``trajectory`` (default: its first) or along
    body ``poses`` (F, 4, 4); ``camera_model``/``laser_model`` are (hit, miss) probabilities
    (default: each sensor's own) or noise models (the range-dependent inverse model)."""
    timings = {}
    t0 = time.perf_counter()
    scene = Scene.load(scene) if isinstance(scene, str) else scene
    rig_obj = rig_by_name(rig or scene.rig)
    if poses is not None:
        bodies = np.asarray(poses, float).reshape(-1, 4, 4)
        if len(bodies) == 0:
            raise ValueError("no body poses given")
    else:
        if not scene.trajectories:
            raise ValueError(f"scene {scene.name!r} has no trajectory: give body poses "
                             "(--poses FILE)")
        name = trajectory or next(iter(scene.trajectories))
        if name not in scene.trajectories:
            raise ValueError(f"scene {scene.name!r} has no trajectory {name!r}; it has "
                             f"{', '.join(scene.trajectories)}")
        bodies = scene.trajectories[name]
    sim = Simulator(scene, seed=seed, noise=noise)
    captures = sim.trajectory(rig_obj, [b for b in bodies for _ in range(frames_per_pose)])
    timings["simulate_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    models = {}
    for sensor_name, sensor in rig_obj.sensors.items():
        model = camera_model if isinstance(sensor, DepthCamera) else laser_model
        if isinstance(model, str):  # a noise-model file
            model = NoiseModel.load(model)
        if isinstance(model, NoiseModel):
            models[sensor_name] = {"model": model}
        else:
            models[sensor_name] = {} if model is None else {"prob_hit": model[0], "prob_miss": model[1]}
    maps = {n: OccupancyMap(resolution, threads=threads,
                            allow_uninformative_model=allow_uninformative_model)
            for n in (*rig_obj.sensors, "fused")}
    frames = 0
    for sensor_name, items in captures.items():
        for c in items:
            c.insert_into(maps[sensor_name], **models[sensor_name])
            c.insert_into(maps["fused"], **models[sensor_name])
            frames += 1
    timings["insert_s"] = time.perf_counter() - t0
    timings["frames"] = frames

    t0 = time.perf_counter()
    gt = voxelize(scene, resolution)
    grids: list[Grid] = [grid_of(m, gt, n) for n, m in maps.items()]
    singles = [g for g in grids if g.name != "fused"]
    if len(singles) == 2:
        grids.append(fuse(singles[0], singles[1], "two_grid", two_grid_threshold, name="two_grid"))
        grids.append(fuse(singles[0], singles[1], "opinion_pool", name="opinion_pool"))
    view = view_pose(rig_obj, bodies[0])
    report = compare(grids, gt, scene.name, view, reference="fused")
    report.notes += same_as_fused_notes(grids, gt, frames_per_sensor=len(bodies) * frames_per_pose)
    timings["evaluate_s"] = time.perf_counter() - t0
    return FusionExperiment(scene, rig_obj, gt, maps, grids, report, view, bodies[0], timings,
                            np.asarray(bodies, float))


def same_as_fused_notes(grids: list, gt: GroundTruth, frames_per_sensor: int) -> list:
    """A note naming the fusion baselines whose states equal the one tree's in every scored
    cell, and why (their rows in the table are then identical)."""
    by_name = {g.name: g for g in grids}
    fused = by_name.get("fused")
    same = [n for n in ("two_grid", "opinion_pool") if n in by_name and fused is not None
            and np.array_equal(by_name[n].state[gt.state != -1], fused.state[gt.state != -1])]
    if not same:
        return []
    text = (f"{' and '.join(same)} {'equal' if len(same) > 1 else 'equals'} fused in every "
            "scored cell, hence the same rows: the opinion pool multiplies the two posteriors' "
            "odds, which is the one tree's sum of log-odds; ")
    if frames_per_sensor == 1:
        text += ("two-grid fusion (P > 0.55 read as 1) changes a state only where one "
                 "sensor's misses outweigh the other's hits, which takes more than one frame "
                 "per sensor")
    else:
        text += ("on these data no cell is clamped differently, and no occupied reading "
                 "(P > 0.55, read as 1 by two-grid fusion) is outweighed by the other "
                 "sensor's misses")
    return [text]


def write_plots(exp: FusionExperiment, folder, fmt: str = "png") -> list:
    """The experiment's figures: slice at the laser's height with the trajectory and its
    sensors' fields of view at every pose, azimuth coverage, recall against distance,
    occupied voxels (top-down and oblique), and a picture of each tree (``view_NAME.png``,
    as ``octofuse view --png`` draws it, all on one extent and one height scale)."""
    from octofuse.eval import plots
    from octofuse.viewer import render_png, shared_limits, shared_z_range, view_of

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    laser = next((n for n, s in exp.rig.sensors.items() if not isinstance(s, DepthCamera)), None)
    z = exp.rig.pose_of(laser, exp.body_pose)[2, 3] if laser else exp.view_pose[2, 3]
    trees = [g for g in exp.grids if g.name in exp.maps]
    bodies = exp.body_pose[None] if exp.body_poses is None else exp.body_poses
    sensor_poses = np.stack([exp.rig.pose_of(n, b) for b in bodies for n in exp.rig.sensors])
    views = {name: view_of(m, poses=sensor_poses) for name, m in exp.maps.items()}
    limits, z_range = shared_limits(list(views.values())), shared_z_range(list(views.values()))
    pictures = [render_png(views[name], folder / f"view_{name}.png",
                           f"{exp.scene.name}: {name} ({m.voxel_counts()['occupied']} occupied "
                           f"voxels)", limits=limits, z_range=z_range).path
                for name, m in exp.maps.items()]
    return [
        plots.plot_slice(exp.grids, exp.ground_truth, z, folder / f"slice.{fmt}",
                         f"{exp.scene.name}: slice at the laser's height, z = {z:.2f} m",
                         rig=exp.rig, body_pose=bodies),
        plots.plot_azimuth_coverage(exp.report, folder / f"azimuth_coverage.{fmt}",
                                    [g.name for g in trees]),
        plots.plot_recall_vs_distance(exp.report, folder / f"recall_vs_distance.{fmt}",
                                      [g.name for g in trees]),
        plots.plot_occupied_3d(exp.maps, folder / f"occupied_3d.{fmt}", sensor_poses,
                               f"{exp.scene.name}: occupied voxels"),
        *pictures,
    ]
