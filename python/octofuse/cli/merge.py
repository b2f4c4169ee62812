"""octofuse merge: maps of the same frame into one (log-odds added and clamped, or the max)."""

from __future__ import annotations

from octofuse.cli.common import UsageError, check_output
from octofuse.map import OccupancyMap


def add_parser(sub) -> None:
    p = sub.add_parser("merge", help="merge .bt/.ot maps of the same frame into one")
    p.add_argument("maps", nargs="+", metavar="MAP", help="two or more maps, same resolution")
    p.add_argument("-o", "--output", required=True, help="the merged .bt or .ot")
    p.add_argument("--mode", choices=("add", "max"), default="add",
                   help="add: log-odds summed and clamped (Bayes fusion, default); "
                        "max: the larger log-odds (conservative)")
    p.set_defaults(run=run)


def run(args) -> int:
    if len(args.maps) < 2:
        raise UsageError("merge needs at least two maps")
    out = check_output(args.output, (".bt", ".ot"), args.maps)
    merged = OccupancyMap.load(args.maps[0])
    for name in args.maps[1:]:
        other = OccupancyMap.load(name)
        if abs(other.resolution - merged.resolution) > 1e-9 * merged.resolution:
            raise UsageError(f"{name}: resolution {other.resolution} m, but {args.maps[0]} "
                             f"has {merged.resolution} m")
        merged.merge(other, args.mode)
    merged.save(out)
    st = merged.stats
    print(f"wrote {out}: {len(args.maps)} maps merged ({args.mode}), {st.leaves} leaves, "
          f"{st.occupied_leaves} occupied")
    return 0
