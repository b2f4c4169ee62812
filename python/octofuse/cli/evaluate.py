"""octofuse evaluate: maps scored against a scene's ground truth."""

from __future__ import annotations

import json
import math
from pathlib import Path

from octofuse.cli.common import UsageError, check_output_folder, positive
from octofuse.map import OccupancyMap


def add_parser(sub) -> None:
    ev = sub.add_parser("evaluate", help="score maps against a scene's ground truth",
                        description="Score each map on the scene's ground truth (same cells "
                                    "for every map) and print one comparison table.")
    ev.add_argument("maps", nargs="+", metavar="MAP", help=".bt/.ot trees of one resolution")
    ev.add_argument("--scene", required=True,
                    help="a bundled scene (kinect_laser_room, xtion_lab, corridor), a scene "
                         ".json, or a triangle mesh (.ply, .obj, ...)")
    ev.add_argument("--pose", type=float, nargs=4, metavar=("X", "Y", "Z", "YAW"),
                    help="viewpoint for field-of-view and range coverage (default: the rig's "
                         "camera at the first pose of the scene's first trajectory)")
    ev.add_argument("--reference", help="map (file stem) for the Mahalanobis distances")
    ev.add_argument("--bin-deg", type=positive, default=1.0,
                    help="angular bins (degrees) of the coverage metrics; no narrower than a "
                         "voxel seen from the viewpoint, or coverage is under-counted")
    ev.add_argument("--json", action="store_true", help="print the comparison as JSON")
    ev.add_argument("--plots", metavar="DIR",
                    help="write figures into DIR (slice, azimuth coverage, recall by distance)")
    ev.add_argument("--sensor-models", action="store_true",
                    help="also learn σ on the scene (simulated) and print the learned vs rigid "
                         "comparison (likelihood ratios, Table I)")
    ev.set_defaults(run=run)


def run(args) -> int:
    from octofuse.eval.experiments import view_pose
    from octofuse.eval.metrics import check_bins, compare, grid_of
    from octofuse.eval.scenes import Scene, voxelize
    from octofuse.eval.simulator import rig_by_name
    from octofuse._support.extras import require_all
    from octofuse.poses import planar_pose

    require_all([need for need, wanted in ((("scipy", "--sensor-models"), args.sensor_models),
                                           (("matplotlib", "--plots"), args.plots)) if wanted],
                "evaluate")
    if args.pose and not all(math.isfinite(v) for v in args.pose):
        raise UsageError(f"--pose must be 4 finite numbers, got {' '.join(map(str, args.pose))}")
    try:
        check_bins("--bin-deg", args.bin_deg, 360.0, "degrees")
        scene = Scene.load(args.scene)
    except ValueError as e:
        raise UsageError(str(e)) from None
    maps = {}
    for path in args.maps:
        name = Path(path).stem
        if name in maps:
            raise UsageError(f"{path}: two maps are called {name!r}")
        maps[name] = OccupancyMap.load(path)
    resolutions = {m.resolution for m in maps.values()}
    if len(resolutions) != 1:
        raise UsageError(f"maps have different resolutions {sorted(resolutions)}: score them "
                         "separately")
    if args.reference and args.reference not in maps:
        raise UsageError(f"--reference {args.reference!r} is none of the maps ({', '.join(maps)})")
    if args.pose:
        x, y, z, yaw = args.pose
        view = planar_pose(x, y, yaw, z)
    else:
        if not scene.trajectories:
            raise UsageError(f"scene {scene.name!r} has no trajectory: pass --pose")
        view = view_pose(rig_by_name(scene.rig), next(iter(scene.trajectories.values()))[0])
    folder = check_output_folder(args.plots) if args.plots else None
    gt = voxelize(scene, resolutions.pop())
    grids = [grid_of(m, gt, name) for name, m in maps.items()]
    try:
        report = compare(grids, gt, scene.name, view, reference=args.reference,
                         bin_deg=args.bin_deg)
    except ValueError as e:
        raise UsageError(str(e).replace("bin_deg", "--bin-deg")) from None
    sm = None
    if args.sensor_models:
        from octofuse.cli.demo import sensor_models_report

        sm, _ = sensor_models_report(scene, gt.resolution, 0, args.plots)
    if args.json:
        print(json.dumps({**report.to_dict(), **({"sensor_models": sm.to_dict()} if sm else {})},
                         indent=2))
    else:
        print(report.table())
        if sm is not None:
            print(sm)
    if args.plots:
        from octofuse.eval import plots

        plots.plot_slice(grids, gt, float(view[2, 3]), folder / "slice.png")
        plots.plot_azimuth_coverage(report, folder / "azimuth_coverage.png")
        plots.plot_recall_vs_distance(report, folder / "recall_vs_distance.png")
    return 0
