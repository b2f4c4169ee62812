"""octofuse info: the statistics of a tree file."""

from __future__ import annotations

import json

from octofuse.cli.common import COUNTS_NOTE, map_summary, print_table
from octofuse.map import OccupancyMap


def add_parser(sub) -> None:
    i = sub.add_parser("info", help="statistics of a .bt/.ot tree",
                       description="Counts, volumes, memory and bounds of a tree file. "
                                   + COUNTS_NOTE + ".")
    i.add_argument("map", metavar="MAP", help="a .bt or .ot tree")
    i.add_argument("--json", action="store_true", help="print the statistics as JSON")
    i.set_defaults(run=run)


def run(args) -> int:
    m = OccupancyMap.load(args.map)
    summary = {"map": args.map, **map_summary(m)}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print_table(summary)
        print(COUNTS_NOTE)
    return 0
