"""octofuse simulate: a rig's captures rendered along poses in a scene."""

from __future__ import annotations

import time
from pathlib import Path

from octofuse.cli.common import UsageError, check_output_folder, read_poses


def add_parser(sub) -> None:
    s = sub.add_parser("simulate", help="render a rig's captures along poses in a scene",
                       description="Render depth frames and laser scans of a scene with "
                                   "Open3D; writes one .npz sequence per sensor into DIR.")
    s.add_argument("scene", metavar="SCENE",
                   help="a bundled scene (kinect_laser_room, xtion_lab, corridor), a scene "
                        ".json, or a triangle mesh (.ply, .obj, ...: give --poses)")
    s.add_argument("--rig", default=None,
                   help="kinect+urg04lx, xtion+urg04lx, xtion+patrolbot, kinect or urg04lx "
                        "(default: the scene's)")
    g = s.add_mutually_exclusive_group()
    g.add_argument("--trajectory", help="a trajectory of the scene (default: its first)")
    g.add_argument("--poses", help="body poses: .npy (F,4,4), or text with 'x y yaw' or 16 "
                                   "numbers per line")
    s.add_argument("-o", "--output", required=True, help="folder for the .npz sequences")
    s.add_argument("--bag", help="also write a ROS bag: NAME.bag (ROS 1), NAME.mcap (a ROS 2 "
                                 "folder NAME, mcap storage) or NAME (ROS 2, sqlite3)")
    s.add_argument("--seed", type=int, default=0,
                   help="seed of the noise and dropout (same seed, same captures)")
    s.add_argument("--dropout", type=float, default=0.01,
                   help="share of valid depth pixels that read 0")
    s.add_argument("--no-noise", action="store_true", help="exact depths and ranges")
    s.set_defaults(run=run)


def run(args) -> int:
    from octofuse._support.extras import require_all
    from octofuse.eval.scenes import Scene
    from octofuse.eval.simulator import Simulator, rig_by_name
    from octofuse.io.npz import save_npz

    try:
        scene = Scene.load(args.scene)
        rig = rig_by_name(args.rig or scene.rig)
    except ValueError as e:
        raise UsageError(str(e)) from None
    if args.poses:
        poses = read_poses(args.poses)
    else:
        name = args.trajectory or next(iter(scene.trajectories), None)
        if name not in scene.trajectories:
            raise UsageError(f"scene {scene.name!r} has no trajectory {name!r}; it has "
                             f"{', '.join(scene.trajectories) or 'none'}")
        poses = scene.trajectories[name]
    if not 0 <= args.dropout < 1:
        raise UsageError(f"--dropout must lie in [0, 1), got {args.dropout}")
    bag = Path(args.bag) if args.bag else None
    kind = None if bag is None else {".bag": "ros1", ".mcap": "mcap"}.get(bag.suffix, "sqlite3")
    if bag is not None and (bag.with_suffix("") if kind == "mcap" else bag).exists():
        raise UsageError(f"{bag}: exists already")
    require_all([("open3d", "the simulator")] + ([("rosbags", "--bag")] if bag else []),
                "simulate")
    out = check_output_folder(args.output)
    sim = Simulator(scene, seed=args.seed, dropout=args.dropout, noise=not args.no_noise)
    start = time.perf_counter()
    captures = sim.trajectory(rig, poses)
    seconds = time.perf_counter() - start
    for name, items in captures.items():
        save_npz(out / f"{name}.npz", items)
    if bag is not None:
        from octofuse.io.bag_writer import write_bag

        write_bag(bag.with_suffix("") if kind == "mcap" else bag, kind, rig, poses, captures,
                  [1.0 + i / 10.0 for i in range(len(poses))])
    print(f"simulated {len(poses)} poses of {scene.name} with {args.rig or scene.rig} in "
          f"{seconds:.2f} s: {', '.join(str(out / f'{n}.npz') for n in captures)}")
    return 0
