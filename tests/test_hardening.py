"""Issue 13's reproducers for the core and the map: each gives a clean error or the right
result, never a crash, a hang, a garbage tree or output on stderr."""

import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from conftest import room_cloud
from octofuse import KINECT_V1, URG_04LX, MapFileError, OccupancyMap
from octofuse.map import MAX_RESOLUTION, MAX_THREADS, MIN_RESOLUTION

ROOT_WITH_8_FREE_LEAVES = (b"# Octomap OcTree binary file\nid OcTree\nsize 9\nres 0.1\ndata\n"
                           b"\x55\x55")


def bt_with_resolution(res: str) -> bytes:
    return ROOT_WITH_8_FREE_LEAVES.replace(b"res 0.1", b"res " + res.encode())


# -- 1. resolution bounds ---------------------------------------------------------------

@pytest.mark.parametrize("res", [1e20, 1e15, 1e10, 1e-30, 1e-10])
def test_resolution_outside_the_bounds_is_refused(res):
    with pytest.raises(ValueError, match=r"resolution .* is outside \[1e-09, 1e\+09\] m"):
        OccupancyMap(res)


@pytest.mark.parametrize("res", ["1e30", "1e-30", "2e9"])
def test_tree_file_with_a_resolution_outside_the_bounds_is_refused(tmp_path, res):
    with pytest.raises(MapFileError, match="resolution .* is outside"):
        OccupancyMap.from_bytes(bt_with_resolution(res))
    path = tmp_path / "huge.bt"
    path.write_bytes(bt_with_resolution(res))
    with pytest.raises(MapFileError, match="huge.bt: header's resolution"):
        OccupancyMap.load(path)


@pytest.mark.parametrize("res", [MIN_RESOLUTION, MAX_RESOLUTION])
def test_every_insert_works_at_the_bounds(res):
    edge = 32000.5 * res  # inside the key range (2^15 resolutions), mid-voxel
    m = OccupancyMap(res)
    r = m.insert_point_cloud([[edge, 0, 0], [-edge, edge, -edge], [3e20, 0, 0]], (0, 0, 0))
    assert (r.hits, r.dropped) == (2, 1)
    pose = np.eye(4)
    r = m.insert_scan(np.array([100 * res, np.inf, 1e30]), 0.0, 0.1, pose=pose,
                      min_range=res / 10, max_range=200 * res)
    assert (r.hits, r.free_rays, r.dropped) == (1, 2, 0)
    depth = np.full((4, 4), 50 * res)
    for method in ("exact", "projective"):
        r = m.insert_depth_image(depth, 2.0, 2.0, 1.5, 1.5, pose=pose, min_range=res,
                                 max_range=1000 * res, method=method)
        assert r.hits == 16
    assert m.stats.leaves > 0 and m.occupancy([[edge, 0, 0]])[0] > 0.5


def test_a_ray_between_points_a_few_float_steps_apart_is_dropped_not_traced_forever():
    # (-1e-45, 1e-45, 0) from the origin: different voxels, but the ray's length in float
    # is 0: OctoMap's computeRayKeys divides by it and never stops (native OctoMap aborts)
    m = OccupancyMap(0.1)
    r = m.insert_point_cloud(np.array([[-1e-45, 1e-45, 0.0], [1.0, 0, 0]]), (0, 0, 0))
    assert (r.hits, r.dropped) == (1, 1)


def test_points_at_minus_2_15_resolutions_are_inside_the_key_range():
    # -3276.8 is the key range's lower end at 0.1 m; in float it is -3276.80005, outside
    m = OccupancyMap(0.1)
    r = m.insert_point_cloud(np.array([[-3276.8, 0.0, 0.0]]), (0, 0, 0))
    assert (r.hits, r.dropped) == (1, 0)
    assert m.classify([[-3276.75, 0.05, 0.05]]).tolist() == [1]
    assert m.insert_point_cloud(np.array([[3276.8, 0.0, 0.0]]), (0, 0, 0)).dropped == 1


def test_far_query_points_are_unknown():
    m = OccupancyMap(0.1)
    m.insert_point_cloud([[1.0, 0, 0]], (0, 0, 0))
    far = [[1e300, 0, 0], [-1e20, 0, 0], [0, 0, np.inf]]
    assert m.classify(far).tolist() == [-1, -1, -1]
    assert m.update_voxels(far, 1.0) == 0


# -- 2. threads -------------------------------------------------------------------------

def test_threads_are_capped():
    assert OccupancyMap(0.1, threads=100000).threads == MAX_THREADS == 256
    assert OccupancyMap(0.1, threads=2**31).threads == 256
    m = OccupancyMap(0.1, threads=1)
    m.threads = 10**12
    assert m.threads == 256


def test_threads_that_cannot_be_started_leave_the_work_to_the_caller(tmp_path):
    # 1 GiB thread stacks under an address-space limit: only a few of the 256 threads start
    script = textwrap.dedent("""
        import resource, numpy as np
        from octofuse import OccupancyMap
        def vm():
            for line in open('/proc/self/status'):
                if line.startswith('VmSize'):
                    return int(line.split()[1]) * 1024
        pts = np.random.default_rng(0).uniform(-5, 5, (600_000, 3))
        m = OccupancyMap(0.2, threads=100000)
        hard = resource.getrlimit(resource.RLIMIT_AS)[1]
        resource.setrlimit(resource.RLIMIT_AS, (vm() + 7 * 2**29, hard))
        m.insert_point_cloud(pts, (0, 0, 0))
        m.insert_point_cloud(pts, (0, 0, 0), discretize=True)
        resource.setrlimit(resource.RLIMIT_AS, (hard, hard))
        ref = OccupancyMap(0.2, threads=1)
        ref.insert_point_cloud(pts, (0, 0, 0))
        ref.insert_point_cloud(pts, (0, 0, 0), discretize=True)
        print(m.threads, m.to_bytes('ot') == ref.to_bytes('ot'))
    """)
    r = subprocess.run(["bash", "-c", f"ulimit -s 1048576 && exec {sys.executable} -c \"$0\"",
                        script], capture_output=True, text=True, timeout=120)
    assert (r.returncode, r.stdout.strip(), r.stderr) == (0, "256 True", "")


# -- 3. model values that collide with the .bt reader's inner-node mark ------------------

def test_clamps_near_the_bt_readers_inner_node_mark_are_refused(tmp_path):
    m = OccupancyMap(0.1)
    m.insert_point_cloud(room_cloud(3000, seed=1), (0, 0, 1))
    m.save(tmp_path / "room.bt")
    for value in (1 / (1 + math.exp(200)), 1 / (1 + math.exp(100.5)), 1e-300):
        with pytest.raises(ValueError, match="clamp_min = .* has log-odds .* outside"):
            OccupancyMap.load(tmp_path / "room.bt", clamp_min=value)
        with pytest.raises(ValueError, match="clamp_min"):
            OccupancyMap(0.1, clamp_min=value)
    with pytest.raises(ValueError, match="prob_miss"):
        OccupancyMap(0.1, prob_miss=1e-90)
    # the extreme values allowed read the same tree
    extreme = OccupancyMap.load(tmp_path / "room.bt", clamp_min=1 / (1 + math.exp(99)))
    assert extreme.stats.nodes == m.stats.nodes
    assert extreme.stats.free_leaves == OccupancyMap.load(tmp_path / "room.bt").stats.free_leaves


# -- 4. the projective path's cost follows the scene -------------------------------------

def small_camera():
    return KINECT_V1.replace(width=64, height=48, fx=58.0, fy=58.0, cx=31.5, cy=23.5)


def camera_pose():
    pose = np.eye(4)
    pose[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]
    pose[:3, 3] = [0.05, 0.05, 1.05]
    return pose


def test_projective_with_a_far_max_range_gives_what_a_near_one_gives():
    depth = np.full((48, 64), 2.0)
    depth[10:20, 10:30] = 1.2
    results = {}
    for max_range in (10.0, 1000.0, 1e12):
        m = OccupancyMap(0.05)
        r = m.insert_depth_image(depth, camera=small_camera(), pose=camera_pose(),
                                 max_range=max_range, method="projective")
        results[max_range] = (r, m.to_bytes("ot"))
    assert results[10.0] == results[1000.0] == results[1e12]
    exact = OccupancyMap(0.05).insert_depth_image(depth, camera=small_camera(),
                                                  pose=camera_pose(), max_range=1e12)
    free = results[1e12][0].free_voxels
    assert exact.free_voxels > 5000 and abs(free - exact.free_voxels) < 0.03 * exact.free_voxels


def test_projective_with_pixels_without_return_and_a_far_max_range_traces_instead():
    depth = np.full((48, 64), 2.0)
    depth[5, 5] = np.inf  # no return: clears 1000 m
    depth[0, 0] = 0.0
    maps = {}
    for method in ("exact", "projective"):
        m = OccupancyMap(0.05)
        r = m.insert_depth_image(depth, camera=small_camera(), pose=camera_pose(),
                                 max_range=1000.0, method=method)
        maps[method] = (r, m.to_bytes("ot"))
    assert maps["exact"] == maps["projective"]
    assert (maps["exact"][0].free_rays, maps["exact"][0].no_information) == (1, 1)


def test_projective_drops_pixels_outside_the_key_range_like_the_exact_path():
    depth = np.full((48, 64), 2.0)
    depth[:, :8] = 5000.0  # beyond the key range (3276.8 m at 0.1 m)
    results = []
    for method in ("exact", "projective"):
        r = OccupancyMap(0.1).insert_depth_image(depth, camera=small_camera(),
                                                 pose=camera_pose(), max_range=1e6,
                                                 method=method)
        results.append((r.hits, r.free_rays, r.dropped))
    assert results[0] == results[1] == (56 * 48, 0, 8 * 48)


# -- 7. output sizes are estimated before anything is allocated --------------------------

def test_expanding_a_tiny_tree_into_2e14_voxels_is_refused():
    m = OccupancyMap.from_bytes(ROOT_WITH_8_FREE_LEAVES)
    assert m.leaf_count("free", expand=True) == 8 * 8**15
    with pytest.raises(ValueError, match=r"gives 2\.81e\+14 voxels .*limit of 10000000; .*expand=False"):
        m.free_voxels(expand=True)
    assert len(m.free_voxels()[0]) == 8
    small = OccupancyMap(0.1)
    small.set_voxels([[0.05, 0.05, 0.05]], -1.0)
    assert len(small.free_voxels(expand=True, max_voxels=1)[0]) == 1


# -- 8. smaller ones ---------------------------------------------------------------------

def test_cast_ray_normalises_in_double_and_prints_nothing(capfd):
    m = OccupancyMap(0.1)
    m.insert_point_cloud([[2.0, 0.05, 0.05]], (0.05, 0.05, 0.05))
    directions = [[1, 0, 0], [1e30, 0, 0], [1e-30, 0, 0], [3e19, 1e10, 0], [0, 0, 0]]
    hit, end = m.cast_ray([0.05, 0.05, 0.05], directions, max_range=5)
    assert hit.tolist() == [True, True, True, True, False]
    assert np.allclose(end[:4], [[2.05, 0.05, 0.05]] * 4)
    # towards the key range's border through known free space, and through unknown space
    m.insert_point_cloud([[0.05, 0.05, -3276.0]], (0.05, 0.05, 0.05))
    hit, end = m.cast_ray([0.05, 0.05, 0.05], [[0, 0, -1], [0, 1, 0]], ignore_unknown=True)
    assert hit.tolist() == [True, False]
    assert end[1, 1] > 3276  # stopped at the border
    out, err = capfd.readouterr()
    assert (out, err) == ("", "")


def test_insert_scan_beam_count_must_match_the_scanner():
    m = OccupancyMap(0.1)
    with pytest.raises(ValueError, match=r"scan has 10 beams, but scanner 'urg_04lx' has 682"):
        m.insert_scan(np.ones(10), scanner=URG_04LX, pose=np.eye(4))
    assert m.insert_scan(np.ones(682), scanner=URG_04LX, pose=np.eye(4)).hits == 682


def test_save_keeps_the_mode_and_writes_through_a_symlink(tmp_path):
    m = OccupancyMap(0.1)
    m.insert_point_cloud([[1.0, 0, 0]], (0, 0, 0))
    target = tmp_path / "real.bt"
    m.save(target)
    os.chmod(target, 0o600)
    link = tmp_path / "link.bt"
    link.symlink_to(target)
    m.insert_point_cloud([[2.0, 0, 0]], (0, 0, 0))
    m.save(link)
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert target.read_bytes() == m.to_bytes("bt")
    assert oct(target.stat().st_mode & 0o777) == "0o600"


def test_save_removes_temporaries_left_by_killed_saves(tmp_path):
    m = OccupancyMap(0.1)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    stale = tmp_path / f".map.{dead}-abcd1234.tmp.bt"
    stale.write_bytes(b"half")
    alive = tmp_path / f".map.{os.getppid()}-abcd1234.tmp.bt"  # a save still running
    alive.write_bytes(b"half")
    other = tmp_path / ".other.99999999-abcd1234.tmp.bt"
    other.write_bytes(b"not ours")
    m.save(tmp_path / "map.bt")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [alive.name, other.name, "map.bt"])


def test_unreadable_missing_and_special_map_files_are_map_file_errors(tmp_path):
    with pytest.raises(MapFileError, match="nope.bt: no such map file"):
        OccupancyMap.load(tmp_path / "nope.bt")
    with pytest.raises(MapFileError, match="/dev/zero: is not a regular file"):
        OccupancyMap.load("/dev/zero")
    fifo = tmp_path / "pipe.bt"
    os.mkfifo(fifo)
    with pytest.raises(MapFileError, match="pipe.bt: is not a regular file"):
        OccupancyMap.load(fifo)
    locked = tmp_path / "locked.bt"
    OccupancyMap(0.1).save(locked)
    os.chmod(locked, 0)
    if os.access(locked, os.R_OK):
        pytest.skip("running as root: permissions are not enforced")
    with pytest.raises(MapFileError, match="locked.bt: cannot read the map file"):
        OccupancyMap.load(locked)


def test_a_header_that_is_not_utf8_is_reported_with_escapes(tmp_path):
    data = ROOT_WITH_8_FREE_LEAVES.replace(b"id OcTree\n", b"id OcTree\nr\xe9s\xff 0.1\n")
    path = tmp_path / "latin1.bt"
    path.write_bytes(data)
    with pytest.raises(MapFileError, match=r"latin1.bt: unknown header line: 'r\\xe9s\\xff 0.1'"):
        OccupancyMap.load(path)


# -- found by the fuzz targets -----------------------------------------------------------

def test_scan_with_an_infinite_angle_increment_is_refused_without_a_warning():
    m = OccupancyMap(0.1)
    with pytest.raises(ValueError, match="angle_min and angle_increment must be finite"):
        m.insert_scan(np.ones(3), 0.0, np.inf, pose=np.eye(4), min_range=0.1, max_range=4)
    with pytest.raises(ValueError, match="angles must be finite"):
        m.insert_scan(np.ones(3), 0.0, 1e308, pose=np.eye(4), min_range=0.1, max_range=4)


def test_huge_log_odds_updates_are_clamped_without_a_cast_warning():
    m = OccupancyMap(0.1)
    assert m.update_voxels([[0.05, 0.05, 0.05], [1.05, 0, 0]], [3.4e38, 1e300]) == 2
    assert m.set_voxels([[0.05, 0.05, 0.05]], -1e300) == 1
    assert m.log_odds([[0.05, 0.05, 0.05]])[0] == pytest.approx(np.log(0.1192 / 0.8808), 1e-6)
