"""The exact trace (a dense key set; eight rays per AVX-512 vector, four per AVX2 one) gives
native OctoMap's bytes on the rays that stress computeRayKeys' arithmetic: axis-parallel rays,
rays through voxel corners (tMax ties), ends and origins on voxel borders, rays a voxel long,
rays near the key range's edge, long rays; on 1 to 3 threads, and with the narrower traces
(OCTOFUSE_TRACE=avx2, =scalar)."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import room_cloud
from octofuse import OccupancyMap

ROOT = Path(__file__).resolve().parents[1]


def _axis_and_diagonal_rays(res, origin, length):
    """Rays along the axes, the face diagonals and the space diagonals (ties of tMax), to
    lengths that end on voxel borders and between them."""
    dirs = []
    for d in np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1])).T.reshape(-1, 3):
        if np.any(d):
            dirs.append(d / np.linalg.norm(d))
    dirs = np.array(dirs)
    lengths = np.concatenate([np.arange(1, 40) * res * 0.5, [length]])
    return (np.asarray(origin) + dirs[:, None, :] * lengths[None, :, None]).reshape(-1, 3)


def _frames(res):
    rng = np.random.default_rng(5)
    corner = np.array([0.0, 0.0, 1.0])  # an origin on a voxel corner: every axis ties
    frames = [
        (_axis_and_diagonal_rays(res, corner, 3.0), corner),
        (_axis_and_diagonal_rays(res, corner + res / 2, 3.0), corner + res / 2),  # a centre
        # ends on a grid of voxel borders, an origin on a border in x only
        (np.round(room_cloud(4000, seed=2) / res) * res, np.array([0.0, 0.013, 1.017])),
        # rays within one voxel and a voxel or two long
        (rng.uniform(-1.5, 1.5, (3000, 3)) * res + [0.3, 0.2, 1.1], np.array([0.3, 0.2, 1.1])),
        # long rays (10-30 m) from an off-grid origin
        (rng.normal(size=(2000, 3)) * 10 + [0.11, -0.07, 1.3], np.array([0.11, -0.07, 1.3])),
        (room_cloud(20000, seed=9, origin=(0.4, -0.3, 1.2)), np.array([0.4, -0.3, 1.2])),
    ]
    return frames


@pytest.mark.parametrize("resolution", [0.05, 0.1, 0.37])
@pytest.mark.parametrize("threads", [1, 2, 3])
def test_stress_rays_match_native_bytes(native_reference, resolution, threads):
    frames = _frames(resolution)
    bt, _ = native_reference(frames, resolution)
    m = OccupancyMap(resolution, threads=threads)
    for points, origin in frames:
        m.insert_point_cloud(points, origin)
    assert m.to_bytes("bt") == bt


def test_rays_at_the_key_range_edge_match_native_bytes(native_reference):
    # at 0.01 m the key range ends at +-327.68 m: rays from near the edge to it, along and
    # across the axes (a step past the last key wraps around in OctoMap's 16-bit keys)
    res = 0.01
    edge = 327.68
    rng = np.random.default_rng(3)
    origin = np.array([edge - 0.5, edge - 0.4, -edge + 0.3])
    ends = origin + rng.uniform(-0.6, 0.6, (3000, 3))
    ends = ends[(np.abs(ends) < edge - 1e-4).all(axis=1)]
    axis = origin + np.array([[0.4999, 0, 0], [0, 0.3999, 0], [0, 0, -0.2999], [0.49, 0.39, -0.29]])
    frames = [(np.vstack([ends, axis]), origin)]
    bt, _ = native_reference(frames, res)
    m = OccupancyMap(res, threads=2)
    m.insert_point_cloud(frames[0][0], origin)
    assert m.to_bytes("bt") == bt


def test_a_sparse_cloud_and_a_dense_one_agree_with_native(native_reference):
    # a handful of very long rays (the hash-set trace) then a frame (the dense one), one tree
    rng = np.random.default_rng(8)
    sparse = rng.normal(size=(20, 3)) * 150
    frames = [(sparse, np.zeros(3)), (room_cloud(10000, seed=4), np.array([0.0, 0.0, 1.0]))]
    bt, _ = native_reference(frames, 0.1)
    m = OccupancyMap(0.1, threads=2)
    for points, origin in frames:
        m.insert_point_cloud(points, origin)
    assert m.to_bytes("bt") == bt


@pytest.mark.parametrize("trace", ["scalar", "avx2"])
def test_narrower_traces_give_native_bytes(native_reference, trace):
    # the traces of CPUs without AVX-512 (avx2) and without AVX2 (scalar), each run in a
    # fresh process with the switch set (the default trace is the widest the CPU has)
    script = (
        "import sys\n"
        f"sys.path.insert(0, {str(ROOT / 'tests')!r})\n"
        "from test_dense_trace import _frames\n"
        "from octofuse import OccupancyMap\n"
        "m = OccupancyMap(0.1, threads=2)\n"
        "for points, origin in _frames(0.1):\n"
        "    m.insert_point_cloud(points, origin)\n"
        "sys.stdout.buffer.write(m.to_bytes('bt'))\n")
    env = dict(os.environ, OCTOFUSE_TRACE=trace)
    scalar = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                            check=True, timeout=120).stdout
    bt, _ = native_reference(_frames(0.1), 0.1)
    assert scalar == bt


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(res=st.sampled_from([0.05, 0.1, 0.25, 1.0 / 3.0]),
       quantum=st.sampled_from([0.0, 0.25, 0.5, 1.0]),
       origin=st.tuples(*[st.integers(-40, 40)] * 3),
       seed=st.integers(0, 2**32 - 1), n=st.integers(1, 3000), threads=st.integers(1, 3))
def test_random_clouds_match_native_bytes(native_reference, res, quantum, origin, seed, n,
                                          threads):
    # ends (and the origin) on a grid of a quarter, half or whole voxel (ties and borders
    # everywhere) or anywhere; rays from a voxel to several metres
    rng = np.random.default_rng(seed)
    o = np.array(origin, dtype=float) * res / 4
    pts = o + rng.normal(size=(n, 3)) * rng.choice([res, 1.0, 4.0])
    if quantum:
        pts = np.round(pts / (res * quantum)) * (res * quantum)
    bt, _ = native_reference([(pts, o)], res)
    m = OccupancyMap(res, threads=threads)
    m.insert_point_cloud(pts, o)
    assert m.to_bytes("bt") == bt
