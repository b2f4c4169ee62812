"""Fuzzing every capture reader: mutated .npz, .ply, Hokuyo .dat, CARMEN .log files and TUM
folders are read completely (and their captures insert into a map) or raise CaptureError
naming the file; never another exception, a warning, a crash or a hang."""

import io
import zipfile

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from fuzz_common import (EXAMPLES_DIR, INTERESTING, TEXT_NUMBERS, WORK, fuzz_settings, mutated,
                         run_target)
from octofuse import OccupancyMap
from octofuse.captures import CaptureError
from octofuse.datasets import CarmenLog, HokuyoLog, TumRgbd
from octofuse.io.npz import load_npz
from octofuse.io.ply import load_ply

MAP = OccupancyMap(0.25, threads=1)


def insert_all(captures) -> None:
    for i, capture in enumerate(captures):
        if i >= 3:
            break
        try:
            capture.insert_into(MAP, **({"stride": 16} if hasattr(capture, "depth") else {}))
        except ValueError as e:  # a capture the map refuses says why, as a ValueError
            assert not isinstance(e, CaptureError)
    MAP.clear()


def check(target, path, data, read):
    def call():
        try:
            insert_all(read(path))
        except CaptureError as e:
            assert str(path.name) in str(e), e
            raise

    run_target(target, data, call, (CaptureError,))


# -- .npz: byte mutations of the examples, and well-formed zips with odd arrays -----------

NPZ_SEEDS = {p.name: p.read_bytes() for p in sorted(EXAMPLES_DIR.glob("*.npz"))
             if p.stat().st_size < 200_000}


def odd_array(draw):
    return draw(st.sampled_from([
        np.array(draw(st.sampled_from(INTERESTING))), np.zeros((0, 3)), np.zeros((2, 2, 2)),
        np.array("text"), np.array([1 + 2j]), np.array(True), np.arange(5, dtype=np.uint8),
        np.full((4, 4), draw(st.sampled_from(INTERESTING))), np.eye(4) * 2, np.zeros((3, 0)),
        np.array([b"bytes"]), np.array(draw(st.integers(-2**63, 2**63 - 1)))]))


@st.composite
def npz_files(draw):
    name = draw(st.sampled_from(sorted(NPZ_SEEDS)))
    seed = NPZ_SEEDS[name]
    if draw(st.booleans()):
        return draw(mutated(seed))
    with np.load(io.BytesIO(seed)) as z:
        arrays = {k: z[k] for k in z.files}
    for _ in range(draw(st.integers(1, 3))):
        key = draw(st.sampled_from(sorted(arrays) + ["extra"]))
        if draw(st.integers(0, 4)) == 0:
            arrays.pop(key, None)
        else:
            arrays[key] = odd_array(draw)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", draw(st.sampled_from([zipfile.ZIP_STORED,
                                                         zipfile.ZIP_DEFLATED]))) as zf:
        for key, value in arrays.items():
            member = io.BytesIO()
            np.lib.format.write_array(member, value, allow_pickle=False)
            zf.writestr(key + ".npy", member.getvalue())
    return buf.getvalue()


@fuzz_settings
@given(npz_files())
def test_npz(data):
    path = WORK / "fuzz.npz"
    path.write_bytes(data)
    check("npz", path, data, load_npz)


# -- .ply -----------------------------------------------------------------------------------

PLY_SEEDS = [
    b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
    b"property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
    b"0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n",
    b"ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty double x\n"
    b"property double y\nproperty double z\nproperty uchar red\nend_header\n"
    + np.array([(1.0, 2.0, 3.0, 7), (4.0, 5.0, 6.0, 9)],
               dtype=[("x", "<f8"), ("y", "<f8"), ("z", "<f8"), ("r", "u1")]).tobytes(),
    b"ply\nformat binary_big_endian 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
    b"property float z\nelement face 1\nproperty list uint int vertex_indices\nend_header\n"
    + np.array([1, 2, 3, 4, 5, 6], ">f4").tobytes() + np.array([3], ">u4").tobytes()
    + np.array([0, 1, 1], ">i4").tobytes(),
    (EXAMPLES_DIR / "room_cloud.ply").read_bytes()[:2000],
    # vertex colours: uchar (binary) and float 0..1 (ascii)
    b"ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty float x\n"
    b"property float y\nproperty float z\nproperty uchar red\nproperty uchar green\n"
    b"property uchar blue\nend_header\n"
    + np.array([(1.0, 2.0, 3.0, 7, 8, 9), (4.0, 5.0, 6.0, 250, 0, 1)],
               dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("r", "u1"), ("g", "u1"),
                      ("b", "u1")]).tobytes(),
    b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
    b"property float z\nproperty float red\nproperty float green\nproperty float blue\n"
    b"end_header\n0 0 0 1 0.5 0\n1 1 1 0 0.25 1\n",
]


@fuzz_settings
@given(st.sampled_from(PLY_SEEDS).flatmap(mutated))
def test_ply(data):
    path = WORK / "fuzz.ply"
    path.write_bytes(data)
    check("ply", path, data, lambda p: [load_ply(p, origin=(0.0, 0.0, 0.0))])


# -- text logs ------------------------------------------------------------------------------

def hokuyo_line(draw):
    fields = ["1000", "0", "100", "200"] + ["0"] * 20 + ["1500"] * 682
    for _ in range(draw(st.integers(0, 4))):
        fields[draw(st.integers(0, len(fields) - 1))] = draw(st.sampled_from(TEXT_NUMBERS))
    if draw(st.integers(0, 5)) == 0:
        del fields[draw(st.integers(0, len(fields))):]
    return " ".join(fields)


@fuzz_settings
@given(st.data())
def test_hokuyo(data_):
    lines = [hokuyo_line(data_.draw) for _ in range(data_.draw(st.integers(0, 3)))]
    data = ("\n".join(lines) + "\n").encode("utf-8", "surrogateescape")
    data = data_.draw(mutated(data, max_ops=2))
    path = WORK / "fuzz.dat"
    path.write_bytes(data)
    check("hokuyo", path, data, HokuyoLog)


CARMEN_SEED = (EXAMPLES_DIR / "corridor_scans.log").read_bytes()[:6000]
CARMEN_LINES = [
    "FLASER 3 1.0 2.0 3.0 0.5 0.5 0.1 0.5 0.5 0.1 12.5 host 12.5",
    "ROBOTLASER1 0 -1.57 3.14 0.01 8.0 0.1 0 3 1.0 2.0 3.0 0 0.1 0.2 0.3 0 0 0 0 0 0 0 0 0 "
    "12.5 host 12.5",
    "ODOM 0 0 0 0 0 0 12.5 host 12.5", "# comment", "PARAM robot_front_laser_max 80",
]


@st.composite
def carmen_logs(draw):
    if draw(st.booleans()):
        return draw(mutated(CARMEN_SEED))
    lines = []
    for _ in range(draw(st.integers(1, 4))):
        words = draw(st.sampled_from(CARMEN_LINES)).split()
        for _ in range(draw(st.integers(0, 3))):
            words[draw(st.integers(0, len(words) - 1))] = draw(st.sampled_from(TEXT_NUMBERS))
        if draw(st.integers(0, 4)) == 0:
            del words[draw(st.integers(1, len(words))):]
        lines.append(" ".join(words))
    return ("\n".join(lines) + "\n").encode("utf-8", "surrogateescape")


@fuzz_settings
@given(carmen_logs())
def test_carmen(data):
    path = WORK / "fuzz.log"
    path.write_bytes(data)
    check("carmen", path, data, CarmenLog)


# -- TUM folders ------------------------------------------------------------------------------

def png_bytes(width, height, value=1000):
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.full((height, width), value, np.uint16)).save(buf, format="PNG")
    return buf.getvalue()


PNG_SEEDS = [png_bytes(640, 480), png_bytes(64, 48), png_bytes(640, 480, 0)]


@st.composite
def tum_folders(draw):
    depth = "# depth\n1.0 depth/1.png\n1.01 depth/2.png\n"
    truth = "# truth\n1.0 0 0 1 0 0 0 1\n1.01 0.1 0 1 0 0 0.1 1\n"
    depth = draw(mutated(depth.encode(), max_ops=3))
    truth = draw(mutated(truth.encode(), max_ops=3))
    png = draw(st.sampled_from(PNG_SEEDS))
    if draw(st.booleans()):
        png = draw(mutated(png, max_ops=2))
    return depth, truth, png


@fuzz_settings
@given(tum_folders())
def test_tum(files):
    depth, truth, png = files
    folder = WORK / "tum"
    (folder / "depth").mkdir(parents=True, exist_ok=True)
    (folder / "depth.txt").write_bytes(depth)
    (folder / "groundtruth.txt").write_bytes(truth)
    for name in ("1.png", "2.png"):
        (folder / "depth" / name).write_bytes(png)
    data = b"\0".join([depth, truth, png])
    check("tum", folder, data, TumRgbd)
