"""Depth images as PNG, PGM and TIFF in every folder layout, the slambook and PCL-grabber
layouts, 7-Scenes vs 3DMatch, folders of one file, what a run says it read, and laser
saturation: each written from simulated frames and read back by its dataloader."""

import contextlib
import io
import subprocess

import numpy as np
import pytest
from PIL import Image

from conftest import OCTOFUSE, ROOT, URG_LOG, needs_urg
from octofuse import OccupancyMap
from octofuse.captures import CaptureError, DepthFrame
from octofuse.cli import main
from octofuse.config import MappingConfig
from octofuse.datasets import detect, open_input
from octofuse.datasets.depth_folder import RGBD_CAMERA, read_depth_image, read_pgm
from octofuse.datasets.pcl_grabber import frame_time
from octofuse.eval import scenes
from octofuse.eval.simulator import Simulator
from octofuse.io.npz import save_npz
from octofuse.pipeline import build_map
from octofuse.poses import as_pose, euler_pose, pose_from_quaternion, quaternion_of
from octofuse.sensors import KINECT_V1, SICK_LMS200

RES = 0.1
EXAMPLES = ROOT / "data" / "examples"
# a small camera keeps every layout's three frames fast
CAM = RGBD_CAMERA.replace(name="small", width=160, height=120, fx=130.0, fy=130.0, cx=79.5,
                          cy=59.5)
K = [130.0, 130.0, 79.5, 59.5]


@pytest.fixture(scope="module")
def frames():
    """(depth in metres (H, W) float, world-from-camera pose) of three views of the room,
    a tenth of the pixels without a measurement (0)."""
    sim = Simulator(scenes.bundled("kinect_laser_room"), seed=3)
    rng = np.random.default_rng(7)
    optical = np.array([[0, 0, 1, 0], [-1, 0, 0, 0], [0, -1, 0, 0], [0, 0, 0, 1.0]])
    out = []
    for i in range(3):
        pose = euler_pose(1.2 + 0.2 * i, 2.4 + 0.1 * i, 0.5, 0.0, 0.05, -0.2 + 0.15 * i) @ optical
        d = sim.depth_image(CAM, pose).astype(float)
        d[rng.random(d.shape) < 0.1] = 0.0
        out.append((d, pose))
    return out


def write_pgm(path, raw, plain=False):
    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = raw.shape
    if plain:
        body = "\n".join(" ".join(str(v) for v in row) for row in raw)
        path.write_bytes(f"P2\n# a comment\n{w} {h}\n65535\n{body}\n".encode())
    else:
        path.write_bytes(f"P5\n{w} {h}\n65535\n".encode() + raw.astype(">u2").tobytes())


def write_image(path, raw):
    """A uint16 (or float32) depth image: PGM by hand, PNG and TIFF by Pillow."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".pgm":
        write_pgm(path, raw)
    else:
        Image.fromarray(raw).save(path)


def matrix_text(p):
    return "\n".join(" ".join(f"{v:.9f}" for v in row) for row in p) + "\n"


def quaternion_line(p, stamp=None):
    values = [*p[:3, 3], *quaternion_of(p)]
    return " ".join(([f"{stamp:.6f}"] if stamp is not None else []) +
                    [f"{v:.9f}" for v in values])


def raw_of(d, scale, invalid):
    raw = np.round(d * scale).astype(np.uint16)
    if invalid is not None:
        raw[raw == 0] = invalid
    return raw


# every layout, written with depth images of one suffix; each returns the path to open
def seven_scenes(root, frames, suffix, invalid):
    seq = root / "seq-01"  # flat: the frames in the folder itself, with colour images
    for i, (d, p) in enumerate(frames):
        write_image(seq / f"frame-{i:06d}.depth{suffix}", raw_of(d, 1000, invalid))
        Image.fromarray(np.zeros((120, 160, 3), np.uint8)).save(seq / f"frame-{i:06d}.color.png")
        (seq / f"frame-{i:06d}.pose.txt").write_text(matrix_text(p))
    return seq


def threedmatch(root, frames, suffix, invalid):
    seven_scenes(root, frames, suffix, invalid)
    (root / "camera-intrinsics.txt").write_text("130 0 79.5\n0 130 59.5\n0 0 1\n")
    return root


def redwood(root, frames, suffix, invalid):
    log = ""
    for i, (d, p) in enumerate(frames):
        write_image(root / "depth" / f"{i:06d}{suffix}", raw_of(d, 1000, invalid))
        log += f"{i} {i} {i + 1}\n" + matrix_text(p)
    (root / "trajectory.log").write_text(log)
    return root


def scannet(root, frames, suffix, invalid):
    for i, (d, p) in enumerate(frames):
        write_image(root / "depth" / f"{i}{suffix}", raw_of(d, 1000, invalid))
        (root / "pose").mkdir(exist_ok=True)
        (root / "pose" / f"{i}.txt").write_text(matrix_text(p))
    (root / "intrinsic").mkdir()
    (root / "intrinsic" / "intrinsic_depth.txt").write_text(
        "130 0 79.5 0\n0 130 59.5 0\n0 0 1 0\n0 0 0 1\n")
    return root


def generic(root, frames, suffix, invalid):
    for i, (d, p) in enumerate(frames):
        write_image(root / "depth" / f"{i}{suffix}", raw_of(d, 1000, invalid))
        (root / "pose").mkdir(exist_ok=True)
        (root / "pose" / f"{i}.txt").write_text(matrix_text(p))
    (root / "intrinsics.json").write_text('{"fx": 130, "fy": 130, "cx": 79.5, "cy": 59.5, '
                                          '"depth_scale": 1000}')
    return root


def tum(root, frames, suffix, invalid):
    depth_txt, truth = "", ""
    for i, (d, p) in enumerate(frames):
        name = f"depth/{10 + i * 0.1:.6f}{suffix}"
        write_image(root / name, raw_of(d, 5000, None))  # 5000 per metre: no 65535 rule
        depth_txt += f"{10 + i * 0.1:.6f} {name}\n"
        truth += quaternion_line(p, 10 + i * 0.1) + "\n"
    (root / "depth.txt").write_text(depth_txt)
    (root / "groundtruth.txt").write_text(truth)
    (root / "calibration.txt").write_text("130 130 79.5 59.5\n")
    return root


def slambook(root, frames, suffix, invalid):
    lines = []
    for i, (d, p) in enumerate(frames):
        write_image(root / "depth" / f"{i + 1}{suffix}", raw_of(d, 1000, invalid))
        lines.append(quaternion_line(p))
    (root / "pose.txt").write_text("\n".join(lines) + "\n")
    return root


def pcl_grabber(root, frames, suffix, invalid):
    for i, (d, p) in enumerate(frames):
        write_image(root / f"frame_20240102T030405.{100000 * (i + 1):06d}_depth{suffix}",
                    raw_of(d, 1000, invalid))
        (root / f"frame_20240102T030405.{100000 * (i + 1):06d}_depth.pose.txt").write_text(
            matrix_text(p))
    return root


LAYOUTS = {f.__name__: f for f in (seven_scenes, threedmatch, redwood, scannet, generic, tum,
                                   slambook, pcl_grabber)}
NEEDS_INTRINSICS = {"seven_scenes", "redwood", "slambook", "pcl_grabber"}


def layout_tree(tmp_path, frames, layout, suffix, invalid, tag):
    root = LAYOUTS[layout](tmp_path / tag / "data", frames, suffix, invalid)
    assert detect(root).name == layout
    config = MappingConfig(resolution=RES, intrinsics=K if layout in NEEDS_INTRINSICS else None,
                           inputs=[str(root)])
    result = build_map(config)
    assert result.frames == 3 and result.dataloaders == [layout]
    return result.map.to_bytes("ot")


@pytest.mark.parametrize("layout", LAYOUTS)
def test_every_layout_reads_pgm_and_tiff_as_png_and_65535_as_no_depth(tmp_path, frames, layout):
    reference = layout_tree(tmp_path, frames, layout, ".png", None, "zero")
    assert OccupancyMap.from_bytes(reference).stats.occupied_leaves > 100
    for suffix in (".pgm", ".tiff", ".tif"):
        # the millimetre layouts' images mark "no depth" with 65535 (as 7-Scenes does)
        assert layout_tree(tmp_path, frames, layout, suffix, 65535, suffix[1:]) == reference, \
            (layout, suffix)


def test_65535_read_as_a_depth_would_clear_the_camera_s_range(tmp_path, frames):
    d, pose = frames[0]
    raw = raw_of(d, 1000, 65535)
    naive = OccupancyMap(RES)
    naive.insert_depth_image(raw, camera=CAM, pose=pose)  # 65.5 m: beyond the 4 m range
    read = OccupancyMap(RES)
    write_image(tmp_path / "x.tiff", raw)
    read.insert_depth_image(read_depth_image(tmp_path / "x.tiff", 65535), camera=CAM, pose=pose)
    assert naive.stats.free_leaves > read.stats.free_leaves * 1.05


def test_pgm_reader_formats_and_refusals(tmp_path):
    raw = (np.arange(12, dtype=np.uint16).reshape(3, 4) * 5000 + 7)
    write_pgm(tmp_path / "a.pgm", raw)
    write_pgm(tmp_path / "b.pgm", raw, plain=True)
    assert np.array_equal(read_pgm(tmp_path / "a.pgm"), raw)
    assert np.array_equal(read_pgm(tmp_path / "b.pgm"), raw)
    (tmp_path / "c.pgm").write_bytes(b"P5 4 3 255\n" + bytes(range(12)))  # 8-bit
    assert read_pgm(tmp_path / "c.pgm").tolist() == np.arange(12).reshape(3, 4).tolist()
    bad = {
        b"P5\n100000 100000\n65535\n" + b"\0" * 8: "larger than",  # a tiny file, a huge claim
        b"P5\n4 3\n65535\n" + b"\0" * 23: "cut short",
        b"P2\n4 3\n65535\n1 2 3\n": "cut short",
        b"P5\n" + b"#" * 5000 + b"\n4 3\n65535\n": "too long",
        b"P5\n4 3\n0\n" + b"\0" * 24: "maxval 0",
        b"P2\n2 1\n100\n5 101\n": "above its maxval",
        b"P2\n2 1\n100\n5 x1\n": "not a whole number",
        b"P6\n2 1\n255\n": "not a PGM",
        b"P5\n99999999999 1\n255\n": "too large",
    }
    for i, (data, reason) in enumerate(bad.items()):
        path = tmp_path / f"bad{i}.pgm"
        path.write_bytes(data)
        with pytest.raises(CaptureError, match=reason) as e:
            read_depth_image(path)
        assert path.name in str(e.value)
    # a size that is not the sequence's is refused from the header
    with pytest.raises(CaptureError, match="4x3 image in a 640x480 sequence"):
        read_depth_image(tmp_path / "a.pgm", size=(640, 480))


def test_tiff_depth_uint16_and_float_metres(tmp_path, frames):
    d, _ = frames[0]
    raw = raw_of(d, 1000, None)
    write_image(tmp_path / "mm.tiff", raw)
    with Image.open(tmp_path / "mm.tiff") as im:
        assert im.mode == "I;16"
    assert np.array_equal(read_depth_image(tmp_path / "mm.tiff"), raw)
    metres = d.astype(np.float32)
    metres[metres == 0] = np.nan  # float images: NaN is no measurement
    write_image(tmp_path / "m.tif", metres)
    got = read_depth_image(tmp_path / "m.tif")
    assert got.dtype == np.float32 and np.array_equal(got, metres, equal_nan=True)
    Image.fromarray(np.zeros((4, 4, 3), np.uint8)).save(tmp_path / "rgb.tiff")
    with pytest.raises(CaptureError, match=r"rgb.tiff: expected a single-channel depth image"):
        read_depth_image(tmp_path / "rgb.tiff")


def test_pcl_grabber_folder_without_poses_is_a_fixed_camera(tmp_path, frames):
    root = tmp_path / "recording"
    # PCL's names hold ISO times: .9 s of one second comes before .1 s of the next
    names = ["frame_20240102T030405.900000_depth.tiff", "frame_20240102T030406.100000_depth.tiff",
             "frame_20240102T030406.500000_depth.tiff"]
    metres = []
    for name, (d, _) in zip(names[::-1], frames):
        m = d.astype(np.float32)
        metres.append(m)
        write_image(root / name, m)
    Image.fromarray(np.zeros((120, 160, 3), np.uint8)).save(
        root / "frame_20240102T030405.900000_rgb.tiff")
    assert detect(root).name == "pcl_grabber"
    with pytest.raises(CaptureError, match=r"--intrinsics FX FY CX CY \(or --camera PRESET\)"):
        open_input(root)
    data = open_input(root, intrinsics=K, color=True)
    got = list(data)
    assert [f.timestamp for f in got] == [frame_time(root / n) for n in names]
    assert got[1].timestamp - got[0].timestamp == pytest.approx(0.2)
    assert got[0].timestamp == pytest.approx(1704164645.9)
    assert all(np.array_equal(f.pose, np.eye(4)) for f in got)
    assert got[0].rgb is not None and got[1].rgb is None
    assert any("identity" in n for n in data.notes) and any("2 of 3" in n for n in data.notes)
    # float TIFFs are metres: the map of the frames as an octofuse .npz
    save_npz(tmp_path / "same.npz", [DepthFrame(m, data.camera, np.eye(4), None)
                                     for m in metres[::-1]])
    ref = build_map(MappingConfig(resolution=RES), [str(tmp_path / "same.npz")]).map
    m = build_map(MappingConfig(resolution=RES, intrinsics=K), [str(root)]).map
    assert m.to_bytes("ot") == ref.to_bytes("ot") and m.stats.occupied_leaves > 100


def test_slambook_folder(tmp_path, frames):
    root = tmp_path / "rgbd"
    slambook(root, frames, ".pgm", None)
    for i in range(1, 4):
        write_image(root / "color" / f"{i}.png", np.zeros((120, 160, 3), np.uint8))
    assert detect(root).name == "slambook"
    with pytest.raises(CaptureError, match=r"rgbd: the layout holds no intrinsics: pass "
                                           r"--intrinsics FX FY CX CY"):
        open_input(root)
    data = open_input(root, intrinsics=K, color=True)
    assert data.camera.depth_scale == 1000 and len(data) == 3
    lines = (root / "pose.txt").read_text().split("\n")
    parsed = [[float(v) for v in ln.split()] for ln in lines if ln]
    written = [pose_from_quaternion(v[:3], v[3:]) for v in parsed]
    got = list(data)
    assert all(np.array_equal(f.pose, p) for f, p in zip(got, written))
    assert all(f.rgb is not None for f in got)
    save_npz(tmp_path / "same.npz", [DepthFrame(raw_of(d, 1000, None), data.camera, as_pose(p))
                                     for (d, _), p in zip(frames, written)])
    ref = build_map(MappingConfig(resolution=RES), [str(tmp_path / "same.npz")]).map
    m = build_map(MappingConfig(resolution=RES, intrinsics=K), [str(root)]).map
    assert m.to_bytes("ot") == ref.to_bytes("ot")
    # frame i takes line i: a line short says both counts
    (root / "pose.txt").write_text("\n".join(lines[:2]) + "\n")
    with pytest.raises(CaptureError, match=r"pose.txt: 2 pose line\(s\) for 3 depth image\(s\)"):
        open_input(root, intrinsics=K)
    (root / "pose.txt").write_text("1 2 3 0 0 0\n")
    with pytest.raises(CaptureError, match=r"pose.txt:1: expected 'tx ty tz qx qy qz qw'"):
        open_input(root, intrinsics=K)


def test_slambook_with_a_camera_preset(tmp_path):
    root = tmp_path / "rgbd"
    write_image(root / "depth" / "1.pgm", np.full((480, 640), 2000, np.uint16))
    (root / "pose.txt").write_text("0 0 0 0 0 0 1\n")
    data = open_input(root, camera="kinect_v1")
    assert data.camera == KINECT_V1 and len(list(data)) == 1


def test_generic_without_images_names_the_suffixes_it_looked_for(tmp_path):
    (tmp_path / "depth").mkdir()
    (tmp_path / "depth" / "0.jpg").write_bytes(b"")
    with pytest.raises(CaptureError, match=r"no depth images \(looked for depth/\* or the "
                                           r"folder's own images with suffix \.png, \.pgm, "
                                           r"\.tif, \.tiff\)"):
        open_input(tmp_path, dataloader="generic", intrinsics=K)


def test_a_3dmatch_sequence_uses_its_scene_s_intrinsics(tmp_path, frames):
    scene = tmp_path / "7-scenes-chess"
    threedmatch(scene, frames, ".png", 65535)
    assert detect(scene / "seq-01").name == "threedmatch"
    data = open_input(scene / "seq-01")
    assert (data.camera.fx, data.camera.cx) == (130, 79.5) and data.notes == []
    # without the scene's file the same folder is 7-Scenes (its published intrinsics)
    (scene / "camera-intrinsics.txt").unlink()
    assert detect(scene / "seq-01").name == "seven_scenes"


def carmen_log(path, scanner, poses, height, saturated):
    """FLASER lines of simulated corridor scans; a fifth of the beams saturated, written
    as ``saturated()`` gives them; beams without return as the 81.91 m code."""
    sim = Simulator(scenes.bundled("corridor"), seed=1)
    rng = np.random.default_rng(0)
    lines = []
    for i, (x, y, yaw) in enumerate(poses):
        r = sim.scan(scanner, euler_pose(x, y, height, 0, 0, yaw))
        r = np.where(np.isfinite(r), r, 81.91)
        pick = rng.random(r.shape) < 0.2
        r[pick] = saturated(rng, pick.sum())
        lines.append(f"FLASER {len(r)} {' '.join(f'{v:.3f}' for v in r)} {x} {y} {yaw} {x} {y} "
                     f"{yaw} {i * 0.1:.1f} host {i * 0.1:.1f}")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path


def test_carmen_readings_just_below_a_saturation_code_mark_nothing(tmp_path):
    lo, hi = scenes.bundled("corridor").eval_box.bounds()
    log = carmen_log(tmp_path / "sick.log", SICK_LMS200, [(1.0 + 0.5 * i, 1.0, 0.0)
                                                          for i in range(6)], 0.3,
                     lambda rng, n: rng.uniform(32.700, 32.766, n))
    text = log.read_text()
    assert "32.700" in text or "32.701" in text
    m = build_map(MappingConfig(resolution=RES), [str(log)]).map
    centres, _ = m.occupied_voxels(expand=True)
    assert len(centres) > 100
    assert np.all((centres >= lo - RES) & (centres <= hi + RES))
    # at the codes' exact values only (no tolerance), they draw walls ~32.7 m out
    exact = OccupancyMap(RES)
    for scan in open_input(log):
        scan.scanner = scan.scanner.replace(no_return_tolerance=0.0)
        scan.insert_into(exact)
    far, _ = exact.occupied_voxels(expand=True)
    assert (far[:, 0] > 30).sum() > 50


def test_tolerance_is_a_field_of_the_scanner():
    r = np.array([32.6, 32.66, 32.667, 32.7, 32.766, 32.767, 32.7674, 32.768, 8.0, 8.1, 81.9])
    out = SICK_LMS200.no_return(r)
    assert np.isinf(out).tolist() == [False, False, True, True, True, True, True, False,
                                      False, True, True]
    tight = SICK_LMS200.replace(no_return_tolerance=0.0).no_return(r)
    assert np.isinf(tight).tolist() == [False] * 5 + [True, True] + [False] * 4
    with pytest.raises(ValueError, match="no_return_tolerance"):
        SICK_LMS200.replace(no_return_tolerance=-1.0)


def test_a_folder_of_one_log_is_that_log(tmp_path):
    folder = tmp_path / "orebro"
    log = carmen_log(folder / "orebro.gfs.log", SICK_LMS200, [(1.0, 1.0, 0.0)], 0.3,
                     lambda rng, n: np.full(n, 81.91))
    (folder / "README.txt").write_text("a Radish data set\n")
    assert detect(folder).name == "carmen"
    result = build_map(MappingConfig(resolution=RES), [str(folder)])
    assert result.notes[0].startswith(f"{folder}: read by carmen (orebro.gfs.log): 1 frame(s), "
                                      "scanner sick_lms200")
    assert result.map.to_bytes("ot") == build_map(MappingConfig(resolution=RES),
                                                  [str(log)]).map.to_bytes("ot")
    (folder / "second.clf").write_bytes(log.read_bytes())
    with pytest.raises(CaptureError, match=r"orebro: no layout of a folder, and 2 files of "
                                           r"inputs \(orebro.gfs.log, second.clf\)"):
        detect(folder)


def test_convert_says_what_it_read_and_info_shows_it(tmp_path, frames):
    scene = tmp_path / "chess"
    for i, (d, p) in enumerate(frames[:2]):
        write_image(scene / "seq-01" / f"frame-{i:06d}.depth.png", raw_of(d, 1000, 65535))
        (scene / "seq-01" / f"frame-{i:06d}.pose.txt").write_text(matrix_text(p))
    out = tmp_path / "map.bt"
    p = subprocess.run([*OCTOFUSE, "convert", str(scene), "-o", str(out), "-r", "0.1",
                        "--intrinsics", *map(str, K)], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    notes = [ln for ln in p.stderr.splitlines() if ln.startswith("octofuse: note:")]
    assert notes == [f"octofuse: note: {scene}: read by seven_scenes: 2 frame(s), camera "
                     "chess_camera (160x120, fx 130 fy 130 cx 79.5 cy 59.5, 0.6-4 m, 1000 units "
                     "per metre)"]
    config = MappingConfig.load(f"{out}.yaml")
    assert config.input.dataloader == "seven_scenes"
    text = io.StringIO()
    with contextlib.redirect_stdout(text):
        assert main(["info", str(out)]) == 0
    assert "1 input(s), read by seven_scenes" in text.getvalue()
    assert "read by seven_scenes: 2 frame(s), camera chess_camera" in text.getvalue()
    again = tmp_path / "again.bt"
    assert main(["convert", "--config", f"{out}.yaml", "-o", str(again)]) == 0
    assert again.read_bytes() == out.read_bytes()


def test_the_readme_example_map_spans_the_room_and_the_corridor_only(tmp_path):
    out = tmp_path / "examples.bt"
    inputs = sorted(EXAMPLES.glob("*.npz")) + [EXAMPLES / "room_cloud.ply",
                                               EXAMPLES / "corridor_scans.log"]
    assert main(["convert", *map(str, inputs), "-o", str(out)]) == 0
    lo, hi = OccupancyMap.load(out).bounds
    # the room: x -2..2, y -1.5..1.5; the corridor: y -1..1, closed at x = 4 m
    assert np.allclose(lo, [-2.0, -1.55, -0.05]) and np.allclose(hi, [4.05, 1.55, 1.65])
    assert MappingConfig.load(f"{out}.yaml").input.dataloader is None  # npz, ply and carmen


@needs_urg
def test_the_urg_readings_beyond_its_4_m_are_as_docs_datasets_says():
    mm = open_input(URG_LOG).ranges_mm
    read = mm[mm > 0]
    beyond = read[(read >= 4000) & (read <= 5600)]
    assert len(read) == 195539 and len(beyond) == 10438 and read.max() == 5580
    assert round(len(beyond) / len(read), 3) == 0.053  # "5.3% of the non-zero readings"
