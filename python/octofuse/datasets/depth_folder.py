"""What the depth-image dataset layouts share: depth images (16-bit PNG, PGM and TIFF,
float TIFF), intrinsics files, pose files, and the choice of camera (given preset > given
intrinsics > the dataset's own file > the layout's documented default, said in a note).

Each layout module (``tum``, ``seven_scenes``, ``threedmatch``, ``redwood``, ``scannet``,
``slambook``, ``pcl_grabber``, ``generic``) finds its frames and poses and hands them to
:class:`DepthFolder`.
"""

from __future__ import annotations

import copy

import contextlib
import json
import math
import re
from pathlib import Path
from typing import Iterator, Optional, Sequence, Union

import numpy as np

from octofuse.captures import CaptureError, DepthFrame
from octofuse.poses import as_pose, pose_from_quaternion
from octofuse.sensors import PRESETS, DepthCamera

#: options every depth layout accepts
DEPTH_OPTIONS = ("camera", "intrinsics", "depth_scale", "force_intrinsics")

#: the widest field of view (degrees, either axis) of intrinsics taken without
#: ``force_intrinsics``: no pixel may look more than half of it off the optical axis.
#: Wide-angle depth cameras reach ~120°; fx = 1 for a 640-pixel image (a 4x4 identity read
#: as a camera matrix) puts its edge 89.9° off the axis
MAX_FIELD_OF_VIEW_DEG = 160.0

#: Ranges, noise and model of a structured-light RGB-D camera (Kinect v1, PrimeSense,
#: Xtion, Structure) for layouts whose files give intrinsics only; the intrinsics are
#: Open3D's PrimeSense default (525, 525, 319.5, 239.5), depth in millimetres.
RGBD_CAMERA = DepthCamera("primesense_default", 640, 480, 525.0, 525.0, 319.5, 239.5,
                          min_range=0.3, max_range=4.0, depth_scale=1000.0)

_FRAME_NUMBER = re.compile(r"(\d+)(?!.*\d)")


def frame_number(path: Path) -> int:
    """The last number in a file name (``frame-000042.depth.png`` -> 42)."""
    m = _FRAME_NUMBER.search(path.name)
    return int(m.group(1)) if m else -1


def sorted_frames(paths) -> list[Path]:
    """Paths in frame order (by the number in their names, then by name)."""
    return sorted(paths, key=lambda p: (frame_number(p), p.name))


#: suffixes of the depth images every layout reads (16-bit PNG, PGM and TIFF; float TIFF)
DEPTH_SUFFIXES = (".png", ".pgm", ".tif", ".tiff")
#: a uint16 depth of 65535 in millimetre images (depth scale 1000) is "no information": the
#: sensor's saturation or invalid code (7-Scenes writes it for every pixel without depth);
#: read as a depth it would be 65.5 m, a ray that clears the camera's whole range
MILLIMETRE_INVALID = 65535
#: the largest header a PGM file may have (magic, sizes, maxval and comments)
PGM_HEADER_LIMIT = 4096


def depth_files(folder: Path, pattern: str = "*") -> list[Path]:
    """The depth images (any of :data:`DEPTH_SUFFIXES`, any case) of ``folder`` whose names
    match ``pattern`` + suffix, in frame order."""
    return sorted_frames(p for p in folder.glob(pattern + ".*")
                         if p.suffix.lower() in DEPTH_SUFFIXES and p.is_file())


def looked_for(where: str) -> str:
    """What a layout looked for, for its "no depth images" error."""
    return f"{where} with suffix {', '.join(DEPTH_SUFFIXES)}"


def _max_pixels() -> int:
    from PIL import Image

    return int(Image.MAX_IMAGE_PIXELS or 2 ** 28)


def _pgm_header(path: Path, head: bytes) -> tuple[str, int, int, int, int]:
    """(magic, width, height, maxval, raster offset) of a PGM file's first bytes."""
    if head[:2] not in (b"P5", b"P2"):
        raise CaptureError(f"{path}: not a PGM file (expected P5 or P2, got {head[:2]!r})")
    values, i, n = [], 2, len(head)
    while len(values) < 3:
        while i < n and head[i:i + 1] in b" \t\r\n\v\f":
            i += 1
        if i < n and head[i:i + 1] == b"#":  # a comment runs to the end of its line
            end = head.find(b"\n", i)
            if end < 0:
                break
            i = end + 1
            continue
        start = i
        while i < n and head[i:i + 1].isdigit():
            i += 1
        if i == start or i >= n:
            break
        if i - start > 9:
            raise CaptureError(f"{path}: PGM header number {head[start:i][:12].decode()!r}... "
                               "is too large")
        values.append(int(head[start:i]))
    if len(values) < 3:
        what = "too long" if n >= PGM_HEADER_LIMIT else "cut short or not numbers"
        raise CaptureError(f"{path}: PGM header {what} (width, height and maxval within the "
                           f"first {PGM_HEADER_LIMIT} bytes)")
    width, height, maxval = values
    if head[i:i + 1] not in (b" ", b"\t", b"\r", b"\n"):
        raise CaptureError(f"{path}: PGM header: no whitespace after maxval")
    if width < 1 or height < 1:
        raise CaptureError(f"{path}: PGM image of {width}x{height} pixels")
    if not 1 <= maxval <= 65535:
        raise CaptureError(f"{path}: PGM maxval {maxval} outside 1..65535")
    if width * height > _max_pixels():
        raise CaptureError(f"{path}: PGM image of {width}x{height} pixels is larger than "
                           f"{_max_pixels()} pixels")
    return head[:2].decode(), width, height, maxval, i + 1


def _read_head(path: Path, size: int) -> bytes:
    try:
        with open(path, "rb") as f:
            return f.read(size)
    except OSError as e:
        raise CaptureError(f"{path}: cannot read ({e.strerror})") from None


def read_pgm(path: Path, size: Optional[tuple[int, int]] = None) -> np.ndarray:
    """A PGM image as uint16: binary P5 (16-bit big-endian when maxval > 255, as OpenCV
    and netpbm write depth, else 8-bit) or plain P2 (decimal text). Its size is checked
    against ``size`` and the file's length before anything is allocated."""
    magic, width, height, maxval, offset = _pgm_header(path, _read_head(path, PGM_HEADER_LIMIT))
    if size is not None and (width, height) != tuple(size):
        raise CaptureError(f"{path}: {width}x{height} image in a {size[0]}x{size[1]} sequence")
    try:
        length = path.stat().st_size
    except OSError as e:
        raise CaptureError(f"{path}: cannot read ({e.strerror})") from None
    left = length - offset
    pixels = width * height
    if magic == "P5":
        sample = 2 if maxval > 255 else 1
        if left < pixels * sample:
            raise CaptureError(f"{path}: PGM raster cut short ({left} bytes for {width}x{height} "
                               f"{8 * sample}-bit pixels: {pixels * sample} needed)")
        with open(path, "rb") as f:
            f.seek(offset)
            raw = f.read(pixels * sample)
        values = np.frombuffer(raw, ">u2" if sample == 2 else np.uint8)
    else:
        if left < 2 * pixels - 1:  # each value is a digit and a separator at least
            raise CaptureError(f"{path}: plain PGM raster cut short ({left} bytes for "
                               f"{width}x{height} values)")
        with open(path, "rb") as f:
            f.seek(offset)
            text = f.read()
        # digits and whitespace only, checked on the bytes (a list of words would take ~20
        # times the file's size); then numpy parses the numbers
        chars = np.frombuffer(text, np.uint8)
        allowed = np.zeros(256, bool)
        allowed[list(b"0123456789 \t\r\n\v\f")] = True
        bad = np.flatnonzero(~allowed[chars])
        if len(bad):
            at = int(bad[0])
            raise CaptureError(f"{path}: plain PGM raster holds {text[at:at + 1]!r} at byte "
                               f"{offset + at}: not a whole number 0..65535")
        values = np.fromstring(text, dtype=np.int64, sep=" ") if text.strip() else \
            np.zeros(0, np.int64)  # numbers past int64 saturate: above maxval below
        if len(values) < pixels:
            raise CaptureError(f"{path}: plain PGM holds {len(values)} values for "
                               f"{width}x{height} pixels")
        values = values[:pixels]
    if values.max(initial=0) > maxval:
        raise CaptureError(f"{path}: PGM value {int(values.max())} above its maxval {maxval}")
    return values.astype(np.uint16).reshape(height, width)


def image_size(path: Path) -> tuple[int, int]:
    """(width, height) of an image, read from its header."""
    from PIL import Image

    if path.suffix.lower() == ".pgm":
        return tuple(_pgm_header(path, _read_head(path, PGM_HEADER_LIMIT))[1:3])
    try:
        with _bomb_check(), Image.open(path) as im:
            return im.size
    except (OSError, ValueError, SyntaxError, Image.DecompressionBombError,
            Image.DecompressionBombWarning) as e:
        raise CaptureError(f"{path}: cannot read image ({e})") from None


@contextlib.contextmanager
def _bomb_check():
    """Pillow warns past Image.MAX_IMAGE_PIXELS (and raises past twice that): an error here.
    Its warnings of odd TIFF metadata (a tag with too many entries, corrupt EXIF) are left
    out: the pixels are read or refused on their own."""
    import warnings

    from PIL import Image

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        warnings.simplefilter("error", Image.DecompressionBombWarning)
        yield


def read_depth_image(path: Path, invalid: Optional[int] = None,
                     size: Optional[tuple[int, int]] = None) -> np.ndarray:
    """A depth image of any layout: 16-bit PNG, PGM (P5 16-bit big-endian or P2 text) or
    TIFF, as uint16 in the layout's units; a float TIFF (32-bit), as float32 metres (NaN:
    no measurement). ``invalid`` (e.g. 65535) reads as 0 in integer images. With ``size``
    (width, height), an image of another size is refused before it is decoded."""
    from PIL import Image

    if path.suffix.lower() == ".pgm":
        depth = read_pgm(path, size)
    else:
        try:
            with _bomb_check(), Image.open(path) as im:
                if size is not None and tuple(im.size) != tuple(size):
                    raise CaptureError(f"{path}: {im.size[0]}x{im.size[1]} image in a "
                                       f"{size[0]}x{size[1]} sequence")
                if im.mode not in ("I;16", "I;16B", "I;16L", "I", "L", "F"):
                    raise CaptureError(f"{path}: expected a single-channel depth image "
                                       f"(16-bit, or 32-bit float), got mode {im.mode}")
                depth = np.asarray(im)
        except CaptureError:
            raise
        except (OSError, ValueError, SyntaxError, TypeError, Image.DecompressionBombError,
                Image.DecompressionBombWarning) as e:
            raise CaptureError(f"{path}: cannot read depth image ({e})") from None
    if depth.ndim != 2 or depth.dtype.kind not in "uif":
        raise CaptureError(f"{path}: expected a single-channel depth image, got "
                           f"{depth.dtype} {depth.shape}")
    if depth.dtype.kind == "f":
        return np.ascontiguousarray(depth, dtype=np.float32)
    if depth.dtype != np.uint16:  # Pillow reads some 16-bit PNGs as 32-bit integers
        if depth.min(initial=0) < 0 or depth.max(initial=0) > 65535:
            raise CaptureError(f"{path}: depth values outside 0..65535")
        depth = depth.astype(np.uint16)
    if invalid is not None:
        depth = np.where(depth == invalid, 0, depth).astype(np.uint16)
    return np.ascontiguousarray(depth)


def read_rgb_image(path: Path, size: tuple[int, int]) -> np.ndarray:
    """An 8-bit colour image (H, W, 3) uint8 of ``size`` (width, height), aligned with the
    depth images; another size is refused before it is decoded."""
    from PIL import Image

    try:
        with _bomb_check(), Image.open(path) as im:
            if tuple(im.size) != tuple(size):
                raise CaptureError(f"{path}: {im.size[0]}x{im.size[1]} colour image for "
                                   f"{size[0]}x{size[1]} depth images")
            if im.mode not in ("RGB", "RGBA", "L", "P"):
                raise CaptureError(f"{path}: expected an 8-bit colour image, got mode {im.mode}")
            rgb = np.asarray(im.convert("RGB"))
    except CaptureError:
        raise
    except (OSError, ValueError, SyntaxError, Image.DecompressionBombError,
            Image.DecompressionBombWarning) as e:
        raise CaptureError(f"{path}: cannot read colour image ({e})") from None
    return np.ascontiguousarray(rgb, dtype=np.uint8)


def _numbers(path: Path) -> list[float]:
    try:
        text = path.read_text(errors="replace")
    except OSError as e:
        raise CaptureError(f"{path}: cannot read ({e.strerror})") from None
    rows = [line.split("#")[0].replace(",", " ") for line in text.splitlines()]
    try:
        return [float(v) for row in rows for v in row.split()]
    except ValueError as e:
        raise CaptureError(f"{path}: not a file of numbers ({e})") from None


def read_matrix(path: Path) -> np.ndarray:
    """A 4x4 pose from a text file of 16 numbers, by the pose rule (named by the file)."""
    values = _numbers(path)
    if len(values) != 16:
        raise CaptureError(f"{path}: expected a 4x4 matrix (16 numbers), got {len(values)}")
    m = np.array(values).reshape(4, 4)
    if not np.all(np.isfinite(m)):
        raise CaptureError(f"{path}: pose has non-finite entries (an invalid frame)")
    try:
        return as_pose(m, str(path))
    except ValueError as e:
        raise CaptureError(str(e)) from None


def _intrinsics_from_matrix(k: Sequence[float], path: Path) -> dict:
    k = np.asarray(k, float)
    if k.size == 16:
        k = k.reshape(4, 4)[:3, :3]
    elif k.size == 9:
        k = k.reshape(3, 3)
    else:
        raise CaptureError(f"{path}: a camera matrix has 9 (3x3) or 16 (4x4) numbers, "
                           f"got {k.size}")
    return {"fx": k[0, 0], "fy": k[1, 1], "cx": k[0, 2], "cy": k[1, 2]}


def read_intrinsics(path: Path) -> dict:
    """fx, fy, cx, cy (and width, height, depth_scale where given) from an intrinsics file:

    - text: ``fx fy cx cy`` (4 numbers, ETH3D's calibration.txt), a 3x3 camera matrix
      (9 numbers, 3DMatch's camera-intrinsics.txt) or a 4x4 one (ScanNet's intrinsic_depth.txt);
    - JSON or YAML: Open3D's ``PinholeCameraIntrinsic`` (``width``, ``height``,
      ``intrinsic_matrix``: 9 numbers, column-major), or keys ``fx fy cx cy`` (optionally
      ``width height depth_scale``), or ``K``/``camera_matrix`` (3x3, row-major; OpenCV's
      ``{rows, cols, data}`` too).
    """
    suffix = path.suffix.lower()
    if suffix not in (".json", ".yaml", ".yml"):
        values = _numbers(path)
        if len(values) == 4:
            out = dict(zip(("fx", "fy", "cx", "cy"), values))
        else:
            out = _intrinsics_from_matrix(values, path)
    else:
        from octofuse.io.safe_yaml import YamlError, parse_yaml

        try:
            text = path.read_text(errors="replace")
            if suffix == ".json":
                data = json.loads(text)
            else:
                data = parse_yaml(text, path)  # no aliases: a few bytes cannot expand
        except YamlError as e:  # names the file and the line
            raise CaptureError(str(e)) from None
        except (OSError, ValueError, RecursionError) as e:
            raise CaptureError(f"{path}: cannot read intrinsics ({e})") from None
        if not isinstance(data, dict):
            raise CaptureError(f"{path}: intrinsics must be a mapping")
        try:
            if "intrinsic_matrix" in data:  # Open3D: column-major
                k = np.asarray(data["intrinsic_matrix"], float).reshape(3, 3).T
                out = _intrinsics_from_matrix(k.ravel(), path)
            elif all(key in data for key in ("fx", "fy", "cx", "cy")):
                out = {key: float(data[key]) for key in ("fx", "fy", "cx", "cy")}
            elif "K" in data or "camera_matrix" in data:
                k = data.get("K", data.get("camera_matrix"))
                if isinstance(k, dict):
                    k = k.get("data")
                out = _intrinsics_from_matrix(np.asarray(k, float).ravel(), path)
            else:
                raise CaptureError(f"{path}: no intrinsics found (expected fx fy cx cy, "
                                   "K, camera_matrix or Open3D's intrinsic_matrix)")
            for key in ("width", "height"):
                if key in data:
                    out[key] = int(data[key])
            if "depth_scale" in data:
                out["depth_scale"] = float(data["depth_scale"])
        except CaptureError:
            raise
        except (TypeError, ValueError, OverflowError) as e:  # int(inf), float(10**400)
            raise CaptureError(f"{path}: bad intrinsics ({e})") from None
    for key in ("fx", "fy", "cx", "cy"):
        if not math.isfinite(out[key]):
            raise CaptureError(f"{path}: {key} is not finite")
    return out


def read_tum_trajectory(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(stamps (N,), poses (N, 4, 4)) of a TUM trajectory: ``t tx ty tz qx qy qz qw`` lines."""
    stamps, poses = [], []
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError as e:
        raise CaptureError(f"{path}: cannot read ({e.strerror})") from None
    for n, line in enumerate(lines, 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        fields = line.replace(",", " ").split()
        if len(fields) < 8:
            raise CaptureError(f"{path}:{n}: expected 't tx ty tz qx qy qz qw', got "
                               f"{len(fields)} fields")
        try:
            v = [float(x) for x in fields[:8]]
            if not all(math.isfinite(x) for x in v):
                raise ValueError("non-finite value")
            poses.append(pose_from_quaternion(v[1:4], v[4:8]))
        except ValueError as e:
            raise CaptureError(f"{path}:{n}: {e}") from None
        stamps.append(v[0])
    if not stamps:
        raise CaptureError(f"{path}: no poses")
    return np.array(stamps), np.array(poses)


def read_redwood_log(path: Path) -> dict[int, np.ndarray]:
    """Frame index -> pose of a Redwood / Open3D ``.log`` trajectory (per frame a line whose
    first number is the frame's index, and four rows of the 4x4 camera-to-world matrix)."""
    try:
        lines = [ln.split() for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError as e:
        raise CaptureError(f"{path}: cannot read ({e.strerror})") from None
    if len(lines) % 5:
        raise CaptureError(f"{path}: a .log trajectory has 5 lines per frame, got {len(lines)}")
    poses = {}
    for i in range(0, len(lines), 5):
        try:
            frame = int(lines[i][0])
            m = np.array([[float(v) for v in row] for row in lines[i + 1:i + 5]])
            if m.shape != (4, 4):
                raise ValueError(f"rows of {[len(r) for r in lines[i + 1:i + 5]]} numbers")
            poses[frame] = as_pose(m, f"{path}: frame {frame}")
        except (ValueError, IndexError) as e:
            raise CaptureError(f"{path}:{i + 1}: {e}") from None
    return poses


def associate(stamps: np.ndarray, pose_stamps: np.ndarray, max_difference: float) -> np.ndarray:
    """For each stamp the index of the nearest pose stamp, or -1 if none is within
    ``max_difference`` (TUM's association rule)."""
    order = np.argsort(pose_stamps)
    ps = pose_stamps[order]
    idx = np.clip(np.searchsorted(ps, stamps), 1, max(len(ps) - 1, 1)) if len(ps) > 1 else \
        np.zeros(len(stamps), int)
    if len(ps) > 1:
        idx = np.where(np.abs(ps[idx - 1] - stamps) <= np.abs(ps[idx] - stamps), idx - 1, idx)
    ok = np.abs(ps[idx] - stamps) <= max_difference
    return np.where(ok, order[idx], -1)


def choose_camera(width: int, height: int, name: str, notes: list, *,
                  camera: Union[DepthCamera, str, None] = None,
                  intrinsics: Optional[Sequence[float]] = None,
                  depth_scale: Optional[float] = None, file_intrinsics: Optional[dict] = None,
                  file_name: str = "", default: Optional[DepthCamera] = None,
                  base: Optional[DepthCamera] = None, force: bool = False) -> DepthCamera:
    """The camera of a depth layout: a given preset (or DepthCamera), else the given
    intrinsics (fx, fy, cx, cy), else the dataset's intrinsics file, else ``default`` (said
    in ``notes``). ``base`` gives ranges, noise and model where a file or the user gives the
    intrinsics only; ``depth_scale`` overrides every source's. Given or read intrinsics that
    cannot describe the images (:func:`check_intrinsics`) are refused unless ``force``."""
    if isinstance(camera, str):
        if not isinstance(PRESETS.get(camera), DepthCamera):
            known = sorted(k for k, v in PRESETS.items() if isinstance(v, DepthCamera))
            raise ValueError(f"unknown camera preset {camera!r}; known: {', '.join(known)}")
        camera = PRESETS[camera]
    base = base or default
    if base is None:
        raise ValueError(f"{name}: no base camera for ranges")
    if camera is not None:
        if (camera.width, camera.height) != (width, height):
            raise ValueError(f"{name}: images are {width}x{height}, camera {camera.name!r} is "
                             f"{camera.width}x{camera.height}")
        cam = camera
    elif intrinsics is not None:
        fx, fy, cx, cy = (float(v) for v in intrinsics)
        if not force:
            check_intrinsics(fx, fy, cx, cy, width, height, f"{name}: the given intrinsics")
        cam = base.replace(name=f"{name}_camera", width=width, height=height, fx=fx, fy=fy,
                           cx=cx, cy=cy)
    elif file_intrinsics is not None:
        k = file_intrinsics
        if not force:
            check_intrinsics(k["fx"], k["fy"], k["cx"], k["cy"], width, height,
                             f"{name}/{file_name}" if file_name else f"{name}: intrinsics file")
        for key, size in (("width", width), ("height", height)):
            if key in k and k[key] != size:
                notes.append(f"{file_name} gives {key} {k[key]}, the images are "
                             f"{width}x{height}: using the images' size")
        cam = base.replace(name=f"{name}_camera", width=width, height=height, fx=k["fx"],
                           fy=k["fy"], cx=k["cx"], cy=k["cy"],
                           depth_scale=k.get("depth_scale", base.depth_scale))
    elif default is not None:
        cam = default if (default.width, default.height) == (width, height) else \
            default.replace(width=width, height=height)
        notes.append(f"no intrinsics given: using {default.name}'s (fx {default.fx:g}, "
                     f"fy {default.fy:g}, cx {default.cx:g}, cy {default.cy:g}); pass "
                     "--intrinsics FX FY CX CY or --camera PRESET if they are not the camera's")
    else:
        raise CaptureError(f"{name}: the layout holds no intrinsics: pass --intrinsics FX FY "
                           "CX CY (or --camera PRESET)")
    if depth_scale is not None:
        cam = cam.replace(depth_scale=float(depth_scale))
    return cam


def check_intrinsics(fx: float, fy: float, cx: float, cy: float, width: int, height: int,
                     source: str) -> None:
    """CaptureError naming ``source`` and the value when pinhole intrinsics (pixels) cannot
    describe a ``width`` x ``height`` image: a focal length that is not positive, a
    principal point outside the image, or a pixel more than MAX_FIELD_OF_VIEW_DEG / 2 off
    the optical axis (intrinsics in other units, or a matrix that is not the camera's, read
    as pixels)."""
    way_out = "--force-intrinsics inserts with them anyway"
    for axis, f in (("fx", fx), ("fy", fy)):
        if not (math.isfinite(f) and f > 0):
            raise CaptureError(f"{source}: {axis} {f:g} is not a focal length in pixels "
                               "(must be > 0)")
    for axis, c, size in (("cx", cx, width), ("cy", cy, height)):
        if not (math.isfinite(c) and 0 <= c <= size):
            raise CaptureError(f"{source}: {axis} {c:g} lies outside the {width}x{height} "
                               f"image (0..{size}); {way_out}")
    for axis, f, c, size in (("fx", fx, cx, width), ("fy", fy, cy, height)):
        # the pixel farthest from the principal point, off the optical axis
        off_axis = math.degrees(math.atan(max(c + 0.5, size - 0.5 - c) / f))
        if off_axis > MAX_FIELD_OF_VIEW_DEG / 2:
            raise CaptureError(f"{source}: {axis} {f:g} puts the image's edge {off_axis:.1f}° "
                               f"off the optical axis (a field of view above "
                               f"{MAX_FIELD_OF_VIEW_DEG:g}°: not the camera's intrinsics in "
                               f"pixels?); {way_out}")


class DepthFolder:
    """Depth frames (16-bit PNG, PGM or TIFF; float TIFF) with their poses, as a layout
    module found them; every layout reads its images by :func:`read_depth_image`.

    Args:
        frames: (depth image path, world-from-camera pose, timestamp or None[, colour image
            path or None]), in order; frames with a colour image carry it (DepthFrame.rgb).
        camera: the frames' camera.
        invalid: a depth value meaning "no measurement" besides 0; default
            :data:`MILLIMETRE_INVALID` (65535) when the camera's depth is in millimetres.
        notes: what the layout assumed (defaults it fell back to), for the user.
        skipped: frames left out (no pose, invalid pose), counted.
    """

    def __init__(self, root: Path, frames: list, camera: DepthCamera,
                 invalid: Optional[int] = None, notes: Optional[list] = None,
                 skipped: int = 0) -> None:
        self.root = root
        self._frames = frames
        self.camera = camera
        if invalid is None and camera.depth_scale == 1000.0:
            invalid = MILLIMETRE_INVALID
        self.invalid = invalid
        self.notes = list(notes or [])
        self.skipped = skipped
        if skipped:
            self.notes.append(f"{skipped} frame(s) without a valid pose skipped")

    def __len__(self) -> int:
        return len(self._frames)

    def poses(self) -> np.ndarray:
        """(F, 4, 4) world-from-camera poses (optical frame) of the frames, without reading
        their images."""
        return np.array([frame[1] for frame in self._frames], float).reshape(-1, 4, 4)

    def window(self, start: int, stop: int) -> "DepthFolder":
        """Frames start..stop-1 only: what a distributed run's task reads."""
        part = copy.copy(self)
        part._frames = self._frames[start:stop]
        return part

    def __iter__(self) -> Iterator[DepthFrame]:
        size = (self.camera.width, self.camera.height)
        for path, pose, stamp, *rgb_path in self._frames:
            depth = read_depth_image(path, self.invalid, size)
            if depth.shape != (self.camera.height, self.camera.width):
                raise CaptureError(f"{path}: {depth.shape[1]}x{depth.shape[0]} image in a "
                                   f"{self.camera.width}x{self.camera.height} sequence")
            rgb = read_rgb_image(rgb_path[0], size) if rgb_path and rgb_path[0] else None
            yield DepthFrame(depth, self.camera, pose, stamp, rgb=rgb)


def first_image_size(paths: Sequence[Path], root: Path,
                     where: str = "") -> tuple[int, int]:
    """(width, height) of the first of a layout's depth images; with none, an error saying
    where the layout looked (``where``, e.g. ``depth/*``) and for which suffixes."""
    if not paths:
        looked = f" (looked for {looked_for(where)})" if where else ""
        raise CaptureError(f"{root}: no depth images{looked}")
    return image_size(paths[0])
