"""octofuse demo: the Kinect + laser fusion experiment, end to end."""

from __future__ import annotations

import time
from pathlib import Path

from octofuse.cli.common import UsageError, count_type, positive, sensor_model


def add_parser(sub) -> None:
    d = sub.add_parser("demo", help="the Kinect + laser fusion experiment, end to end",
                       description="Simulate the Kinect paper's rig in kinect_laser_room, build "
                                   "camera-only, laser-only and fused trees, write them, print "
                                   "the comparison and write the plots.")
    d.add_argument("-o", "--output", default="out/demo", help="folder (out/demo)")
    d.add_argument("--scene", default="kinect_laser_room")
    d.add_argument("--trajectory", help="the scene's trajectory (default: its first)")
    d.add_argument("-r", "--resolution", type=positive, default=0.05)
    d.add_argument("--frames-per-pose", type=count_type, default=1)
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--camera-model", type=sensor_model, metavar="HIT,MISS")
    d.add_argument("--laser-model", type=sensor_model, metavar="HIT,MISS")
    d.add_argument("--json", action="store_true", help="print the comparison as JSON")
    d.add_argument("--no-plots", action="store_true")
    d.set_defaults(run=run)


def run(args) -> int:
    from octofuse.eval.experiments import run_fusion_experiment, write_plots

    start = time.perf_counter()
    try:
        exp = run_fusion_experiment(args.scene, args.resolution, args.trajectory,
                                    args.frames_per_pose, args.seed,
                                    camera_model=args.camera_model, laser_model=args.laser_model)
    except ValueError as e:
        raise UsageError(str(e)) from None
    out = Path(args.output)
    written = exp.save_maps(out)
    report_path = out / "report.json"
    from octofuse.io.files import write_atomic

    text = exp.report.to_json(indent=2)
    write_atomic(report_path, lambda tmp: tmp.write_text(text))
    figures = [] if args.no_plots else write_plots(exp, out)
    if args.json:
        print(text)
    else:
        print(exp.report.table())
        print(f"wrote {', '.join(str(p) for p in written + [report_path] + figures)} "
              f"in {time.perf_counter() - start:.1f} s")
    return 0
