"""Fuzzing the numeric entry points: any numbers (huge, tiny, NaN, inf, denormal) into the
constructor, every insert and every query give a result or a ValueError naming the
argument, never a crash, a hang, a garbage tree or output on stderr."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from fuzz_common import INTERESTING, fuzz_settings, numbers, run_target
from octofuse import OccupancyMap


def vec(draw, n=3):
    return [draw(numbers()) for _ in range(n)]


def pose(draw):
    p = np.eye(4)
    if draw(st.booleans()):
        p[:3, 3] = vec(draw)
    if draw(st.integers(0, 3)) == 0:
        p[draw(st.integers(0, 2)), draw(st.integers(0, 3))] = draw(numbers())
    return p


@fuzz_settings
@given(data=st.data())
def test_numeric_entry_points(data, capfd):
    draw = data.draw
    resolution = draw(st.one_of(st.sampled_from(INTERESTING + [1e-9, 1e9, 2e-9, 5e8]),
                                st.floats(1e-9, 1e9)))
    threads = draw(st.sampled_from([0, 1, 2, 3, 1000, 2**31]))
    call_name = draw(st.sampled_from(["cloud", "block cloud", "scan", "depth", "queries"]))
    blob = repr((resolution, threads, call_name)).encode()  # the rest: hypothesis's report

    def call():
        m = OccupancyMap(resolution, threads=threads)
        scale = m.resolution
        if call_name == "cloud":
            pts = np.array([vec(draw) for _ in range(draw(st.integers(0, 4)))] +
                           [[1000 * scale, 5 * scale, -3 * scale]]).reshape(-1, 3)
            origin = draw(st.sampled_from([[0.0, 0.0, 0.0], vec(draw)]))
            max_range = draw(st.one_of(st.none(), numbers()))
            with np.errstate(all="ignore"):  # float32 points: the caller's own rounding
                pts = pts.astype(draw(st.sampled_from([np.float64, np.float32])))
            m.insert_point_cloud(pts, origin, max_range=max_range, discretize=draw(st.booleans()))
        elif call_name == "block cloud":
            # clouds of whole blocks of 64 points (the colour points' and discretize's vector
            # passes) drawn from a few vectors: NaN, inf, huge and border values among
            # ordinary ones, neighbours often equal, in colour and plain maps
            pool = np.array([vec(draw) for _ in range(draw(st.integers(1, 6)))] +
                            [[2.5 * scale, -1.5 * scale, 0.5 * scale]])
            rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
            n = draw(st.integers(64, 200))
            pts = pool[rng.integers(0, len(pool), n)]
            with np.errstate(all="ignore"):
                pts = pts.astype(draw(st.sampled_from([np.float64, np.float32])))
            color = draw(st.booleans())
            m = OccupancyMap(resolution, threads=threads, color=color)
            m.insert_point_cloud(pts, (0.0, 0.0, 0.0), discretize=draw(st.booleans()),
                                 colors=rng.integers(0, 256, (n, 3)).astype(np.uint8)
                                 if color else None)
        elif call_name == "scan":
            ranges = np.array(vec(draw, draw(st.integers(1, 6))))
            m.insert_scan(ranges, draw(numbers()), draw(numbers()), pose=pose(draw),
                          min_range=draw(numbers()), max_range=draw(numbers()))
        elif call_name == "depth":
            depth = np.array(vec(draw, 6)).reshape(2, 3)
            m.insert_depth_image(depth, draw(numbers()), draw(numbers()), draw(numbers()),
                                 draw(numbers()), pose=pose(draw), min_range=draw(numbers()),
                                 max_range=draw(numbers()),
                                 method=draw(st.sampled_from(["exact", "projective"])))
        else:
            m.insert_point_cloud([[3 * scale, 0.0, 0.0]], (0.0, 0.0, 0.0))
            pts = np.array([vec(draw) for _ in range(3)])
            m.classify(pts)
            m.occupancy(pts)
            m.update_voxels(pts, draw(numbers()))
            m.cast_ray(vec(draw), pts, max_range=draw(st.one_of(st.none(), numbers())),
                       ignore_unknown=draw(st.booleans()))
            m.leaves("free", expand=True, max_voxels=10_000)
        m.stats
        OccupancyMap.from_bytes(m.to_bytes("bt"))

    run_target("numbers", blob, call, (ValueError,))
    assert capfd.readouterr() == ("", "")  # no OctoMap messages
