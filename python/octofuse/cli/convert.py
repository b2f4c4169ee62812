"""octofuse convert: captures and datasets into one tree."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from octofuse.captures import DepthFrame, LaserScan, PointCloud
from octofuse.cli.common import (
    COUNTS_NOTE,
    UsageError,
    add_model_options,
    check_model_options,
    check_output,
    count_type,
    map_summary,
    positive,
    print_table,
)
from octofuse.cli.progress import Progress
from octofuse.map import OccupancyMap


def add_parser(sub) -> None:
    c = sub.add_parser("convert", help="captures and datasets -> one .bt/.ot tree",
                       description="Insert every input (.npz captures, .ply clouds, TUM RGB-D "
                                   "folders, Hokuyo .dat and CARMEN .log files) into one tree.")
    c.add_argument("inputs", nargs="+", metavar="INPUT",
                   help="capture files and datasets, inserted in this order")
    c.add_argument("-o", "--output", required=True, help="the tree to write (.bt or .ot)")
    c.add_argument("-r", "--resolution", type=positive, default=0.05,
                   help="finest voxel edge, metres")
    c.add_argument("--max-range", type=positive,
                   help="cap every sensor's max range (metres); clouds: OctoMap's maxrange")
    c.add_argument("--discretize", action="store_true", help="one ray per end voxel")
    c.add_argument("--depth-method", choices=("exact", "projective"), default="exact",
                   help="depth images: trace every ray (exact) or the fast projective path")
    c.add_argument("--pixel-stride", type=count_type, default=1, help="take every Nth pixel")
    c.add_argument("--every", type=count_type, default=1, help="take every Nth frame")
    c.add_argument("--limit", type=count_type, help="stop after N frames in all")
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
    add_model_options(c)
    c.set_defaults(run=run)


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


def run(args) -> int:
    from octofuse.datasets.registry import count, open_input

    out = check_output(args.output, (".bt", ".ot"), args.inputs)
    check_model_options(args)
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
                         occupancy_threshold=args.threshold, threads=args.threads,
                         allow_uninformative_model=args.allow_uninformative_model)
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
    saved = OccupancyMap.load(out)  # counts of the file, as `octofuse info` prints them
    summary = {"output": str(out), "file_bytes": out.stat().st_size, **totals, "seconds": round(seconds, 3),
               "frames_per_second": round(totals["frames"] / seconds, 2) if seconds > 0 else None,
               **map_summary(saved)}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"wrote {out}: {totals['frames']} frames, {totals['hits']} hits, "
              f"{totals['free_rays']} free rays, {totals['no_information']} without information, "
              f"{totals['dropped']} dropped, in {seconds:.2f} s")
        print_table(map_summary(saved))
        print(COUNTS_NOTE)
    return 0
