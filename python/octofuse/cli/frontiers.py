"""octofuse frontiers: free voxels next to unknown space, as a PLY cloud."""

from __future__ import annotations

from octofuse.cli.common import UsageError, check_output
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
    p.add_argument("--fov", type=float, default=57.0, help="horizontal field of view, degrees (default: 57)")
    p.add_argument("--range", type=float, default=4.0, help="sensor range, metres (default: 4)")
    p.add_argument("--max-voxels", type=int, default=DEFAULT_MAX_VOXELS,
                   help="refuse more frontier voxels than this (counted first)")
    p.set_defaults(run=run)


def run(args) -> int:
    from octofuse.io.ply import write_ply

    out = check_output(args.output, (".ply",), [args.map])
    if (args.min is None) != (args.max is None):
        raise UsageError("give both --min and --max, or neither")
    m = OccupancyMap.load(args.map)
    box = None if args.min is None else (args.min, args.max)
    try:
        centers = m.frontiers(box=box, max_voxels=args.max_voxels)
    except ValueError as e:
        raise UsageError(f"{args.map}: {e}".replace("max_voxels", "--max-voxels")) from None
    write_ply(out, centers)
    print(f"wrote {out}: {len(centers)} frontier voxels")
    if args.position is not None:
        import numpy as np

        from octofuse.eval.exploration import next_view

        if box is None:
            raise UsageError("--from needs --min and --max (the region to explore)")
        if not (0 < args.fov <= 360 and args.range > 0):
            raise UsageError("--fov must lie in (0, 360] and --range be > 0")
        v = next_view(m, args.position, box, fov=np.radians(args.fov), max_range=args.range)
        print(f"look next: yaw {np.degrees(v.yaw):.0f} deg ({v.unknown} unknown cells and "
              f"{v.frontiers} frontier voxels in view)")
    return 0
