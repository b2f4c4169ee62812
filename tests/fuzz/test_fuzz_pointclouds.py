"""Fuzzing the point-cloud readers: mutated PCD files (every DATA kind, LZF with
back-references) and KITTI scans and sequence folders are read completely (their clouds
insert into a map) or raise CaptureError naming the file; the LZF decoder decodes or raises
LzfError. Never another exception, a warning, a crash, a hang or an unbounded allocation."""

import shutil

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from fuzz_common import TEXT_NUMBERS, WORK, fuzz_settings, mutated, run_target
from octofuse import OccupancyMap
from octofuse.captures import CaptureError
from octofuse.datasets.kitti import KittiScans
from octofuse.datasets.pcd import PcdFile
from octofuse.io import lzf
from pcd_files import lzf_compress, lzf_literals, pack_rgb, write_pcd

MAP = OccupancyMap(0.25, threads=1)


def check(target, path, data, read):
    def call():
        try:
            for i, cloud in enumerate(read(path)):
                if i >= 3:
                    break
                try:
                    cloud.insert_into(MAP, max_range=20.0)
                except ValueError as e:  # a cloud the map refuses says why, as a ValueError
                    assert not isinstance(e, CaptureError)
            MAP.clear()
        except CaptureError as e:
            assert str(path.name) in str(e), e
            raise

    run_target(target, data, call, (CaptureError,))


# -- PCD ------------------------------------------------------------------------------------

def _pcd_seeds():
    rng = np.random.default_rng(0)
    xyz = rng.uniform(-2, 2, (8, 3)).astype(np.float32)
    xyz[2] = np.nan
    colors = pack_rgb(rng.integers(0, 256, (8, 3)))
    fields = [("x", "F", 4, xyz[:, 0]), ("y", "F", 4, xyz[:, 1]), ("z", "F", 4, xyz[:, 2])]
    richer = [("normal_x", "F", 4, rng.normal(size=8)), ("_", "F", 4, np.zeros(8))] + fields + [
        ("rgba", "U", 4, colors), ("histogram", "F", 4, rng.normal(size=(8, 2))),
        ("ring", "U", 2, np.arange(8))]
    repeated = [("x", "F", 4, np.ones(8)), ("y", "F", 4, np.full(8, 2.0)),
                ("z", "F", 4, np.full(8, 3.0)), ("rgb", "F", 4, colors.view("<f4"))]
    seeds = []
    for i, (f, w, h, kind, compress) in enumerate([
            (fields + [("rgb", "F", 4, colors.view("<f4"))], 8, 1, "ascii", None),
            (richer, 4, 2, "ascii", None),
            (richer, 4, 2, "binary", None),
            (richer, 4, 2, "binary_compressed", lzf_literals),
            (fields, 8, 1, "binary_compressed", lzf_compress),
            (repeated, 4, 2, "binary_compressed", lzf_compress)]):
        path = WORK / f"seed{i}.pcd"
        write_pcd(path, f, w, h, kind, viewpoint=(0.5, 0, 1, 1, 0, 0, 0),
                  compress=compress or lzf_literals, pad=i % 2 == 0)
        seeds.append(path.read_bytes()[:1200])  # PCL's page padding: the first bytes suffice
    seeds.append(b"# .PCD v.6\nFIELDS x y z\nPOINTS 2\nDATA ascii\n1 2 3\nnan 0 0\n")
    return seeds


PCD_SEEDS = _pcd_seeds()
PCD_LINES = ["FIELDS x y z rgb", "SIZE 4 4 4 4", "TYPE F F F U", "COUNT 1 1 1 1", "WIDTH 2",
             "HEIGHT 1", "VIEWPOINT 0 0 0 1 0 0 0", "POINTS 2", "DATA binary_compressed",
             "DATA binary", "DATA ascii", "FIELDS x y z _", "SIZE 8 8 8 4", "TYPE F F F F",
             "COUNT 1 1 1 3", "WIDTH 4294967295", "HEIGHT 4294967295", "POINTS 0"]


@st.composite
def pcd_files(draw):
    if draw(st.integers(0, 3)):
        return draw(mutated(draw(st.sampled_from(PCD_SEEDS))))
    # a header of shuffled, repeated or odd lines and a body of random bytes
    lines = draw(st.lists(st.sampled_from(PCD_LINES), min_size=1, max_size=10))
    for _ in range(draw(st.integers(0, 2))):
        k = draw(st.integers(0, len(lines) - 1))
        words = lines[k].split()
        words[draw(st.integers(0, len(words) - 1))] = draw(st.sampled_from(TEXT_NUMBERS))
        lines[k] = " ".join(words)
    head = ("\n".join(lines) + "\n").encode("utf-8", "surrogateescape")
    return head + draw(st.binary(max_size=200))


@fuzz_settings
@given(pcd_files())
def test_pcd(data):
    path = WORK / "fuzz.pcd"
    path.write_bytes(data)
    check("pcd", path, data, PcdFile)


LZF_SEEDS = [(lzf_compress(d), len(d)) for d in (
    b"abcabcabc" * 20, bytes(600), np.arange(64, dtype="<f4").tobytes() * 3, bytes(range(256)))]


@st.composite
def lzf_streams(draw):
    if draw(st.booleans()):
        return draw(st.binary(max_size=300)), draw(st.integers(0, 30000))
    stream, size = draw(st.sampled_from(LZF_SEEDS))
    return draw(mutated(stream, max_ops=2)), draw(st.sampled_from([size, size - 1, size + 1, 0]))


@fuzz_settings
@given(lzf_streams())
def test_lzf(case):
    stream, size = case

    def call():
        out = lzf.decompress(stream, size)
        assert len(out) == size

    run_target("lzf", stream, call, (lzf.LzfError,))


# -- KITTI ----------------------------------------------------------------------------------

SCAN = np.column_stack([np.random.default_rng(1).uniform(-30, 30, (40, 3)),
                        np.full(40, 0.5)]).astype("<f4").tobytes()
POSES = ("1.000000e+00 0.000000e+00 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 "
         "0.000000e+00 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00\n"
         "9.999976e-01 5.258545e-04 -2.048940e-03 -4.690294e-02 -5.272628e-04 9.999996e-01 "
         "-6.862095e-04 -2.839928e-02 2.048578e-03 6.872880e-04 9.999977e-01 8.586941e-01\n")
CALIB = ("P0: 7.188560e+02 0 6.071928e+02 0 0 7.188560e+02 1.852157e+02 0 0 0 1 0\n"
         "Tr: 4.276802e-04 -9.999672e-01 -8.084492e-03 -1.198460e-02 -7.210626e-03 "
         "8.081198e-03 -9.999413e-01 -5.403985e-02 9.999739e-01 4.859486e-04 -7.206934e-03 "
         "-2.921969e-01\n")


@st.composite
def kitti_folders(draw):
    files = {"velodyne/000000.bin": SCAN, "velodyne/000001.bin": SCAN[:320]}
    for name, text in (("poses.txt", POSES), ("calib.txt", CALIB), ("times.txt", "0.0\n0.1\n")):
        if draw(st.integers(0, 5)):
            files[name] = text.encode()
    name = draw(st.sampled_from(sorted(files)))
    files[name] = draw(mutated(files[name], max_ops=3))
    return files


@fuzz_settings
@given(st.one_of(st.just(None), st.binary(max_size=100)), kitti_folders())
def test_kitti(scan, files):
    if scan is not None:  # a lone .bin of any bytes
        path = WORK / "000000.bin"
        path.write_bytes(scan)
        check("kitti", path, scan, KittiScans)
        return
    seq = WORK / "kitti" / "00"
    shutil.rmtree(seq.parent, ignore_errors=True)
    (seq / "velodyne").mkdir(parents=True)
    for name, data in files.items():
        (seq / name).write_bytes(data)
    blob = b"\0".join(k.encode() + b"\0" + v for k, v in sorted(files.items()))
    check("kitti", seq, blob, KittiScans)
