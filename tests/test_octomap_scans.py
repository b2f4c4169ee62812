"""OctoMap's own scan files: binary scan graphs (.graph) and text logs (log2graph's input,
also compressed), read as OctoMap's graph2tree and log2graph read them, so that
``octofuse convert`` writes the very bytes graph2tree writes."""

import bz2
import gzip
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from conftest import OCTOFUSE, OCTOMAP_EXAMPLES, ROOT
from octofuse import OccupancyMap
from octofuse.captures import CaptureError
from octofuse.config import MappingConfig
from octofuse.datasets import OctomapGraph, OctomapLog, detect
from octofuse.datasets import octomap_log
from octofuse.datasets.octomap_graph import octomath_quaternion, write_scan_graph
from octofuse.pipeline import build_map

SPHERICAL = OCTOMAP_EXAMPLES / "spherical_scan.graph"
SCAN_DAT = OCTOMAP_EXAMPLES / "scan.dat.bz2"
needs_examples = pytest.mark.skipif(
    not (SPHERICAL.is_file() and SCAN_DAT.is_file()),
    reason="Debian's liboctomap-dev examples (spherical_scan.graph, scan.dat.bz2) are absent")
needs_tools = pytest.mark.skipif(
    not (shutil.which("graph2tree") and shutil.which("log2graph")),
    reason="Debian's octomap-tools (graph2tree, log2graph) are not installed")


def graph2tree(graph, out: Path, *flags) -> tuple[bytes, bytes]:
    """graph2tree's .bt, and the .ot it writes beside it (the tree before max-likelihood)."""
    subprocess.run(["graph2tree", "-i", str(graph), "-o", str(out), *map(str, flags)],
                   check=True, capture_output=True, timeout=120)
    return out.read_bytes(), Path(f"{out}.ot").read_bytes()


def log2graph(log: Path, graph: Path) -> Path:
    subprocess.run(["log2graph", str(log), str(graph)], check=True, capture_output=True,
                   timeout=120)
    return graph


def convert(*args, exit_code=0):
    p = subprocess.run(OCTOFUSE + ["convert", *map(str, args)], capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == exit_code, (p.stdout, p.stderr)
    return p


def octofuse_trees(path, resolution=0.1, **config) -> tuple[bytes, bytes]:
    """The .bt and .ot of the tree convert builds (the .ot: the log-odds too, not only the
    .bt's bits)."""
    result = build_map(MappingConfig(resolution=resolution, **config), [str(path)])
    return result.map.to_bytes("bt"), result.map.to_bytes("ot")


# -- the real files ---------------------------------------------------------------------------
@needs_examples
@needs_tools
# every point lies 4.01002502 to 4.01002598 m from the sensor: 4.010025 cuts between them
@pytest.mark.parametrize("max_range, hits, occupied", [(None, 10201, 1521), (3.0, 0, 0),
                                                       (4.010025, 1805, 969)])
def test_spherical_scan_graph_gives_graph2trees_bytes(tmp_path, max_range, hits, occupied):
    limit = () if max_range is None else ("-m", max_range)
    ref_bt, ref_ot = graph2tree(SPHERICAL, tmp_path / "ref.bt", "-res", 0.1, *limit)
    limit = () if max_range is None else ("--max-range", max_range)
    p = convert(SPHERICAL, "-r", 0.1, *limit, "-o", tmp_path / "a.bt")
    assert (tmp_path / "a.bt").read_bytes() == ref_bt
    assert f"1 frames, {hits} hits, {10201 - hits} free rays" in p.stdout
    assert octofuse_trees(SPHERICAL, max_range=max_range) == (ref_bt, ref_ot)
    assert OccupancyMap.load(tmp_path / "a.bt").stats.occupied_leaves == occupied


@needs_examples
def test_spherical_scan_graph_structure():
    graph = OctomapGraph(SPHERICAL)
    assert len(graph) == 1
    [(t, q)] = graph.poses()
    assert t.tolist() == [1.0, 0.0, -0.5] and q.tolist() == [1.0, 0.0, 0.0, 0.0]
    [cloud] = list(graph)
    assert cloud.points.dtype == np.float32 and cloud.points.shape == (10201, 3)
    assert cloud.origin.tolist() == [1.0, 0.0, -0.5]
    np.testing.assert_array_equal(cloud.points, graph.scan(0) + t)  # identity rotation


@needs_examples
@needs_tools
def test_scan_dat_as_log2graph_and_graph2tree_read_it(tmp_path):
    """scan.dat holds points only (no NODE line): one cloud from the origin, as log2graph
    reads it after a line 'NODE 0 0 0 0 0 0' (log2graph alone finds no scan in it)."""
    text = bz2.decompress(SCAN_DAT.read_bytes())
    assert b"NODE" not in text and text.count(b"\n") == 88206
    log = tmp_path / "scan.log"
    log.write_bytes(b"NODE 0 0 0 0 0 0\n" + text)
    graph = log2graph(log, tmp_path / "scan.graph")
    ref_bt, ref_ot = graph2tree(graph, tmp_path / "ref.bt", "-res", 0.1, "-m", 4)
    p = convert(SCAN_DAT, "-r", 0.1, "--max-range", 4, "-o", tmp_path / "a.bt")
    assert (tmp_path / "a.bt").read_bytes() == ref_bt
    assert "no NODE line: one point cloud seen from the origin" in p.stderr
    plain = tmp_path / "scan.dat"  # uncompressed, as a .dat (not a Hokuyo log)
    plain.write_bytes(text)
    assert octofuse_trees(plain, max_range=4.0) == (ref_bt, ref_ot)
    # the log's points are the graph's, bit for bit
    np.testing.assert_array_equal(OctomapLog(plain).scans()[0][0], OctomapGraph(graph).scan(0))


# -- synthetic files with rotated poses ---------------------------------------------------------
def room_points(rng, n):
    """Points on a 2.5 m sphere around a sensor, some close to it (rays that overlap)."""
    d = rng.normal(size=(n, 3))
    r = np.where(rng.random(n) < 0.8, 2.5, rng.uniform(0.3, 2.5, n))
    return d / np.linalg.norm(d, axis=1, keepdims=True) * r[:, None]


def grid_points() -> np.ndarray:
    """Points on voxel boundaries (multiples of 0.25 m): turned a quarter, they land a few
    float32 roundings off a boundary, and OctoMap's float32 arithmetic decides the side."""
    g = np.arange(-8, 9) * 0.25
    pts = np.array(np.meshgrid(g, g, [-1.0, 1.0])).reshape(3, -1).T
    return np.concatenate([pts, pts[:, [0, 2, 1]], pts[:, [2, 0, 1]]])


def double_rotation_tree(scans, resolution, **options) -> bytes:
    """The tree of (points, translation, quaternion) scans moved in float64 arithmetic."""
    m = OccupancyMap(resolution)
    for points, t, (w, x, y, z) in scans:
        w, x, y, z = (float(np.float32(c)) for c in (w, x, y, z))
        r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
        t = np.asarray(t, np.float32).astype(np.float64)
        m.insert_point_cloud((points @ r.T + t).astype(np.float32), t, **options)
    return m.to_bytes("ot")


# roll, pitch, yaw: general angles, negative ones, beyond pi, pitch at and near +-pi/2,
# quarter turns (the last two scans: points on voxel boundaries)
POSES = [(0.3, -0.2, 0.1, 0.25, -1.1, 2.2), (-0.4, 0.5, 0.2, -2.9, 0.7, -0.4),
         (0.1, 0.1, -0.3, 1.0, math.pi / 2, 0.5), (0.0, -0.6, 0.4, 4.0, -1.5707, 7.0),
         (0.2, 0.3, 0.0, 0.0, 0.0, -math.pi), (0.25, 0.5, -0.25, 0.0, 0.0, math.pi / 2),
         (-0.5, 0.25, 0.0, math.pi / 2, math.pi / 2, 0.0)]


def write_log(path: Path, rng) -> Path:
    lines = ["# a log with comments", ""]
    for k, (x, y, z, roll, pitch, yaw) in enumerate(POSES):
        lines.append(f"NODE {x} {y} {z} {roll!r} {pitch!r} {yaw!r}")
        if k == 2:
            continue  # a scan without points
        points = room_points(rng, 300) if k < 5 else grid_points()
        for i, p in enumerate(points):
            fmt = "{:.9g} {:.9g} {:.9g}" if i % 3 else "{:.4f} {:.4f} {:.4f}"
            lines.append(fmt.format(*p) + (" 17 intensity" if i % 7 == 0 else ""))
            if i % 50 == 0:
                lines.append("# a comment among the points")
    path.write_text("\n".join(lines) + "\n")
    return path


@needs_tools
def test_text_log_with_rotations_as_log2graph_and_graph2tree(tmp_path):
    log = write_log(tmp_path / "scans.log", np.random.default_rng(3))
    graph = log2graph(log, tmp_path / "scans.graph")
    # the nodes log2graph writes: the same float32 poses and points
    theirs = OctomapGraph(graph)
    ours = OctomapLog(log).scans()
    assert len(theirs) == len(ours) == 7
    for i, ((t, q), (points, t2, q2)) in enumerate(zip(theirs.poses(), ours)):
        np.testing.assert_array_equal(t, t2)
        np.testing.assert_array_equal(q, q2)
        np.testing.assert_array_equal(theirs.scan(i), points)
    ref_bt, ref_ot = graph2tree(graph, tmp_path / "ref.bt", "-res", 0.25)
    packed = tmp_path / "scans.log.gz"
    packed.write_bytes(gzip.compress(log.read_bytes()))
    p = convert(packed, "-r", 0.25, "-o", tmp_path / "a.bt")
    assert (tmp_path / "a.bt").read_bytes() == ref_bt
    assert "7 frames, 4668 hits" in p.stdout
    for source in (log, graph):
        assert octofuse_trees(source, 0.25) == (ref_bt, ref_ot), source
    assert double_rotation_tree(ours, 0.25) != ref_ot  # float64 arithmetic: another tree
    # graph2tree's -sensor MISS HIT, -clamping MIN MAX, -discretize are convert's options
    ref = graph2tree(graph, tmp_path / "ref.bt", "-res", 0.25, "-sensor", 0.45, 0.95,
                     "-clamping", 0.2, 0.8, "-discretize")
    assert octofuse_trees(log, 0.25, prob_hit=0.95, prob_miss=0.45, clamp_min=0.2,
                          clamp_max=0.8, discretize=True) == ref != (ref_bt, ref_ot)


@needs_tools
def test_synthetic_graph_with_rotated_poses(tmp_path):
    """Quaternions as stored (not from roll, pitch, yaw; rounded to float32 on reading),
    overlapping scans, non-finite points (dropped by both), a max range."""
    rng = np.random.default_rng(7)
    scans = []
    for i in range(4):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        points = room_points(rng, 400)
        if i == 1:
            points[::40] = np.nan
        scans.append((points, rng.uniform(-0.5, 0.5, 3), q))
    s = math.sqrt(0.5)  # quarter turns of points on voxel boundaries
    scans += [(grid_points(), (0.25, 0.5, -0.25), (s, 0, 0, s)),
              (grid_points(), (0.0, -0.25, 0.5), (0.5, 0.5, 0.5, 0.5)),
              (grid_points(), (0.75, 0.0, 0.25), (s, 0, s, 0))]
    graph = write_scan_graph(tmp_path / "rotated.graph", scans)
    ref_bt, ref_ot = graph2tree(graph, tmp_path / "ref.bt", "-res", 0.25, "-m", 1.7)
    p = convert(graph, "-r", 0.25, "--max-range", 1.7, "-o", tmp_path / "a.bt")
    assert (tmp_path / "a.bt").read_bytes() == ref_bt
    assert "7 frames" in p.stdout and "10 dropped" in p.stdout
    assert octofuse_trees(graph, 0.25, max_range=1.7) == (ref_bt, ref_ot)
    ref_bt, ref_ot = graph2tree(graph, tmp_path / "ref.bt", "-res", 0.25)
    assert octofuse_trees(graph, 0.25) == (ref_bt, ref_ot)
    assert double_rotation_tree(scans, 0.25) != ref_ot  # float64 arithmetic: another tree


@needs_tools
def test_decimals_are_rounded_once_to_float32(tmp_path):
    """1 + 2^-24 + 2^-70 lies above the float32 midpoint 1 + 2^-24, but its nearest float64
    is that midpoint, which rounds to 1.0 (even): C++ streams (strtof) give 1 + 2^-23."""
    from decimal import Decimal, getcontext

    getcontext().prec = 60
    value = format(Decimal(1) + Decimal(2) ** -24 + Decimal(2) ** -70, "f")
    assert np.float32(float(value)) == 1.0  # what rounding twice gives
    log = tmp_path / "tie.log"
    log.write_text(f"NODE {value} 0 0 0 0 0\n{value} 1 1\n")
    theirs = OctomapGraph(log2graph(log, tmp_path / "tie.graph"))
    points, t, _ = OctomapLog(log).scans()[0]
    above = np.nextafter(np.float32(1), np.float32(2))
    assert t[0] == theirs.poses()[0][0][0] == above
    assert points[0, 0] == theirs.scan(0)[0, 0] == above


def test_quaternion_from_roll_pitch_yaw():
    q = octomath_quaternion(0.0, 0.0, math.pi / 2)
    assert q.dtype == np.float32
    np.testing.assert_allclose(q, [math.sqrt(0.5), 0, 0, math.sqrt(0.5)], atol=1e-7)
    assert octomath_quaternion(0, 0, 0).tolist() == [1.0, 0.0, 0.0, 0.0]


@needs_tools
def test_line_rules_of_log2graph(tmp_path):
    """Lines led by a space are skipped (as log2graph does; said); a last line without its
    line end is read (log2graph leaves it out; said)."""
    log = tmp_path / "rules.log"
    log.write_bytes(b"NODE 0 0 0 0 0 0\n1 0 0\r\n 2 0 0\n\t3 0 0\n\n4 0 0")
    theirs = OctomapGraph(log2graph(log, tmp_path / "rules.graph"))
    assert theirs.scan(0).tolist() == [[1, 0, 0], [3, 0, 0]]
    ours = OctomapLog(log)
    assert ours.scans()[0][0].tolist() == [[1, 0, 0], [3, 0, 0], [4, 0, 0]]
    assert ours.notes == ["1 line(s) starting with a space skipped, as log2graph skips them",
                          "line 6 has no line end: read (log2graph would leave it out)"]


def test_blocks_of_points_read_as_line_by_line(tmp_path, monkeypatch):
    """Blocks of point lines only are read at numpy's pace: the same scans, notes and errors
    as reading every line (small blocks here, so both ways alternate)."""
    text = write_log(tmp_path / "a.log", np.random.default_rng(5)).read_bytes()
    text += b"NODE 1 2 3 0.1 0.2 0.3\n" + b"".join(
        b"%.6f %.6f %.6f\n" % tuple(p) for p in room_points(np.random.default_rng(6), 2000))
    monkeypatch.setattr(octomap_log, "_CHUNK_BYTES", 512)
    fast_blocks = []
    point_block = OctomapLog._point_block

    def counted(self, block, line_no):
        fast_blocks.append(point_block(self, block, line_no))
        return fast_blocks[-1]

    monkeypatch.setattr(OctomapLog, "_point_block", counted)

    class LineByLine(OctomapLog):
        def _point_block(self, block, line_no):
            return False

    cases = {"mixed.log": text, "tail.log": text + b"0.5 0.5 0.5",
             "bad.log": text + b"1 2 3\n" * 400 + b"1 2 3e\n" + b"1 2 3\n" * 50}
    for name, data in cases.items():
        path = tmp_path / name
        path.write_bytes(data)
        try:
            fast = OctomapLog(path)
        except CaptureError as e:
            with pytest.raises(CaptureError) as slow_error:
                LineByLine(path)
            assert str(e) == str(slow_error.value) and ":%d: not a point" % (
                data.count(b"\n") - 50) in str(e)
            continue
        slow = LineByLine(path)
        assert fast.notes == slow.notes
        for a, b in zip(fast.scans(), slow.scans(), strict=True):
            assert all(x.tobytes() == y.tobytes() for x, y in zip(a, b))
    assert sum(fast_blocks) > 100 and not all(fast_blocks)  # both ways, in turn


# -- recognition ----------------------------------------------------------------------------
@needs_examples
def test_recognised_by_content_before_laser_logs(tmp_path):
    assert detect(SPHERICAL).name == "octomap_graph"
    assert detect(SCAN_DAT).name == "octomap_log"
    plain = tmp_path / "scan.dat"
    plain.write_bytes(bz2.decompress(SCAN_DAT.read_bytes())[:100_000])
    assert detect(plain).name == "octomap_log"  # not Hokuyo: three numbers a line
    for name in ("scans.log", "scans.txt", "scans"):
        (tmp_path / name).write_text("# poses and points\nNODE 1 2 3 0 0 0\n1 2 3\n")
        assert detect(tmp_path / name).name == "octomap_log", name
    as_log = tmp_path / "points.log"
    as_log.write_text("1 2 3\n4 5 6\n")
    assert detect(as_log).name == "octomap_log"  # not CARMEN
    carmen = ROOT / "data" / "examples" / "corridor_scans.log"
    assert detect(carmen).name == "carmen"
    hokuyo = tmp_path / "exp2.dat"
    hokuyo.write_text(" ".join(["1"] * 706) + "\n")
    assert detect(hokuyo).name == "hokuyo"
    other = tmp_path / "cloud.txt"
    other.write_text("1 2 3\n")  # three numbers in a .txt: not claimed
    with pytest.raises(CaptureError, match="no dataloader recognises"):
        detect(other)


# -- refused files --------------------------------------------------------------------------
def small_graph(tmp_path) -> bytes:
    rng = np.random.default_rng(0)
    return write_scan_graph(tmp_path / "small.graph",
                            [(room_points(rng, 5), (0, 0, 0), (1, 0, 0, 0)),
                             (room_points(rng, 3), (1, 0, 0), (0, 1, 0, 0))]).read_bytes()


def test_refused_corrupt_graphs(tmp_path):
    good = small_graph(tmp_path)
    assert len(good) == 4 + 2 * 72 + 8 * 28 + 4
    node1 = 4 + 4 + 5 * 28 + 64 + 4  # after node 0's point count, 5 points, pose and id
    u32 = lambda v: np.uint32(v).tobytes()  # noqa: E731
    cases = {
        "empty": (b"", "the file ends inside the node count"),
        "cut": (good[:-10], "node 1 announces 3 points, the 146 bytes left hold at most 2"),
        "huge_count": (u32(0xFFFFFFFF) + good[4:],
                       "4294967295 nodes announced, the file's 376 bytes hold at most 5"),
        "huge_points": (good[:node1] + u32(2 ** 31) + good[node1 + 4:],
                        "node 1 announces 2147483648 points"),
        "bad_tag": (good[:8] + u32(7) + good[12:], "node 0's point 0 has the size tag 7"),
        "pose_tag": (good[:node1 - 68] + u32(9) + good[node1 - 64:],
                     "node 0's pose has the size tags 9, 4"),
        "trailing": (good + b"\0" * 80 + b"x", "0 edges announced \\(0 bytes\\), 81 bytes follow"),
        "nan_pose": (good[:node1 - 64] + np.float64(np.nan).tobytes() + good[node1 - 56:],
                     "node 0's pose is not finite"),
    }
    for name, (data, problem) in cases.items():
        path = tmp_path / f"{name}.graph"
        path.write_bytes(data)
        with pytest.raises(CaptureError, match=f"{name}.graph: not a valid OctoMap scan graph: "
                                               f"(?:{problem})"):
            OctomapGraph(path)
    p = convert(tmp_path / "huge_count.graph", "-o", tmp_path / "x.bt", exit_code=2)
    assert p.stderr.count("\n") == 1 and "4294967295 nodes announced" in p.stderr
    assert not (tmp_path / "x.bt").exists()


def test_refused_bad_logs(tmp_path, monkeypatch):
    cases = {
        "early.log": (b"1 2 3\nNODE 0 0 0 0 0 0\n", "early.log:1: a point before the first NODE"),
        "short.log": (b"NODE 0 0 0 0 0\n1 2 3\n", "short.log:1: not a NODE line"),
        "nan.log": (b"NODE 0 0 0 0 0 0\nnan 1 2\n", "nan.log:2: not a point 'x y z'"),
        "sep.log": (b"NODE 0 0 0 0 0 0\n1_0 1 2\n", "sep.log:2: not a point"),
        "two.log": (b"NODE 0 0 0 0 0 0\n1 2\n", "two.log:2: not a point"),
        "big.log": (b"NODE 0 0 0 0 0 0\n1 2 1e39\n",
                    "big.log: scan 1's point 1 is \\[1.0, 2.0, inf\\]"),
        "bigpose.log": (b"NODE 1e39 0 0 0 0 0\n", "bigpose.log:1: the NODE pose"),
        "empty.dat": (b"# nothing\n", "empty.dat: no NODE lines and no points"),
        "cut.log.bz2": (bz2.compress(b"NODE 0 0 0 0 0 0\n1 2 3\n" * 100)[:-20],
                        "cut.log.bz2: cannot be decompressed"),
    }
    for name, (data, problem) in cases.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(CaptureError, match=problem):
            OctomapLog(tmp_path / name)
    # a small file that decompresses to more than the bound
    monkeypatch.setattr(octomap_log, "MAX_DECOMPRESSED_BYTES", 1 << 20)
    bomb = tmp_path / "bomb.log.gz"
    bomb.write_bytes(gzip.compress(b"NODE 0 0 0 0 0 0\n" + b"# " + b"x" * (2 << 20) + b"\n"))
    assert bomb.stat().st_size < 5000
    with pytest.raises(CaptureError, match="bomb.log.gz: decompresses to more than"):
        OctomapLog(bomb)
