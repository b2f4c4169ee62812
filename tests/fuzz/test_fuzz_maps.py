"""Fuzzing OccupancyMap.from_bytes / load: mutated .bt and .ot files load as a valid tree
(which then works) or raise MapFileError; nothing crashes, hangs or allocates without bound."""

from hypothesis import given
from hypothesis import strategies as st

from fuzz_common import WORK, exercise_map, fuzz_settings, mutated, run_target, seed_trees
from octofuse import MapFileError, OccupancyMap

HEADERS = [b"# Octomap OcTree binary file\n", b"# Octomap OcTree file\n"]
LINES = [b"id OcTree\n", b"id ColorOcTree\n", b"id OcTreeStamped\n", b"size 9\n", b"size 18446744073709551615\n",
         b"size -1\n", b"res 0.1\n", b"res 1e30\n", b"res 1e-30\n", b"res nan\n", b"res 1e9\n",
         b"res 1e-9\n", b"data\n", b"# comment\n", b"\xff\xfe\n", b"res\n", b"size\n"]


@st.composite
def tree_files(draw):
    kind = draw(st.sampled_from(["bt", "ot", "color_ot", "stamped_ot", "built"]))
    if kind != "built":
        return draw(mutated(seed_trees()[kind]))
    # a header built from lines, then a node stream of random bytes
    head = draw(st.sampled_from(HEADERS)) + b"".join(draw(st.lists(st.sampled_from(LINES),
                                                                    max_size=6)))
    return head + b"data\n" + draw(st.binary(max_size=64))


@fuzz_settings
@given(data=tree_files())
def test_from_bytes(data, capfd):
    def call():
        m = OccupancyMap.from_bytes(data)
        exercise_map(m)

    run_target("from_bytes", data, call, (MapFileError,))
    assert capfd.readouterr() == ("", "")  # no OctoMap messages


@fuzz_settings
@given(tree_files(), st.sampled_from(["bt", "ot"]))
def test_load(data, suffix):
    path = WORK / f"fuzz.{suffix}"
    path.write_bytes(data)

    def call():
        try:
            exercise_map(OccupancyMap.load(path))
        except MapFileError as e:
            assert str(path) in str(e)
            raise

    run_target("load", data, call, (MapFileError,))
