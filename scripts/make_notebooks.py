"""Writes the notebooks in notebooks/ (stored without outputs; the tests execute them).

    python3 scripts/make_notebooks.py [FOLDER]

The same bytes on every run: cells get stable ids (``cell-00``, ``cell-01``, ...).
"""

from __future__ import annotations

from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

OUT = Path(__file__).resolve().parents[1] / "notebooks"

SETUP = """\
import os, tempfile
from pathlib import Path
import numpy as np
from IPython.display import Image, display
FIGURES = Path(os.environ.get("OCTOFUSE_FIGURES", tempfile.mkdtemp(prefix="octofuse-figures-")))
FIGURES.mkdir(parents=True, exist_ok=True)
"""

KINECT = [
    new_markdown_cell("""\
# Kinect + laser in one octree: field of view and minimum range

Reproduces *Improvement of Kinect sensor capabilities by fusion with laser sensing data using
octree*: a Kinect (57.8° × 45°, nothing nearer than 0.6 m) with a URG-04LX laser on top
(240°, from 6 cm) insert into **one** OctoMap tree. The scene is the bundled
`kinect_laser_room`: walls with a door and a corridor opening, furniture, and a post
0.38 m in front of the rig, in the laser's plane and inside the camera's minimum range."""),
    new_code_cell(SETUP + """\
from octofuse.eval.experiments import run_fusion_experiment, write_plots
exp = run_fusion_experiment("kinect_laser_room", resolution=0.05, seed=0)
exp.timings"""),
    new_markdown_cell("""\
## Occupied and empty volumes per sensor (the paper's Figs. 5–7)
Occupied voxels of the camera-only, laser-only and fused trees, and the volumes each holds."""),
    new_code_cell("""\
from octofuse.eval import plots
display(Image(filename=plots.plot_occupied_3d(exp.maps, FIGURES / "occupied_3d.png")))
volumes = {name: (m.stats.occupied_volume, m.stats.free_volume) for name, m in exp.maps.items()}
for name, (occ, free) in volumes.items():
    print(f"{name:>7}: occupied {occ:6.3f} m^3, empty {free:6.2f} m^3")"""),
    new_markdown_cell("""\
## Field of view
Azimuth bins (1°) that hold ground-truth obstacles between 5 cm and 2 m above the floor, and
those in which each map holds a correctly occupied voxel."""),
    new_code_cell("""\
figs = write_plots(exp, FIGURES)
display(Image(filename=str(FIGURES / "azimuth_coverage.png")))
fov = {r.name: r.fov["horizontal"].covered_degrees for r in exp.report.maps}
print({k: fov[k] for k in ("camera", "laser", "fused")},
      f"gain over the camera: {fov['fused'] - fov['camera']:.0f} degrees")"""),
    new_markdown_cell("""\
## The obstacle 0.38 m in front of the rig (the paper's Figs. 10–12)
The slice at the laser's height: the camera map has nothing at the post, the fused map has it."""),
    new_code_cell("""\
display(Image(filename=str(FIGURES / "slice.png")))
display(Image(filename=str(FIGURES / "recall_vs_distance.png")))
near = {r.name: r.objects["near_obstacle"] for r in exp.report.maps}
nearest = {r.name: r.range["nearest_detected"] for r in exp.report.maps}
print(near, nearest)"""),
    new_markdown_cell("## All metrics"),
    new_code_cell("print(exp.report.table())"),
    new_code_cell("""\
# the findings this notebook stands for
assert fov["fused"] >= fov["laser"] >= fov["camera"] and fov["camera"] <= 57.8 + 1
assert fov["fused"] - fov["camera"] > 90
assert near["fused"]["detected"] and near["laser"]["detected"] and not near["camera"]["detected"]
assert nearest["fused"] < 0.45 < 0.6 < nearest["camera"]
rec = {r.name: r.scores["recall"] for r in exp.report.maps}
assert rec["fused"] > max(rec["camera"], rec["laser"])"""),
]

XTION = [
    new_markdown_cell("""\
# Xtion + laser in the lab: fusion methods compared

Reproduces *Map building based on a Xtion Pro Live RGBD and a laser sensor*: a robot drives
the middle corridor of a 5.0 m × 7.06 m lab with an Xtion and a 512-reading, 180° laser,
ending turned 45° towards a wall with a door. The paper builds one 2D grid per sensor
(5 cm cells) and fuses them afterwards (its eqs. 4–5, T_o = 0.55); here that two-grid fusion
and the independent opinion pool are compared with octofuse's one-tree log-odds fusion,
in 3D and projected to the paper's 2D grids."""),
    new_code_cell(SETUP + """\
from octofuse.eval.experiments import run_fusion_experiment
from octofuse.sensors import XTION_PAPER_MODEL
paper = (XTION_PAPER_MODEL["prob_hit"], XTION_PAPER_MODEL["prob_miss"])
exp = run_fusion_experiment("xtion_lab", resolution=0.05, trajectory="corridor", seed=0,
                            camera_model=paper, laser_model=paper)
print(exp.report.table())"""),
    new_markdown_cell("""\
## The paper's 2D grids (5 cm cells)
Each tree projected over the band 0.05–1.0 m (a cell is occupied if any voxel of its column
in the band is), then the single-sensor grids fused both ways."""),
    new_code_cell("""\
from octofuse.eval.fusion import fuse
from octofuse.eval.metrics import project_on
from octofuse.eval.scenes import project_ground_truth
from octofuse.eval.metrics import compare
band = (0.05, 1.0)
gt2 = project_ground_truth(exp.ground_truth, *band)
grids = [project_on(exp.maps[n], gt2, *band, name=n) for n in ("camera", "laser", "fused")]
names = {"camera": "RGBD", "laser": "laser", "fused": "one-tree fusion"}
grids.append(fuse(grids[1], grids[0], "two_grid", name="two_grid"))
grids.append(fuse(grids[1], grids[0], "opinion_pool", name="opinion_pool"))
rep2d = compare(grids, gt2, "xtion_lab 2D", exp.view_pose, reference="two_grid")
print(rep2d.table())
from octofuse.eval import plots
# the five 2D grids scored above, against the 2D ground truth, with the robot at its first pose
display(Image(filename=plots.plot_slice(
    grids, gt2, None, FIGURES / "lab_grids_2d.png",
    f"xtion_lab: the 2D grids scored (band {band[0]}–{band[1]} m, 5 cm cells)",
    rig=exp.rig, body_pose=exp.body_pose)))
# and the trees themselves, sliced at the laser's height
z = exp.rig.pose_of("laser", exp.body_pose)[2, 3]
trees = [g for g in exp.grids if g.name in ("camera", "laser", "fused")]
display(Image(filename=plots.plot_slice(
    trees, exp.ground_truth, z, FIGURES / "lab_slice.png",
    f"xtion_lab: slice at the laser's height, z = {z:.2f} m", rig=exp.rig,
    body_pose=exp.body_pose)))"""),
    new_markdown_cell("""\
## Tables 1–2: occupied cells and Mahalanobis distances
The paper reports occupied-cell counts (laser 2180, RGBD 1151, fused 2906) and the mean
Mahalanobis distance of each single-sensor map's occupied cells to the fused map's
distribution (laser 2.1603, RGBD 1.4863)."""),
    new_code_cell("""\
rows = {r.name: r for r in rep2d.maps}
print(f"{'map':>12} {'ours: cells':>12} {'maha mean':>10} {'maha var':>9} | paper: cells, maha mean")
for ours, theirs in (("laser", (2180, 2.1603)), ("camera", (1151, 1.4863)), ("two_grid", (2906, None))):
    r = rows[ours]
    print(f"{ours:>12} {r.scores['map_occupied']:>12} {r.mahalanobis['mean']:>10.4f} "
          f"{r.mahalanobis['variance']:>9.4f} | {theirs[0]}, {theirs[1]}")"""),
    new_markdown_cell("""\
What agrees: as in the paper, the fused grid holds more occupied cells than either sensor's
but fewer than their sum (both sensors see the walls ahead), and the laser's cells lie
further from the fused distribution than the RGBD's (mean Mahalanobis distance about 1.6
against 1.1 here, 2.16 against 1.49 in the paper): the fused map's mass sits where the camera
looks, while the laser adds cells all around the robot. What differs: the paper's laser grid
holds about twice the RGBD grid's cells (2180 against 1151), ours about as many (some 840
against 930). Our simulated lab is smaller and cleaner than the authors' (furniture of
boxes, 16 poses, a 5.6 m laser in a 5 m room), so the laser meets fewer distinct surfaces,
while the camera's 2D projection keeps everything it sees between 5 cm and 1 m (desk tops,
chair seats) that a single laser plane misses; absolute counts depend on the room and the
path, not on the method."""),
    new_code_cell("""\
errors = {r.name: r.scores["error_count"] for r in rep2d.maps}
print("cell-state error E per 2D map:", errors)
# the effect of the sensor model: OctoMap's default (0.7/0.4) against the paper's (0.95/0.40)
default = run_fusion_experiment("xtion_lab", resolution=0.05, trajectory="corridor", seed=0)
for label, e in (("octomap 0.70/0.40", default), ("paper 0.95/0.40", exp)):
    r = {m.name: m.scores for m in e.report.maps}
    print(f"{label}: fused occupied {r['fused']['map_occupied']}, precision "
          f"{r['fused']['precision']:.3f}, recall {r['fused']['recall']:.3f}")"""),
    new_code_cell("""\
# the findings this notebook stands for
s = {r.name: r.scores for r in rep2d.maps}
singles = s["laser"]["map_occupied"] + s["camera"]["map_occupied"]
assert max(s["laser"]["map_occupied"], s["camera"]["map_occupied"]) < s["two_grid"]["map_occupied"] < singles
assert s["fused"]["recall"] > max(s["laser"]["recall"], s["camera"]["recall"])
assert rows["laser"].mahalanobis["mean"] > rows["camera"].mahalanobis["mean"]
assert errors["fused"] < min(errors["camera"], errors["laser"])"""),
]

REAL = [
    new_markdown_cell("""\
# Real captures: TUM fr1/xyz (Kinect) and a URG-04LX log

The real sensor data in `../shared/data` (not part of the package: every cell below skips
when it is absent): the first 37 depth frames of TUM RGB-D `freiburg1_xyz` with their
motion-capture poses, inserted into one tree, and a Hokuyo URG-04LX log of a wheeled robot
with odometry poses."""),
    new_code_cell(SETUP + """\
import time
DATA = Path("..") / "shared" / "data"
if not DATA.is_dir():
    DATA = Path.cwd().parent.parent / "shared" / "data"
HAVE_DATA = (DATA / "tum_fr1_xyz").is_dir() and (DATA / "urg04lx_breezyslam").is_dir()
print("real data:", DATA.resolve() if HAVE_DATA else "not found, skipping")"""),
    new_code_cell("""\
if HAVE_DATA:
    from octofuse import OccupancyMap
    from octofuse.datasets import TumRgbd
    tum = TumRgbd(DATA / "tum_fr1_xyz")
    frames = list(tum)
    speeds, maps = {}, {}
    for method in ("exact", "projective"):
        m = OccupancyMap(0.05)
        start = time.perf_counter()
        for f in frames:
            f.insert_into(m, method=method)
        speeds[method] = len(frames) / (time.perf_counter() - start)
        maps[method] = m
    print(f"{len(frames)} frames ({tum.skipped} without a pose within 20 ms)")
    for k, m in maps.items():
        print(f"{k:>10}: {speeds[k]:5.1f} frames/s, {m.stats}")
    same = maps["exact"].compare(maps["projective"])
    print(f"projective vs exact: {same.agree / same.both:.4f} of the voxels known in both "
          "agree in state")"""),
    new_code_cell("""\
if HAVE_DATA:
    from octofuse.eval import plots
    display(Image(filename=plots.plot_occupied_3d({"TUM fr1/xyz, exact": maps["exact"]},
                                                  FIGURES / "tum_3d.png")))"""),
    new_code_cell("""\
if HAVE_DATA:
    from octofuse.datasets import HokuyoLog
    from octofuse.grid2d import project
    log = HokuyoLog(DATA / "urg04lx_breezyslam" / "exp2.dat")
    scans = OccupancyMap(0.05)
    start = time.perf_counter()
    for s in log:
        s.insert_into(scans)
    scan_rate = len(log) / (time.perf_counter() - start)
    grid = project(scans, 0.05, 2.0)  # the scan plane is at the URG mount, 0.36 m
    written = grid.save(FIGURES / "urg_map.yaml")
    print(f"{len(log)} scans at {scan_rate:.0f} scans/s; 2D map {grid.state.shape}, "
          f"{(grid.state == 1).sum()} occupied cells")
    display(Image(filename=str(FIGURES / "urg_map.png")))"""),
    new_code_cell("""\
# the findings this notebook stands for
if HAVE_DATA:
    assert len(frames) + tum.skipped == 37
    assert maps["exact"].stats.occupied_leaves > 1000
    # (the exact path is now about as fast as the projective one: README "Speed")
    assert same.agree / same.both > 0.999
    assert (grid.state == 1).sum() > 1000 and len(log) == 641"""),
]

SENSOR_MODELS = [
    new_markdown_cell("""\
# Learned sensor models: σ by maximum likelihood, and fusion weighted by them

Reproduces the third source paper (sensor modelling and fusion in 3D occupancy grids) in
octofuse's setting. A sensor's error is Gaussian, `p(z | x) = N(z; x, σ(I)²)`, with σ a
function of the sensor's own signal I (here the depth or range). The **rigid** model is one
constant σ fitted by maximum likelihood; the **learned** model is a network with one hidden
layer of 5 nodes and a softplus output, trained without any target σ by maximising
`Σ log N(z_i; x_i, σ(I_i)²)` over pairs (measured z, true x). Then: grids from the points'
posteriors (eqs. 13–15), fusion weighted by the models (eqs. 17–20), against the opinion
pool, scored by the error E (eq. 29, cells wrong); and octofuse's one-tree OctoMap fusion
with the constant and the learned range-dependent inverse sensor model.

The likelihood ratio is per sample: `exp(mean(log p_learned − log p_rigid))` on held-out
pairs (the geometric mean of the per-sample ratios; the total ratio of n pairs is its n-th
power). The source's figures can only be per sample (docs/sensor_models.md)."""),
    new_code_cell(SETUP + """\
import time
from octofuse.eval import plots, sensor_models as sm
from octofuse.eval.learned_fusion import SOURCE_RATIOS, SOURCE_TABLE_I, run_sensor_model_experiment
from octofuse.sensors import KINECT_V1, URG_04LX
start = time.perf_counter()
# the whole experiment: fits on a simulated training run (truth: the noiseless ray cast of the
# same pixel/beam), Table I on a test run; `octofuse demo --sensor-models` prints the same
exp = run_sensor_model_experiment("kinect_laser_room", 0.05, seed=0)
sim = exp.fits
cam_s, las_s = sim["camera"].samples, sim["laser"].samples
FIT = dict(restarts=2, max_samples=8000, seed=0)  # the experiment's fit settings
truth = {"camera": lambda z: KINECT_V1.noise_k * np.square(z), "laser": URG_04LX.range_sigma}
recovery = {}
for key, s in (("camera", cam_s), ("laser", las_s)):
    lo, hi = np.quantile(s.z, [0.02, 0.98])
    inside = (s.z >= lo) & (s.z <= hi)
    recovery[key] = sm.sigma_recovery(sim[key].learned, truth[key](s.x[inside]),
                                      {sim[key].learned.inputs[0]: s.z[inside]})
    print(f"{key}: {len(s)} pairs, learned σ vs the simulator's: max error "
          f"{recovery[key]['max_relative_error']:.1%}, RMS {recovery[key]['rms_relative_error']:.1%}")
display(Image(filename=plots.plot_sigma_curves(list(sim.values()), FIGURES / "sigma_simulated.png",
                                               truths={sim[k].name: truth[k] for k in sim})))"""),
    new_markdown_cell("""\
## Real captures
The Kinect frames of TUM fr1/xyz (odd frames against local planes fitted to the even frames'
points, motion-capture poses) and the URG-04LX log (each beam against the line fitted to its
20 neighbours, itself left out). docs/sensor_models.md says what each truth is and its own
error. Skipped when `../shared/data` is absent."""),
    new_code_cell("""\
DATA = Path("..") / "shared" / "data"
if not DATA.is_dir():
    DATA = Path.cwd().parent.parent / "shared" / "data"
HAVE_DATA = (DATA / "tum_fr1_xyz").is_dir() and (DATA / "urg04lx_breezyslam").is_dir()
real = {}
if HAVE_DATA:
    from octofuse.datasets import HokuyoLog
    tum_s = sm.tum_samples(DATA / "tum_fr1_xyz", stride=8)
    urg_s = sm.laser_line_samples(HokuyoLog(DATA / "urg04lx_breezyslam" / "exp2.dat"), every=8)
    real = {"camera": sm.fit_both("camera (TUM fr1/xyz Kinect)", tum_s, ("depth",), **FIT),
            "laser": sm.fit_both("laser (URG-04LX log)", urg_s, ("range",), **FIT)}
    display(Image(filename=plots.plot_sigma_curves(list(real.values()), FIGURES / "sigma_real.png")))
    for f in real.values():
        print(f"{f.name}: {f.samples.source}; truth: {f.samples.truth}")
else:
    print("real data not found, skipping")"""),
    new_markdown_cell("## Likelihood ratios learned / rigid, next to the source's"),
    new_code_cell("""\
print(f"{'fit':>30} {'pairs':>7} {'rigid σ mm':>10} {'train':>7} {'held-out':>8}")
for f in list(sim.values()) + list(real.values()):
    r = f.row()
    print(f"{f.name:>30} {r['pairs']:>7} {r['rigid_sigma_mm']:>10.2f} {r['ratio_train']:>7.3f} "
          f"{r['ratio_heldout']:>8.3f}")
print("source: stereo (x, y, z)", SOURCE_RATIOS["stereo"], " IR (x, y, z)", SOURCE_RATIOS["IR"])"""),
    new_markdown_cell("""\
## Table I in our setting
The Kinect + URG-04LX rig in `kinect_laser_room` along its sweep (7 poses), the models fitted
above on a training run (seed 0), scored on a test run (seed 1): the 2D grid (5 cm cells) of
the band ±10 cm around the laser's plane, where both sensors see the same walls."""),
    new_code_cell("""\
print(exp.table())
E = exp.errors
print("co-located pairs fused:", exp.pairs_fused)
display(Image(filename=plots.plot_slice([exp.grids[k] for k in ("camera, learned σ", "laser, learned σ",
                                                                 "fused, learned σ", "one tree, learned model")],
                                        exp.ground_truth, 0.0, FIGURES / "sensor_models_slice.png")))
print(f"{time.perf_counter() - start:.1f} s")"""),
    new_markdown_cell("""\
**What agrees with the source.** The learned model raises the likelihood of held-out frames
over the rigid one where σ varies with the signal: the depth camera's σ grows as z² (about
2.0× per sample in simulation, 1.5× on the real Kinect frames, between the source's stereo
figures 1.10–1.21 and its IR x figure 3.67); the simulated laser's σ = max(1 cm, 1%·r) much
less (1.07×). On the real URG-04LX log it gains nothing measurable on scans held out (about
0.99, against 1.03 on the scans it was trained on): within 0.5–3.5 m the log's errors,
against line fits, do not depend on the range, and the network's bumps fit particular walls. On the simulator, where σ is
known, the learned σ(z) is within 15% of it everywhere it has data (2–4% RMS; the largest
errors at the ends of the range, where pairs are few). Fusing the two sensors'
point grids gives fewer wrong cells than either sensor alone, as in the source (956 against
1070 and 1160).

**What does not.** Our ratios never approach the source's IR figures (27.4, 2.34e4): its IR
sensor's σ spans orders of magnitude with its voltage, ours about 28× (camera over 0.75–4 m)
and 4× (simulated laser). In Table I the learned model makes no material difference to the point-posterior
grids (camera, laser and fused within about ten cells of the rigid model's, the rigid one
even slightly ahead), where the source reports 956 against 1214; and the independent opinion
pool is as good as the model-weighted fusion, where the source found it no better than IR
alone. The reason is the scale: our σ (1–40 mm) is below the 5 cm cell and the points are
dense, so the union rule (eq. 15) saturates every cell next to a surface whatever σ is; σ
only moves where a cell boundary falls. Where the learned model does pay here is in the
octree: the range-dependent inverse sensor model lowers the one-tree map's error (and raises
its precision) against the constant model, and the one-tree maps have the fewest wrong cells
of all."""),
    new_code_cell("""\
# the findings this notebook stands for
assert all(r["max_relative_error"] < 0.15 and r["rms_relative_error"] < 0.04 for r in recovery.values())
fits = list(sim.values()) + list(real.values())
assert sim["camera"].heldout["ratio"] > 1.5 and 1.03 < sim["laser"].heldout["ratio"] < 1.2
if real:  # the real Kinect gains clearly; the real URG not measurably, on scans held out
    assert real["camera"].heldout["ratio"] > 1.3 and 0.97 < real["laser"].heldout["ratio"] < 1.03
    assert real["laser"].train["ratio"] > real["laser"].heldout["ratio"]
assert max(f.heldout["ratio"] for f in fits) < SOURCE_RATIOS["IR"][1]
singles = min(E["camera, learned σ"], E["laser, learned σ"])
assert E["fused, learned σ"] < singles and E["fused, rigid σ"] < singles
assert abs(E["fused, learned σ"] - E["fused, rigid σ"]) < 0.05 * E["fused, rigid σ"]
assert abs(E["camera, learned σ"] - E["camera, rigid σ"]) < 0.05 * E["camera, rigid σ"]
assert E["opinion pool"] < singles and E["opinion pool"] <= 1.02 * E["fused, learned σ"]
assert E["one tree, learned model"] < E["one tree, constant model"] < min(
    v for k, v in E.items() if not k.startswith("one tree"))
prec = {k: exp.scores[k]["precision"] for k in ("one tree, constant model", "one tree, learned model")}
assert prec["one tree, learned model"] > prec["one tree, constant model"]"""),
]


NOTEBOOKS = {"kinect_laser_fov_min_range": KINECT, "xtion_lab_fusion_methods": XTION,
             "real_data": REAL, "sensor_models_fusion": SENSOR_MODELS}


def main(folder: Path = OUT) -> list:
    folder = Path(folder)
    folder.mkdir(exist_ok=True)
    written = []
    for name, cells in NOTEBOOKS.items():
        for i, cell in enumerate(cells):  # nbformat gives random ids: these are stable
            cell["id"] = f"cell-{i:02d}"
        nb = new_notebook(cells=cells, metadata={"kernelspec": {"name": "python3",
                                                                "display_name": "Python 3",
                                                                "language": "python"}})
        path = folder / f"{name}.ipynb"
        nbformat.write(nb, path)
        written.append(path)
        print(f"wrote {path}")
    return written


if __name__ == "__main__":
    import sys

    main(Path(sys.argv[1]) if len(sys.argv) > 1 else OUT)
