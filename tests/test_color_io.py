"""Colour through the readers and writers: PLY vertex colours in and out, TUM RGB-D colour
images, ``convert --color`` and ``export`` of a colour map (issue 16, item 1)."""

import subprocess

import numpy as np
import pytest
from PIL import Image

from conftest import OCTOFUSE, room_cloud
from octofuse import OccupancyMap
from octofuse.captures import CaptureError
from octofuse.datasets import open_input
from octofuse.io.ply import read_colored_points, read_points, write_ply
from octofuse.poses import quaternion_of

RES = 0.1


def test_ply_colors_round_trip_binary_and_ascii(tmp_path):
    pts = room_cloud(50, 0)
    rgb = np.random.default_rng(1).integers(0, 256, (50, 3)).astype(np.uint8)
    write_ply(tmp_path / "c.ply", pts, colors=rgb)
    p, c = read_colored_points(tmp_path / "c.ply")
    np.testing.assert_array_equal(c, rgb)
    np.testing.assert_array_equal(p, pts.astype(np.float32))
    # ascii, float colours in 0..1 (scaled by 255, rounded), a colourless file
    lines = ["ply", "format ascii 1.0", "element vertex 2", "property float x",
             "property float y", "property float z", "property float red",
             "property float green", "property float blue", "end_header",
             "0 0 0 1 0.5 0", "1 1 1 0 0.2 1"]
    (tmp_path / "a.ply").write_text("\n".join(lines) + "\n")
    assert read_colored_points(tmp_path / "a.ply")[1].tolist() == [[255, 128, 0], [0, 51, 255]]
    write_ply(tmp_path / "plain.ply", pts)
    assert read_colored_points(tmp_path / "plain.ply")[1] is None
    np.testing.assert_array_equal(read_points(tmp_path / "c.ply"), p)


@pytest.mark.parametrize("props,rows,message", [
    (["uchar red", "uchar green"], ["0 0 0 1 2"], "have red, green but not all of red"),
    (["float red", "float green", "float blue"], ["0 0 0 1 2 0.5"], "green 2, outside 0..1"),
    (["int red", "int green", "int blue"], ["0 0 0 1 256 3"], "green 256, outside 0..255"),
    (["int red", "int green", "int blue"], ["0 0 0 -1 2 3"], "red -1, outside 0..255"),
])
def test_ply_bad_colors_are_refused_naming_the_file(tmp_path, props, rows, message):
    lines = ["ply", "format ascii 1.0", f"element vertex {len(rows)}", "property float x",
             "property float y", "property float z", *[f"property {p}" for p in props],
             "end_header", *rows]
    (tmp_path / "bad.ply").write_text("\n".join(lines) + "\n")
    with pytest.raises(CaptureError, match=message) as e:
        read_colored_points(tmp_path / "bad.ply")
    assert str(tmp_path / "bad.ply") in str(e.value)


def write_tum_folder(folder, frames=3, rgb_listing=True, period=0.1, poses=None):
    """A small TUM folder (64x48, freiburg1's intrinsics scaled) with colour images."""
    (folder / "depth").mkdir(parents=True)
    (folder / "rgb").mkdir()
    v, u = np.mgrid[0:48, 0:64]
    depth_txt, rgb_txt, gt = "", "", ""
    images = []
    for i in range(frames):
        t = 100 + i * period
        depth = np.round((1.4 + 0.2 * np.sin(u / 7.0 + i) + 0.1 * v / 48) * 5000).astype(np.uint16)
        depth[3, 4] = 0
        rgb = np.stack([(u * 4 + i * 30) % 256, v * 5, np.full_like(u, 40 * i)], -1).astype(np.uint8)
        Image.fromarray(depth).save(folder / "depth" / f"{t:.6f}.png")
        Image.fromarray(rgb).save(folder / "rgb" / f"{t + 0.005:.6f}.png")
        depth_txt += f"{t:.6f} depth/{t:.6f}.png\n"
        rgb_txt += f"{t + 0.005:.6f} rgb/{t + 0.005:.6f}.png\n"
        pose = np.eye(4) if poses is None else poses[i]
        pose[:3, 3] = (0.1 * i, 0.0, 1.0)
        gt += f"{t:.6f} {0.1 * i} 0 1 " + " ".join(map(str, quaternion_of(pose))) + "\n"
        images.append((depth, rgb, pose))
    (folder / "depth.txt").write_text(depth_txt)
    if rgb_listing:
        (folder / "rgb.txt").write_text(rgb_txt)
    (folder / "groundtruth.txt").write_text(gt)
    (folder / "calibration.txt").write_text("51.7 51.6 31.5 23.5\n")
    return images


def test_tum_colour_images_go_into_a_colour_map(tmp_path):
    images = write_tum_folder(tmp_path / "tum")
    frames = list(open_input(tmp_path / "tum", color=True))
    assert [f.rgb is not None for f in frames] == [True] * 3
    np.testing.assert_array_equal(frames[1].rgb, images[1][1])
    assert all(f.rgb is None for f in open_input(tmp_path / "tum"))  # colour only when asked
    r = subprocess.run([*OCTOFUSE, "convert", str(tmp_path / "tum"), "--color", "-r", str(RES),
                        "-o", str(tmp_path / "c.ot")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    m = OccupancyMap.load(tmp_path / "c.ot")
    assert m.color
    direct = OccupancyMap(RES, color=True)
    for f in frames:
        f.insert_into(direct, max_range=f.camera.max_range)
    assert m.to_bytes("ot") == direct.to_bytes("ot")
    _, _, colors = m.colored_voxels("occupied")
    assert (colors != 255).any(axis=1).mean() > 0.9  # the occupied voxels are coloured
    # export writes the colours (the same voxels, in order)
    r = subprocess.run([*OCTOFUSE, "export", str(tmp_path / "c.ot"), "-o",
                        str(tmp_path / "c.ply")], capture_output=True, text=True)
    assert r.returncode == 0 and "with their colours" in r.stdout, r.stderr
    pts, rgb = read_colored_points(tmp_path / "c.ply")
    centers, _, colors = m.colored_voxels("occupied")
    np.testing.assert_array_equal(rgb, colors)
    np.testing.assert_array_equal(pts, centers.astype(np.float32))
    # .bt keeps occupancy only, and says so
    r = subprocess.run([*OCTOFUSE, "convert", str(tmp_path / "tum"), "--color", "-r", str(RES),
                        "-o", str(tmp_path / "c.bt")], capture_output=True, text=True)
    assert r.returncode == 0 and "write .ot to keep the colours" in r.stderr


def test_tum_frames_without_colour_image_are_noted(tmp_path):
    write_tum_folder(tmp_path / "tum", rgb_listing=False)
    data = open_input(tmp_path / "tum", color=True)
    assert any("3 of 3 frame(s) have no colour image" in n for n in data.notes)
    assert all(f.rgb is None for f in data)


def test_tum_colour_image_of_another_size_is_refused(tmp_path):
    write_tum_folder(tmp_path / "tum", frames=1)
    rgb = next((tmp_path / "tum" / "rgb").glob("*.png"))
    Image.fromarray(np.zeros((10, 10, 3), np.uint8)).save(rgb)
    with pytest.raises(CaptureError, match="10x10 colour image for 64x48 depth images"):
        list(open_input(tmp_path / "tum", color=True))


def test_colored_ply_converts_into_a_colour_map(tmp_path):
    pts = room_cloud(3000, 2)
    rgb = np.random.default_rng(2).integers(0, 256, (3000, 3)).astype(np.uint8)
    write_ply(tmp_path / "room.ply", pts, colors=rgb)
    r = subprocess.run([*OCTOFUSE, "convert", str(tmp_path / "room.ply"), "--origin", "0", "0",
                        "1", "--color", "-r", str(RES), "-o", str(tmp_path / "room.ot")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    direct = OccupancyMap(RES, color=True)
    direct.insert_point_cloud(pts.astype(np.float32).astype(np.float64), (0, 0, 1), colors=rgb)
    assert (tmp_path / "room.ot").read_bytes() == direct.to_bytes("ot")


def test_ply_property_line_without_a_name_is_refused(tmp_path):
    # found by fuzzing the colour seeds: a bare "property" line once raised IndexError
    (tmp_path / "p.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty\n"
                                     b"end_header\n0\n")
    with pytest.raises(CaptureError, match="bad PLY property line 'property'"):
        read_points(tmp_path / "p.ply")


def test_convert_color_refuses_a_scheduler(tmp_path):
    write_ply(tmp_path / "c.ply", room_cloud(10, 0))
    r = subprocess.run([*OCTOFUSE, "convert", str(tmp_path / "c.ply"), "--origin", "0", "0", "1",
                        "--color", "--scheduler", "local:1", "-o", str(tmp_path / "c.ot")],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip() == ("octofuse: error: --color and --decay are not available with "
                                "--scheduler (distributed runs compose plain trees)")


def test_convert_decay_stamps_frames_with_their_timestamps(tmp_path):
    # frames 2 s apart, the camera turning away: what the first frames saw decays
    turn = [np.array([[np.cos(a), 0, np.sin(a), 0], [0, 1, 0, 0], [-np.sin(a), 0, np.cos(a), 0],
                      [0, 0, 0, 1.0]]) for a in (0.0, 0.4, 0.8, 1.2)]
    write_tum_folder(tmp_path / "tum", frames=4, period=2.0, poses=turn)
    r = subprocess.run([*OCTOFUSE, "convert", str(tmp_path / "tum"), "--decay", "1", "-r",
                        str(RES), "-o", str(tmp_path / "d.ot")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    m = OccupancyMap.load(tmp_path / "d.ot")
    assert m.stamped
    direct, plain = OccupancyMap(RES, stamped=True), OccupancyMap(RES)
    direct.auto_decay = 1
    for f in open_input(tmp_path / "tum"):
        direct.time = int(f.timestamp)
        f.insert_into(direct, max_range=f.camera.max_range)
        f.insert_into(plain, max_range=f.camera.max_range)
    assert m.to_bytes("ot") == direct.to_bytes("ot")
    assert direct.voxel_counts()["occupied"] < plain.voxel_counts()["occupied"]
    c, _, _ = direct.leaves("all", expand=True)
    assert set(direct.stamps(c).tolist()) <= {100, 102, 104, 106}
