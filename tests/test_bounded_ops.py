"""Operations on whole maps are bounded by the tree's nodes, not its finest voxels: a pruned
leaf near the root stands for up to 2^45 voxels, and a 51-byte .bt can hold eight of them.
Merge, compare, crop, coarsen, clear_box, unknown space, frontiers and distance maps work on
pruned leaves (giving the trees OctoMap's per-voxel calls give: checked against those calls
and against brute force on small maps); what still grows with the voxels (voxels returned one
by one, nodes made by cutting leaves at a box's faces) is counted first and refused with the
count. Each call on a huge tree runs in a child process under a time and a memory limit."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest

from conftest import OCTOFUSE
from forked import run_forked
from octofuse import MapFileError, OccupancyMap
from octofuse.map import DEFAULT_MAX_NODES, DEFAULT_MAX_VOXELS

RES = 0.1
HEADER = b"# Octomap OcTree binary file\nsize %d\nres 0.1\ndata\n"
#: a root whose 8 children are free leaves of 2^45 finest voxels each (the whole key range)
WHOLE_RANGE_BT = HEADER % 9 + bytes([0x55, 0x55])
#: the root's child 0 alone (x, y, z < 0): a free leaf next to 7 unknown octants
ONE_OCTANT_BT = HEADER % 2 + bytes([0x01, 0x00])
#: the same octant occupied
OCCUPIED_OCTANT_BT = HEADER % 2 + bytes([0x02, 0x00])
EDGE = 32768 * RES  # the key range is [-EDGE, EDGE) on each axis
KEY_RANGE = ((-EDGE,) * 3, (EDGE - RES / 2,) * 3)
VOXELS = 8 ** 16  # finest voxels of the key range


def bounded(call, seconds=10.0):
    return run_forked(call, seconds=seconds, memory_mb=1024)


def test_the_whole_range_tree_loads_and_every_operation_is_immediate():
    m = OccupancyMap.from_bytes(WHOLE_RANGE_BT)
    assert len(WHOLE_RANGE_BT) == 51 and m.stats.leaves == 8 and m.voxel_counts()["free"] == VOXELS
    assert bounded(lambda: len(m.frontiers())) == 0  # every face against a leaf or the border
    assert bounded(lambda: len(m.frontiers(box=((-1, -1, -1), (1, 1, 1))))) == 0
    assert bounded(lambda: len(m.unknown_voxels(*KEY_RANGE))) == 0
    assert bounded(lambda: m.crop(*KEY_RANGE).to_bytes("bt")) == m.to_bytes("bt")
    assert bounded(lambda: m.coarsen(0.2).voxel_counts()) == {"occupied": 0, "free": VOXELS // 8}

    def compare():
        c = m.compare(m)
        return c.both, c.only_first, c.only_second, c.agree, c.kld

    assert bounded(compare) == (VOXELS, 0, 0, VOXELS, 0.0)
    for mode in ("add", "max"):
        def merge():
            merged = m.copy()
            r = merged.merge(m, mode)
            return r.voxels, r.added, merged.to_bytes("ot")

        # free leaves at clamp_min stay so (add: OctoMap's early abort; max: not larger)
        assert bounded(merge) == (VOXELS, 0, m.to_bytes("ot"))
    assert bounded(lambda: len(m.speckles())) == 0
    assert bounded(lambda: len(m.leaves_in_box(*KEY_RANGE)[0])) == 8
    assert len(bounded(lambda: m.to_bytes("bt"))) < 200


def test_merging_a_whole_range_tree_into_an_empty_map_sets_pruned_nodes():
    m = OccupancyMap.from_bytes(WHOLE_RANGE_BT)

    def merge_into_empty():
        e = OccupancyMap(RES)
        r = e.merge(m)
        return r.voxels, r.added, e.to_bytes("bt"), e.leaves()

    voxels, added, bt, leaves = bounded(merge_into_empty)
    assert voxels == added == VOXELS
    # the root keeps its eight equal children, as OctoMap's prune() keeps them: a .bt holds
    # no root without children (it would read back as an occupied key range)
    assert bt == m.to_bytes("bt")
    for ours, theirs in zip(leaves, m.leaves()):
        np.testing.assert_array_equal(ours, theirs)
    assert OccupancyMap.from_bytes(bt).voxel_counts() == {"occupied": 0, "free": VOXELS}


def test_frontiers_and_unknown_space_of_a_huge_leaf_are_counted_first():
    m = OccupancyMap.from_bytes(ONE_OCTANT_BT)
    # three faces of 2^30 voxels each face unknown octants (the other three: the border)
    with pytest.raises(ValueError, match=r"about 3\.22e\+09 frontier voxels, more than the "
                                         r"limit of 1e\+07 \(max_voxels\)"):
        bounded(m.frontiers)
    box = ((-0.55,) * 3, (0.45,) * 3)  # keys -6..4 on each axis; the leaf holds -6..-1
    f = bounded(lambda: m.frontiers(box=box))
    keys = {tuple(k) for k in np.floor(f / RES).astype(int).tolist()}
    assert len(f) == len(keys) == 6 ** 3 - 5 ** 3 and all(-1 in k for k in keys)
    assert np.all(m.classify(f) == 0)
    u = bounded(lambda: m.unknown_voxels(*box))
    assert len(u) == 11 ** 3 - 6 ** 3 and np.all(m.classify(u) == -1)
    assert len(bounded(lambda: m.unknown_voxels(*KEY_RANGE, depth=1))) == 7
    with pytest.raises(ValueError, match=r"2\.46e\+14 unknown cells at depth 16"):
        bounded(lambda: m.unknown_voxels(*KEY_RANGE))
    assert len(bounded(lambda: m.unknown_voxels(*KEY_RANGE, depth=3))) == 8 ** 3 - 8 ** 2


def test_a_box_cutting_huge_leaves_is_refused_with_the_count_and_the_way_out():
    m = OccupancyMap.from_bytes(WHOLE_RANGE_BT)
    box = ((-100.05,) * 3, (100.05,) * 3)
    for call in (lambda: m.crop(*box), lambda: m.copy().clear_box(*box)):
        with pytest.raises(ValueError, match=r"cut pruned leaves into 6\.42e\+07 nodes, more "
                                             r"than the limit of 1e\+07 \(max_nodes\)"):
            bounded(call)
    small = ((-1.05,) * 3, (1.05,) * 3)  # 22 voxels across, keys -11..10
    c = bounded(lambda: m.crop(*small))
    assert c.voxel_counts() == {"occupied": 0, "free": 22 ** 3}
    cleared = m.copy()
    assert bounded(lambda: cleared.clear_box(*small)) == 22 ** 3


def _split_nodes(box_keys, leaf_first, leaf_size):
    """Brute force: the nodes cutting one leaf at the box's faces makes (8 per split)."""
    lo, hi = box_keys
    first, size = np.array(leaf_first), leaf_size
    if np.all(first >= lo) and np.all(first + size - 1 <= hi):
        return 0
    if np.any(first > hi) or np.any(first + size - 1 < lo):
        return 0
    half = size // 2
    return 8 + sum(_split_nodes(box_keys, first + half * np.array([i & 1, i >> 1 & 1, i >> 2]),
                                half) for i in range(8))


def test_max_nodes_is_the_exact_count_of_the_nodes_a_cut_makes():
    m = OccupancyMap(RES)
    g = (np.arange(16) + 0.5) * RES  # one pruned free leaf of 16^3 voxels, keys 0..15
    m.set_voxels(np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3), -1.0)
    assert m.stats.leaves == 1
    box = ((0.35, -1.0, 0.55), (1.05, 0.95, 2.0))  # keys 3..10, -10..9, 5..20
    expected = _split_nodes((np.array([3, -10, 5]), np.array([10, 9, 20])), (0, 0, 0), 16)
    assert expected == 8 * (1 + 8 + 23 + 75)  # by hand: the cubes of 16, 8, 4, 2 voxels cut
    for op in ("crop", "clear_box"):
        call = getattr(m.copy(), op)
        with pytest.raises(ValueError, match=f"into {expected} nodes"):
            call(*box, max_nodes=expected - 1)
        call(*box, max_nodes=expected)
    assert m.crop(*box).voxel_counts()["free"] == 8 * 10 * 11


def test_distance_maps_of_a_huge_occupied_leaf_visit_only_the_box():
    from octofuse import _core

    if not _core.HAS_DISTANCE:
        pytest.skip("octofuse was built without libdynamicedt3d")
    m = OccupancyMap.from_bytes(OCCUPIED_OCTANT_BT)
    box = ((-0.55,) * 3, (0.45,) * 3)
    d = bounded(lambda: m.distances([[-0.25, -0.25, -0.25], [0.25, 0.25, 0.25]], box,
                                    max_distance=1.0))
    np.testing.assert_allclose(d, [0.0, np.sqrt(3) * 0.3], rtol=1e-5)
    with pytest.raises(ValueError, match=r"the box holds 1\.76e\+07 voxels .* max_voxels"):
        m.distances([[0, 0, 0]], ((-13, -13, -13), (12.9, 12.9, 12.9)))


def test_maps_recording_every_voxel_refuse_huge_merges_and_clears_with_the_count():
    m = OccupancyMap.from_bytes(WHOLE_RANGE_BT)
    for attribute in ("change_detection", "update_tracking"):
        target = OccupancyMap(RES)
        setattr(target, attribute, True)
        with pytest.raises(ValueError, match=r"holds 2\.81e\+14 finest voxels, more than the "
                                             r"limit of 1e\+07 \(max_voxels\)"):
            bounded(lambda: target.merge(m) and None)
        recording = m.copy()
        setattr(recording, attribute, True)
        with pytest.raises(ValueError, match=r"holds 1\.76e\+07 known finest voxels"):
            recording.clear_box((-13, -13, -13), (12.9, 12.9, 12.9))
        assert recording.clear_box((-0.15,) * 3, (0.05,) * 3) == 27


def test_decay_of_a_huge_stamped_leaf_sets_the_plain_tree_on_pruned_leaves():
    # a stamped .ot whose root is one occupied leaf (the whole key range): stamps read as 0
    data = (b"# Octomap OcTree file\nid OcTreeStamped\nsize 1\nres 0.1\ndata\n"
            + np.float32(3.0).tobytes() + b"\x00")
    m = OccupancyMap.from_bytes(data)
    assert m.stamped and m.leaf_count("occupied", expand=True) == VOXELS

    def decay():
        return m.decay(0, now=1), m.log_odds([[0.0, 0.0, 0.0], [-3000.0, 5.0, 3000.0]])

    n, lo = bounded(decay)
    assert n == 1
    np.testing.assert_allclose(lo, 3.0 + np.log(0.4 / 0.6), rtol=1e-6)  # one miss


# ---- the same trees as OctoMap's per-voxel calls, on maps with pruned leaves ----------------
def random_map(rng, kind=None, span=24, cubes=6, singles=20):
    """Pruned cubes of 1..16 voxels and single voxels, with values that sometimes repeat
    (so merged and cleared parts prune again) and reach the clamping bounds."""
    m = OccupancyMap(RES, color=kind == "color", stamped=kind == "stamped")
    if kind == "stamped":
        m.time = 7
    values = [-2.0, -1.0, -0.4, 0.0, 0.4, 0.85, 2.0, 3.5, 1.5]
    for _ in range(cubes):
        size = int(rng.choice([1, 2, 4, 8, 16]))
        first = rng.integers(-span // size, span // size, 3) * size
        g = (np.arange(size) + 0.5) * RES
        cube = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3) + first * RES
        m.set_voxels(cube, float(rng.choice(values)))
    m.update_voxels((rng.integers(-span, span, (singles, 3)) + 0.5) * RES,
                    rng.choice(values, singles))
    return m


def per_voxel(m):
    """A copy that takes OctoMap's per-voxel path (recording updates needs every voxel)."""
    c = m.copy()
    c.update_tracking = True
    return c


def voxels_of(m):
    c, _, lo = m.leaves(expand=True)
    return dict(zip(map(tuple, np.floor(c / RES).astype(int).tolist()), lo.tolist()))


@pytest.mark.parametrize("kind", [None, "color", "stamped"])
def test_merge_and_clear_box_give_the_per_voxel_trees(kind):
    rng = np.random.default_rng(1)
    for _ in range(8):
        a, b = random_map(rng, kind), random_map(rng)
        for mode in ("add", "max"):
            pruned, reference = a.copy(), per_voxel(a)
            r, r_ref = pruned.merge(b, mode), reference.merge(b, mode)
            assert (r.voxels, r.added) == (r_ref.voxels, r_ref.added)
            assert pruned.to_bytes("ot") == reference.to_bytes("ot")
        pruned, reference = a.copy(), per_voxel(a)
        pruned.merge(pruned)
        reference.merge(reference)
        assert pruned.to_bytes("ot") == reference.to_bytes("ot")
        lo = rng.uniform(-2.4, 2.0, 3)
        hi = lo + rng.uniform(0, 1.5, 3)
        pruned, reference = a.copy(), per_voxel(a)
        assert pruned.clear_box(lo, hi) == reference.clear_box(lo, hi)
        assert pruned.to_bytes("ot") == reference.to_bytes("ot")


def test_decay_gives_the_per_voxel_plain_tree():
    rng = np.random.default_rng(4)
    for _ in range(6):
        m = random_map(rng, "stamped").copy()  # stamps read back as 0
        pruned, reference = m.copy(), per_voxel(m)
        assert pruned.decay(0, now=1) == reference.decay(0, now=1)
        assert pruned.to_bytes("bt") == reference.to_bytes("bt")  # the plain tree
        for ours, theirs in zip(pruned.leaves(), reference.leaves()):
            np.testing.assert_array_equal(ours, theirs)


def test_merge_crop_and_clear_box_of_pruned_maps_match_native_octomap(native_ops, tmp_path):
    rng = np.random.default_rng(2)
    box = ((-1.05, -0.75, -0.55), (0.85, 1.25, 0.45))
    for i in range(3):
        a, b = random_map(rng), random_map(rng)
        a.save(tmp_path / "a.ot")
        b.save(tmp_path / "b.ot")
        for mode in ("add", "max"):
            merged = a.copy()
            merged.merge(b, mode)
            native_ops("merge", tmp_path / "a.ot", tmp_path / "b.ot", mode, tmp_path / "n.ot")
            assert merged.to_bytes("ot") == (tmp_path / "n.ot").read_bytes()
        native_ops("crop", tmp_path / "a.ot", *box[0], *box[1], tmp_path / "n.ot")
        assert a.crop(*box).to_bytes("ot") == (tmp_path / "n.ot").read_bytes()
        native_ops("clearbox", tmp_path / "a.ot", *box[0], *box[1], tmp_path / "n.ot")
        a.clear_box(*box)
        assert a.to_bytes("ot") == (tmp_path / "n.ot").read_bytes()


def test_compare_frontiers_unknown_space_and_coarsen_match_brute_force():
    rng = np.random.default_rng(3)
    for _ in range(6):
        a, b = random_map(rng), random_map(rng)
        va, vb = voxels_of(a), voxels_of(b)
        c = a.compare(b)
        both = va.keys() & vb.keys()
        assert (c.both, c.only_first, c.only_second) == (len(both), len(va.keys() - vb.keys()),
                                                         len(vb.keys() - va.keys()))
        assert c.agree == sum((va[k] >= 0) == (vb[k] >= 0) for k in both)
        pa = {k: 1 / (1 + np.exp(-np.float64(v))) for k, v in va.items()}
        pb = {k: 1 / (1 + np.exp(-np.float64(v))) for k, v in vb.items()}
        kld = sum(pa[k] * np.log(pa[k] / pb[k]) + (1 - pa[k]) * np.log((1 - pa[k]) / (1 - pb[k]))
                  for k in both)
        assert c.kld == pytest.approx(kld, rel=1e-6, abs=1e-9)
        # frontiers: free voxels with an unknown face neighbour
        steps = [np.eye(3, dtype=int)[i] * d for i in range(3) for d in (-1, 1)]
        frontier = {k for k, v in va.items() if v < 0
                    and any(tuple(np.add(k, s)) not in va for s in steps)}
        f = a.frontiers()
        keys = list(map(tuple, np.floor(f / RES).astype(int).tolist()))
        assert len(keys) == len(set(keys)) and set(keys) == frontier
        # unknown space at three depths: every cell of the box without a node
        lo = rng.uniform(-2.4, 2.0, 3)
        hi = lo + rng.uniform(0, 1.5, 3)
        for depth in (16, 15, 14):
            cell = RES * 2 ** (16 - depth)
            u = a.unknown_voxels(lo, hi, depth=depth)
            found = list(map(tuple, np.floor(u / cell).astype(int).tolist()))
            axes = [np.arange(np.floor(lo[i] / cell), np.floor(hi[i] / cell) + 1) for i in range(3)]
            cells = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
            unknown = np.isnan(a.log_odds_at_depth((cells + 0.5) * cell, depth))
            assert len(found) == len(set(found))
            assert set(found) == set(map(tuple, cells[unknown].astype(int).tolist()))
        # coarsen: each node at the cut depth set voxel by voxel into a coarse map
        centres, sizes, values = a.leaves_at_depth(14)
        reference = OccupancyMap(4 * RES)
        for centre, size, value in zip(centres, sizes, values):
            n = int(round(size / (4 * RES)))
            g = (np.arange(n) + 0.5) * 4 * RES
            grid = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
            reference.set_voxels(grid + (centre - size / 2), value)
        assert a.coarsen(4 * RES).to_bytes("ot") == reference.to_bytes("ot")


# ---- arguments ------------------------------------------------------------------------------
def test_resolution_must_be_a_number_not_text_or_a_bool():
    for bad in ("0.1", True, b"1", None, [0.1]):
        with pytest.raises(TypeError, match="resolution must be a number of metres, got"):
            OccupancyMap(bad)
    assert OccupancyMap(np.float32(0.25)).resolution == 0.25 and OccupancyMap(2).resolution == 2


def test_from_bytes_takes_bytes_like_data_and_load_takes_paths(tmp_path):
    data = OccupancyMap.from_bytes(WHOLE_RANGE_BT).to_bytes("bt")
    for like in (bytearray(data), memoryview(data), np.frombuffer(data, np.uint8)):
        assert OccupancyMap.from_bytes(like).to_bytes("bt") == data
    with pytest.raises(TypeError, match=r"got str \(to read a file: OccupancyMap.load\(path\)\)"):
        OccupancyMap.from_bytes("abc")
    with pytest.raises(TypeError, match="bytes-like\\), got int"):
        OccupancyMap.from_bytes(10 ** 12)  # not a buffer of 10^12 zero bytes
    with pytest.raises(TypeError, match=r"path must be a str or os.PathLike, got bytes "
                                        r"\(the bytes of a map: OccupancyMap.from_bytes\)"):
        OccupancyMap.load(b"path")
    with pytest.raises(TypeError, match="path must be a str or os.PathLike, got NoneType"):
        OccupancyMap.load(None)
    (tmp_path / "m.bt").write_bytes(data)
    assert OccupancyMap.load(str(tmp_path / "m.bt")).to_bytes("bt") == data
    with pytest.raises(MapFileError):
        OccupancyMap.from_bytes(b"abc")


def test_non_finite_log_odds_are_refused_naming_the_value():
    m = OccupancyMap(RES)
    for call in (m.update_voxels, m.set_voxels):
        with pytest.raises(ValueError, match="log_odds must be finite, got nan at index 1"):
            call([[0.05, 0.05, 0.05], [0.15, 0.05, 0.05]], [1.0, np.nan])
        with pytest.raises(ValueError, match="log_odds must be finite, got -inf"):
            call([[0.05, 0.05, 0.05]], -np.inf)
    assert len(m) == 0  # nothing updated


def test_a_box_outside_the_key_range_names_the_corner_and_the_range():
    m = OccupancyMap(RES)
    with pytest.raises(ValueError, match=r"box max \(1000000, 1, 1\) lies outside the map's key "
                                         r"range: coordinates must lie in \[-3276\.8, 3276\.8\) m "
                                         r"at resolution 0\.1 m"):
        m.crop((0, 0, 0), (1e6, 1, 1))
    with pytest.raises(ValueError, match=r"box min \(-3276\.9, 0, 0\) lies outside"):
        m.frontiers(box=((-3276.9, 0, 0), (1, 1, 1)))
    with pytest.raises(ValueError, match="max_nodes must be >= 0, got -1"):
        m.crop((0, 0, 0), (1, 1, 1), max_nodes=-1)
    assert DEFAULT_MAX_NODES == DEFAULT_MAX_VOXELS == 10 ** 7


# ---- the commands ---------------------------------------------------------------------------
def octofuse(*args, seconds=60):
    return subprocess.run(OCTOFUSE + [str(a) for a in args], capture_output=True, text=True,
                          timeout=seconds)


def test_commands_on_huge_leaves_finish_or_refuse_in_one_line(tmp_path):
    whole, octant = tmp_path / "whole.bt", tmp_path / "octant.bt"
    whole.write_bytes(WHOLE_RANGE_BT)
    octant.write_bytes(ONE_OCTANT_BT)
    p = octofuse("merge", whole, whole, "-o", tmp_path / "m.bt")
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "m.bt").read_bytes() == OccupancyMap.load(whole).to_bytes("bt")
    p = octofuse("merge", tmp_path / "m.bt", whole, octant, "--mode", "max", "-o",
                 tmp_path / "mm.ot")
    assert p.returncode == 0, p.stderr
    p = octofuse("compare", whole, whole, "--json")
    assert p.returncode == 0 and f'"known_in_both": {VOXELS}' in p.stdout
    p = octofuse("frontiers", whole, "-o", tmp_path / "f.ply")
    assert p.returncode == 0 and "0 frontier voxels" in p.stdout
    refusals = [
        (("frontiers", octant, "-o", tmp_path / "x.ply"),
         "octant.bt: the map has about 3.22e+09 frontier voxels, more than the limit of 1e+07 "
         "(--max-voxels)"),
        (("crop", whole, "--min", -100.05, -100.05, -100.05, "--max", 100.05, 100.05, 100.05,
          "-o", tmp_path / "x.bt"), "cut pruned leaves into 6.42e+07 nodes"),
        (("crop", whole, "--clear", "--min", -100.05, -100.05, -100.05, "--max", 1, 1, 1,
          "-o", tmp_path / "x.bt"), "(--max-nodes)"),
        (("crop", whole, "--min", 0, 0, 0, "--max", 4000, 1, 1, "-o", tmp_path / "x.bt"),
         "box max (4000, 1, 1) lies outside the map's key range"),
    ]
    for args, words in refusals:
        p = octofuse(*args)
        assert p.returncode == 2 and p.stderr.startswith("octofuse: error: "), p.stderr
        assert words in p.stderr and p.stderr.count("\n") == 1, p.stderr
    assert not list(tmp_path.glob("x.*")) and not list(tmp_path.glob(".x*"))
    p = octofuse("frontiers", octant, "-o", tmp_path / "f.ply", "--min", -0.55, -0.55, -0.55,
                 "--max", 0.45, 0.45, 0.45)
    assert p.returncode == 0 and f"{6 ** 3 - 5 ** 3} frontier voxels" in p.stdout
