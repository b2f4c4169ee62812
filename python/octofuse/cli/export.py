"""octofuse export: occupied (or free) voxel centres as a PLY cloud."""

from __future__ import annotations

import numpy as np

from octofuse.cli.common import UsageError, check_output
from octofuse.map import DEFAULT_MAX_VOXELS, OccupancyMap


def add_parser(sub) -> None:
    e = sub.add_parser("export", help="occupied (or free) voxel centres -> .ply",
                       description="Write the centres of a tree's occupied (or free) leaves as "
                                   "a PLY cloud with each one's occupancy probability (and "
                                   "colour, for a ColorOcTree .ot).")
    e.add_argument("map", metavar="MAP", help="a .bt or .ot tree")
    e.add_argument("-o", "--output", required=True, help="the .ply to write")
    e.add_argument("--free", action="store_true", help="export free voxels instead")
    e.add_argument("--expand", action="store_true",
                   help="split pruned leaves into voxels of the finest resolution")
    e.add_argument("--max-voxels", type=int, default=DEFAULT_MAX_VOXELS,
                   help="refuse to expand into more voxels")
    e.set_defaults(run=run)


def run(args) -> int:
    from octofuse.io.ply import write_ply

    m = OccupancyMap.load(args.map)
    which = "free" if args.free else "occupied"
    if args.expand and m.leaf_count(which, expand=True) > args.max_voxels:
        raise UsageError(f"{args.map}: --expand gives {m.leaf_count(which, expand=True):.3g} "
                         f"{which} voxels, more than --max-voxels {args.max_voxels}; drop "
                         "--expand (pruned leaves, with their sizes) or raise --max-voxels")
    out = check_output(args.output, (".ply",), [args.map])
    centers, _, log_odds = m.leaves(which, args.expand, max_voxels=args.max_voxels)
    colors = None
    if m.color:  # a ColorOcTree: the voxels' colours too (the same leaves, in order)
        _, _, colors = m.colored_voxels(which, args.expand, max_voxels=args.max_voxels)
    write_ply(out, centers, 1.0 / (1.0 + np.exp(-log_odds.astype(np.float64))), "occupancy",
              colors=colors)
    kind = "free" if args.free else "occupied"
    what = f"{kind} voxels (finest resolution)" if args.expand else f"{kind} leaves"
    if colors is not None:
        what += " with their colours"
    print(f"wrote {out}: the centres of {len(centers)} {what}")
    return 0
