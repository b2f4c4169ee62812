"""octofuse view: a map in an Open3D window, or rendered off-screen into a PNG."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from octofuse.cli.common import UsageError, check_output, read_poses
from octofuse.cli.up_axis import add_up_argument, capture_poses, warn_about_up
from octofuse.map import OccupancyMap


def add_parser(sub) -> None:
    v = sub.add_parser("view", help="look at a map: an Open3D window, --png OUT, --rerun",
                       description="Show a tree's occupied voxels coloured by height (and "
                                   "optionally its free voxels and sensor poses) in an Open3D "
                                   "window, render it into a PNG off-screen (a top-down and an "
                                   "oblique panel), or log it for the Rerun viewer (--rerun).")
    v.add_argument("map", metavar="MAP", help="a .bt or .ot tree")
    v.add_argument("--free", action="store_true", help="also show the free voxels (points)")
    v.add_argument("--poses", metavar="SOURCE",
                   help="sensor poses to draw: any convert input (.npz capture, TUM folder, "
                        "log, bag: each frame's sensor pose), a poses file (.npy (F,4,4), or "
                        ".txt with 'x y yaw' or 16 numbers per line), or a scene (bundled name "
                        "or .json: its first trajectory)")
    v.add_argument("--png", metavar="OUT", help="render off-screen into OUT.png instead of "
                                                 "opening a window (matplotlib)")
    v.add_argument("--rerun", nargs="?", const="", metavar="FILE.rrd",
                   help="log the map, its 2D projection and the poses for the Rerun viewer: "
                        "into FILE.rrd, or (no FILE) into a viewer spawned for it")
    v.add_argument("--colors", choices=("auto", "height", "map"), default="auto",
                   help="--rerun boxes: the map's own colours (a colour map), or height")
    v.add_argument("--title", help="window or picture title (default: the map's file name)")
    add_up_argument(v, "the view turns it upright (colours by height along it)")
    v.set_defaults(run=run)


def load_poses(source: str):
    """(P, 4, 4) world-from-sensor poses from a capture or dataset, a poses file or a scene,
    and, for captures, what :func:`~octofuse.cli.up_axis.capture_poses` says of them."""
    p = Path(source)
    if p.suffix.lower() in (".npy", ".txt"):
        return read_poses(source), None
    if p.suffix.lower() == ".json" or (not p.exists() and not p.suffix):
        from octofuse.eval.scenes import Scene

        scene = Scene.load(source)
        if not scene.trajectories:
            raise UsageError(f"{source}: scene {scene.name!r} has no trajectory")
        return np.asarray(next(iter(scene.trajectories.values())), float), None
    from octofuse.datasets.registry import open_input

    found = capture_poses(open_input(source))
    if not len(found[0]):
        raise UsageError(f"{source}: no captures, so no poses")
    return found[0], found


def upright(view, up: str):
    """The view turned so that the map's axis ``up`` points up (+z of the picture)."""
    import dataclasses

    from octofuse.poses import up_rotation

    if up == "z":
        return view
    r = up_rotation(up)
    turn = np.eye(4)
    turn[:3, :3] = r
    centers = view.occupied_centers @ r.T
    heights = centers[:, 2]
    return dataclasses.replace(
        view, occupied_centers=centers,
        free_centers=None if view.free_centers is None else view.free_centers @ r.T,
        poses=turn @ view.poses,
        z_range=(float(heights.min()), float(heights.max())) if len(heights) else view.z_range)


def run(args) -> int:
    from octofuse import viewer

    if args.rerun is not None:
        from octofuse._support.extras import require

        require("rerun", "--rerun")
    m = OccupancyMap.load(args.map)
    poses, found = load_poses(args.poses) if args.poses else (None, None)
    out = check_output(args.png, (".png",), [args.map]) if args.png else None
    rrd = check_output(args.rerun, (".rrd",), [args.map]) if args.rerun else None
    warn_about_up(args.map, args.up, found, f"--poses {args.poses}")
    if args.rerun is not None:
        log_rerun(args, m, poses, rrd)
    if args.rerun is not None and out is None:
        return 0
    view = upright(viewer.view_of(m, args.free, poses), args.up)
    title = args.title or Path(args.map).name
    if out is None:
        viewer.show(view, title)
        return 0
    r = viewer.render_png(view, out, title)
    print(f"wrote {r.path} ({r.size_px[0]}x{r.size_px[1]}, {r.renderer}): "
          f"{len(view.occupied_centers)} occupied leaves"
          + (f", {len(view.free_centers)} free" if view.free_centers is not None else "")
          + (f", {len(view.poses)} poses" if len(view.poses) else "")
          + (f"; {r.hidden} far from the rest not drawn" if r.hidden else ""))
    return 0


def log_rerun(args, m: OccupancyMap, poses, rrd) -> None:
    """view --rerun: the map, its projection and the poses into FILE.rrd or a viewer. The
    config beside a map (MAP.yaml) says how it was made, not where its sensors were: the
    trajectory comes from --poses only."""
    from octofuse.viewer import recording as rerun_log

    sidecar = Path(f"{args.map}.yaml")
    if poses is None:
        print("octofuse: note: no trajectory logged: "
              + (f"{sidecar.name} records the config and inputs, not the sensor poses"
                 if sidecar.exists() else f"no {sidecar.name} beside the map")
              + "; --poses SOURCE (e.g. one of the inputs) draws them", file=sys.stderr)

    def log(rec):
        return rerun_log.log_view(m, rec, free=args.free, colors=args.colors, poses=poses)

    if rrd is None:
        counts = log(rerun_log.spawn_viewer())
    else:
        counts = rerun_log.write_recording(rrd, log)
    for note in counts["notes"]:
        print(f"octofuse: note: {note}", file=sys.stderr)
    where = f"wrote {rrd}" if rrd is not None else "sent to the Rerun viewer"
    print(f"{where}: {counts['occupied']} occupied boxes"
          + (f", {counts['free']} free" if "free" in counts else "")
          + (f", a 2D projection of {counts['grid_cells']} cells" if counts["grid_cells"] else "")
          + (f", {counts['poses']} poses" if counts["poses"] else ""))
