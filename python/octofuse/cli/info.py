"""octofuse info: the statistics of a tree file."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from octofuse.cli.common import COUNTS_NOTE, map_summary, print_table, short_line
from octofuse.map import OccupancyMap


def add_parser(sub) -> None:
    i = sub.add_parser("info", help="statistics of a .bt/.ot tree",
                       description="Counts, volumes, memory and bounds of a tree file. "
                                   + COUNTS_NOTE + ".")
    i.add_argument("map", metavar="MAP", help="a .bt or .ot tree")
    i.add_argument("--json", action="store_true", help="print the statistics as JSON")
    i.set_defaults(run=run)


def made_by(map_path: str) -> dict:
    """What the map's config (``MAP.yaml``, written by convert) says of how it was made: the
    config file, the inputs, the dataloader that read them all (None when they differ) and
    the notes (per input what read it, its sensor, frames and defaults)."""
    from octofuse.config import flat_keys, sidecar_mismatch
    from octofuse.io.safe_yaml import YamlError, read_yaml

    config = Path(f"{map_path}.yaml")
    if not config.is_file():
        return {}
    try:
        d = read_yaml(config, errors="replace")
    except (OSError, YamlError):
        return {"config": f"{config} (not readable YAML)"}
    if not isinstance(d, dict):
        return {}
    mismatch = sidecar_mismatch(config, map_path)
    keys = flat_keys(d)
    return {"config": str(config), "inputs": keys.get("inputs") or [],
            "dataloader": keys.get("dataloader"), "notes": d.get("notes") or [],
            "matches_map": mismatch is None, **({"mismatch": mismatch} if mismatch else {})}


def run(args) -> int:
    m = OccupancyMap.load(args.map)
    summary = {"map": args.map, **map_summary(m)}
    origin = made_by(args.map)
    if args.json:
        print(json.dumps({**summary, **({"made_by": origin} if origin else {})}, indent=2))
    else:
        print_table(summary)
        print(COUNTS_NOTE)
        if origin and origin.get("mismatch"):
            pass  # said below, on stderr
        elif origin:
            loader = origin.get("dataloader")
            print(f"made by {origin['config']}: {len(origin.get('inputs', []))} input(s)"
                  + (f", read by {loader}" if loader else ""))
            for note in origin.get("notes", []):
                print(f"  note: {note}")
    if origin.get("mismatch"):
        print(short_line(f"octofuse: warning: {origin['mismatch']}"), file=sys.stderr)
    return 0
