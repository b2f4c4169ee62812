"""octofuse frontiers: free voxels next to unknown space, as a PLY cloud."""

from __future__ import annotations

from octofuse.cli.common import UsageError, check_output
from octofuse.map import OccupancyMap


def add_parser(sub) -> None:
    p = sub.add_parser("frontiers", help="frontier voxels (free, next to unknown) -> .ply")
    p.add_argument("map")
    p.add_argument("-o", "--output", required=True, help="the .ply to write")
    p.add_argument("--min", type=float, nargs=3, metavar=("X", "Y", "Z"))
    p.add_argument("--max", type=float, nargs=3, metavar=("X", "Y", "Z"))
    p.set_defaults(run=run)


def run(args) -> int:
    from octofuse.io.ply import write_ply

    out = check_output(args.output, (".ply",), [args.map])
    if (args.min is None) != (args.max is None):
        raise UsageError("give both --min and --max, or neither")
    m = OccupancyMap.load(args.map)
    box = None if args.min is None else (args.min, args.max)
    centers = m.frontiers(box=box)
    write_ply(out, centers)
    print(f"wrote {out}: {len(centers)} frontier voxels")
    return 0
