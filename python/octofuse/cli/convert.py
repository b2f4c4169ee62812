"""octofuse convert: captures and datasets into one tree, by a MappingConfig (a YAML file,
flags, or both; flags win), with the effective config written beside the tree."""

from __future__ import annotations

import argparse
import json
import sys

from octofuse.cli.common import (ALLOW_HELP, COUNTS_NOTE, MODEL_HELP, UsageError,
                                 add_former_name, check_model_options, check_output,
                                 count_type, map_summary, positive, preset, print_table,
                                 probability, sensor_model, short_line)
from octofuse.map import OccupancyMap
from octofuse.cli.progress import Progress
from octofuse.config import MappingConfig, sidecar_mismatch
from octofuse.map import DEPTH_METHODS, RANGE_MODES
from octofuse.sensors import camera_preset, laser_preset

# a flag's destination is its config key (--max-range: max_range), but these
_NOT_CONFIG = {"inputs", "output", "config", "progress", "json", "run", "command", "scheduler",
               "batch", "rerun"}


def add_parser(sub) -> None:
    c = sub.add_parser(
        "convert", help="captures and datasets -> one .bt/.ot tree",
        description="Insert every input into one tree. Inputs are recognised by their "
                    "dataloader (see 'octofuse datasets'): .npz captures, .ply and .pcd "
                    "clouds, KITTI Velodyne scans and sequences, TUM RGB-D, 7-Scenes, "
                    "3DMatch, Redwood, ScanNet, slambook, PCL-grabber and generic depth "
                    "folders (PNG, PGM or TIFF depth images), OctoMap .graph scan graphs and "
                    "text logs (graph2tree's tree), Hokuyo .dat and CARMEN .log files, ROS "
                    "bags; a folder holding one such file is that file. The effective config is "
                    "written to OUT.yaml (e.g. map.bt.yaml); --config reads one (flags win).")
    c.add_argument("inputs", nargs="*", metavar="INPUT",
                   help="files or folders (default: the config's inputs)")
    c.add_argument("-o", "--output", required=True, help="the tree to write (.bt or .ot)")
    add_mapping_arguments(c)
    s = c.add_argument_group("distributed (Dask; pip install 'octofuse[distributed]')")
    s.add_argument("--scheduler", metavar="ADDRESS|local:N",
                   help="build on a Dask cluster: a scheduler's address (tcp://host:8786) or "
                        "local:N worker processes; the same bytes as without")
    s.add_argument("--batch", type=count_type, default=None,
                   help="frames per task with --scheduler (8)")
    c.add_argument("--rerun", metavar="FILE.rrd",
                   help="also write the run as a Rerun recording: every frame's depth image "
                        "and camera frustum, scan or cloud, the poses, and the map as it grows "
                        "(at most 21 times)")
    c.add_argument("--progress", action="store_true", help="show progress even when piped")
    c.add_argument("--json", action="store_true", help="print the summary as JSON")
    c.set_defaults(run=run)


def add_mapping_arguments(c, sweep: bool = False) -> None:
    """The MappingConfig's flags, grouped by its sections, each named as its key
    (``--max-range``: ``sensors.max_range``); sweep's take several resolutions and models."""
    c.add_argument("--config", metavar="YAML", help="a MappingConfig (e.g. a map's .bt.yaml)")
    many = dict(nargs="+") if sweep else {}
    g = c.add_argument_group("map (the config's map section: the filter and the kind of "
                             "tree)")
    g.add_argument("-r", "--resolution", type=positive, **many,
                   help="metres (default 0.05)" + ("; several: one map each" if sweep else ""))
    g.add_argument("--clamp-min", type=probability, help="lower clamp (0.1192)")
    g.add_argument("--clamp-max", type=probability, help="upper clamp (0.971)")
    threshold = g.add_argument("--occupancy-threshold", type=probability, metavar="P",
                               help="occupancy threshold (0.5; formerly --threshold)")
    add_former_name(g, "--threshold", threshold)
    g.add_argument("--color", action="store_true", default=None,
                   help="a colour map (OctoMap's ColorOcTree; write .ot to keep the colours): "
                        "RGB-D frames' colour images (TUM) and PLY/PCD clouds' colours")
    g.add_argument("--decay", type=positive, metavar="SECONDS",
                   help="a stamped map (OcTreeStamped): each frame stamps its voxels with its "
                        "timestamp, and occupied voxels not seen for SECONDS take a miss per "
                        "later frame (what moved away fades)")
    m = c.add_argument_group("sensors (the config's sensors section: models, ranges, and what "
                             "describes the sensors where the inputs do not)")
    for name in ("hit", "miss"):
        action = m.add_argument(f"--prob-{name}", type=probability, metavar="P",
                                help=f"{name} probability for every sensor (formerly --{name})")
        add_former_name(m, f"--{name}", action)
    m.add_argument("--camera-model", type=sensor_model, metavar="HIT,MISS|FILE.json", **many,
                   help=f"depth cameras' model: {MODEL_HELP}; or a noise-model .json: the "
                        "range-dependent model, docs/sensor_models.md (default: the camera's own)")
    m.add_argument("--laser-model", type=sensor_model, metavar="HIT,MISS|FILE.json", **many,
                   help=f"laser scanners' model: {MODEL_HELP}; or a noise-model .json "
                        "(default: the laser's own)")
    m.add_argument("--allow-uninformative-model", action="store_true", default=None,
                   help=ALLOW_HELP)
    m.add_argument("--max-range", type=positive,
                   help="cap every sensor's max range (metres); clouds: OctoMap's maxrange")
    m.add_argument("--range-mode", choices=RANGE_MODES,
                   help="what depth cameras' ranges measure: depth z (default) or the "
                        "Euclidean ray length (OctoMap's insertPointCloud convention)")
    m.add_argument("--camera", type=preset(camera_preset),
                   help="a camera preset for depth layouts (e.g. kinect_v1)")
    m.add_argument("--intrinsics", type=float, nargs=4, metavar=("FX", "FY", "CX", "CY"),
                   help="depth images' intrinsics (pixels), over the layout's own")
    m.add_argument("--force-intrinsics", action="store_true", default=None,
                   help="take intrinsics that cannot describe the images (a field of view "
                        "above 160 degrees, a principal point outside the image); refused "
                        "otherwise")
    m.add_argument("--depth-scale", type=positive, help="depth units per metre (e.g. 1000)")
    m.add_argument("--laser", type=preset(laser_preset),
                   help="a laser preset for logs: max range, no-return codes, mount (e.g. "
                        "sick_lms200, urg_04lx)")
    m.add_argument("--laser-pose", type=float, nargs=6,
                   metavar=("X", "Y", "Z", "ROLL", "PITCH", "YAW"),
                   help="the laser on the robot, for logs with 2D poses (m, rad)")
    m.add_argument("--origin", type=float, nargs=3, metavar=("X", "Y", "Z"),
                   help="sensor origin of .ply inputs without an .origin.txt sidecar, and "
                        "of .pcd inputs (over their VIEWPOINT)")
    i = c.add_argument_group("insertion (the config's insertion section)")
    method = i.add_argument("--method", choices=DEPTH_METHODS,
                            help="depth images and LiDAR range images: trace every ray "
                                 "(exact, default) or the projective path (formerly "
                                 "--depth-method)")
    add_former_name(i, "--depth-method", method)
    i.add_argument("--discretize", action=argparse.BooleanOptionalAction, default=None,
                   help="one ray per end voxel (OctoMap's discretize)")
    stride = i.add_argument("--stride", type=count_type, metavar="N",
                            help="depth images: take every Nth pixel (1; formerly "
                                 "--pixel-stride)")
    add_former_name(i, "--pixel-stride", stride)
    i.add_argument("--threads", type=int, help="ray-tracing threads (default 0: all cores)")
    i.add_argument("--max-frame-steps", type=count_type, metavar="N",
                   help="refuse a depth frame estimated to take more than N voxel steps "
                        "(its rays' lengths over the resolution; 5e8)")
    d = c.add_argument_group("input (the config's input section; the inputs are INPUT)")
    d.add_argument("--dataloader", help="read every input with this dataloader (default: "
                                        "recognised per input)")
    d.add_argument("--every", type=count_type, help="take every Nth frame (1)")
    d.add_argument("--limit", type=count_type, help="stop after N frames in all")
    d.add_argument("--depth-topic", help="ROS bags (.bag, ROS 2 folders, .mcap, .db3): "
                                         "sensor_msgs/Image depth topic ('' to skip)")
    d.add_argument("--camera-info-topic", help="its sensor_msgs/CameraInfo topic")
    d.add_argument("--scan-topic", help="sensor_msgs/LaserScan topic ('' to skip)")
    d.add_argument("--cloud-topic", help="sensor_msgs/PointCloud2 topic ('' to skip)")
    d.add_argument("--pose-topic", help="nav_msgs/Odometry or geometry_msgs/PoseStamped poses")
    d.add_argument("--fixed-frame", help="world frame (default map, else odom)")


def effective_config(args, leave_out=()) -> MappingConfig:
    """The config file's values, overridden by every flag given (but those left out), each
    in its key's section."""
    config = MappingConfig.load(args.config) if args.config else MappingConfig()
    mismatch = sidecar_mismatch(args.config) if args.config else None
    if mismatch:
        print(short_line(f"octofuse: warning: {mismatch}"), file=sys.stderr)
    flags = {dest: list(value) if isinstance(value, tuple) else value
             for dest, value in vars(args).items()
             if dest not in _NOT_CONFIG and dest not in leave_out and value is not None}
    if args.inputs:
        flags["inputs"] = list(args.inputs)
    try:
        return config.replace(**flags)
    except ValueError as e:
        raise ValueError(f"options: {e}") from None


def run(args) -> int:
    from octofuse.pipeline import InputError, build_map, frame_total, open_inputs

    config = effective_config(args)
    sensors, inputs = config.sensors, config.input.inputs
    if not inputs:
        raise UsageError("no inputs: name them, or give a --config that lists them")
    check_model_options(sensors.prob_hit, sensors.prob_miss, sensors.camera_model,
                        sensors.laser_model, sensors.allow_uninformative_model)
    if args.batch is not None and not args.scheduler:
        raise UsageError("--batch needs --scheduler")
    if args.scheduler and (config.map.color or config.map.decay is not None):
        raise UsageError("--color and --decay are not available with --scheduler (distributed "
                         "runs compose plain trees)")
    if args.rerun and args.scheduler:
        raise UsageError("--rerun is not available with --scheduler (the frames are inserted "
                         "on the workers)")
    rrd = check_output(args.rerun, (".rrd",), inputs) if args.rerun else None
    if rrd is not None:
        from octofuse._support.extras import require

        require("rerun", "--rerun")
    out = check_output(args.output, (".bt", ".ot"), inputs)
    if args.scheduler:
        result = _distributed(config, args)
    else:
        sources = open_inputs(config, inputs)
        total = frame_total(config, sources)
        progress = Progress(total, args.progress or sys.stderr.isatty())
        try:
            if rrd is None:
                result = build_map(config, sources=sources, on_frame=progress.step)
            else:
                result = _recorded(config, sources, progress, rrd, total)
        except InputError as e:
            raise UsageError(str(e)) from None
        finally:
            progress.close()
    if config.map.color and out.suffix.lower() == ".bt":
        result.notes.append(f"{out.name}: a .bt holds occupancy only; write .ot to keep the "
                            "colours (a ColorOcTree)")
    for note in result.notes:
        print(f"octofuse: note: {note}", file=sys.stderr)
    data = result.map.to_bytes(out.suffix.lower().lstrip("."))
    saved = OccupancyMap.from_bytes(data)  # counts of the file, as `octofuse info` prints them
    # the sidecar names the dataloader that read the inputs, when one read them all
    recorded = config if config.input.dataloader or result.dataloader() is None else \
        config.replace(dataloader=result.dataloader())
    out, config_path = recorded.save_with_map(out, data, result.notes)
    seconds = result.seconds
    summary = {"output": str(out), "config": str(config_path),
               "file_bytes": len(data), **result.totals(),
               "seconds": round(seconds, 3),
               "frames_per_second": round(result.frames / seconds, 2) if seconds > 0 else None,
               **map_summary(saved), "notes": result.notes}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        t = result.totals()
        print(f"wrote {out} (and {config_path.name}): {t['frames']} frames, {t['hits']} hits, "
              f"{t['free_rays']} free rays, {t['no_information']} without information, "
              f"{t['dropped']} dropped, in {seconds:.2f} s")
        print_table(map_summary(saved))
        print(COUNTS_NOTE)
    return 0


def _recorded(config: MappingConfig, sources, progress, rrd: Path, total):
    """build_map with every frame and the growing map logged into the recording ``rrd``."""
    from octofuse.pipeline import build_map
    from octofuse.viewer.recording import RunLog, write_recording

    def run(rec):
        log = RunLog(rec, total)
        result = build_map(config, sources=sources, on_frame=progress.step, on_capture=log)
        log.finish(result.map)
        return result

    return write_recording(rrd, run)


def _distributed(config: MappingConfig, args):
    from octofuse import distributed
    from octofuse.pipeline import InputError

    try:
        with distributed.connect(args.scheduler) as client:
            progress = Progress(None, args.progress or sys.stderr.isatty())
            try:
                return distributed.build_map(config, None, client,
                                             batch=args.batch or distributed.DEFAULT_BATCH,
                                             on_frame=progress.step)
            finally:
                progress.close()
    except (InputError, distributed.ClusterError) as e:
        raise UsageError(str(e)) from None
