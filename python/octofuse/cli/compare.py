"""octofuse compare: two maps voxel by voxel (OctoMap's compare_octrees KLD, agreement)."""

from __future__ import annotations

import json

from octofuse.cli.common import UsageError, print_table
from octofuse.map import OccupancyMap


def add_parser(sub) -> None:
    p = sub.add_parser("compare", help="compare two .bt/.ot maps voxel by voxel")
    p.add_argument("first", help="the first .bt/.ot map (KL divergence from it)")
    p.add_argument("second", help="the second map, same resolution")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(run=run)


def run(args) -> int:
    a, b = OccupancyMap.load(args.first), OccupancyMap.load(args.second)
    if abs(a.resolution - b.resolution) > 1e-9 * a.resolution:
        raise UsageError(f"the maps have different resolutions ({a.resolution} and "
                         f"{b.resolution} m)")
    c = a.compare(b)
    summary = {"first": args.first, "second": args.second, "resolution": a.resolution,
               "known_in_both": c.both, "only_first": c.only_first,
               "only_second": c.only_second, "agree": c.agree, "agreement": c.agreement,
               "occupied_free": c.occupied_free, "free_occupied": c.free_occupied,
               "kld": c.kld, "max_abs_log_odds": c.max_abs_log_odds}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print_table(summary)
    return 0
