"""octofuse view: a map in an Open3D window, or rendered off-screen into a PNG."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from octofuse.cli.common import UsageError, check_output, read_poses
from octofuse.cli.up_axis import add_up_argument, capture_poses, warn_about_up
from octofuse.map import OccupancyMap


def add_parser(sub) -> None:
    v = sub.add_parser("view", help="look at a map: an Open3D window, or --png OUT",
                       description="Show a tree's occupied voxels coloured by height (and "
                                   "optionally its free voxels and sensor poses) in an Open3D "
                                   "window, or render the same view into a PNG off-screen.")
    v.add_argument("map", metavar="MAP", help="a .bt or .ot tree")
    v.add_argument("--free", action="store_true", help="also show the free voxels (points)")
    v.add_argument("--poses", metavar="SOURCE",
                   help="sensor poses to draw: any convert input (.npz capture, TUM folder, "
                        "log, bag: each frame's sensor pose), a poses file (.npy (F,4,4), or "
                        ".txt with 'x y yaw' or 16 numbers per line), or a scene (bundled name "
                        "or .json: its first trajectory)")
    v.add_argument("--png", metavar="OUT", help="render off-screen into OUT.png instead of "
                                                 "opening a window (matplotlib)")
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

    m = OccupancyMap.load(args.map)
    poses, found = load_poses(args.poses) if args.poses else (None, None)
    out = check_output(args.png, (".png",), [args.map]) if args.png else None
    warn_about_up(args.map, args.up, found, f"--poses {args.poses}")
    view = upright(viewer.view_of(m, args.free, poses), args.up)
    title = args.title or Path(args.map).name
    if out is None:
        viewer.show(view, title)
        return 0
    r = viewer.render_png(view, out, title)
    print(f"wrote {r.path} ({r.size_px[0]}x{r.size_px[1]}, {r.renderer}): "
          f"{len(view.occupied_centers)} occupied leaves"
          + (f", {len(view.free_centers)} free" if view.free_centers is not None else "")
          + (f", {len(view.poses)} poses" if len(view.poses) else ""))
    return 0
