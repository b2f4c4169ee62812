"""The ``octofuse`` command line: thin wrappers over the API.

User errors (missing or corrupt files, bad option values) print one line
``octofuse: error: ...`` and exit with code 2; outputs are written atomically at the end.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from octofuse import __version__
from octofuse.captures import CaptureError, DepthFrame, LaserScan, PointCloud
from octofuse.map import MapFileError, OccupancyMap
from octofuse.sensors import XTION_PAPER_MODEL

EXIT_USAGE = 2


class UsageError(Exception):
    """A user error: reported in one line, exit code 2."""


def _checked(convert, ok, what: str, kind: str = "number"):
    """An argparse type: ``convert`` the text, then require ``ok(value)`` ("must ``what``")."""
    def parse(text: str):
        try:
            value = convert(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a {kind}: {text!r}") from None
        if not ok(value):
            raise argparse.ArgumentTypeError(f"must {what}, got {value}")
        return value
    return parse


_probability = _checked(float, lambda v: 0.0 < v < 1.0, "lie in (0, 1)")
_positive = _checked(float, lambda v: bool(np.isfinite(v) and v > 0), "be > 0")
_count = _checked(int, lambda v: v >= 1, "be >= 1", "whole number")


def sensor_model(text: str) -> tuple[float, float]:
    """``HIT,MISS`` probabilities, or the name of a preset model (``xtion_paper``)."""
    presets = {"xtion_paper": XTION_PAPER_MODEL, "octomap": {"prob_hit": 0.7, "prob_miss": 0.4}}
    if text in presets:
        return presets[text]["prob_hit"], presets[text]["prob_miss"]
    parts = text.split(",")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(
            f"expected HIT,MISS or one of {', '.join(presets)}, got {text!r}")
    return _probability(parts[0]), _probability(parts[1])


def _add_model_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("sensor model (probabilities)")
    g.add_argument("--hit", type=_probability, help="hit probability for every sensor")
    g.add_argument("--miss", type=_probability, help="miss probability for every sensor")
    g.add_argument("--camera-model", type=sensor_model, metavar="HIT,MISS",
                   help="depth cameras' model (or 'xtion_paper': 0.95,0.40)")
    g.add_argument("--laser-model", type=sensor_model, metavar="HIT,MISS",
                   help="laser scanners' model")
    g.add_argument("--clamp-min", type=_probability, default=0.1192)
    g.add_argument("--clamp-max", type=_probability, default=0.971)
    g.add_argument("--threshold", type=_probability, default=0.5, help="occupancy threshold")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="octofuse",
        description="Fuse depth cameras and 2D lasers into one OctoMap occupancy octree.")
    parser.add_argument("--version", action="version", version=f"octofuse {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    c = sub.add_parser("convert", help="captures and datasets -> one .bt/.ot tree",
                       description="Insert every input (.npz captures, .ply clouds, TUM RGB-D "
                                   "folders, Hokuyo .dat and CARMEN .log files) into one tree.")
    c.add_argument("inputs", nargs="+", metavar="INPUT")
    c.add_argument("-o", "--output", required=True, help="the tree to write (.bt or .ot)")
    c.add_argument("-r", "--resolution", type=_positive, default=0.05, help="metres (0.05)")
    c.add_argument("--max-range", type=_positive,
                   help="cap every sensor's max range (metres); clouds: OctoMap's maxrange")
    c.add_argument("--discretize", action="store_true", help="one ray per end voxel")
    c.add_argument("--depth-method", choices=("exact", "projective"), default="exact",
                   help="depth images: trace every ray (exact) or the fast projective path")
    c.add_argument("--pixel-stride", type=_count, default=1, help="take every Nth pixel")
    c.add_argument("--every", type=_count, default=1, help="take every Nth frame")
    c.add_argument("--limit", type=_count, help="stop after N frames in all")
    c.add_argument("--origin", type=float, nargs=3, metavar=("X", "Y", "Z"),
                   help="sensor origin of .ply inputs without an .origin.txt sidecar")
    c.add_argument("--threads", type=int, default=0, help="ray-tracing threads (0: all cores)")
    b = c.add_argument_group("ROS bags (.bag, ROS 2 folders, .mcap, .db3)")
    b.add_argument("--depth-topic", help="sensor_msgs/Image depth topic ('' to skip)")
    b.add_argument("--camera-info-topic", help="its sensor_msgs/CameraInfo topic")
    b.add_argument("--scan-topic", help="sensor_msgs/LaserScan topic ('' to skip)")
    b.add_argument("--cloud-topic", help="sensor_msgs/PointCloud2 topic ('' to skip)")
    b.add_argument("--pose-topic", help="nav_msgs/Odometry or geometry_msgs/PoseStamped poses")
    b.add_argument("--fixed-frame", help="world frame (default map, else odom)")
    c.add_argument("--progress", action="store_true", help="show progress even when piped")
    c.add_argument("--json", action="store_true", help="print the summary as JSON")
    _add_model_options(c)

    i = sub.add_parser("info", help="statistics of a .bt/.ot tree")
    i.add_argument("map")
    i.add_argument("--json", action="store_true")

    e = sub.add_parser("export", help="occupied (or free) voxel centres -> .ply")
    e.add_argument("map")
    e.add_argument("-o", "--output", required=True, help="the .ply to write")
    e.add_argument("--free", action="store_true", help="export free voxels instead")
    e.add_argument("--expand", action="store_true", help="split leaves into finest voxels")
    s = sub.add_parser("simulate", help="render a rig's captures along poses in a scene",
                       description="Render depth frames and laser scans of a scene with "
                                   "Open3D; writes one .npz sequence per sensor into DIR.")
    s.add_argument("scene", help="a bundled scene name or a scene .json")
    s.add_argument("--rig", default=None, help="kinect+urg04lx, xtion+urg04lx, kinect, urg04lx "
                                               "(default: the scene's)")
    g = s.add_mutually_exclusive_group()
    g.add_argument("--trajectory", help="a trajectory of the scene (default: its first)")
    g.add_argument("--poses", help="body poses: .npy (F,4,4), or text with 'x y yaw' or 16 "
                                   "numbers per line")
    s.add_argument("-o", "--output", required=True, help="folder for the .npz sequences")
    s.add_argument("--bag", help="also write a ROS bag: NAME.bag (ROS 1), NAME.mcap (a ROS 2 "
                                 "folder NAME, mcap storage) or NAME (ROS 2, sqlite3)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--dropout", type=float, default=0.01, help="share of pixels lost (0.01)")
    s.add_argument("--no-noise", action="store_true")
    pr = sub.add_parser("project", help="a tree over a height band -> a 2D map_server map",
                        description="Project a tree onto a 2D occupancy grid over a height band "
                                    "and write it as map_server YAML + PGM (and PNG, NPY).")
    pr.add_argument("map")
    pr.add_argument("-o", "--output", required=True, help="the .yaml to write")
    pr.add_argument("--z-min", type=float, required=True, help="band bottom (m)")
    pr.add_argument("--z-max", type=float, required=True, help="band top (m)")
    pr.add_argument("--resolution", type=_positive, help="cell size, a multiple of the tree's")
    pr.add_argument("--min-free-fraction", type=float, default=0.0,
                    help="share of a column's band voxels that must be free (0: any)")

    ev = sub.add_parser("evaluate", help="score maps against a scene's ground truth",
                        description="Score each map on the scene's ground truth (same cells "
                                    "for every map) and print one comparison table.")
    ev.add_argument("maps", nargs="+", metavar="MAP")
    ev.add_argument("--scene", required=True, help="a bundled scene name or a scene .json")
    ev.add_argument("--pose", type=float, nargs=4, metavar=("X", "Y", "Z", "YAW"),
                    help="viewpoint for field-of-view and range coverage (default: the rig's "
                         "camera at the first pose of the scene's first trajectory)")
    ev.add_argument("--reference", help="map (file stem) for the Mahalanobis distances")
    ev.add_argument("--bin-deg", type=_positive, default=1.0,
                    help="angular bins (degrees) of the coverage metrics; no narrower than a "
                         "voxel seen from the viewpoint, or coverage is under-counted")
    ev.add_argument("--json", action="store_true")
    ev.add_argument("--plots", metavar="DIR", help="write figures into DIR")

    d = sub.add_parser("demo", help="the Kinect + laser fusion experiment, end to end",
                       description="Simulate the Kinect paper's rig in kinect_laser_room, build "
                                   "camera-only, laser-only and fused trees, write them, print "
                                   "the comparison and write the plots.")
    d.add_argument("-o", "--output", default="out/demo", help="folder (out/demo)")
    d.add_argument("--scene", default="kinect_laser_room")
    d.add_argument("--trajectory", help="the scene's trajectory (default: its first)")
    d.add_argument("-r", "--resolution", type=_positive, default=0.05)
    d.add_argument("--frames-per-pose", type=_count, default=1)
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--camera-model", type=sensor_model, metavar="HIT,MISS")
    d.add_argument("--laser-model", type=sensor_model, metavar="HIT,MISS")
    d.add_argument("--json", action="store_true", help="print the comparison as JSON")
    d.add_argument("--no-plots", action="store_true")
    return parser


def _check_output(output: str, suffixes: Sequence[str], inputs: Sequence[str] = ()) -> Path:
    out = Path(output)
    if out.suffix.lower() not in suffixes:
        raise UsageError(f"{out}: unknown output format {out.suffix or '(none)'!r}; "
                         f"use {' or '.join(suffixes)}")
    for name in inputs:
        if Path(name).exists() and Path(name).resolve() == out.resolve():
            raise UsageError(f"{out}: refusing to overwrite an input")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"{out}: cannot create its folder ({e.strerror})") from None
    return out


class Progress:
    """A one-line progress report on stderr: frames done, total and frames per second."""

    def __init__(self, total: Optional[int], enabled: bool) -> None:
        self.total, self.enabled, self.start, self.done = total, enabled, time.perf_counter(), 0

    def step(self, label: str) -> None:
        self.done += 1
        if not self.enabled:
            return
        fps = self.done / max(time.perf_counter() - self.start, 1e-9)
        if self.total:
            filled = int(30 * min(self.done / self.total, 1.0))
            bar = f"[{'#' * filled}{'.' * (30 - filled)}] {self.done}/{self.total}"
        else:
            bar = f"frame {self.done}"
        sys.stderr.write(f"\r{label}: {bar}  {fps:6.1f} frames/s")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled and self.done:
            sys.stderr.write("\n")


def map_summary(m: OccupancyMap) -> dict:
    st = m.stats
    bounds = m.bounds
    return {
        "resolution": st.resolution, "nodes": st.nodes, "leaves": st.leaves,
        "occupied_leaves": st.occupied_leaves, "free_leaves": st.free_leaves,
        "occupied_volume_m3": round(st.occupied_volume, 6),
        "free_volume_m3": round(st.free_volume, 6), "memory_bytes": st.memory_bytes,
        "bounds_min": None if bounds is None else [round(v, 6) for v in bounds[0].tolist()],
        "bounds_max": None if bounds is None else [round(v, 6) for v in bounds[1].tolist()],
    }


def insert_capture(m: OccupancyMap, capture, args):
    """Inserts one capture with the convert options (ranges, models, strides)."""
    hit_miss = {}
    if isinstance(capture, DepthFrame) and args.camera_model:
        hit_miss = dict(zip(("prob_hit", "prob_miss"), args.camera_model))
    if isinstance(capture, LaserScan) and args.laser_model:
        hit_miss = dict(zip(("prob_hit", "prob_miss"), args.laser_model))
    if args.hit is not None:
        hit_miss["prob_hit"] = args.hit
    if args.miss is not None:
        hit_miss["prob_miss"] = args.miss
    if isinstance(capture, DepthFrame):
        max_range = capture.camera.max_range
        if args.max_range is not None:
            max_range = min(max_range, args.max_range)
        if max_range <= capture.camera.min_range:
            raise UsageError(f"--max-range {args.max_range} is below the camera's min range")
        return capture.insert_into(m, max_range=max_range, stride=args.pixel_stride,
                                   discretize=args.discretize, method=args.depth_method,
                                   **hit_miss)
    if isinstance(capture, LaserScan):
        max_range = capture.scanner.max_range
        if args.max_range is not None:
            max_range = min(max_range, args.max_range)
        if max_range <= capture.scanner.min_range:
            raise UsageError(f"--max-range {args.max_range} is below the laser's min range")
        return capture.insert_into(m, max_range=max_range, **hit_miss)
    assert isinstance(capture, PointCloud)
    return capture.insert_into(m, max_range=args.max_range, discretize=args.discretize,
                               **hit_miss)


def cmd_convert(args) -> int:
    from octofuse.inputs import count, open_input

    out = _check_output(args.output, (".bt", ".ot"), args.inputs)
    origin = np.array(args.origin) if args.origin else None
    bag_options = {k: getattr(args, k) for k in ("depth_topic", "camera_info_topic", "scan_topic",
                                                "cloud_topic", "pose_topic", "fixed_frame")
                   if getattr(args, k) is not None}
    sources = [(name, open_input(name, origin, **bag_options)) for name in args.inputs]
    total = sum(count(s) or 0 for _, s in sources) if all(count(s) for _, s in sources) else None
    if total is not None:
        total = -(-total // args.every) if args.every > 1 else total
        total = min(total, args.limit) if args.limit else total
    try:
        m = OccupancyMap(args.resolution, clamp_min=args.clamp_min, clamp_max=args.clamp_max,
                         occupancy_threshold=args.threshold, threads=args.threads)
    except ValueError as e:
        raise UsageError(str(e)) from None
    progress = Progress(total, args.progress or sys.stderr.isatty())
    totals = {"frames": 0, "hits": 0, "free_rays": 0, "no_information": 0, "dropped": 0}
    start = time.perf_counter()
    frame_index = 0
    for name, captures in sources:
        for capture in captures:
            frame_index += 1
            if (frame_index - 1) % args.every:
                continue
            if args.limit and totals["frames"] >= args.limit:
                break
            try:
                r = insert_capture(m, capture, args)
            except ValueError as e:
                raise UsageError(f"{name}: frame {frame_index}: {e}") from None
            totals["frames"] += 1
            for key in ("hits", "free_rays", "no_information", "dropped"):
                totals[key] += getattr(r, key)
            progress.step(Path(name).name)
    progress.close()
    seconds = time.perf_counter() - start
    m.save(out)
    summary = {"output": str(out), "file_bytes": out.stat().st_size, **totals, "seconds": round(seconds, 3),
               "frames_per_second": round(totals["frames"] / seconds, 2) if seconds > 0 else None,
               **map_summary(m)}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"wrote {out}: {totals['frames']} frames, {totals['hits']} hits, "
              f"{totals['free_rays']} free rays, {totals['no_information']} without information, "
              f"{totals['dropped']} dropped, in {seconds:.2f} s")
        _print_table(map_summary(m))
    return 0


def _print_table(d: dict) -> None:
    width = max(len(k) for k in d)
    for k, v in d.items():
        print(f"  {k:<{width}}  {v}")


def cmd_info(args) -> int:
    m = OccupancyMap.load(args.map)
    summary = {"map": args.map, **map_summary(m)}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        _print_table(summary)
    return 0


def cmd_export(args) -> int:
    from octofuse.ply import write_ply

    out = _check_output(args.output, (".ply",), [args.map])
    m = OccupancyMap.load(args.map)
    centers, _, log_odds = m.leaves("free" if args.free else "occupied", args.expand)
    write_ply(out, centers, 1.0 / (1.0 + np.exp(-log_odds.astype(np.float64))), "occupancy")
    print(f"wrote {out}: {len(centers)} {'free' if args.free else 'occupied'} voxel centres")
    return 0


def read_poses(path: str) -> np.ndarray:
    """Body poses (F, 4, 4) from .npy, or text rows of 'x y yaw' or 16 numbers."""
    from octofuse._validate import as_pose
    from octofuse.scenes import body_pose

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such poses file")
    try:
        if p.suffix == ".npy":
            a = np.load(p, allow_pickle=False)
        else:
            a = np.loadtxt(p, ndmin=2, comments="#")
            if a.shape[1] == 3:
                a = np.stack([body_pose(x, y, yaw) for x, y, yaw in a])
            elif a.shape[1] == 16:
                a = a.reshape(-1, 4, 4)
            else:
                raise ValueError(f"rows have {a.shape[1]} numbers, expected 3 or 16")
        a = np.asarray(a, float).reshape(-1, 4, 4)
        return np.stack([as_pose(q, f"pose {i + 1}") for i, q in enumerate(a)])
    except ValueError as e:
        raise UsageError(f"{p}: {e}") from None


def cmd_simulate(args) -> int:
    from octofuse.captures import save_npz
    from octofuse.scenes import Scene
    from octofuse.simulator import Simulator, rig_by_name

    try:
        scene = Scene.load(args.scene)
        rig = rig_by_name(args.rig or scene.rig)
    except ValueError as e:
        raise UsageError(str(e)) from None
    if args.poses:
        poses = read_poses(args.poses)
    else:
        name = args.trajectory or next(iter(scene.trajectories), None)
        if name not in scene.trajectories:
            raise UsageError(f"scene {scene.name!r} has no trajectory {name!r}; it has "
                             f"{', '.join(scene.trajectories) or 'none'}")
        poses = scene.trajectories[name]
    if not 0 <= args.dropout < 1:
        raise UsageError(f"--dropout must lie in [0, 1), got {args.dropout}")
    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out}: exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    sim = Simulator(scene, seed=args.seed, dropout=args.dropout, noise=not args.no_noise)
    start = time.perf_counter()
    captures = sim.trajectory(rig, poses)
    seconds = time.perf_counter() - start
    for name, items in captures.items():
        save_npz(out / f"{name}.npz", items)
    if args.bag:
        from octofuse.datasets.rosbag import write_bag

        bag = Path(args.bag)
        kind = {".bag": "ros1", ".mcap": "mcap"}.get(bag.suffix, "sqlite3")
        if bag.exists():
            raise UsageError(f"{bag}: exists already")
        write_bag(bag.with_suffix("") if kind == "mcap" else bag, kind, rig, poses, captures,
                  [1.0 + i / 10.0 for i in range(len(poses))])
    print(f"simulated {len(poses)} poses of {scene.name} with {args.rig or scene.rig} in "
          f"{seconds:.2f} s: {', '.join(str(out / f'{n}.npz') for n in captures)}")
    return 0


def cmd_project(args) -> int:
    from octofuse.grid2d import project

    out = _check_output(args.output, (".yaml", ".yml"), [args.map])
    m = OccupancyMap.load(args.map)
    try:
        grid = project(m, args.z_min, args.z_max, args.resolution,
                       min_free_fraction=args.min_free_fraction)
    except ValueError as e:
        raise UsageError(f"{args.map}: {e}") from None
    written = grid.save(out)
    counts = {n: int((grid.state == v).sum()) for n, v in (("occupied", 1), ("free", 0), ("unknown", -1))}
    print(f"wrote {', '.join(map(str, written))}: {grid.state.shape[0]}x{grid.state.shape[1]} cells "
          f"of {grid.resolution} m, {counts['occupied']} occupied, {counts['free']} free, "
          f"{counts['unknown']} unknown")
    return 0


def cmd_evaluate(args) -> int:
    from octofuse.experiments import view_pose
    from octofuse.metrics import compare, grid_of
    from octofuse.scenes import Scene, body_pose, voxelize
    from octofuse.simulator import rig_by_name

    try:
        scene = Scene.load(args.scene)
    except ValueError as e:
        raise UsageError(str(e)) from None
    maps = {}
    for path in args.maps:
        name = Path(path).stem
        if name in maps:
            raise UsageError(f"{path}: two maps are called {name!r}")
        maps[name] = OccupancyMap.load(path)
    resolutions = {m.resolution for m in maps.values()}
    if len(resolutions) != 1:
        raise UsageError(f"maps have different resolutions {sorted(resolutions)}: score them "
                         "separately")
    if args.reference and args.reference not in maps:
        raise UsageError(f"--reference {args.reference!r} is none of the maps ({', '.join(maps)})")
    if args.pose:
        x, y, z, yaw = args.pose
        view = body_pose(x, y, yaw, z)
    else:
        if not scene.trajectories:
            raise UsageError(f"scene {scene.name!r} has no trajectory: pass --pose")
        view = view_pose(rig_by_name(scene.rig), next(iter(scene.trajectories.values()))[0])
    gt = voxelize(scene, resolutions.pop())
    grids = [grid_of(m, gt, name) for name, m in maps.items()]
    report = compare(grids, gt, scene.name, view, reference=args.reference, bin_deg=args.bin_deg)
    print(report.to_json(indent=2) if args.json else report.table())
    if args.plots:
        from octofuse import plots

        folder = Path(args.plots)
        folder.mkdir(parents=True, exist_ok=True)
        plots.plot_slice(grids, gt, float(view[2, 3]), folder / "slice.png")
        plots.plot_azimuth_coverage(report, folder / "azimuth_coverage.png")
        plots.plot_recall_vs_distance(report, folder / "recall_vs_distance.png")
    return 0


def cmd_demo(args) -> int:
    from octofuse.experiments import run_fusion_experiment, write_plots

    start = time.perf_counter()
    try:
        exp = run_fusion_experiment(args.scene, args.resolution, args.trajectory,
                                    args.frames_per_pose, args.seed,
                                    camera_model=args.camera_model, laser_model=args.laser_model)
    except ValueError as e:
        raise UsageError(str(e)) from None
    out = Path(args.output)
    written = exp.save_maps(out)
    report_path = out / "report.json"
    from octofuse._files import write_atomic

    text = exp.report.to_json(indent=2)
    write_atomic(report_path, lambda tmp: tmp.write_text(text))
    figures = [] if args.no_plots else write_plots(exp, out)
    if args.json:
        print(text)
    else:
        print(exp.report.table())
        print(f"wrote {', '.join(str(p) for p in written + [report_path] + figures)} "
              f"in {time.perf_counter() - start:.1f} s")
    return 0


COMMANDS = {"convert": cmd_convert, "info": cmd_info, "export": cmd_export,
            "simulate": cmd_simulate, "evaluate": cmd_evaluate, "demo": cmd_demo,
            "project": cmd_project}


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    handler = COMMANDS[args.command]
    try:
        return handler(args)
    except (UsageError, CaptureError, MapFileError, FileNotFoundError, IsADirectoryError,
            PermissionError, FileExistsError, ValueError) as e:
        print(f"octofuse: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:  # e.g. piped into head
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        print("octofuse: interrupted; nothing written", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
