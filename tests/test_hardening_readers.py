"""Issue 13's reproducers for the readers and the CLI: every bad input is one error naming
the file (CaptureError / MapFileError in the API, one line and exit 2 in the CLI)."""

import errno
import io
import struct
import subprocess
import sys
import zipfile

import numpy as np
import pytest
from PIL import Image

from conftest import ROOT
from octofuse import OccupancyMap
from octofuse.captures import CaptureError
from octofuse.datasets import CarmenLog, HokuyoLog, TumRgbd
from octofuse._support.files import OutputError, write_atomic
from octofuse.io.npz import capture_arrays, load_npz, read_arrays
from octofuse.io.ply import read_points
from octofuse.poses import planar_pose

EXAMPLES = ROOT / "data" / "examples"
ROOT_WITH_8_FREE_LEAVES = (b"# Octomap OcTree binary file\nid OcTree\nsize 9\nres 0.1\ndata\n"
                           b"\x55\x55")


def write_npz(path, arrays, compression=zipfile.ZIP_STORED):
    with zipfile.ZipFile(path, "w", compression) as zf:
        for key, value in arrays.items():
            if isinstance(value, bytes):
                zf.writestr(key + ".npy", value)
                continue
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.asarray(value), allow_pickle=False)
            zf.writestr(key + ".npy", buf.getvalue())
    return path


def scan_arrays():
    return dict(capture_arrays(load_npz(EXAMPLES / "urg_scan.npz")))


# -- .npz ---------------------------------------------------------------------------------

@pytest.mark.parametrize("key, value, match", [
    ("angle_min", "left", r"'angle_min' must be a number, got <U4"),
    ("angle_min", np.zeros(3), r"'angle_min' must be one number, got an array of shape \(3,\)"),
    ("max_range", np.inf, r"'max_range' must be finite, got inf"),
    ("octofuse_format", np.inf, r"'octofuse_format' must be finite"),
    ("octofuse_format", 1 + 2j, r"'octofuse_format' must be a number, got complex128"),
    ("kind", 7, r"'kind' must be one text value"),
    ("ranges", np.array(["a", "b"]), r"'ranges' has dtype <U1, expected real numbers"),
])
def test_npz_values_of_the_wrong_type_name_the_key_and_the_file(tmp_path, key, value, match):
    arrays = scan_arrays()
    arrays[key] = value
    path = write_npz(tmp_path / "bad.npz", arrays)
    with pytest.raises(CaptureError, match=f"bad.npz: {match}"):
        load_npz(path)


def test_npz_array_header_claiming_1e12_elements_is_refused_before_reading(tmp_path):
    arrays = scan_arrays()
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False,
                                                  "shape": (10**12,)})
    arrays["ranges"] = header.getvalue() + bytes(80)  # raw member bytes
    path = write_npz(tmp_path / "huge.npz", arrays)
    with pytest.raises(CaptureError, match=r"huge.npz: 'ranges' claims shape \(1000000000000,\) "
                                           r"of float64 \(8000000000000 bytes\) but holds 80"):
        load_npz(path)


def test_npz_member_whose_directory_and_header_claim_4_gib_allocates_nothing(tmp_path):
    """A 200-byte deflated member whose zip directory entry and .npy header agree on 4 GiB
    (found reading the reader after the npz fuzz run): the reader allocated the 4 GiB
    before reading, a MemoryError traceback under an address-space limit such as
    scripts/fuzz.sh's 4 GiB."""
    n = (4 * 2**30 - 1024) // 8
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False,
                                                  "shape": (n,)})
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("ranges.npy", header.getvalue() + bytes(1000))
    data = bytearray(buf.getvalue())
    struct.pack_into("<I", data, data.rfind(b"PK\x01\x02") + 24, len(header.getvalue()) + 8 * n)
    (tmp_path / "claim.npz").write_bytes(bytes(data))
    script = (
        "import resource, sys\n"
        "from octofuse.io.npz import load_npz\n"
        "from octofuse.captures import CaptureError\n"
        "vm = next(int(l.split()[1]) for l in open('/proc/self/status') if l.startswith('VmSize'))\n"
        "limit = vm * 1024 + 2**30  # 1 GiB more than the interpreter holds now\n"
        "resource.setrlimit(resource.RLIMIT_AS, (limit, limit))\n"
        "try:\n"
        "    load_npz(sys.argv[1])\n"
        "except CaptureError as e:\n"
        "    print(e)\n")
    out = subprocess.run([sys.executable, "-c", script, str(tmp_path / "claim.npz")],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "claim.npz: 'ranges' is truncated (1000 of 4294966272 bytes)" in out.stdout


def test_npz_with_unsupported_zip_compression_or_objects(tmp_path):
    path = write_npz(tmp_path / "method.npz", scan_arrays())
    data = bytearray(path.read_bytes())
    # compression method 99 (AES) in every local and central header
    for sig, offset in ((b"PK\x03\x04", 8), (b"PK\x01\x02", 10)):
        start = 0
        while (i := data.find(sig, start)) >= 0:
            struct.pack_into("<H", data, i + offset, 99)
            start = i + 4
    path.write_bytes(bytes(data))
    with pytest.raises(CaptureError, match="method.npz: member .* uses zip compression method 99"):
        load_npz(path)
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with zipfile.ZipFile(tmp_path / "obj.npz", "w") as zf:
        zf.writestr("kind.npy", buf.getvalue())
    with pytest.raises(CaptureError, match="obj.npz: 'kind' holds Python objects"):
        load_npz(tmp_path / "obj.npz")


def test_npz_point_cloud_with_overflowing_points_warns_nothing(tmp_path):
    path = write_npz(tmp_path / "far.npz", dict(
        octofuse_format=1, kind="point_cloud", points=np.array([[1e308, 1e308, 0], [1, 0, 0]]),
        pose=planar_pose(0.0, 0.0, np.pi / 4)))  # rotates (1e308, 1e308) to (0, 1.4e308)
    (cloud,) = load_npz(path)  # RuntimeWarnings are errors in the test suite
    r = cloud.insert_into(OccupancyMap(0.1))
    assert (r.dropped, r.hits) == (1, 1)


def test_npz_round_trip_still_reads_every_example():
    for path in sorted(EXAMPLES.glob("*.npz")):
        arrays = read_arrays(path)
        with np.load(path) as z:
            assert sorted(arrays) == sorted(z.files)
            for key in z.files:
                assert np.array_equal(arrays[key], z[key])


# -- .ply ---------------------------------------------------------------------------------

def ascii_ply(body: str, vertices: int = 3, extra_header: str = "") -> bytes:
    return (f"ply\nformat ascii 1.0\nelement vertex {vertices}\nproperty float x\n"
            f"property float y\nproperty float z\n{extra_header}end_header\n{body}").encode()


@pytest.mark.parametrize("body, vertices, extra, match", [
    ("1 2 3\na b c\n4 5 6\n", 3, "", r"vertex data holds 'a', not a number"),
    ("1 2 3\n4 5\n6 7 8\n", 3, "", r"vertex row 2 has 2 values, expected 3"),
    ("1 2 3\n4 5 6\n", 3, "", r"truncated PLY data \(3 vertex rows announced, 2 lines left\)"),
    ("1 2 3\n4 5 6\n7 8 9\n10 11 12\n", 3, "", r"1 lines after the PLY data's last element"),
    ("1 2 3\n4 5 6\n7 8 9\n99999999 0 1 2\n", 3,
     "element face 1\nproperty list uchar int vertex_indices\n",
     r"face row 1 has 4 values, its properties take 100000000"),
    ("1 2 nan\n", 1, "", r"vertex 1 has a non-finite coordinate"),
])
def test_corrupt_ascii_ply_is_an_error(tmp_path, body, vertices, extra, match):
    path = tmp_path / "bad.ply"
    path.write_bytes(ascii_ply(body, vertices, extra))
    with pytest.raises(CaptureError, match="bad.ply: (PLY )?" + match):
        read_points(path)


def test_ply_property_line_without_a_type_is_an_error(tmp_path):
    """The ply fuzz target's input (after ~5,400 clean examples; shrunk): a header line
    'property' alone (IndexError: list index out of range before)."""
    data = (b"ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty double x\n"
            b"property\nendian 1.0\nelement vertex 2\nproperty double x\nproperty double y\n"
            b"endian 1.0\nelement vertex 2\nproperty double x\nproperty double y\n"
            b"property double z\nproperty uchar red\nend_header\n"
            + struct.pack("<3dB", 1, 2, 3, 7) + struct.pack("<3dB", 4, 5, 6, 9))
    (tmp_path / "p.ply").write_bytes(data)
    with pytest.raises(CaptureError, match=r"p.ply: bad PLY property line 'property'$"):
        read_points(tmp_path / "p.ply")
    (tmp_path / "q.ply").write_bytes(ascii_ply("1 2 3\n", 1, "property\n"))
    with pytest.raises(CaptureError, match=r"q.ply: bad PLY property line 'property'$"):
        read_points(tmp_path / "q.ply")


def test_binary_ply_list_with_a_huge_count_is_an_error(tmp_path):
    header = (b"ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\n"
              b"property float y\nproperty float z\nelement face 1\n"
              b"property list uint int vertex_indices\nend_header\n")
    body = struct.pack("<3f", 1, 2, 3) + struct.pack("<I", 4_000_000_000) + bytes(12)
    (tmp_path / "huge.ply").write_bytes(header + body)
    with pytest.raises(CaptureError, match="huge.ply: PLY list face.vertex_indices claims "
                                           "4000000000 entries"):
        read_points(tmp_path / "huge.ply")
    (tmp_path / "junk.ply").write_bytes(header.replace(b"element face 1\n", b"").replace(
        b"property list uint int vertex_indices\n", b"") + body)
    with pytest.raises(CaptureError, match="junk.ply: 16 bytes after the PLY data's last element"):
        read_points(tmp_path / "junk.ply")


def test_a_ply_parses_the_same_way_every_time(tmp_path):
    path = tmp_path / "ok.ply"
    path.write_bytes(ascii_ply("1 2 3\n4 5 6\n7 8 9\n", 3,
                               "element face 1\nproperty list uchar int vertex_indices\n")
                     + b"3 0 1 2\n")
    for _ in range(3):
        assert read_points(path).tolist() == [[1, 2, 3], [4, 5, 6], [7, 8, 9]]



@pytest.mark.parametrize("order", ["<", ">"])
@pytest.mark.parametrize("counts", [(2, 2), (0, 3)])  # read at once / walked row by row
def test_ply_vertices_with_a_list_property(tmp_path, order, counts):
    """A vertex element with a list property (found by reading the parser after the ply
    fuzz run: read_points raised TypeError 'NoneType' object is not subscriptable)."""
    fmt = "binary_little_endian" if order == "<" else "binary_big_endian"
    header = (f"ply\nformat {fmt} 1.0\nelement vertex 2\nproperty float x\n"
              "property list uchar int idx\nproperty double y\nproperty float z\n"
              "end_header\n").encode()
    body = b"".join(struct.pack(order + "f", x) + struct.pack("B", n)
                    + struct.pack(order + f"{n}i", *range(n)) + struct.pack(order + "df", y, z)
                    for (x, y, z), n in zip([(1, 2, 3), (4, 5, 6)], counts))
    (tmp_path / "v.ply").write_bytes(header + body)
    assert read_points(tmp_path / "v.ply").tolist() == [[1, 2, 3], [4, 5, 6]]
    (tmp_path / "v.ply").write_bytes(header + body[:-1])
    with pytest.raises(CaptureError, match="v.ply: (truncated PLY data|PLY list)"):
        read_points(tmp_path / "v.ply")
    (tmp_path / "a.ply").write_bytes(ascii_ply("1 2 3 2 7 8\n4 5 6 0\n", 2,
                                               "property list uchar int idx\n"))
    assert read_points(tmp_path / "a.ply").tolist() == [[1, 2, 3], [4, 5, 6]]
    (tmp_path / "a.ply").write_bytes(ascii_ply("1 2 3 2 7 8\n4 x 6 0\n", 2,
                                               "property list uchar int idx\n"))
    with pytest.raises(CaptureError, match="a.ply: PLY vertex row 2 holds a value that is not"):
        read_points(tmp_path / "a.ply")


@pytest.mark.parametrize("order", ["<", ">"])
@pytest.mark.parametrize("listed", [False, True])  # read at once / walked row by row
def test_binary_ply_with_a_signalling_nan_warns_nothing(tmp_path, order, listed):
    """A float32 signalling NaN (0xffa00000) among the coordinates: numpy's cast to float64
    raised 'RuntimeWarning: invalid value encountered in cast' (found by the 100,000-case
    ply fuzz run). It is the reader's documented error for a non-finite coordinate."""
    fmt = "binary_little_endian" if order == "<" else "binary_big_endian"
    extra = "property list uchar int idx\n" if listed else ""
    header = (f"ply\nformat {fmt} 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
              f"property float z\n{extra}end_header\n").encode()
    snan = (0xFFA00000).to_bytes(4, "little" if order == "<" else "big")
    tail = struct.pack("B", 0) if listed else b""
    body = struct.pack(order + "3f", 1, 2, 3) + tail + struct.pack(order + "2f", 4, 5) + snan + tail
    (tmp_path / "s.ply").write_bytes(header + body)
    # filterwarnings = error: the warning would fail the test before the error is raised
    with pytest.raises(CaptureError, match="s.ply: vertex 2 has a non-finite coordinate"):
        read_points(tmp_path / "s.ply")


def test_ply_property_names_that_look_like_internal_fields(tmp_path):
    """A scalar property 'n_a' beside a list 'a' (ValueError "field 'n_a' occurs more than
    once" from the structured dtype before the fix)."""
    header = (b"ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\n"
              b"property float y\nproperty float z\nelement face 1\nproperty uchar n_a\n"
              b"property list uchar int a\nend_header\n")
    (tmp_path / "n.ply").write_bytes(header + struct.pack("<3f", 1, 2, 3) + bytes(2))
    assert read_points(tmp_path / "n.ply").tolist() == [[1, 2, 3]]


@pytest.mark.parametrize("name, text, match", [
    ("k.yaml", "fx: 5\nfy: 5\ncx: 2\ncy: 2\nwidth: .inf\n", "cannot convert float infinity"),
    ("k.yaml", "fx: 1" + "0" * 400 + "\nfy: 5\ncx: 2\ncy: 2\n", "int too large to convert"),
    ("k.yaml", "K: [1" + "0" * 400 + ", 0, 2, 0, 5, 2, 0, 0, 1]\n", "int too large to convert"),
    ("k.json", '{"fx": 5, "fy": 5, "cx": 2, "cy": 2, "depth_scale": 1' + "0" * 400 + "}",
     "int too large to convert"),
])
def test_intrinsics_whose_numbers_overflow_are_an_error(tmp_path, name, text, match):
    """YAML/JSON intrinsics with inf where an integer goes or an integer past float's range
    (OverflowError tracebacks before; found reading the reader, not by the datasets target,
    whose intrinsics files were never mappings: it now writes them too)."""
    from octofuse.datasets.depth_folder import read_intrinsics

    (tmp_path / name).write_text(text)
    with pytest.raises(CaptureError, match=f"{name}: bad intrinsics \\({match}"):
        read_intrinsics(tmp_path / name)


def test_intrinsics_error_names_the_file_once(tmp_path):
    from octofuse.datasets.depth_folder import read_intrinsics

    (tmp_path / "k.yaml").write_text("K: {data: 5}\n")
    with pytest.raises(CaptureError) as e:
        read_intrinsics(tmp_path / "k.yaml")
    assert str(e.value) == (f"{tmp_path / 'k.yaml'}: a camera matrix has 9 (3x3) or 16 (4x4) "
                            "numbers, got 1")


# -- logs and folders ------------------------------------------------------------------------

def test_hokuyo_log_with_inf_ticks_or_overflowing_odometry(tmp_path):
    line = ["1000", "0", "0", "0"] + ["0"] * 20 + ["1500"] * 682
    rows = [line, line[:2] + ["inf", "5"] + line[4:]]
    (tmp_path / "inf.dat").write_text("\n".join(" ".join(r) for r in rows) + "\n")
    with pytest.raises(CaptureError, match=r"inf.dat:2: field 2 is 'inf', not a finite number"):
        HokuyoLog(tmp_path / "inf.dat")
    rows = [line[:2] + ["-1e308", "0"] + line[4:], line[:2] + ["1e308", "0"] + line[4:]]
    (tmp_path / "far.dat").write_text("\n".join(" ".join(r) for r in rows) + "\n")
    with pytest.raises(CaptureError, match=r"far.dat: the wheel odometry of scan 2 is not finite"):
        HokuyoLog(tmp_path / "far.dat")


def test_carmen_lines_with_bad_counts_or_values(tmp_path):
    good = "FLASER 3 1.0 1.0 1.0 0 0 0 0 0 0 12.5 host 12.5"
    cases = {
        "ROBOTLASER1 0 -1.5 3.1 0.01 8 0.1 0 -5 1 2 3": "-5 readings announced",
        "ROBOTLASER1 0 -1.5 3.1 0.01 8 0.1 0 2 1.0 1.0 999 0 0 0": "999 remission values",
        "FLASER 3 1.0 1.0 1.0 0 0 inf 0 0 0 12.5 host 12.5": "finite",
        "FLASER 3 1.0 1.0 1.0 0 0 0 0 0 0 nan host 12.5": "timestamp 'nan' is not finite",
    }
    for i, (line, match) in enumerate(cases.items()):
        path = tmp_path / f"c{i}.log"
        path.write_text(good + "\n" + line + "\n")
        with pytest.raises(CaptureError, match=f"c{i}.log:2: bad .* line .*{match}"):
            CarmenLog(path)


def tum_folder(tmp_path, image: Image.Image):
    folder = tmp_path / "tum"
    (folder / "depth").mkdir(parents=True)
    image.save(folder / "depth" / "1.png")
    (folder / "depth.txt").write_text("1.0 depth/1.png\n")
    (folder / "groundtruth.txt").write_text("1.0 0 0 0 0 0 0 1\n")
    return folder


def test_tum_png_of_another_size_or_a_decompression_bomb(tmp_path, monkeypatch):
    folder = tum_folder(tmp_path, Image.new("I;16", (640, 480)))
    Image.new("I;16", (64000, 48)).save(folder / "depth" / "2.png")
    (folder / "depth.txt").write_text("1.0 depth/1.png\n1.001 depth/2.png\n")
    frames = iter(TumRgbd(folder))
    next(frames)
    with pytest.raises(CaptureError, match=r"2.png: 64000x48 image in a 640x480 sequence"):
        next(frames)  # refused from the header, before 3 million pixels are decoded
    monkeypatch.setattr(Image, "MAX_IMAGE_PIXELS", 1000)  # a 640x480 PNG is then a "bomb"
    with pytest.raises(CaptureError, match=r"1.png: cannot read image \(Image size"):
        TumRgbd(folder)


def test_tum_list_naming_an_image_that_is_not_there(tmp_path):
    """The tum fuzz target's input (after 40,959 clean examples): depth.txt lists '/1.png',
    an absolute path; the error named '/1.png' only, neither the list nor the folder."""
    folder = tum_folder(tmp_path, Image.fromarray(np.full((48, 64), 1000, np.uint16)))
    Image.fromarray(np.full((48, 64), 1000, np.uint16)).save(folder / "depth" / "2.png")
    (folder / "depth.txt").write_bytes(b"# depth\n1.0 depth/1.png\n1.01 /1.png\n"
                                       b"1.01 depth/2.png\n")
    (folder / "groundtruth.txt").write_bytes(b"# truth\n1.0 0 0 1 0 0 0 1\n"
                                             b"1.01 0.1 0 1 0 0 0.1 1\n")
    with pytest.raises(CaptureError) as e:
        TumRgbd(folder)
    assert str(e.value) == (f"{folder / 'depth.txt'}:3: depth image '/1.png' is not a file "
                            "(/1.png)")
    (folder / "depth.txt").write_text("1.0 depth/1.png\n1.01 depth/3.png\n")
    with pytest.raises(CaptureError, match=r"tum/depth.txt:2: depth image 'depth/3.png' is not "
                                           r"a file \(.*tum/depth/3.png\)"):
        TumRgbd(folder)
    (folder / "depth.txt").write_text("1.0 depth/1.png\n5.0 depth/3.png\n")  # no pose: skipped
    assert len(TumRgbd(folder)) == 1


def test_tum_lists_with_inf_or_bad_quaternions(tmp_path):
    folder = tum_folder(tmp_path, Image.new("I;16", (640, 480)))
    (folder / "groundtruth.txt").write_text("1.0 0 0 inf 0 0 0 1\n")
    with pytest.raises(CaptureError, match=r"groundtruth.txt:1: non-finite value"):
        TumRgbd(folder)
    (folder / "groundtruth.txt").write_text("1.0 0 0 0 0 0 0 0\n")
    with pytest.raises(CaptureError, match=r"groundtruth.txt:1: quaternion .*direction"):
        TumRgbd(folder)
    (folder / "groundtruth.txt").write_text("1.0 0 0 0 1e200 1e200 0 0\n")
    assert len(TumRgbd(folder)) == 1  # huge but finite: normalised without overflow


# -- writes and the CLI -------------------------------------------------------------------

@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EROFS, errno.EACCES])
def test_failed_writes_name_the_target(tmp_path, code):
    def fail(tmp):
        raise OSError(code, os_strerror(code))

    with pytest.raises(OutputError, match=f"m.bt: cannot write \\({os_strerror(code)}\\)") as e:
        write_atomic(tmp_path / "m.bt", fail)
    assert e.value.errno == code and list(tmp_path.iterdir()) == []


def os_strerror(code):
    import os
    return os.strerror(code)


def cli(capsys, *args):
    from octofuse.cli import main
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EROFS])
def test_cli_disk_full_or_read_only_is_one_line(tmp_path, capsys, monkeypatch, code):
    import octofuse._support.files as files

    def no_space(fd):
        raise OSError(code, os_strerror(code))

    monkeypatch.setattr(files.os, "fsync", no_space)
    m = OccupancyMap(0.1)
    m.insert_point_cloud([[1.0, 0, 0]], (0, 0, 0))
    (tmp_path / "m.bt").write_bytes(m.to_bytes("bt"))
    for args in (["convert", EXAMPLES / "urg_scan.npz", "-o", tmp_path / "o.bt"],
                 ["export", tmp_path / "m.bt", "-o", tmp_path / "o.ply"]):
        status, _, err = cli(capsys, *args)
        err = "".join(ln for ln in err.splitlines(True) if not ln.startswith("octofuse: note: "))
        assert status == 2 and err.count("\n") == 1, err  # the note says what was read
        assert err.startswith("octofuse: error: ") and os_strerror(code) in err


def test_cli_bad_numbers_and_huge_outputs_are_one_line(tmp_path, capsys):
    tiny = tmp_path / "tiny.bt"
    tiny.write_bytes(ROOT_WITH_8_FREE_LEAVES)
    cases = [
        (["convert", EXAMPLES / "urg_scan.npz", "-o", tmp_path / "a.bt", "--threads", "100000"], 0),
        (["convert", EXAMPLES / "urg_scan.npz", "-o", tmp_path / "b.bt", "--threads",
          "2147483648"], 0),
        (["export", tiny, "-o", tmp_path / "t.ply", "--free", "--expand"], "--max-voxels"),
        (["project", tiny, "-o", tmp_path / "t.yaml", "--z-min", "0", "--z-max", "1"],
         "more than --max-cells 50000000"),
        (["project", tiny, "-o", tmp_path / "t.yaml", "--z-min", "0", "--z-max", "inf"],
         "z_max must be finite"),
        (["info", "/dev/zero"], "/dev/zero: is not a regular file"),
        (["info", tmp_path / "missing.bt"], "missing.bt: no such map file"),
        (["evaluate", tiny, "--scene", "kinect_laser_room", "--pose", "nan", "0", "0", "0"],
         "--pose must be 4 finite numbers"),
        (["evaluate", tiny, "--scene", "kinect_laser_room", "--bin-deg", "1e-9"],
         "--bin-deg 1e-09 gives 3.6e\\+11 bins"),
    ]
    import re
    for args, expected in cases:
        status, out, err = cli(capsys, *args)
        if expected == 0:  # nothing on stderr but the note of what was read
            assert status == 0 and err.startswith("octofuse: note: ") \
                and err.count("\n") == 1 and "read by npz" in err, (args, err)
        else:
            assert status == 2 and err.count("\n") == 1 and re.search(expected, err), (args, err)


def test_npz_with_a_corrupt_array_header_found_by_fuzzing(tmp_path):
    # numpy parses .npy headers as Python: an unclosed bracket is a tokenize.TokenError
    arrays = scan_arrays()
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False,
                                                  "shape": (682,)})
    raw = header.getvalue().replace(b"(682,)", b"(682\xc3\xb5")
    arrays["ranges"] = raw + bytes(8 * 682)
    path = write_npz(tmp_path / "header.npz", arrays)
    with pytest.raises(CaptureError, match="header.npz: 'ranges' has a corrupt .npy header"):
        load_npz(path)
