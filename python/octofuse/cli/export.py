"""octofuse export: occupied (or free) voxel centres as a PLY cloud."""

from __future__ import annotations

import numpy as np

from octofuse.cli.common import check_output
from octofuse.map import OccupancyMap


def add_parser(sub) -> None:
    e = sub.add_parser("export", help="occupied (or free) voxel centres -> .ply")
    e.add_argument("map")
    e.add_argument("-o", "--output", required=True, help="the .ply to write")
    e.add_argument("--free", action="store_true", help="export free voxels instead")
    e.add_argument("--expand", action="store_true", help="split leaves into finest voxels")
    e.set_defaults(run=run)


def run(args) -> int:
    from octofuse.io.ply import write_ply

    out = check_output(args.output, (".ply",), [args.map])
    m = OccupancyMap.load(args.map)
    centers, _, log_odds = m.leaves("free" if args.free else "occupied", args.expand)
    write_ply(out, centers, 1.0 / (1.0 + np.exp(-log_odds.astype(np.float64))), "occupancy")
    print(f"wrote {out}: {len(centers)} {'free' if args.free else 'occupied'} voxel centres")
    return 0
