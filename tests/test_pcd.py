"""PCL's .pcd files: organized depth-camera frames with NaNs and colours, every DATA kind
and field layout, read into the same tree as the same finite points through the API;
LZF decoded as liblzf encodes it; hostile files refused in one line."""

import time

import numpy as np
import pytest

from octofuse import OccupancyMap
from octofuse.captures import CaptureError
from octofuse.cli import main
from octofuse.datasets import detect, open_input
from octofuse.datasets.pcd import read_pcd
from octofuse.io import lzf
from octofuse.poses import euler_pose
from pcd_files import (LIBLZF, liblzf_compress, liblzf_decompress, lzf_compress, lzf_literals,
                       pack_rgb, write_pcd)

VIEWPOINT = (0.4, -0.3, 1.2, 1, 0, 0, 0)
needs_liblzf = pytest.mark.skipif(LIBLZF is None, reason="liblzf (Debian's liblzf1) not installed")


def frame(width=64, height=48, origin=VIEWPOINT[:3], seed=0):
    """An organized depth-camera frame in the world: each pixel's ray from ``origin`` to the
    floor (z = 0) or a wall (x = 3), NaN (no return) where neither is within 5 m or at
    random dropouts; a colour per pixel. Returns (points (H*W, 3) float32, colours)."""
    v, u = np.mgrid[0:height, 0:width]
    optical = np.array([[0, 0, 1, 0], [-1, 0, 0, 0], [0, -1, 0, 0], [0, 0, 0, 1.0]])
    pose = euler_pose(*origin, 0.0, 0.35, 0.1) @ optical
    f = width / 1.1
    rays = np.stack([(u - width / 2 + 0.5) / f, (v - height / 2 + 0.5) / f,
                     np.ones(u.shape)], -1).reshape(-1, 3) @ pose[:3, :3].T
    o = np.asarray(origin, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(rays[:, 2] < 0, -o[2] / rays[:, 2], np.inf)
        t_wall = np.where(rays[:, 0] > 0, (3.0 - o[0]) / rays[:, 0], np.inf)
    t = np.minimum(t_floor, t_wall)
    points = o + rays * t[:, None]
    rng = np.random.default_rng(seed)
    gone = (np.linalg.norm(points - o, axis=1) > 5.0) | (rng.random(len(t)) < 0.05)
    points[gone] = np.nan
    colors = rng.integers(0, 256, (len(t), 3)).astype(np.uint8)
    return points.astype(np.float32), colors


def api_map(points, colors=None, origin=VIEWPOINT[:3], color=False, resolution=0.05):
    finite = np.all(np.isfinite(points), axis=1)
    m = OccupancyMap(resolution, color=color)
    m.insert_point_cloud(points[finite], origin, colors=None if colors is None else colors[finite])
    return m


def xyz_fields(points):
    return [("x", "F", 4, points[:, 0]), ("y", "F", 4, points[:, 1]), ("z", "F", 4, points[:, 2])]


def convert(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    assert code == 0, err
    return err


# -- LZF ------------------------------------------------------------------------------------

BODY = bytes(range(256)) + bytes(range(44))  # 300 bytes, no repeats


@pytest.mark.parametrize("stream, expected", [
    (b"\x02abc\x20\x02", b"abcabc"),             # 3 literals, then 3 bytes from 3 back
    (b"\x00a\xe0\x01\x00", b"a" * 11),           # a long length (7 + 1, + 2) overlapping
    (b"\x01ab\x40\x01\x20\x00", b"abababbbb"),  # 4 bytes from 2 back, 3 from 1 back
    (lzf_literals(BODY) + b"\x21\x2b", BODY + BODY[:3]),  # 3 bytes from 300 back (high bits)
])
def test_lzf_back_references_by_hand(stream, expected):
    assert bytes(lzf.decompress(stream, len(expected))) == expected
    if LIBLZF is not None:  # liblzf itself agrees
        assert liblzf_decompress(stream, len(expected)) == expected


@pytest.mark.parametrize("stream, size, words", [
    (b"\x20\x00", 3, "before the start"),
    (b"\x05ab", 6, "passes the end"),
    (b"\x00a\xe0", 11, "ends inside a back-reference"),
    (b"\x00a\x20", 4, "ends inside a back-reference"),
    (b"\x02abc\x20\x02", 5, "more than 5 bytes"),
    (b"\x02abc", 4, "decodes to 3 bytes, not 4"),
    (b"\x02abc", 1000, "cannot hold 1000 bytes"),
])
def test_lzf_refuses_bad_streams(stream, size, words):
    with pytest.raises(lzf.LzfError, match=words):
        lzf.decompress(stream, size)


def test_lzf_decodes_what_a_greedy_encoder_writes():
    rng = np.random.default_rng(1)
    points, _ = frame(40, 30)
    for data in (points.T.tobytes(), bytes(5000), rng.integers(0, 4, 9000, np.uint8).tobytes(),
                 b"ab" * 4000 + rng.bytes(100), rng.bytes(10000)[::2] * 2):
        packed = lzf_compress(data)
        assert bytes(lzf.decompress(packed, len(data))) == data
        if LIBLZF is not None:
            assert liblzf_decompress(packed, len(data)) == data
    assert len(lzf_compress(bytes(5000))) < 70  # long overlapping references


@needs_liblzf
def test_lzf_decodes_what_liblzf_encodes():
    rng = np.random.default_rng(1)
    points, _ = frame(160, 120)
    for data in (points.T.tobytes(), bytes(5000), rng.integers(0, 4, 20000, np.uint8).tobytes(),
                 rng.bytes(3000), b"ab" * 4000 + rng.bytes(100)):
        packed = liblzf_compress(data)
        assert bytes(lzf.decompress(packed, len(data))) == data


# -- organized frames, every kind ----------------------------------------------------------

def test_organized_compressed_frame_with_nans_and_rgba_converts_with_no_option(tmp_path, capsys):
    points, colors = frame()
    assert np.isnan(points[:, 0]).sum() > 100  # the frame has holes
    path = write_pcd(tmp_path / "frame.pcd", xyz_fields(points) + [
        ("rgba", "U", 4, pack_rgb(colors, alpha=200))], 64, 48, "binary_compressed",
        viewpoint=VIEWPOINT)
    assert detect(path).name == "pcd"
    err = convert(capsys, "convert", path, "-o", tmp_path / "m.bt")
    holes = int(np.isnan(points[:, 0]).sum())
    assert f"{holes} of 3072 points have no return (NaN) and are left out" in err
    assert "sensor origin (0.4, -0.3, 1.2) from its VIEWPOINT" in err
    assert (tmp_path / "m.bt").read_bytes() == api_map(points).to_bytes("bt")
    convert(capsys, "convert", path, "--color", "-o", tmp_path / "m.ot")
    reference = api_map(points, colors, color=True).to_bytes("ot")
    assert (tmp_path / "m.ot").read_bytes() == reference
    result = OccupancyMap.load(tmp_path / "m.ot")
    centers, _, voxel_colors = result.colored_voxels("occupied")
    assert len(centers) > 1000 and len(np.unique(voxel_colors, axis=0)) > 1000


@pytest.mark.parametrize("color_field", [("rgb", "F"), ("rgb", "U"), ("rgba", "U")])
def test_ascii_binary_and_compressed_give_the_same_tree(tmp_path, color_field):
    points, colors = frame(40, 30, seed=2)
    name, kind = color_field
    packed = pack_rgb(colors, alpha=0 if name == "rgb" else 255)
    rng = np.random.default_rng(3)
    # PCL's field order for PointXYZRGBNormal, with padding, COUNT > 1 and an int field
    fields = [("normal_x", "F", 4, rng.normal(size=1200)), ("_", "F", 4, np.zeros(1200)),
              ("z", "F", 4, points[:, 2]), ("x", "F", 4, points[:, 0]),
              ("histogram", "F", 4, rng.normal(size=(1200, 3))),
              (name, kind, 4, packed.view("<f4") if kind == "F" else packed),
              ("y", "F", 4, points[:, 1]), ("ring", "U", 2, np.arange(1200) % 64)]
    trees = []
    for data in ("ascii", "binary", "binary_compressed"):
        path = write_pcd(tmp_path / f"{data}.pcd", fields, 40, 30, data, viewpoint=VIEWPOINT)
        cloud = read_pcd(path)
        assert cloud.header.data == data and (cloud.header.width, cloud.header.height) == (40, 30)
        assert np.array_equal(cloud.colors, colors[np.all(np.isfinite(points), axis=1)])
        (capture,) = open_input(path)
        m = OccupancyMap(0.05, color=True)
        capture.insert_into(m)
        trees.append(m.to_bytes("ot"))
    assert trees[0] == trees[1] == trees[2] == api_map(points, colors, color=True).to_bytes("ot")


def test_ascii_rgb_written_as_floats_reads_the_same_colours(tmp_path):
    points, colors = frame(16, 12, seed=4)
    fields = xyz_fields(points) + [("rgb", "F", 4, pack_rgb(colors, 0).view("<f4"))]
    a = read_pcd(write_pcd(tmp_path / "a.pcd", fields, 16, 12, "ascii", ascii_rgb="float"))
    b = read_pcd(write_pcd(tmp_path / "b.pcd", fields, 16, 12, "ascii", ascii_rgb="uint"))
    assert np.array_equal(a.colors, b.colors) and np.array_equal(a.points, b.points)
    assert np.array_equal(a.colors, colors[np.all(np.isfinite(points), axis=1)])


@needs_liblzf
def test_a_full_kinect_frame_compressed_by_liblzf(tmp_path):
    points, colors = frame(640, 480, seed=5)
    path = write_pcd(tmp_path / "kinect.pcd", xyz_fields(points) + [
        ("rgb", "F", 4, pack_rgb(colors, 0).view("<f4"))], 640, 480, "binary_compressed",
        viewpoint=VIEWPOINT, compress=liblzf_compress)
    assert path.stat().st_size < 640 * 480 * 16  # really compressed (back-references)
    start = time.perf_counter()
    cloud = read_pcd(path)
    seconds = time.perf_counter() - start
    finite = np.all(np.isfinite(points), axis=1)
    assert np.array_equal(cloud.points, points[finite].astype(np.float64))
    assert np.array_equal(cloud.colors, colors[finite]) and cloud.nonfinite == (~finite).sum()
    assert seconds < 2.0  # ~0.2 s measured; a loaded machine is slower


def test_older_header_without_viewpoint_and_origin_option(tmp_path, capsys):
    points, _ = frame(20, 10, seed=6)
    finite = points[np.all(np.isfinite(points), axis=1)]
    body = "\n".join(" ".join(repr(float(v)) for v in p) for p in finite) + "\n"
    path = tmp_path / "old.pcd"  # v0.6: no VIEWPOINT, no COUNT, no WIDTH/HEIGHT
    path.write_text(f"# .PCD v.6\nVERSION .6\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\n"
                    f"POINTS {len(finite)}\nDATA ascii\n{body}")
    err = convert(capsys, "convert", path, "-o", tmp_path / "o.bt")
    assert "no VIEWPOINT (an older PCD header): sensor origin (0, 0, 0)" in err
    assert (tmp_path / "o.bt").read_bytes() == api_map(finite, origin=(0, 0, 0)).to_bytes("bt")
    # --origin sets it, and over a VIEWPOINT too (said in a note when they differ)
    convert(capsys, "convert", path, "--origin", "0.4", "-0.3", "1.2", "-o", tmp_path / "p.bt")
    assert (tmp_path / "p.bt").read_bytes() == api_map(finite).to_bytes("bt")
    other = write_pcd(tmp_path / "vp.pcd", xyz_fields(points), 20, 10, "binary",
                      viewpoint=(9, 9, 9, 0.7071068, 0, 0, 0.7071068))
    err = convert(capsys, "convert", other, "--origin", "0.4", "-0.3", "1.2", "-o",
                  tmp_path / "q.bt")
    assert "sensor origin (0.4, -0.3, 1.2) as given, not its VIEWPOINT's (9, 9, 9)" in err
    assert (tmp_path / "q.bt").read_bytes() == api_map(points).to_bytes("bt")
    (capture,) = open_input(other)
    assert open_input(other).notes == [
        "sensor origin (9, 9, 9) from its VIEWPOINT; the points are taken as given (world "
        "frame), the VIEWPOINT's rotation is not applied", f"{200 - len(finite)} of 200 points "
        "have no return (NaN) and are left out"] and np.array_equal(capture.origin, [9, 9, 9])


def test_pcl_default_viewpoint_is_said_to_be_often_unset(tmp_path):
    points, _ = frame(8, 6, seed=8)
    path = write_pcd(tmp_path / "map.pcd", xyz_fields(points), 8, 6, "binary")
    assert open_input(path).notes[0] == (
        "sensor origin (0, 0, 0) from its VIEWPOINT (PCL's default, often left unset: --origin "
        "X Y Z sets it); the points are taken as given (world frame)")


def test_unpadded_files_and_empty_clouds(tmp_path):
    points, _ = frame(8, 6, seed=7)
    for data in ("binary", "binary_compressed"):
        a = read_pcd(write_pcd(tmp_path / "a.pcd", xyz_fields(points), 8, 6, data, pad=False))
        b = read_pcd(write_pcd(tmp_path / "b.pcd", xyz_fields(points), 8, 6, data))
        assert np.array_equal(a.points, b.points) and len(a.points) == 48 - a.nonfinite
        empty = read_pcd(write_pcd(tmp_path / "e.pcd", xyz_fields(np.zeros((0, 3))), 0, 0, data))
        assert empty.points.shape == (0, 3)


# -- hostile files ----------------------------------------------------------------------------

HEAD = "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {w}\nHEIGHT {h}\nPOINTS {n}\n"


def compressed(n, sizes=(None, None), stream=None):
    """A binary_compressed file of n points, its sizes and LZF stream as given or right."""
    soa = np.arange(3 * n, dtype="<f4").tobytes()
    stream = lzf_literals(soa) if stream is None else stream
    c, u = sizes[0] or len(stream), sizes[1] or len(soa)
    return (HEAD.format(w=n, h=1, n=n) + "DATA binary_compressed\n").encode() + \
        np.array([c, u], "<u4").tobytes() + stream


HOSTILE = {
    "truncated binary": ((HEAD.format(w=4, h=1, n=4) + "DATA binary\n").encode() + bytes(40),
                         "truncated PCD data (40 of 48 bytes"),
    "huge WIDTH/HEIGHT": ((HEAD.format(w=4_000_000_000, h=4_000_000_000,
                                       n=16_000_000_000_000_000_000) + "DATA binary\n").encode()
                          + bytes(12), "truncated PCD data"),
    "huge compressed": ((HEAD.format(w=4_000_000_000, h=4_000_000_000,
                                     n=16_000_000_000_000_000_000)
                         + "DATA binary_compressed\n").encode() + bytes(8),
                        "says it holds 0 bytes"),
    "huge ascii": ((HEAD.format(w=4_000_000_000, h=1, n=4_000_000_000) + "DATA ascii\n1 2 3\n")
                   .encode(), "1 point lines, fewer than POINTS 4000000000"),
    "compressed size lies": (compressed(8, sizes=(10_000, 96)), "truncated PCD data"),
    "uncompressed size lies": (compressed(8, sizes=(None, 4096)), "says it holds 4096 bytes"),
    "bad LZF": (compressed(8, stream=b"\x20\x00" + bytes(94)), "before the start"),
    "LZF ends early": (compressed(8, stream=b"\x01ab"), "decodes to 2 bytes, not 96"),
    "LZF too short": (compressed(1000, stream=b"\x01ab"), "3 bytes of LZF data cannot hold"),
    "no DATA": (HEAD.format(w=1, h=1, n=1).encode(), "no DATA line"),
    "not a PCD": (b"ply\nformat ascii 1.0\n", "not a PCD file 'ply'"),
    "no z": (b"FIELDS x y\nSIZE 4 4\nTYPE F F\nPOINTS 1\nDATA ascii\n1 2\n", "no z field"),
    "SIZE count": (b"FIELDS x y z\nSIZE 4 4\nPOINTS 1\nDATA ascii\n1 2 3\n",
                   "SIZE has 2 entries for 3 FIELDS"),
    "half float": (b"FIELDS x y z\nSIZE 2 4 4\nPOINTS 1\nDATA ascii\n1 2 3\n", "SIZE 2"),
    "repeated": (b"FIELDS x y z x\nPOINTS 1\nDATA ascii\n1 2 3 4\n", "repeats a field name"),
    "COUNT x": (b"FIELDS x y z\nCOUNT 2 1 1\nPOINTS 1\nDATA ascii\n1 1 2 3\n", "COUNT 2"),
    "points mismatch": (b"FIELDS x y z\nWIDTH 2\nHEIGHT 2\nPOINTS 3\nDATA ascii\n",
                        "WIDTH 2 x HEIGHT 2 is not POINTS 3"),
    "negative": (b"FIELDS x y z\nWIDTH -2\nDATA ascii\n", "PCD WIDTH: expected whole numbers"),
    "long number": (b"FIELDS x y z\nPOINTS " + b"9" * 5000 + b"\nDATA ascii\n", "up to 20 digits"),
    "viewpoint": (b"FIELDS x y z\nPOINTS 1\nVIEWPOINT 0 0 0\nDATA ascii\n1 2 3\n",
                  "VIEWPOINT must be 7 finite numbers"),
    "DATA kind": (b"FIELDS x y z\nPOINTS 1\nDATA binary_lzma\n", "unknown PCD DATA"),
    "ascii word": (b"FIELDS x y z\nPOINTS 1\nDATA ascii\n1 2 zz\n", "holds 'zz', not a number"),
    "ascii short": (b"FIELDS x y z\nPOINTS 2\nDATA ascii\n1 2 3\n4 5\n", "point 2 has 2 values"),
    "ascii extra": (b"FIELDS x y z\nPOINTS 1\nDATA ascii\n1 2 3\n4 5 6\n", "more than POINTS 1"),
    "rgb size": (b"FIELDS x y z rgb\nSIZE 4 4 4 1\nTYPE F F F U\nPOINTS 1\nDATA ascii\n1 2 3 4\n",
                 "rgb has SIZE 1"),
    "rgb range": (b"FIELDS x y z rgb\nPOINTS 1\nDATA ascii\n1 2 3 99999999999\n",
                  "above 0xFFFFFFFF"),
    "two WIDTH": (b"FIELDS x y z\nWIDTH 1\nWIDTH 1\nDATA ascii\n1 2 3\n", "two WIDTH lines"),
}


@pytest.mark.parametrize("name", sorted(HOSTILE))
def test_hostile_files_give_one_error_naming_the_file(tmp_path, name):
    data, words = HOSTILE[name]
    path = tmp_path / "hostile.pcd"
    path.write_bytes(data)
    start = time.perf_counter()
    with pytest.raises(CaptureError) as e:
        open_input(path)
    assert str(e.value).startswith(str(path)) and words in str(e.value), str(e.value)
    assert time.perf_counter() - start < 0.5


def test_hostile_file_on_the_command_line(tmp_path, capsys):
    path = tmp_path / "cut.pcd"
    path.write_bytes(HOSTILE["bad LZF"][0])
    assert main(["convert", str(path), "-o", str(tmp_path / "m.bt")]) == 2
    out, err = capsys.readouterr()
    assert err.splitlines() == [f"octofuse: error: {path}: bad compressed PCD data: a "
                                "back-reference at output byte 0 refers 1 bytes back, before "
                                "the start"]
    assert not (tmp_path / "m.bt").exists()
