"""The fast depth-image path (method="projective") against the exact one."""

import numpy as np
import pytest

from conftest import TUM_DIR, needs_tum
from octofuse import KINECT_V1, OccupancyMap
from octofuse.eval import scenes
from octofuse.eval.metrics import grid_of, occupancy_scores
from octofuse.eval.simulator import Simulator, rig_by_name


def agreement(a, b):
    """Share of voxels (finest resolution) with the same state over the union of known ones."""
    ca, _, _ = a.leaves("all", expand=True)
    cb, _, _ = b.leaves("all", expand=True)
    pts = np.unique(np.vstack([ca, cb]).round(6), axis=0)
    return float((a.classify(pts) == b.classify(pts)).mean())


@pytest.fixture(scope="module")
def room_frames():
    room = scenes.bundled("kinect_laser_room")
    sim = Simulator(room, seed=0)
    return room, sim.trajectory(rig_by_name("kinect+urg04lx"), room.trajectories["sweep"])["camera"]


def test_agrees_with_exact_and_keeps_occupied_recall(room_frames):
    room, frames = room_frames
    maps = {}
    for method in ("exact", "projective"):
        m = OccupancyMap(0.05)
        for f in frames:
            f.insert_into(m, method=method)
        maps[method] = m
    # 0.99996 measured (0.9985 when voxels whose centre projected just outside the image were
    # freed by the border pixels' rays without a test)
    assert agreement(maps["exact"], maps["projective"]) >= 0.9999
    gt = scenes.voxelize(room, 0.05)
    recall = {k: occupancy_scores(grid_of(m, gt), gt)["recall"] for k, m in maps.items()}
    assert recall["projective"] >= recall["exact"]


def test_one_frame_marks_exactly_the_exact_paths_occupied_voxels(room_frames):
    _, frames = room_frames
    a, b = OccupancyMap(0.05), OccupancyMap(0.05)
    ra = frames[0].insert_into(a)
    rb = frames[0].insert_into(b, method="projective")
    assert (ra.hits, ra.occupied_voxels) == (rb.hits, rb.occupied_voxels)
    occ_a = {tuple(p) for p in a.occupied_voxels(expand=True)[0].round(6)}
    occ_b = {tuple(p) for p in b.occupied_voxels(expand=True)[0].round(6)}
    assert occ_a == occ_b


def camera_pose():
    pose = np.eye(4)
    pose[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]
    pose[:3, 3] = [0.05, 0.05, 0.05]
    return pose


def test_range_rules_hold():
    depth = np.zeros((48, 64))
    depth[:, :16] = 1.5       # hits
    depth[:, 16:32] = 9.0     # beyond max range: free up to it, no hit
    depth[:, 32:48] = 0.3     # below min range: nothing
    depth[:, 48:] = np.nan    # nothing
    cam = KINECT_V1.replace(width=64, height=48, fx=58.0, fy=58.0, cx=31.5, cy=23.5)
    m = OccupancyMap(0.1)
    r = m.insert_depth_image(depth, camera=cam, pose=camera_pose(), method="projective",
                             max_range=3.0)
    assert (r.hits, r.free_rays, r.no_information) == (16 * 48, 16 * 48, 32 * 48)
    # straight ahead of the "beyond" columns: free up to 3 m, unknown past it
    cols = np.array([[0.05 + d, 0.05 + 0.6, 0.05] for d in (1.0, 2.5, 3.3)])
    assert m.classify(cols).tolist() == [0, 0, -1]
    # the too-close and NaN columns give no information beyond what others cleared
    assert m.classify([[0.05 + 2.0, 0.05 - 1.2, 0.05]]).tolist() == [-1]
    with pytest.raises(ValueError, match="method"):
        m.insert_depth_image(depth, camera=cam, pose=camera_pose(), method="fast")


@needs_tum
@pytest.mark.parametrize("res, measured", [(0.05, 0.9998), (0.1, 0.9985)])
def test_real_tum_frames_agree_with_exact(res, measured):
    # 10 frames: 0.99990 at 0.05 m, 0.99909 at 0.1 m (0.9983 and 0.9928 when voxels just
    # outside the image were freed untested)
    from octofuse.datasets import TumRgbd
    frames = list(TumRgbd(TUM_DIR))[:10]
    a, b = OccupancyMap(res), OccupancyMap(res)
    for f in frames:
        f.insert_into(a)
        f.insert_into(b, method="projective")
    assert agreement(a, b) >= measured


def test_ray_range_mode_agrees_with_exact(room_frames):
    _, frames = room_frames
    maps = {}
    for method in ("exact", "projective"):
        m = OccupancyMap(0.05)
        for f in frames[:3]:
            f.insert_into(m, method=method, range_mode="ray", max_range=2.5)
        maps[method] = m
    # 0.9833 measured: voxels at the max-range cut inside the room are the hard ones
    assert agreement(maps["exact"], maps["projective"]) >= 0.983
    depth_mode = OccupancyMap(0.05)
    for f in frames[:3]:
        f.insert_into(depth_mode, range_mode="depth", max_range=2.5)
    assert agreement(maps["exact"], depth_mode) < 0.8  # 0.78: the conventions differ


@pytest.mark.parametrize("threads", [1, 2])
def test_bricks_skip_no_voxel_that_projects_just_outside_the_image(threads):
    """Voxels ~20 pixels wide whose centres project just left of a 39x23 image: each one's
    window lies around its centre moved onto the image, and a brick of them was skipped by a
    window clamped on one side only (review of the brick change). The exact path's 124 free
    voxels are what the classification gives (191 when a centre up to 0.75 voxel edges
    outside the image was freed by the border pixels' rays without the slab test)."""
    rotation = np.array([0.61772029033565212, 0.36049200763590061, -0.6989042533410964,
                         0.75005004704078915, -0.0030066199682708683, 0.66137424138718659,
                         0.23631878859233277, -0.93275745650571151, -0.272244297444865])
    pose = np.eye(4)
    pose[:3, :3] = rotation.reshape(3, 3)
    pose[:3, 3] = (-0.072020297581763884, -0.023697793475320743, 0.061941981862177073)
    depth = np.full((23, 39), 0.001)
    depth[0:17, 14:17] = 7.21638775
    m = OccupancyMap(0.11852544874937396, threads=threads)
    r = m.insert_depth_image(depth, 2308.31, 2488.48, 4.9733, 37.5497, pose=pose, min_range=0.0,
                             max_range=1e9, depth_scale=1.0, method="projective")
    assert (r.free_voxels, r.occupied_voxels) == (124, 2)
    exact = OccupancyMap(0.11852544874937396)
    exact.insert_depth_image(depth, 2308.31, 2488.48, 4.9733, 37.5497, pose=pose, min_range=0.0,
                             max_range=1e9, depth_scale=1.0)
    assert m.to_bytes("bt") == exact.to_bytes("bt")


def test_the_inner_test_frees_only_voxels_a_ray_crosses():
    # A voxel is freed at once when a pixel within 0.3 voxel edges of its projected centre,
    # per axis, saw beyond it. The window was rounded outwards (a pixel up to 0.5 px farther)
    # and sized by the larger focal length on both axes; both freed voxels that no ray
    # crosses (found in review).
    # One measured pixel, voxels ~9 px wide: its ray runs at x = -0.015 z, beside the voxels
    # centred at x = 0.05, which stay unknown as on the exact path.
    d = np.zeros((11, 11), np.float32)
    d[5, 5] = 5.0
    q = np.array([[0.05, -0.05, z] for z in (3.95, 4.05, 4.45)])
    for method in ("exact", "projective"):
        m = OccupancyMap(0.1, threads=1)
        m.insert_depth_image(d, 20.0, 20.0, 5.3, 5.3, pose=np.eye(4), method=method,
                             min_range=0.05, max_range=10.0)
        assert m.classify(q).tolist() == [-1, -1, -1], method
    # fy twice fx, every 20th column measured: no voxel free that the exact path leaves
    # unknown (128 were), 922 of the exact path's 924 free (the sampled slab test's misses)
    h, w = 120, 160
    d = np.zeros((h, w), np.float32)
    d[:, ::20] = 3.0
    axes = [np.arange(lo, hi, 0.1) + 0.05 for lo, hi in ((-3, 3), (-2, 2), (0, 3.1))]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    states = {}
    for method in ("exact", "projective"):
        m = OccupancyMap(0.1, threads=1)
        m.insert_depth_image(d, 300.0, 600.0, w / 2 - 0.5, h / 2 - 0.5, pose=np.eye(4),
                             method=method, min_range=0.05, max_range=10.0)
        states[method] = m.classify(grid)
    exact, projective = states["exact"], states["projective"]
    assert ((projective == 0) & (exact == -1)).sum() == 0
    assert ((exact == 0).sum(), (projective == 0).sum()) == (924, 922)


def _stress_images():
    """Depth images whose pixels take every branch of the back-projection: NaN, inf, 0,
    negative, below min range, beyond max range (depth and ray ranges), ends beyond the key
    range; float, double and uint16 depths; strides 1 to 3 (rows of 8 pixels and their rest)."""
    from octofuse.sensors import DepthCamera
    rng = np.random.default_rng(11)
    for case in range(12):
        h, w = [(29, 45), (8, 17), (60, 83)][case % 3]
        d = rng.uniform(0.1, 6.0, (h, w))
        m = rng.random((h, w))
        d[m < 0.05] = np.nan
        d[(m > 0.05) & (m < 0.08)] = 0.0
        d[(m > 0.08) & (m < 0.1)] = np.inf
        d[(m > 0.1) & (m < 0.12)] = -1.0
        dtype = [np.float64, np.float32, np.uint16][case % 3]
        scale = 1000.0 if dtype == np.uint16 else 1.0
        img = (np.nan_to_num(d * scale, nan=0, posinf=0, neginf=0).clip(0, 65535).astype(dtype)
               if dtype == np.uint16 else d.astype(dtype))
        cam = DepthCamera(name="t", width=w, height=h, fx=float(rng.uniform(20, 300)),
                          fy=float(rng.uniform(20, 300)), cx=w / 2 - 0.5, cy=h / 2 - 0.5,
                          depth_scale=scale, min_range=0.3, max_range=4.0)
        pose = np.eye(4)
        pose[:3, :3] = np.linalg.qr(rng.normal(size=(3, 3)))[0] * [1, 1, 1]
        if np.linalg.det(pose[:3, :3]) < 0:
            pose[:3, 0] *= -1
        res = [0.05, 0.1][case % 2]
        # every third image: the camera 2.2 m inside the key range's edge, so that measured
        # ends are beyond it and ends cut at max_range (2 m) are not
        edge = case % 3 == 2
        pose[0, 3] = 32768 * res - 2.2 if edge else rng.uniform(-1, 1)
        if edge:  # (looking along +x)
            pose[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]
        yield dict(depth=img, camera=cam, pose=pose, res=res, stride=1 + case % 3,
                   range_mode="ray" if case % 2 else "depth",
                   max_range=2.0 if edge else [4.0, 50.0][case % 2],
                   rgb=rng.integers(0, 256, (h, w, 3), dtype=np.uint8), color=case % 4 == 1)
    # ends on voxel borders: (u - cx) z / fx is a whole number of voxels, exactly, where the
    # operations are the scalar ones (in another order, an end a hair below a border)
    d = 0.75 * rng.integers(1, 6, (16, 40)).astype(float)
    cam = DepthCamera(name="t", width=40, height=16, fx=3.0, fy=3.0, cx=20.0, cy=8.0,
                      depth_scale=1.0, min_range=0.3, max_range=50.0)
    for mode in ("depth", "ray"):
        yield dict(depth=d, camera=cam, pose=np.eye(4), res=0.25, stride=1, range_mode=mode,
                   max_range=50.0, rgb=None, color=False)


def _stress_maps(method):
    out = []
    for c in _stress_images():
        m = OccupancyMap(c["res"], color=c["color"], threads=2)
        r = m.insert_depth_image(c["depth"], camera=c["camera"], pose=c["pose"],
                                 method=method, stride=c["stride"],
                                 range_mode=c["range_mode"], max_range=c["max_range"],
                                 **({"rgb": c["rgb"]} if c["color"] else {}))
        out.append((r.hits, r.free_rays, r.no_information, r.dropped,
                    m.to_bytes("ot" if c["color"] else "bt")))
    return out


@pytest.mark.parametrize("method", ["projective", "exact"])
def test_eight_pixels_at_once_give_the_scalar_maps(method):
    # the back-projection eight pixels per AVX-512 vector (this process, where the CPU has it)
    # against the one-pixel loop (OCTOFUSE_TRACE=scalar, in a fresh process), on both paths
    import os
    import pickle
    import subprocess
    import sys
    from pathlib import Path
    script = ("import pickle, sys\n"
              f"sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
              "from test_projective import _stress_maps\n"
              f"sys.stdout.buffer.write(pickle.dumps(_stress_maps({method!r})))\n")
    env = dict(os.environ, OCTOFUSE_TRACE="scalar")
    scalar = pickle.loads(subprocess.run([sys.executable, "-c", script], env=env,
                                         capture_output=True, check=True, timeout=120).stdout)
    here = _stress_maps(method)
    assert [s[:4] for s in here] == [s[:4] for s in scalar]
    assert sum(s[3] for s in here) > 0 and sum(s[2] for s in here) > 0  # (the branches ran)
    assert all(a[4] == b[4] for a, b in zip(here, scalar))
