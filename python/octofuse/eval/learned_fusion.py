"""The third source paper's experiment in octofuse's setting: learn each sensor's σ, build
grids from point posteriors, fuse them weighted by the models, and count the cells wrong.

:func:`run_sensor_model_experiment` simulates the rig of a scene twice (a training run and a
test run with other seeds), fits a rigid and a learned noise model per sensor to the
training pairs, and on the test captures builds, on the 2D grid of a band around the
laser's plane (5 cm cells by default):

- each sensor's grid from point posteriors (eqs. 13–15) with its learned and its rigid σ;
- the fusion weighted by the models: co-located camera and laser points fused by Gaussian
  fusion (eqs. 17–20), the rest kept, one posterior grid of all (learned, and rigid σ);
- the independent opinion pool of the two learned single-sensor grids (eq. 16);
- octofuse's one-tree OctoMap fusion with the constant inverse sensor model and with the
  learned range-dependent one, projected over the band;

and scores each with the source's error E (eq. 29, cells whose state differs from the ground
truth). :data:`SOURCE_TABLE_I` holds the source's figures.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

from octofuse._support.extras import require
from octofuse.eval.fusion import fuse
from octofuse.eval.metrics import occupancy_scores, project_on
from octofuse.eval.point_grids import fuse_points, points_with_sigma, posterior_grid
from octofuse.eval.scenes import GroundTruth, Scene, project_ground_truth, voxelize
from octofuse.eval.sensor_models import (fit_both, simulated_camera_samples,
                                         simulated_laser_samples)
from octofuse.eval.simulator import Simulator, rig_by_name
from octofuse.grid2d import Grid
from octofuse.map import OccupancyMap
from octofuse.sensors import DepthCamera

#: The source's Table I (cells wrong, eq. 29): its stereo camera and IR sensor.
SOURCE_TABLE_I = {"stereo, learned": 1160, "stereo, rigid": 1279, "IR, learned": 1070,
                  "IR, rigid": 1070, "fused, learned": 956, "fused, rigid": 1214,
                  "opinion pool": 1063}
#: The source's likelihood ratios learned/rigid per axis.
SOURCE_RATIOS = {"stereo": (1.21, 1.10, 1.13), "IR": (3.67, 27.4, 2.34e4)}

# our rows and the source's row each stands beside
ROWS = [("camera, learned σ", "stereo, learned"), ("camera, rigid σ", "stereo, rigid"),
        ("laser, learned σ", "IR, learned"), ("laser, rigid σ", "IR, rigid"),
        ("fused, learned σ", "fused, learned"), ("fused, rigid σ", "fused, rigid"),
        ("opinion pool", "opinion pool"), ("one tree, constant model", None),
        ("one tree, learned model", None)]


@dataclass
class SensorModelExperiment:
    scene: str
    resolution: float
    band: tuple
    fits: dict  # "camera" / "laser" -> FitReport
    grids: dict  # row name -> Grid
    ground_truth: GroundTruth  # 2D, the band's
    errors: dict  # row name -> E
    scores: dict  # row name -> occupancy_scores
    pairs_fused: dict = field(default_factory=dict)  # "learned"/"rigid" -> co-located pairs
    maps: dict = field(default_factory=dict)  # the one-tree maps

    def ratio_table(self) -> str:
        lines = [f"{'sensor':>7} {'pairs':>7} {'rigid σ mm':>10} {'ratio train':>11} "
                 f"{'ratio held-out':>14} | source (x, y, z)"]
        src = {"camera": "stereo", "laser": "IR"}
        for name, f in self.fits.items():
            r = f.row()
            lines.append(f"{name:>7} {r['pairs']:>7} {r['rigid_sigma_mm']:>10.2f} "
                         f"{r['ratio_train']:>11.3f} {r['ratio_heldout']:>14.3f} | "
                         f"{src[name]} {SOURCE_RATIOS[src[name]]}")
        return "\n".join(lines)

    def table(self) -> str:
        lines = [f"Table I, {self.scene}, 2D grid of z in [{self.band[0]:.2f}, {self.band[1]:.2f}] m "
                 f"at {self.resolution} m ({int((self.ground_truth.state != -1).sum())} scored cells)",
                 f"{'grid':>26} {'E':>6} {'occupied':>8} {'precision':>9} {'recall':>6} | source"]
        for ours, theirs in ROWS:
            s = self.scores[ours]
            src = "-" if theirs is None else f"{theirs} {SOURCE_TABLE_I[theirs]}"
            lines.append(f"{ours:>26} {self.errors[ours]:>6} {s['map_occupied']:>8} "
                         f"{_f(s['precision']):>9} {_f(s['recall']):>6} | {src}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {"scene": self.scene, "resolution": self.resolution, "band": list(self.band),
                "likelihood_ratios": {k: f.row() for k, f in self.fits.items()},
                "errors": dict(self.errors), "source_table_i": SOURCE_TABLE_I,
                "source_ratios": SOURCE_RATIOS, "pairs_fused": dict(self.pairs_fused)}

    def __str__(self) -> str:
        return self.ratio_table() + "\n\n" + self.table()


def _f(v) -> str:
    return "-" if v is None else f"{v:.3f}"


def _xy(points, sigma):
    return points[:, :2], sigma[:, :2]


def run_sensor_model_experiment(scene="kinect_laser_room", resolution: float = 0.05,
                                trajectory: Optional[str] = None, seed: int = 0,
                                stride: int = 4, tree_stride: int = 2, band_half: float = 0.1,
                                train_repeats: int = 1, max_samples: int = 8000,
                                restarts: int = 2, threads: int = 0,
                                fits: Optional[dict] = None) -> SensorModelExperiment:
    """Runs the experiment (see the module docstring). Training uses seed ``seed``, the
    test captures ``seed + 1``; ``fits`` may bring FitReports already made (keys "camera",
    "laser"). ``stride`` subsamples the camera's pixels for the point grids,
    ``tree_stride`` for the trees."""
    require("scipy", "the learned sensor models' experiment (octofuse.eval.learned_fusion)")
    scene_obj = Scene.load(scene) if isinstance(scene, str) else scene
    rig = rig_by_name(scene_obj.rig)
    cam_name = next(n for n, s in rig.sensors.items() if isinstance(s, DepthCamera))
    las_name = next(n for n, s in rig.sensors.items() if not isinstance(s, DepthCamera))
    if trajectory is None:
        trajectory = max(scene_obj.trajectories, key=lambda k: len(scene_obj.trajectories[k]))
    if fits is None:
        cam_s = simulated_camera_samples(scene_obj, trajectory=trajectory, seed=seed,
                                         stride=8, repeats=train_repeats)
        las_s = simulated_laser_samples(scene_obj, trajectory=trajectory, seed=seed,
                                        repeats=4 * train_repeats)
        fits = {"camera": fit_both("camera (simulated)", cam_s, ("depth",), restarts=restarts,
                                   seed=seed, max_samples=max_samples),
                "laser": fit_both("laser (simulated)", las_s, ("range",), restarts=restarts,
                                  seed=seed, max_samples=max_samples)}
    bodies = scene_obj.trajectories[trajectory]
    captures = Simulator(scene_obj, seed=seed + 1).trajectory(rig, bodies)
    z_laser = float(rig.pose_of(las_name, bodies[0])[2, 3])
    band = (z_laser - band_half, z_laser + band_half)
    gt2 = project_ground_truth(voxelize(scene_obj, resolution), *band)

    grids: dict[str, Grid] = {}
    pts: dict = {}
    for kind in ("learned", "rigid"):
        for name, key in ((cam_name, "camera"), (las_name, "laser")):
            p, s = points_with_sigma(captures[name], getattr(fits[key], kind), stride, band)
            pts[(key, kind)] = _xy(p, s)
            grids[f"{key}, {kind} σ"] = posterior_grid(*pts[(key, kind)], gt2,
                                                       f"{key}, {kind} σ")
    pairs = {}
    for kind in ("learned", "rigid"):
        fp, fs, n = fuse_points(*pts[("laser", kind)], *pts[("camera", kind)])
        pairs[kind] = n
        grids[f"fused, {kind} σ"] = posterior_grid(fp, fs, gt2, f"fused, {kind} σ")
    grids["opinion pool"] = fuse(grids["laser, learned σ"], grids["camera, learned σ"],
                                 "opinion_pool", name="opinion pool")

    maps = {}
    for label, use in (("one tree, constant model", False), ("one tree, learned model", True)):
        m = OccupancyMap(resolution, threads=threads)
        for name, key in ((cam_name, "camera"), (las_name, "laser")):
            model = fits[key].learned if use else None
            for c in captures[name]:
                opts = {"stride": tree_stride} if key == "camera" else {}
                c.insert_into(m, model=model, **opts)
        maps[label] = m
        grids[label] = project_on(m, gt2, *band, name=label)
    scores = {k: occupancy_scores(g, gt2) for k, g in grids.items()}
    errors = {k: s["error_count"] for k, s in scores.items()}
    return SensorModelExperiment(scene_obj.name, resolution, band, fits, grids, gt2, errors,
                                 scores, pairs, maps)
