"""octofuse frontiers: free voxels next to unknown space, as a PLY cloud."""

from __future__ import annotations

import math

import numpy as np

from octofuse.cli.common import UsageError, add_former_name, check_output
from octofuse.cli.up_axis import add_up_argument, warn_about_up
from octofuse.map import DEFAULT_MAX_VOXELS, OccupancyMap


def add_parser(sub) -> None:
    p = sub.add_parser("frontiers", help="frontier voxels (free, next to unknown) -> .ply")
    p.add_argument("map", help="the .bt/.ot map")
    p.add_argument("-o", "--output", required=True, help="the .ply to write")
    p.add_argument("--min", type=float, nargs=3, metavar=("X", "Y", "Z"),
                   help="limit to a box: its min corner, metres (default: the whole map)")
    p.add_argument("--max", type=float, nargs=3, metavar=("X", "Y", "Z"),
                   help="the box's max corner, metres")
    p.add_argument("--from", dest="position", type=float, nargs=3, metavar=("X", "Y", "Z"),
                   help="also print where a sensor at this position should look next "
                        "(needs --min/--max)")
    p.add_argument("--fov", type=float, default=57.0, help="horizontal field of view, degrees")
    max_range = p.add_argument("--max-range", type=float, default=4.0,
                               help="the sensor's max range, metres (formerly --range)")
    add_former_name(p, "--range", max_range)
    add_up_argument(p, "--from's heading turns about it (the cloud stays in the map's frame)")
    p.add_argument("--max-voxels", type=int, default=DEFAULT_MAX_VOXELS,
                   help="refuse more frontier voxels than this (counted first)")
    p.set_defaults(run=run)


def check_arguments(args) -> None:
    """Every argument error, before anything is read or written."""
    if (args.min is None) != (args.max is None):
        raise UsageError("give both --min and --max, or neither")
    if args.min is not None and any(lo > hi for lo, hi in zip(args.min, args.max)):
        raise UsageError(f"--min {args.min} exceeds --max {args.max} on some axis")
    if args.position is not None:
        if args.min is None:
            raise UsageError("--from needs --min and --max (the region to explore)")
        if not all(math.isfinite(v) for v in args.position):
            raise UsageError(f"--from must be 3 finite numbers, got {args.position}")
        if not (0 < args.fov <= 360 and args.max_range > 0 and math.isfinite(args.max_range)):
            raise UsageError("--fov must lie in (0, 360] and --max-range be a finite number > 0")


def run(args) -> int:
    from octofuse.io.ply import write_ply

    check_arguments(args)
    m = OccupancyMap.load(args.map)
    out = check_output(args.output, (".ply",), [args.map])
    if args.position is not None:
        warn_about_up(args.map, args.up)
    box = None if args.min is None else (args.min, args.max)
    try:
        centers = m.frontiers(box=box, max_voxels=args.max_voxels)
    except ValueError as e:
        raise UsageError(f"{args.map}: {e}".replace("max_voxels", "--max-voxels")) from None
    view = None
    if args.position is not None:
        from octofuse.eval.exploration import next_view

        view = next_view(m, args.position, box, fov=np.radians(args.fov), max_range=args.max_range,
                         up=args.up)
    write_ply(out, centers)
    print(f"wrote {out}: {len(centers)} frontier voxels")
    if view is not None:
        about = "" if args.up == "z" else f" about {args.up}"
        print(f"look next: yaw {np.degrees(view.yaw):.0f} deg{about} ({view.unknown} unknown "
              f"cells and {view.frontiers} frontier voxels in view)")
    return 0
