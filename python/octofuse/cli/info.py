"""octofuse info: the statistics of a tree file."""

from __future__ import annotations

import json

from octofuse.cli.common import map_summary, print_table
from octofuse.map import OccupancyMap


def add_parser(sub) -> None:
    i = sub.add_parser("info", help="statistics of a .bt/.ot tree")
    i.add_argument("map")
    i.add_argument("--json", action="store_true")
    i.set_defaults(run=run)


def run(args) -> int:
    m = OccupancyMap.load(args.map)
    summary = {"map": args.map, **map_summary(m)}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print_table(summary)
    return 0
