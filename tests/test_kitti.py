"""KITTI Velodyne scans: a single .bin, and an odometry sequence (camera-0 poses moved to
the velodyne by calib.txt's Tr) read into the same tree as the same scans inserted through
the API with the composed poses; hostile files refused in one line."""

import numpy as np
import pytest

from octofuse import OccupancyMap
from octofuse.captures import CaptureError
from octofuse.cli import main
from octofuse.datasets import detect, open_input
from octofuse.poses import as_pose, euler_pose

# KITTI odometry sequence 00's Tr (velodyne -> camera 0), as its calib.txt gives it
TR = np.array([
    [4.276802385584e-04, -9.999672484946e-01, -8.084491683471e-03, -1.198459927713e-02],
    [-7.210626507497e-03, 8.081198471645e-03, -9.999413164504e-01, -5.403984729748e-02],
    [9.999738645903e-01, 4.859485810390e-04, -7.206933692422e-03, -2.921968648686e-01],
    [0, 0, 0, 1]])
CALIB = ("P0: 7.188560000000e+02 0 6.071928000000e+02 0 0 7.188560000000e+02 "
         "1.852157000000e+02 0 0 0 1 0\n"
         "Tr: " + " ".join(f"{v:.12e}" for v in TR[:3].ravel()) + "\n")
RES = 0.2


def corridor(seed=0, n=2500):
    """World points (z up) of a corridor's floor and walls, 40 m long, 8 m wide."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-5, 35, n)
    side = rng.integers(0, 3, n)
    y = np.where(side == 0, rng.uniform(-4, 4, n), np.where(side == 1, -4.0, 4.0))
    z = np.where(side == 0, 0.0, rng.uniform(0, 3, n))
    return np.stack([x, y, z], -1)


def velodyne_poses():
    """World-from-velodyne poses of three scans driving down the corridor."""
    return [euler_pose(2.0 * i, 0.1 * i, 1.73, 0.01, -0.02 * i, 0.05 * i) for i in range(3)]


def scan_bytes(world, pose, seed=0):
    """The world points seen from ``pose`` as a KITTI scan: float32 x y z reflectance."""
    inv = np.linalg.inv(pose)
    local = world @ inv[:3, :3].T + inv[:3, 3]
    refl = np.random.default_rng(seed).uniform(0, 1, len(local))
    return np.column_stack([local, refl]).astype("<f4").tobytes()


def write_sequence(root, poses_at="root", calib=True, times=True):
    """A KITTI odometry layout: root/sequences/00/{velodyne/*.bin, calib.txt, times.txt} and
    the camera-0 poses (P = Tr V Tr⁻¹, as the devkit's poses are) at root/poses/00.txt, or
    inside the sequence (``poses_at="sequence"``), or nowhere (None)."""
    seq = root / "sequences" / "00"
    (seq / "velodyne").mkdir(parents=True)
    world = corridor()
    lines = []
    for i, v in enumerate(velodyne_poses()):
        (seq / "velodyne" / f"{i:06d}.bin").write_bytes(scan_bytes(world, v, seed=i))
        camera = TR @ v @ np.linalg.inv(TR)
        lines.append(" ".join(f"{x:.6e}" for x in camera[:3].ravel()))  # KITTI's 7 digits
    if calib:
        (seq / "calib.txt").write_text(CALIB)
    if times:
        (seq / "times.txt").write_text("0.000000e+00\n1.036594e-01\n2.073194e-01\n")
    if poses_at == "root":
        (root / "poses").mkdir()
        (root / "poses" / "00.txt").write_text("\n".join(lines) + "\n")
    elif poses_at == "sequence":
        (seq / "poses.txt").write_text("\n".join(lines) + "\n")
    return seq


def api_tree(seq, pose_file):
    """The same scans through the API: poses composed here, inv(Tr) · P · Tr, each matrix
    by octofuse.poses' rule; points moved into the world and inserted from the sensor."""
    rows = np.loadtxt(pose_file).reshape(-1, 3, 4)
    tr_line = next(l for l in (seq / "calib.txt").read_text().splitlines() if l.startswith("Tr:"))
    tr = as_pose(np.vstack([np.array(tr_line.split()[1:], float).reshape(3, 4), [0, 0, 0, 1]]))
    m = OccupancyMap(RES)
    for i, row in enumerate(rows):
        camera = as_pose(np.vstack([row, [0, 0, 0, 1]]))
        pose = as_pose(np.linalg.inv(tr) @ camera @ tr)
        scan = np.fromfile(seq / "velodyne" / f"{i:06d}.bin", "<f4").reshape(-1, 4)[:, :3]
        world = scan.astype(np.float64) @ pose[:3, :3].T + pose[:3, 3]
        m.insert_point_cloud(world, pose[:3, 3])
    return m.to_bytes("bt")


def convert(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    assert code == 0, err
    return err


def test_a_single_scan_converts_with_no_option(tmp_path, capsys):
    world = corridor(1)
    scan = tmp_path / "000042.bin"
    scan.write_bytes(scan_bytes(world, velodyne_poses()[0]))
    assert detect(scan).name == "kitti"
    err = convert(capsys, "convert", scan, "-o", tmp_path / "m.bt", "-r", RES)
    assert "one scan in the sensor's frame (the sensor at the origin)" in err
    assert "Velodyne HDL-64E scans: rays capped at the HDL-64E's max range, 120 m" in err
    points = np.frombuffer(scan.read_bytes(), "<f4").reshape(-1, 4)[:, :3]
    m = OccupancyMap(RES)
    m.insert_point_cloud(points.astype(np.float64), (0, 0, 0), max_range=120.0)
    assert (tmp_path / "m.bt").read_bytes() == m.to_bytes("bt")


def test_rays_are_capped_at_the_hdl_64e_max_range(tmp_path, capsys):
    # returns at 150 m and 60 m along +x and +y: the first ray is cut at the preset's 120 m
    # (it clears up to there and marks nothing), the second is a hit; --max-range caps both
    scan = tmp_path / "000000.bin"
    scan.write_bytes(np.array([[150.0, 0, 0, 0.5], [0, 60.0, 0, 0.5]], "<f4").tobytes())
    (cloud,) = list(open_input(scan))
    assert cloud.max_range == 120.0
    convert(capsys, "convert", scan, "-o", tmp_path / "m.bt", "-r", 1.0)
    m = OccupancyMap.load(tmp_path / "m.bt")
    assert m.classify([(118.5, 0, 0), (120.5, 0, 0), (150.5, 0, 0), (0, 60.5, 0)]).tolist() == \
        [0, -1, -1, 1]
    api = OccupancyMap(1.0)
    api.insert_point_cloud([(150.0, 0, 0), (0, 60.0, 0)], (0, 0, 0), max_range=120.0)
    assert m.to_bytes("bt") == api.to_bytes("bt")
    convert(capsys, "convert", scan, "-o", tmp_path / "m50.bt", "-r", 1.0, "--max-range", 50)
    m50 = OccupancyMap.load(tmp_path / "m50.bt")
    assert m50.classify([(48.5, 0, 0), (50.5, 0, 0), (0, 48.5, 0), (0, 60.5, 0)]).tolist() == \
        [0, -1, 0, -1]


def test_odometry_sequence_equals_the_api_with_the_composed_poses(tmp_path, capsys):
    seq = write_sequence(tmp_path)
    reference = api_tree(seq, tmp_path / "poses" / "00.txt")
    # the dataset root, sequences/, the sequence and its velodyne/ folder: the same tree
    for i, given in enumerate((tmp_path, tmp_path / "sequences", seq, seq / "velodyne")):
        assert detect(given).name == "kitti"
        err = convert(capsys, "convert", given, "-o", tmp_path / f"m{i}.bt", "-r", RES)
        assert "poses from poses/00.txt (camera 0), moved to the velodyne by calib.txt's Tr" in err
        assert (tmp_path / f"m{i}.bt").read_bytes() == reference
    scans = open_input(seq)
    assert len(scans) == 3
    # the composition recovers the velodyne's own poses (to the poses' 7 digits)
    assert np.allclose(scans.poses, velodyne_poses(), atol=2e-5)
    clouds = list(scans)
    assert [c.timestamp for c in clouds] == [0.0, 0.1036594, 0.2073194]
    assert np.allclose([c.origin for c in clouds], [v[:3, 3] for v in velodyne_poses()], atol=2e-5)
    # a floor point seen from every scan lands at the same place in the world
    floor = [c.points[np.argmin(np.linalg.norm(c.points - [10, 0, 0], axis=1))] for c in clouds]
    assert np.ptp(np.array(floor)[:, 2]) < 1e-4


def test_semantic_kitti_poses_inside_the_sequence(tmp_path, capsys):
    seq = write_sequence(tmp_path, poses_at="sequence")
    err = convert(capsys, "convert", seq, "-o", tmp_path / "m.bt", "-r", RES)
    assert "poses from sequences/00/poses.txt (camera 0)" in err
    assert (tmp_path / "m.bt").read_bytes() == api_tree(seq, seq / "poses.txt")


def test_scans_without_poses_are_at_the_identity(tmp_path, capsys):
    seq = write_sequence(tmp_path, poses_at=None, calib=False, times=False)
    scans = open_input(tmp_path)
    assert scans.notes[0] == ("no poses (poses.txt, or poses/00.txt at the dataset root): every "
                              "scan at the identity pose")
    assert all(np.array_equal(c.origin, [0, 0, 0]) and c.timestamp is None for c in scans)
    first = next(iter(scans)).points
    assert np.array_equal(first, np.frombuffer((seq / "velodyne" / "000000.bin").read_bytes(),
                                               "<f4").reshape(-1, 4)[:, :3])


@pytest.mark.parametrize("break_it, words", [
    (lambda seq: (seq / "calib.txt").unlink(), "no calib.txt: 00.txt's camera-0 poses need"),
    (lambda seq: (seq / "calib.txt").write_text("P0: 1 2 3\n"), "no 'Tr:' line"),
    (lambda seq: (seq / "calib.txt").write_text("Tr: 1 0 0 0 0 1 0 0 0 0 1\n"),
     "calib.txt:1: Tr must be 12 finite numbers"),
    (lambda seq: (seq.parents[1] / "poses" / "00.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n"),
     "00.txt: 1 poses for the scans 000000.bin..000002.bin"),
    (lambda seq: (seq.parents[1] / "poses" / "00.txt").write_text(
        "1 0 0 0 0 1 0 0 0 0 1 0\n\n2 0 0 0 0 2 0 0 0 0 2 0\n1 0 0 0 0 1 0 0 0 0 1 0\n"),
     "00.txt:3: pose is not rigid"),
    (lambda seq: (seq.parents[1] / "poses" / "00.txt").write_text("1 0 0 0 nan\n"),
     "00.txt:1: expected 12 finite numbers, got '1 0 0 0 nan'"),
    (lambda seq: (seq / "times.txt").write_text("0\nx\n"), "times.txt:2: expected 1 finite"),
    (lambda seq: (seq / "velodyne" / "000001.bin").write_bytes(bytes(20)),
     "000001.bin: not a KITTI velodyne scan: 20 bytes is not a positive multiple of 16"),
    (lambda seq: (seq / "velodyne" / "000001.bin").write_bytes(b""), "0 bytes is not"),
])
def test_bad_sequences_give_one_error_naming_the_file(tmp_path, capsys, break_it, words):
    seq = write_sequence(tmp_path)
    break_it(seq)
    with pytest.raises(CaptureError, match=words.replace("(", r"\(").replace(".", r"\.")):
        list(open_input(tmp_path))
    assert main(["convert", str(tmp_path), "-o", str(tmp_path / "m.bt")]) == 2
    out, err = capsys.readouterr()
    assert len(err.splitlines()) == 1 and err.startswith("octofuse: error: ") and words in err
    assert not (tmp_path / "m.bt").exists()


def test_a_root_with_several_sequences_asks_for_one(tmp_path):
    write_sequence(tmp_path)
    other = tmp_path / "sequences" / "01" / "velodyne"
    other.mkdir(parents=True)
    (other / "000000.bin").write_bytes(bytes(16))
    with pytest.raises(CaptureError, match="holds 2 KITTI sequences \\(00, 01\\), each in its own "
                                           "world frame: give one"):
        open_input(tmp_path)
    assert len(open_input(other.parent)) == 1


def test_a_truncated_scan_on_the_command_line(tmp_path, capsys):
    scan = tmp_path / "000000.bin"
    scan.write_bytes(bytes(16 * 5 + 7))
    assert main(["convert", str(scan), "-o", str(tmp_path / "m.bt")]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"octofuse: error: {scan}: not a KITTI velodyne scan: 87 bytes is not a positive "
        "multiple of 16 (float32 x y z reflectance)"]
