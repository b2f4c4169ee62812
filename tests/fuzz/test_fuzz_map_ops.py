"""Fuzzing the operations on whole maps with loaded (mutated) trees: frontiers, unknown
voxels, crop, clear_box, coarsen, merge (both modes, into a copy and into an empty map),
compare, leaves (expanded), occupied voxels, speckles, distance maps, to_bytes in both formats
— each works, gives the right counts, or refuses with ValueError naming its limit; never a
crash, a hang or an allocation without bound. Random valid .bt trees with leaves near the root
(2^45 voxels each) are the interesting inputs. Every case runs in a forked child under a
time and a memory limit (tests/forked.py), so a hang or a MemoryError is a failure of the
case, kept in the corpus like any other.

``map_ops`` takes plain trees; ``tree_kinds`` takes colour and stamped ``.ot`` files
(``id ColorOcTree`` / ``id OcTreeStamped``) and maps recording their changes."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from forked import run_forked
from fuzz_common import (INTERESTING, exercise_map, fuzz_settings, mutated, run_target,
                         seed_trees)
from octofuse import MapFileError, OccupancyMap, _core
from octofuse.map import MAX_RESOLUTION

LIMIT = 100_000  # max_voxels / max_nodes of the battery: a case stays fast
SECONDS, MEMORY_MB = 10.0, 1024  # per case, in the child

BT = b"# Octomap OcTree binary file\nsize %d\nres %s\ndata\n"
OT_IDS = [b"OcTree", b"ColorOcTree", b"OcTreeStamped"]


@st.composite
def shallow_trees(draw, res=None):
    """A valid .bt (or .ot) tree of a few nodes whose leaves lie near the root: random child
    bits (01 free, 10 occupied, 11 inner) down to a random depth."""
    max_depth = draw(st.integers(1, 16))
    budget = [draw(st.integers(1, 40))]  # inner nodes left

    def node(depth, out, nodes):
        bits = []
        for _ in range(8):
            inner_ok = depth + 1 < max_depth and budget[0] > 0
            b = draw(st.sampled_from([0, 1, 2, 3] if inner_ok else [0, 1, 2]))
            if b == 3:
                budget[0] -= 1
            bits.append(b)
        word = sum(b << (2 * (c % 4)) << (8 * (c // 4)) for c, b in enumerate(bits))
        out += word.to_bytes(2, "little")
        nodes[0] += sum(b != 0 for b in bits)
        for b in bits:
            if b == 3:
                node(depth + 1, out, nodes)

    stream, nodes = bytearray(), [1]
    node(0, stream, nodes)
    res = res or draw(st.sampled_from([b"0.1", b"0.05", b"1", b"1e-9", b"1e9", b"0.3"]))
    data = BT % (nodes[0], res) + bytes(stream)
    if draw(st.booleans()):  # as an .ot: the same tree with log-odds, of any kind
        m = OccupancyMap.from_bytes(data)
        data = m.to_bytes("ot")
        kind = draw(st.sampled_from(OT_IDS))
        data = data.replace(b"id OcTree\n", b"id " + kind + b"\n", 1)
        if kind == b"ColorOcTree":  # a colour after every value: rebuild the stream
            data = _as_color_ot(data)
    return data


def _as_color_ot(data: bytes) -> bytes:
    """An OcTree .ot's node stream with 3 colour bytes after each value."""
    head, stream = data.split(b"data\n", 1)
    out, pos = bytearray(), 0

    def node():
        nonlocal pos
        out.extend(stream[pos:pos + 4])
        out.extend(bytes([pos % 251, 7, 200]))
        children = stream[pos + 4]
        out.append(children)
        pos += 5
        for c in range(8):
            if children >> c & 1:
                node()

    if stream:
        node()
    return head + b"data\n" + bytes(out)


@st.composite
def tree_inputs(draw, kinds):
    source = draw(st.sampled_from(["shallow", "mutated_shallow", "seed", "mixed"]))
    kind = draw(st.sampled_from(kinds))
    if source == "seed":
        return draw(mutated(seed_trees()[kind]))
    tree = draw(shallow_trees(res=b"0.2" if source == "mixed" else None))
    if source == "mixed":  # a real-looking map (0.2 m) with leaves near the root merged in
        m = OccupancyMap.from_bytes(seed_trees()[kind])
        m.merge(OccupancyMap.from_bytes(tree), draw(st.sampled_from(["add", "max"])))
        return m.to_bytes("bt" if kind == "bt" else "ot")
    return draw(mutated(tree, max_ops=3)) if source == "mutated_shallow" else tree


def limited(call):
    """call(), or None if it refused for one of its documented limits."""
    try:
        return call()
    except ValueError as e:
        if "(max_voxels)" in str(e) or "(max_nodes)" in str(e) or "expanding the leaves" in str(e):
            return None
        raise


def map_battery(m: OccupancyMap, box, depth: int) -> None:
    """Every operation on whole maps, with the invariants that must hold."""
    res = m.resolution
    known = m.leaf_count("all", expand=True)
    c = m.compare(m)
    assert (c.both, c.only_first, c.only_second, c.agree, c.kld) == (known, 0, 0, known, 0.0)
    same = m.copy()
    r = same.merge(m, "max")  # nothing is larger than itself: unchanged
    assert r.voxels == known and r.added == 0 and same.to_bytes("ot") == m.to_bytes("ot")
    added = m.copy()
    added.merge(m)
    assert added.leaf_count("all", expand=True) == known
    empty = OccupancyMap(res)
    r = empty.merge(m)
    assert r.voxels == r.added == known
    c = empty.compare(m)
    assert (c.both, c.only_first, c.only_second) == (known, 0, 0)
    back = OccupancyMap.from_bytes(empty.to_bytes("bt"))
    assert back.leaf_count("all", expand=True) == known
    whole = ((-32768 * res,) * 3, (32768 * res * (1 - 1e-9),) * 3)
    assert m.crop(*whole).leaf_count("all", expand=True) == known
    cropped = limited(lambda: m.crop(*box, max_nodes=LIMIT))
    if cropped is not None:
        assert cropped.leaf_count("all", expand=True) <= known
        cropped.to_bytes("bt")
    cleared = m.copy()
    n = limited(lambda: cleared.clear_box(*box, max_nodes=LIMIT))
    if n is not None:
        assert n <= known and cleared.leaf_count("all", expand=True) == known
    for levels in (1, 3, 15):
        if res * 2 ** levels > MAX_RESOLUTION:  # refused: ValueError naming the bounds
            continue
        coarse = m.coarsen(res * 2 ** levels)
        assert coarse.leaf_count("all", expand=True) * 8 ** levels >= known
    f = limited(lambda: m.frontiers(max_voxels=LIMIT))
    if f is not None and len(f):
        assert len(f) <= LIMIT and np.all(m.classify(f[:1000]) == 0)
    f = limited(lambda: m.frontiers(box=box, max_voxels=LIMIT))
    if f is not None:
        assert len(f) <= LIMIT
    u = limited(lambda: m.unknown_voxels(*box, depth=depth, max_voxels=LIMIT))
    if u is not None and len(u):
        assert len(u) <= LIMIT and np.all(np.isnan(m.log_odds_at_depth(u[:1000], depth)))
    leaves = limited(lambda: m.leaves("all", expand=True, max_voxels=LIMIT))
    if leaves is not None:
        assert len(leaves[0]) == known
    limited(lambda: m.occupied_voxels(expand=True, max_voxels=LIMIT))
    s = m.speckles()
    assert np.all(m.classify(s) == 1) if len(s) else True
    if _core.HAS_DISTANCE:
        limited(lambda: m.distances([[0.0, 0.0, 0.0]], box, max_distance=3 * res,
                                    max_voxels=LIMIT))
    ot = m.to_bytes("ot")
    assert OccupancyMap.from_bytes(ot).to_bytes("ot") == ot
    OccupancyMap.from_bytes(m.to_bytes("bt"))


def run_battery(data: bytes, draw_box, depth: int, kinds: bool):
    def battery():
        try:
            m = OccupancyMap.from_bytes(data)
        except MapFileError:
            return "not a tree"
        box = draw_box(m.resolution)
        map_battery(m, box, depth)
        if kinds:
            kind_battery(m, box)
        return "ok"

    return run_forked(battery, seconds=SECONDS, memory_mb=MEMORY_MB)


def kind_battery(m: OccupancyMap, box) -> None:
    """Colour and stamped trees, and maps recording their changes (the per-voxel paths)."""
    exercise_map(m)
    ot = m.to_bytes("ot")
    again = OccupancyMap.from_bytes(ot)
    assert (again.color, again.stamped) == (m.color, m.stamped)
    for mode in ("add", "max"):
        m.copy().merge(again, mode)
    if m.color:
        limited(lambda: m.colored_voxels("all", expand=True, max_voxels=LIMIT))
    recording = m.copy()
    recording.change_detection = True
    limited(lambda: recording.merge(again, max_voxels=LIMIT))
    limited(lambda: recording.clear_box(*box, max_nodes=LIMIT, max_voxels=LIMIT))
    recording.changed_keys(reset=True)
    tracking = m.copy()
    tracking.update_tracking = True
    limited(lambda: tracking.merge(again, "max", max_voxels=LIMIT))


def _seeded_box(seed: int, kind: int):
    """(min, max) boxes for a resolution known only once the tree is loaded: the key range,
    small ones around interesting points, ones at interesting coordinates, random ones (up to
    the key range's size)."""
    def draw_box(res):
        rng = np.random.default_rng(seed)
        edge = 32768 * res
        top = edge * (1 - 1e-9)
        if kind == 0:
            return (-edge,) * 3, (top,) * 3
        if kind == 1:
            c = rng.choice([0.0, -res, res / 2, 3.3, -1000.0 * res], 3)
            half = res * rng.choice([0.5, 3, 17.5, 100])
            return tuple(np.clip(c - half, -edge, top)), tuple(np.clip(c + half, -edge, top))
        if kind == 2:
            c = rng.choice(INTERESTING[:12], 3) * res
            c = np.clip(np.nan_to_num(c, posinf=top, neginf=-edge), -edge, top)
            return tuple(c), tuple(np.clip(c + res * rng.integers(0, 40, 3), -edge, top))
        lo = rng.uniform(-edge, top, 3)
        size = rng.choice([0.0, res, 10 * res, edge / 7, edge], 3)
        return tuple(lo), tuple(np.minimum(lo + size, top))

    return draw_box


@fuzz_settings
@given(data=tree_inputs(["bt", "ot"]), depth=st.sampled_from([0, 1, 8, 15, 16]),
       box_seed=st.integers(0, 2 ** 32), box_kind=st.integers(0, 3))
def test_map_ops(data, depth, box_seed, box_kind):
    run_target("map_ops", data,
               lambda: run_battery(data, _seeded_box(box_seed, box_kind), depth, False), ())


@fuzz_settings
@given(data=tree_inputs(["color_ot", "stamped_ot"]), depth=st.sampled_from([0, 16]),
       box_seed=st.integers(0, 2 ** 32), box_kind=st.integers(0, 3))
def test_tree_kinds(data, depth, box_seed, box_kind):
    run_target("tree_kinds", data,
               lambda: run_battery(data, _seeded_box(box_seed, box_kind), depth, True), ())
