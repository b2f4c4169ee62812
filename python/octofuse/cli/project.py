"""octofuse project: a tree over a height band as a 2D map_server map."""

from __future__ import annotations

import sys

from octofuse.cli.common import UsageError, check_output, count_type, positive
from octofuse.cli.up_axis import add_up_argument, warn_about_up
from octofuse.grid2d import BYTES_PER_CELL, DEFAULT_MAX_CELLS
from octofuse.map import OccupancyMap


def add_parser(sub) -> None:
    pr = sub.add_parser("project", help="a tree over a height band -> a 2D map_server map",
                        description="Project a tree onto a 2D occupancy grid over a height band "
                                    "and write it as map_server YAML + PGM (and PNG, NPY). The "
                                    "tree's leaves in the band are visited and rasterised: the "
                                    "time grows with them, the memory with the grid.")
    pr.add_argument("map", metavar="MAP", help="a .bt or .ot tree")
    pr.add_argument("-o", "--output", required=True, help="the .yaml to write")
    pr.add_argument("--z-min", type=float, default=0.05, help="band bottom (m; above the floor)")
    pr.add_argument("--z-max", type=float, default=2.0, help="band top (m)")
    pr.add_argument("-r", "--resolution", type=positive,
                    help="cell size, a whole multiple of the tree's (default: the tree's)")
    pr.add_argument("--min-free-fraction", type=float, default=0.0,
                    help="share of a column's band voxels that must be free for a free cell "
                         "(0: any one)")
    pr.add_argument("--bounds", type=float, nargs=4, metavar=("X_MIN", "Y_MIN", "X_MAX", "Y_MAX"),
                    help="the part of the map to project, metres (default: the whole map)")
    pr.add_argument("--max-cells", type=count_type, default=DEFAULT_MAX_CELLS,
                    help=f"refuse a grid of more cells (about {BYTES_PER_CELL} bytes a cell in "
                         "memory)")
    add_up_argument(pr, "the band runs along it and the grid lies across it")
    pr.set_defaults(run=run)


def run(args) -> int:
    from octofuse.grid2d import project, projection_shape

    m = OccupancyMap.load(args.map)
    options = dict(bounds=args.bounds, min_free_fraction=args.min_free_fraction,
                   max_cells=args.max_cells, up=args.up)
    try:
        projection_shape(m, args.z_min, args.z_max, args.resolution, **options)
    except ValueError as e:
        words = str(e).replace("max_cells", "--max-cells").replace(
            "coarser resolution, bounds", "coarser --resolution, --bounds")
        raise UsageError(f"{args.map}: {words}") from None
    out = check_output(args.output, (".yaml", ".yml"), [args.map])
    warn_about_up(args.map, args.up)
    grid = project(m, args.z_min, args.z_max, args.resolution, **options)
    for warning in grid.warnings:
        print(f"octofuse: warning: {args.map}: {warning}", file=sys.stderr)
    written = grid.save(out)
    counts = {n: int((grid.state == v).sum()) for n, v in (("occupied", 1), ("free", 0), ("unknown", -1))}
    print(f"wrote {', '.join(map(str, written))}: {grid.state.shape[0]}x{grid.state.shape[1]} cells "
          f"of {grid.resolution} m, {counts['occupied']} occupied, {counts['free']} free, "
          f"{counts['unknown']} unknown")
    return 0
