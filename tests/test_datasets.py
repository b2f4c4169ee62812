"""Dataset layouts as users bring them: each written from simulated frames (real values),
read by its dataloader, and mapped into the same tree as the same frames from an .npz."""

import json
import subprocess

import numpy as np
import pytest
from PIL import Image

from conftest import OCTOFUSE
from octofuse import OccupancyMap
from octofuse.captures import DepthFrame
from octofuse.config import MappingConfig
from octofuse.datasets import dataloaders, detect, open_input
from octofuse.datasets.depth_folder import RGBD_CAMERA
from octofuse.datasets.seven_scenes import SEVEN_SCENES
from octofuse.eval import scenes
from octofuse.eval.simulator import Simulator
from octofuse.grid2d import project
from octofuse.io.npz import save_npz
from octofuse.pipeline import build_map
from octofuse.poses import as_pose, euler_pose, pose_from_quaternion, quaternion_of, rotation_deviation
from octofuse.sensors import SICK_LMS200, TUM_FREIBURG1

RES = 0.1


@pytest.fixture(scope="module")
def room():
    scene = scenes.bundled("kinect_laser_room")
    return scene, Simulator(scene, seed=3)


def camera_poses(n=3, wobble=0.0, seed=0):
    """World-from-camera (optical) poses in the room, rotations perturbed by ``wobble`` as
    tracking systems' poses are."""
    rng = np.random.default_rng(seed)
    body = [euler_pose(1.2 + 0.2 * i, 2.4 + 0.1 * i, 0.5, 0.0, 0.05, -0.2 + 0.15 * i)
            for i in range(n)]
    optical = np.array([[0, 0, 1, 0], [-1, 0, 0, 0], [0, -1, 0, 0], [0, 0, 0, 1.0]])
    poses = []
    for b in body:
        p = b @ optical
        if wobble:
            p[:3, :3] += wobble * rng.normal(size=(3, 3))
        poses.append(p)
    return poses


def render(sim, camera, poses, scale, invalid=None):
    """uint16 depth images (units of 1/scale m) of the poses; 0 (or ``invalid``) = none."""
    out = []
    for p in poses:
        d = sim.depth_image(camera, as_pose(p))
        raw = np.round(d * scale).astype(np.uint16)
        if invalid is not None:
            raw[raw == 0] = invalid
        out.append(raw)
    return out


def write_png(path, raw):
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(raw).save(path)


def pose_text(p):
    return "\n".join(" ".join(f"{v:.9f}" for v in row) for row in p) + "\n"


def npz_map(tmp_path, raws, camera, poses, invalid=None, **config):
    """The tree of the same frames stored as an octofuse .npz."""
    frames = [DepthFrame(np.where(r == invalid, 0, r).astype(np.uint16) if invalid else r,
                         camera, as_pose(p), None) for r, p in zip(raws, poses)]
    save_npz(tmp_path / "same.npz", frames)
    return build_map(MappingConfig(resolution=RES, **config), [str(tmp_path / "same.npz")]).map


def layout_map(folder, **config):
    result = build_map(MappingConfig(resolution=RES, **config), [str(folder)])
    return result.map, result.notes


def test_registry_lists_every_layout_with_what_it_needs():
    loaders = dataloaders()
    assert list(loaders) == ["npz", "ply", "pcd", "octomap_graph", "octomap_log", "hokuyo",
                             "carmen", "rosbag", "kitti", "tum", "scannet", "threedmatch",
                             "seven_scenes", "redwood", "slambook", "pcl_grabber", "generic"]
    assert all(d.needs and d.summary for d in loaders.values())


def test_seven_scenes_with_tracking_poses(tmp_path, room):
    _, sim = room
    poses = camera_poses(wobble=1e-4)
    raws = render(sim, SEVEN_SCENES, poses, 1000, invalid=65535)
    seq = tmp_path / "chess" / "seq-01"
    for i, (raw, p) in enumerate(zip(raws, poses)):
        write_png(seq / f"frame-{i:06d}.depth.png", raw)
        (seq / f"frame-{i:06d}.pose.txt").write_text(pose_text(p))
    written = [np.loadtxt(seq / f"frame-{i:06d}.pose.txt") for i in range(len(poses))]
    assert min(rotation_deviation(p) for p in written) > 1e-4  # as 7-Scenes' files are
    assert detect(tmp_path / "chess").name == "seven_scenes"
    m, notes = layout_map(tmp_path / "chess")
    assert any("585" in n for n in notes)  # the published intrinsics, said
    assert m.to_bytes("ot") == npz_map(tmp_path, raws, SEVEN_SCENES, written, 65535).to_bytes("ot")
    assert m.stats.occupied_leaves > 500


def test_threedmatch(tmp_path, room):
    _, sim = room
    cam = RGBD_CAMERA.replace(name="x", fx=570.0, fy=568.0, cx=318.0, cy=242.0)
    poses = camera_poses(seed=1)
    raws = render(sim, cam, poses, 1000)
    (tmp_path / "camera-intrinsics.txt").write_text("570 0 318\n0 568 242\n0 0 1\n")
    for i, (raw, p) in enumerate(zip(raws, poses)):
        write_png(tmp_path / "seq-01" / f"frame-{i:06d}.depth.png", raw)
        (tmp_path / "seq-01" / f"frame-{i:06d}.pose.txt").write_text(pose_text(p))
    assert detect(tmp_path).name == "threedmatch"
    m, notes = layout_map(tmp_path)
    written = [np.loadtxt(tmp_path / "seq-01" / f"frame-{i:06d}.pose.txt") for i in range(3)]
    assert m.to_bytes("ot") == npz_map(tmp_path, raws, cam, written).to_bytes("ot")
    assert notes == [f"{tmp_path}: read by threedmatch: 3 frame(s), camera {tmp_path.name}_camera "
                     "(640x480, fx 570 fy 568 cx 318 cy 242, 0.3-4 m, 1000 units per metre)"]


def test_redwood_with_open3d_intrinsics(tmp_path, room):
    _, sim = room
    cam = RGBD_CAMERA.replace(name="x", fx=535.0, fy=537.0, cx=320.5, cy=238.0)
    poses = camera_poses(seed=2)
    raws = render(sim, cam, poses, 1000)
    log = ""
    for i, (raw, p) in enumerate(zip(raws, poses)):
        write_png(tmp_path / "depth" / f"{i:06d}.png", raw)
        log += f"{i} {i} {i + 1}\n" + pose_text(p)
    (tmp_path / "trajectory.log").write_text(log)
    # Open3D's PinholeCameraIntrinsic JSON: the matrix column-major
    (tmp_path / "camera_intrinsic.json").write_text(json.dumps(
        {"width": 640, "height": 480, "intrinsic_matrix": [535.0, 0, 0, 0, 537.0, 0, 320.5, 238.0, 1]}))
    assert detect(tmp_path).name == "redwood"
    m, _ = layout_map(tmp_path)
    written = [np.array([[float(v) for v in ln.split()] for ln in pose_text(p).splitlines()])
               for p in poses]
    assert m.to_bytes("ot") == npz_map(tmp_path, raws, cam, written).to_bytes("ot")


def test_scannet_skips_frames_with_lost_tracking(tmp_path, room):
    _, sim = room
    cam = RGBD_CAMERA.replace(name="x", fx=577.6, fy=578.7, cx=318.9, cy=242.7)
    poses = camera_poses(seed=4)
    raws = render(sim, cam, poses, 1000)
    for i, (raw, p) in enumerate(zip(raws, poses)):
        write_png(tmp_path / "depth" / f"{i}.png", raw)
        (tmp_path / "pose").mkdir(exist_ok=True)
        (tmp_path / "pose" / f"{i}.txt").write_text(pose_text(p))
    write_png(tmp_path / "depth" / "3.png", raws[0])
    (tmp_path / "pose" / "3.txt").write_text("\n".join(["-inf -inf -inf -inf"] * 4))
    (tmp_path / "intrinsic").mkdir()
    (tmp_path / "intrinsic" / "intrinsic_depth.txt").write_text(
        "577.6 0 318.9 0\n0 578.7 242.7 0\n0 0 1 0\n0 0 0 1\n")
    assert detect(tmp_path).name == "scannet"
    data = open_input(tmp_path)
    assert len(data) == 3 and data.skipped == 1
    m, _ = layout_map(tmp_path)
    written = [np.loadtxt(tmp_path / "pose" / f"{i}.txt") for i in range(3)]
    assert m.to_bytes("ot") == npz_map(tmp_path, raws, cam, written).to_bytes("ot")


def test_tum_layout_of_another_camera_reads_its_calibration(tmp_path, room):
    _, sim = room
    cam = TUM_FREIBURG1.replace(name="x", fx=726.2, fy=726.2, cx=354.6, cy=186.5)  # ETH3D-like
    poses = camera_poses(seed=5)
    raws = render(sim, cam, poses, 5000)
    folder = tmp_path / "eth3d_table_3"
    depth_txt, gt = "# depth\n", "# ground truth\n"
    written = []
    for i, (raw, p) in enumerate(zip(raws, poses)):
        write_png(folder / "depth" / f"{10 + i * 0.1:.6f}.png", raw)
        depth_txt += f"{10 + i * 0.1:.6f} depth/{10 + i * 0.1:.6f}.png\n"
        q = quaternion_of(p)
        values = [*p[:3, 3], *q]
        gt += f"{10 + i * 0.1 + 0.004:.6f} " + " ".join(f"{v:.7f}" for v in values) + "\n"
        parsed = [float(f"{v:.7f}") for v in values]
        written.append(pose_from_quaternion(parsed[:3], parsed[3:]))
    (folder / "depth.txt").write_text(depth_txt)
    (folder / "groundtruth.txt").write_text(gt)
    (folder / "calibration.txt").write_text("726.2 726.2 354.6 186.5\n")
    assert detect(folder).name == "tum"
    m, notes = layout_map(folder)
    assert notes == [f"{folder}: read by tum: 3 frame(s), camera eth3d_table_3_camera (640x480, "
                     "fx 726.2 fy 726.2 cx 354.6 cy 186.5, 0.5-4 m, 5000 units per metre)"]
    assert m.to_bytes("ot") == npz_map(tmp_path, raws, cam, written).to_bytes("ot")
    # without its calibration the folder falls back to freiburg1's, and says so
    (folder / "calibration.txt").unlink()
    data = open_input(folder)
    assert data.camera.fx == TUM_FREIBURG1.fx and any("517.3" in n for n in data.notes)
    # --intrinsics wins over every source
    data = open_input(folder, intrinsics=[700, 701, 350, 190])
    assert (data.camera.fx, data.camera.fy, data.camera.cx) == (700, 701, 350) and not data.notes


def test_generic_folder_with_tum_poses_and_yaml_intrinsics(tmp_path, room):
    _, sim = room
    cam = RGBD_CAMERA.replace(name="x", fx=600.0, fy=600.0, cx=320.0, cy=240.0,
                              depth_scale=4000.0)
    poses = camera_poses(seed=6)
    raws = render(sim, cam, poses, 4000)
    lines, written = [], []
    for i, (raw, p) in enumerate(zip(raws, poses)):
        write_png(tmp_path / "depth" / f"{100 + i}.5.png", raw)
        q = quaternion_of(p)
        values = [*p[:3, 3], *q]
        lines.append(f"{100 + i}.5 " + " ".join(f"{v:.8f}" for v in values))
        parsed = [float(f"{v:.8f}") for v in values]
        written.append(pose_from_quaternion(parsed[:3], parsed[3:]))
    (tmp_path / "poses.txt").write_text("\n".join(lines) + "\n")
    (tmp_path / "intrinsics.yaml").write_text("fx: 600\nfy: 600\ncx: 320\ncy: 240\n"
                                              "depth_scale: 4000\n")
    assert detect(tmp_path).name == "generic"
    m, notes = layout_map(tmp_path)
    assert len(notes) == 1 and "; " not in notes[0]  # what was read, and no fallback
    assert notes[0].startswith(f"{tmp_path}: read by generic: 3 frame(s), camera ")
    assert m.to_bytes("ot") == npz_map(tmp_path, raws, cam, written).to_bytes("ot")


def test_generic_folder_needs_intrinsics(tmp_path, room):
    _, sim = room
    raws = render(sim, RGBD_CAMERA, camera_poses(1), 1000)
    write_png(tmp_path / "depth" / "0.png", raws[0])
    (tmp_path / "pose").mkdir()
    (tmp_path / "pose" / "0.txt").write_text(pose_text(camera_poses(1)[0]))
    with pytest.raises(ValueError, match="--intrinsics"):
        open_input(tmp_path)
    data = open_input(tmp_path, intrinsics=[525, 525, 319.5, 239.5])
    assert len(data) == 1 and any("1000 units per metre" in n for n in data.notes)


def test_pose_beyond_tolerance_names_the_file(tmp_path, room):
    _, sim = room
    raws = render(sim, SEVEN_SCENES, camera_poses(1), 1000)
    write_png(tmp_path / "seq-01" / "frame-000000.depth.png", raws[0])
    bad = camera_poses(1)[0]
    bad[:3, :3] *= 1.01
    (tmp_path / "seq-01" / "frame-000000.pose.txt").write_text(pose_text(bad))
    with pytest.raises(ValueError, match=r"frame-000000.pose.txt.*deviates.*tolerance 0.001"):
        open_input(tmp_path)


def carmen_log(tmp_path, sim, scanner, poses, height):
    """FLASER lines of simulated scans, beams without return written as the SICK's 81.91 m
    code and a tenth of the beams as the 32.767 m code."""
    rng = np.random.default_rng(0)
    lines = []
    for i, (x, y, yaw) in enumerate(poses):
        r = sim.scan(scanner, euler_pose(x, y, height, 0, 0, yaw))
        r = np.where(np.isfinite(r), r, 81.91)
        r[rng.random(r.shape) < 0.1] = 32.767
        values = " ".join(f"{v:.3f}" for v in r)
        lines.append(f"FLASER {len(r)} {values} {x} {y} {yaw} {x} {y} {yaw} {i * 0.1:.1f} "
                     f"host {i * 0.1:.1f}")
    path = tmp_path / "corridor.log"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_carmen_saturation_codes_never_mark_and_the_log_projects_to_a_floor_plan(tmp_path):
    scene = scenes.bundled("corridor")
    sim = Simulator(scene, seed=1)
    poses = [(1.0 + 0.5 * i, 1.0, 0.0) for i in range(6)]
    log = carmen_log(tmp_path, sim, SICK_LMS200, poses, 0.30)
    m, notes = layout_map(log)
    assert any("no maximum range" in n for n in notes)
    centres, _ = m.occupied_voxels(expand=True)
    lo, hi = scene.eval_box.bounds()
    # the walls only: nothing near 32.767 m or 81.91 m from any pose
    assert len(centres) > 100
    assert np.all((centres[:, 0] > lo[0] - RES) & (centres[:, 0] < hi[0] + RES))
    # read as hits, the codes would have made walls ~33 m away
    naive = OccupancyMap(RES)
    for s in open_input(log):
        naive.insert_scan(s.ranges, s.scanner.angle_min, s.scanner.angle_increment,
                          pose=s.pose, min_range=0.01, max_range=82.0)
    far, _ = naive.occupied_voxels(expand=True)
    assert (far[:, 0] > 30).sum() > 50
    # 2D poses: the scan plane sits at the preset's mount, 0.30 m, inside the default band
    grid = project(m, 0.05, 2.0)
    assert grid.warnings == [] and (grid.state == 1).sum() > 50


def test_project_warns_when_the_band_holds_nothing():
    m = OccupancyMap(RES)
    m.insert_scan(np.full(20, 2.0), -0.5, 0.05, pose=np.eye(4), min_range=0.05, max_range=4.0)
    grid = project(m, 0.5, 2.0)
    assert (grid.state == -1).all()
    assert grid.warnings and "holds no known voxel" in grid.warnings[0] \
        and "spans z 0..0.1 m" in grid.warnings[0]


def test_convert_recognises_a_layout_and_writes_its_config(tmp_path, room):
    _, sim = room
    poses = camera_poses(2, wobble=1e-4)
    raws = render(sim, SEVEN_SCENES, poses, 1000, invalid=65535)
    for i, (raw, p) in enumerate(zip(raws, poses)):
        write_png(tmp_path / "scene" / "seq-01" / f"frame-{i:06d}.depth.png", raw)
        (tmp_path / "scene" / "seq-01" / f"frame-{i:06d}.pose.txt").write_text(pose_text(p))
    out = tmp_path / "out" / "map.bt"
    p = subprocess.run([*OCTOFUSE, "convert", str(tmp_path / "scene"), "-o", str(out), "-r", "0.1",
                        "--max-range", "3.5"], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert "note:" in p.stderr and "585" in p.stderr
    config = MappingConfig.load(tmp_path / "out" / "map.bt.yaml")
    assert config.map.resolution == 0.1 and config.sensors.max_range == 3.5
    again = tmp_path / "again.bt"
    p = subprocess.run([*OCTOFUSE, "convert", "--config", str(tmp_path / "out" / "map.bt.yaml"), "-o",
                        str(again)], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert again.read_bytes() == out.read_bytes()
    p = subprocess.run([*OCTOFUSE, "datasets"], capture_output=True, text=True)
    assert p.returncode == 0 and "seven_scenes" in p.stdout and "needs:" in p.stdout


def test_info_says_how_a_converted_map_was_made(tmp_path):
    from octofuse.cli import main

    scene = scenes.bundled("corridor")
    log = carmen_log(tmp_path, Simulator(scene, seed=2), SICK_LMS200, [(1.0, 1.0, 0.0)], 0.3)
    out = tmp_path / "m.bt"
    assert main(["convert", str(log), "-o", str(out), "-r", "0.1"]) == 0
    import contextlib
    import io

    text = io.StringIO()
    with contextlib.redirect_stdout(text):
        assert main(["info", str(out)]) == 0
    said = text.getvalue()
    assert "made by" in said and "m.bt.yaml" in said
    assert "no maximum range" in said and "sick_lms200" in said
