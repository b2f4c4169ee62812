"""octofuse sweep: sequences x resolutions x sensor models -> one table, one map per task on
a Dask cluster (local worker processes by default)."""

from __future__ import annotations

import csv
import io
import json
import os
import sys
from pathlib import Path

from octofuse.cli.common import (UsageError, check_model_options, check_output,
                                 check_output_folder)
from octofuse.cli.convert import add_mapping_arguments, effective_config
from octofuse._support.files import write_bytes_atomic

_SWEPT = ("resolution", "camera_model", "laser_model", "scene", "maps")
_FORMATS = (".csv", ".json")


def add_parser(sub) -> None:
    s = sub.add_parser(
        "sweep", help="many maps at once: inputs x resolutions x models -> one table",
        description="Build one map per combination of input, resolution, camera model and "
                    "laser model, each as one task on a Dask cluster, and write one table: "
                    "per map the frames, time and voxel counts, and with --scene the metrics "
                    "against the scene's ground truth (precision, recall, F1, free recall, "
                    "known fraction, error count).")
    s.add_argument("inputs", nargs="*", metavar="INPUT",
                   help="files or folders, each its own sequence (default: the config's)")
    s.add_argument("-o", "--output", required=True, help="the table to write (.csv or .json)")
    s.add_argument("--scene", help="ground truth to score against (a bundled scene, a scene "
                                   ".json or a mesh), for simulated sequences")
    s.add_argument("--maps", metavar="DIR", help="also save every map (.bt + .yaml) into DIR")
    s.add_argument("--scheduler", metavar="ADDRESS|local:N",
                   help="a Dask scheduler's address or local:N worker processes (default: "
                        "local:CORES)")
    add_mapping_arguments(s, sweep=True)
    s.set_defaults(run=run)


def run(args) -> int:
    from octofuse import distributed
    from octofuse.pipeline import InputError

    base = effective_config(args, leave_out=_SWEPT)
    sensors, inputs = base.sensors, base.input.inputs
    if not inputs:
        raise UsageError("no inputs: name them, or give a --config that lists them")
    for model in (args.camera_model or [None]):
        for laser in (args.laser_model or [None]):
            check_model_options(sensors.prob_hit, sensors.prob_miss, model, laser,
                                sensors.allow_uninformative_model)
    if args.scene:
        from octofuse.eval.scenes import Scene

        Scene.load(args.scene)  # a bad scene is an error now, not in every task
    out = check_output(args.output, _FORMATS, inputs)
    resolved = [str(Path(p).resolve()) for p in inputs]  # the workers' paths
    maps_dir = str(check_output_folder(args.maps)) if args.maps else None
    scheduler = args.scheduler or f"local:{os.cpu_count() or 1}"
    try:
        with distributed.connect(scheduler) as client:
            rows = distributed.sweep(
                base, resolved, client, resolutions=args.resolution or (),
                camera_models=[_model(m) for m in args.camera_model or ()],
                laser_models=[_model(m) for m in args.laser_model or ()], scene=args.scene,
                maps_dir=maps_dir,
                on_row=lambda r: print(f"octofuse: done {Path(r['input']).name} at "
                                       f"{r['resolution']:g} m ({r['camera_model']}, "
                                       f"{r['laser_model']})", file=sys.stderr))
    except (InputError, distributed.ClusterError) as e:
        raise UsageError(str(e)) from None
    write_bytes_atomic(out, _table_bytes(rows, out.suffix.lower()))
    print(f"wrote {out}: {len(rows)} maps")
    print(_summary(rows))
    return 0


_SUMMARY = ("input", "resolution", "camera_model", "laser_model", "frames", "occupied", "free",
            "precision", "recall", "f1")


def _summary(rows: list) -> str:
    """The table's main columns, aligned (the file has them all)."""
    columns = [c for c in _SUMMARY if any(c in r for r in rows)]

    def cell(row, c):
        v = row.get(c)
        if c == "input":
            return Path(str(v)).name
        return "-" if v is None else f"{v:.4f}" if isinstance(v, float) and c != "resolution" \
            else f"{v:g}" if isinstance(v, float) else str(v)

    cells = [[cell(r, c) for c in columns] for r in rows]
    widths = [max(len(c), *(len(r[i]) for r in cells)) for i, c in enumerate(columns)]
    lines = ["  ".join(c.rjust(w) for c, w in zip(columns, widths))]
    lines += ["  ".join(v.rjust(w) for v, w in zip(r, widths)) for r in cells]
    return "\n".join(lines)


def _model(m):
    return list(m) if isinstance(m, tuple) else m


def _table_bytes(rows: list, suffix: str) -> bytes:
    if suffix == ".json":
        return (json.dumps(rows, indent=2) + "\n").encode()
    columns = []
    for row in rows:
        columns += [k for k in row if k not in columns]
    text = io.StringIO()
    writer = csv.DictWriter(text, columns, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return text.getvalue().encode()
