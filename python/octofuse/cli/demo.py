"""octofuse demo: the Kinect + laser fusion experiment, end to end."""

from __future__ import annotations

import json
import time
from pathlib import Path

from octofuse.cli.common import (
    ALLOW_HELP,
    MODEL_HELP,
    UsageError,
    check_model_options,
    check_output,
    check_output_folder,
    count_type,
    positive,
    read_poses,
    sensor_model,
)

BUNDLED_SCENES = "kinect_laser_room, xtion_lab, corridor"


def add_parser(sub) -> None:
    d = sub.add_parser("demo", help="the Kinect + laser fusion experiment, end to end",
                       description="Simulate a rig in a scene (by default the Kinect paper's "
                                   "rig in kinect_laser_room), build camera-only, laser-only "
                                   "and fused trees, write them with a picture of each, print "
                                   "the comparison and write the plots.")
    d.add_argument("-o", "--output", default="out/demo", help="folder for everything written")
    d.add_argument("--scene", default="kinect_laser_room",
                   help=f"a bundled scene ({BUNDLED_SCENES}), a scene .json, or a triangle "
                        "mesh (.ply, .obj, ...: give --poses)")
    g = d.add_mutually_exclusive_group()
    g.add_argument("--trajectory", help="the scene's trajectory (default: its first)")
    g.add_argument("--poses", metavar="FILE",
                   help="body poses instead: .npy (F,4,4), or text with 'x y yaw' or 16 "
                        "numbers per line")
    d.add_argument("-r", "--resolution", type=positive, default=0.05,
                   help="finest voxel edge, metres")
    d.add_argument("--frames-per-pose", type=count_type, default=1,
                   help="frames each sensor takes at every pose")
    d.add_argument("--seed", type=int, default=0,
                   help="seed of the simulator's noise and dropout (same seed, same output)")
    d.add_argument("--camera-model", type=sensor_model, metavar="HIT,MISS",
                   help=f"the camera's model: {MODEL_HELP} (default: the camera's own, 0.7,0.4)")
    d.add_argument("--laser-model", type=sensor_model, metavar="HIT,MISS",
                   help=f"the laser's model: {MODEL_HELP} (default: the laser's own, 0.7,0.4)")
    d.add_argument("--allow-uninformative-model", action="store_true", help=ALLOW_HELP)
    d.add_argument("--json", action="store_true",
                   help="print the comparison as JSON instead of a table")
    d.add_argument("--no-plots", action="store_true",
                   help="write no figures or pictures (no matplotlib needed)")
    d.add_argument("--rerun", metavar="FILE.rrd",
                   help="also write the experiment as a Rerun recording: the camera, laser "
                        "and fused maps side by side, the fields of view at every pose, the "
                        "trajectory and the scores")
    d.add_argument("--sensor-models", action="store_true",
                   help="also learn each sensor's σ (rigid and learned) and print the learned "
                        "vs rigid comparison (likelihood ratios, Table I); writes the models "
                        "as camera_noise.json / laser_noise.json")
    d.set_defaults(run=run)


def run(args) -> int:
    from octofuse._support.extras import require_all
    from octofuse.eval.experiments import run_fusion_experiment, write_plots
    from octofuse.eval.scenes import Scene
    from octofuse._support.files import write_atomic

    start = time.perf_counter()
    check_model_options(camera_model=args.camera_model, laser_model=args.laser_model,
                        allow=args.allow_uninformative_model)
    needs = [("open3d", "the simulator")]
    if not args.no_plots:
        needs.append(("matplotlib", "the figures; or pass --no-plots"))
    if args.sensor_models:
        needs.append(("scipy", "--sensor-models"))
    if args.rerun:
        needs.append(("rerun", "--rerun"))
    require_all(needs, "the demo")  # every missing extra at once, before anything is written
    rrd = check_output(args.rerun, (".rrd",)) if args.rerun else None
    poses = read_poses(args.poses) if args.poses else None
    try:
        scene = Scene.load(args.scene)
    except ValueError as e:
        raise UsageError(str(e)) from None
    out = check_output_folder(args.output)
    try:
        exp = run_fusion_experiment(scene, args.resolution, args.trajectory,
                                    args.frames_per_pose, args.seed,
                                    camera_model=args.camera_model, laser_model=args.laser_model,
                                    poses=poses,
                                    allow_uninformative_model=args.allow_uninformative_model)
    except ValueError as e:
        raise UsageError(str(e)) from None
    written = exp.save_maps(out)
    report_path = out / "report.json"
    text = exp.report.to_json(indent=2)
    write_atomic(report_path, lambda tmp: tmp.write_text(text))
    figures = [] if args.no_plots else write_plots(exp, out)
    if rrd is not None:
        from octofuse.viewer.recording import experiment_blueprint, log_experiment, write_recording

        write_recording(rrd, lambda rec: log_experiment(exp, rec),
                        blueprint=experiment_blueprint(exp.maps))
        figures.append(rrd)
    sm = None
    if args.sensor_models:
        sm, files = sensor_models_report(scene, args.resolution, args.seed, out)
        written += files
    if args.json:
        print(text if sm is None else json.dumps({**exp.report.to_dict(),
                                                  "sensor_models": sm.to_dict()}, indent=2))
    else:
        print(exp.report.table())
        if sm is not None:
            print(sm)
        print(f"wrote {', '.join(str(p) for p in written + [report_path] + figures)} "
              f"in {time.perf_counter() - start:.1f} s")
    return 0


def sensor_models_report(scene, resolution, seed, folder=None):
    """The learned-vs-rigid comparison on a scene (eval.learned_fusion) and, with a folder,
    the files written there: sensor_models.json and the learned models."""
    from octofuse._support.files import write_atomic

    from octofuse.eval.learned_fusion import run_sensor_model_experiment

    try:
        sm = run_sensor_model_experiment(scene, resolution, seed=seed)
    except ValueError as e:
        raise UsageError(str(e)) from None
    if folder is None:
        return sm, []
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    text = json.dumps(sm.to_dict(), indent=2)
    path = folder / "sensor_models.json"
    write_atomic(path, lambda tmp: tmp.write_text(text))
    return sm, [path] + [sm.fits[k].learned.save(folder / f"{k}_noise.json")
                         for k in ("camera", "laser")]
