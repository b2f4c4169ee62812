"""Fuzzing the depth-image readers every folder layout shares (PGM P5/P2, TIFF) and the
slambook layout (its ``pose.txt`` and depth PGMs): any input gives an image or a folder's
frames, or a CaptureError naming the file; never another exception, a warning, a crash, a
hang or an allocation larger than the file can hold."""

import io

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from fuzz_common import TEXT_NUMBERS, WORK, fuzz_settings, mutated, run_target
from octofuse import OccupancyMap
from octofuse.captures import CaptureError
from octofuse.datasets.depth_folder import image_size, read_depth_image
from octofuse.datasets.slambook import Slambook

MAP = OccupancyMap(0.25, threads=1)


def pgm(width, height, maxval=65535, plain=False, value=1500):
    raw = np.full((height, width), min(value, maxval), np.uint16)
    if plain:
        body = "\n".join(" ".join(str(v) for v in row) for row in raw)
        return f"P2\n# depth\n{width} {height}\n{maxval}\n{body}\n".encode()
    data = raw.astype(">u2" if maxval > 255 else np.uint8).tobytes()
    return f"P5\n{width} {height}\n{maxval}\n".encode() + data


def tiff(array, compression=None):
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(array).save(buf, format="TIFF", **({"compression": compression}
                                                       if compression else {}))
    return buf.getvalue()


PGM_SEEDS = [pgm(16, 12), pgm(16, 12, plain=True), pgm(8, 6, maxval=255), pgm(1, 1)]
TIFF_SEEDS = [tiff(np.full((12, 16), 1500, np.uint16)),
              tiff(np.full((12, 16), 1.5, np.float32)),
              tiff(np.arange(192, dtype=np.uint16).reshape(12, 16), "tiff_deflate"),
              tiff(np.full((12, 16), 1500, np.uint16), "tiff_lzw")]


def read_image(path):
    size = image_size(path)
    depth = read_depth_image(path)
    assert depth.shape == (size[1], size[0]) and depth.dtype in (np.uint16, np.float32)
    read_depth_image(path, 65535, size)


def check(target, path, data, call):
    def guarded():
        try:
            call(path)
        except CaptureError as e:
            assert path.name in str(e), e
            raise

    run_target(target, data, guarded, (CaptureError,))


@st.composite
def pgm_files(draw):
    if draw(st.booleans()):
        return draw(mutated(draw(st.sampled_from(PGM_SEEDS))))
    # headers with odd numbers: huge sizes, zero, maxval out of range
    words = ["P5", "16", "12", "65535"]
    for _ in range(draw(st.integers(1, 3))):
        words[draw(st.integers(0, 3))] = draw(st.sampled_from(
            TEXT_NUMBERS + ["P2", "99999999", "100000", "0", "65536", "# c\n"]))
    return " ".join(words).encode("utf-8", "surrogateescape") + b"\n" + bytes(
        draw(st.binary(max_size=400)))


@fuzz_settings
@given(pgm_files())
def test_pgm(data):
    path = WORK / "fuzz.pgm"
    path.write_bytes(data)
    check("pgm", path, data, read_image)


@fuzz_settings
@given(st.sampled_from(TIFF_SEEDS).flatmap(lambda seed: mutated(seed, max_ops=4)))
def test_tiff(data):
    path = WORK / "fuzz.tiff"
    path.write_bytes(data)
    check("tiff", path, data, read_image)


POSE_LINES = ["0 0 0 0 0 0 1", "0.1 -0.2 1.5 0.01 0.02 0.03 0.999", "# comment", "",
              "1 2 3 0 0 0 0", "1,2,3,0,0,0,1"]


@st.composite
def slambook_folders(draw):
    lines = []
    for _ in range(draw(st.integers(0, 4))):
        words = draw(st.sampled_from(POSE_LINES)).split()
        for _ in range(draw(st.integers(0, 2))):
            if words:
                words[draw(st.integers(0, len(words) - 1))] = draw(st.sampled_from(TEXT_NUMBERS))
        lines.append(" ".join(words))
    poses = ("\n".join(lines) + "\n").encode("utf-8", "surrogateescape")
    poses = draw(mutated(poses, max_ops=2))
    image = draw(st.sampled_from(PGM_SEEDS))
    if draw(st.booleans()):
        image = draw(mutated(image, max_ops=2))
    return poses, image, draw(st.integers(1, 3))


def read_slambook(folder):
    data = Slambook(folder, intrinsics=[20.0, 20.0, 8.0, 6.0])
    for i, frame in enumerate(data):
        if i >= 3:
            break
        try:
            frame.insert_into(MAP, stride=4)
        except ValueError as e:  # a frame the map refuses says why, as a ValueError
            assert not isinstance(e, CaptureError)
    MAP.clear()


@fuzz_settings
@given(slambook_folders())
def test_slambook(files):
    poses, image, n = files
    folder = WORK / "slambook"
    (folder / "depth").mkdir(parents=True, exist_ok=True)
    for old in (folder / "depth").iterdir():
        old.unlink()
    (folder / "pose.txt").write_bytes(poses)
    for i in range(1, n + 1):
        (folder / "depth" / f"{i}.pgm").write_bytes(image)
    data = b"\0".join([poses, image, bytes([n])])

    def call(_):
        try:
            read_slambook(folder)
        except CaptureError as e:  # the folder, pose.txt or an image, by name
            assert "slambook" in str(e) or "pose.txt" in str(e) or ".pgm" in str(e), e
            raise CaptureError(f"{folder}: {e}") from None

    check("slambook", folder, data, call)
