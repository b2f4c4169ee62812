"""octofuse crop: keep (or, with --clear, clear to free) the voxels of a box."""

from __future__ import annotations

from octofuse.cli.common import UsageError, check_output
from octofuse.map import DEFAULT_MAX_NODES, OccupancyMap


def add_parser(sub) -> None:
    p = sub.add_parser("crop", help="keep only a box of a map, or clear a box (--clear)")
    p.add_argument("map", help="the .bt/.ot map")
    p.add_argument("--min", type=float, nargs=3, required=True, metavar=("X", "Y", "Z"),
                   help="the box's min corner, metres")
    p.add_argument("--max", type=float, nargs=3, required=True, metavar=("X", "Y", "Z"),
                   help="the box's max corner, metres")
    p.add_argument("-o", "--output", required=True, help="the .bt or .ot to write")
    p.add_argument("--clear", action="store_true",
                   help="set the box's known voxels free (octomap_server's clear_bbx) and "
                        "keep the rest, instead of keeping only the box")
    p.add_argument("--max-nodes", type=int, default=DEFAULT_MAX_NODES,
                   help="refuse a box whose faces would cut pruned leaves into more nodes "
                        "than this (counted first)")
    p.set_defaults(run=run)


def run(args) -> int:
    if any(lo > hi for lo, hi in zip(args.min, args.max)):
        raise UsageError(f"--min {args.min} exceeds --max {args.max} on some axis")
    out = check_output(args.output, (".bt", ".ot"), [args.map])
    m = OccupancyMap.load(args.map)
    try:
        if args.clear:
            n = m.clear_box(args.min, args.max, max_nodes=args.max_nodes)
        else:
            cropped = m.crop(args.min, args.max, max_nodes=args.max_nodes)
    except ValueError as e:
        raise UsageError(f"{args.map}: {e}".replace("max_nodes", "--max-nodes")) from None
    if args.clear:
        m.save(out)
        print(f"wrote {out}: {n} voxels in the box set free")
    else:
        cropped.save(out)
        print(f"wrote {out}: {cropped.stats.leaves} leaves in the box")
    return 0
