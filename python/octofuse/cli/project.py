"""octofuse project: a tree over a height band as a 2D map_server map."""

from __future__ import annotations

import sys

from octofuse.cli.common import UsageError, check_output, positive
from octofuse.map import OccupancyMap


def add_parser(sub) -> None:
    pr = sub.add_parser("project", help="a tree over a height band -> a 2D map_server map",
                        description="Project a tree onto a 2D occupancy grid over a height band "
                                    "and write it as map_server YAML + PGM (and PNG, NPY).")
    pr.add_argument("map", metavar="MAP", help="a .bt or .ot tree")
    pr.add_argument("-o", "--output", required=True, help="the .yaml to write")
    pr.add_argument("--z-min", type=float, default=0.05, help="band bottom (m; above the floor)")
    pr.add_argument("--z-max", type=float, default=2.0, help="band top (m)")
    pr.add_argument("--resolution", type=positive,
                    help="cell size, a whole multiple of the tree's (default: the tree's)")
    pr.add_argument("--min-free-fraction", type=float, default=0.0,
                    help="share of a column's band voxels that must be free for a free cell "
                         "(0: any one)")
    pr.set_defaults(run=run)


def run(args) -> int:
    from octofuse.grid2d import project

    out = check_output(args.output, (".yaml", ".yml"), [args.map])
    m = OccupancyMap.load(args.map)
    try:
        grid = project(m, args.z_min, args.z_max, args.resolution,
                       min_free_fraction=args.min_free_fraction)
    except ValueError as e:
        raise UsageError(f"{args.map}: {e}") from None
    for warning in grid.warnings:
        print(f"octofuse: warning: {args.map}: {warning}", file=sys.stderr)
    written = grid.save(out)
    counts = {n: int((grid.state == v).sum()) for n, v in (("occupied", 1), ("free", 0), ("unknown", -1))}
    print(f"wrote {', '.join(map(str, written))}: {grid.state.shape[0]}x{grid.state.shape[1]} cells "
          f"of {grid.resolution} m, {counts['occupied']} occupied, {counts['free']} free, "
          f"{counts['unknown']} unknown")
    return 0
