"""Fuzzing the readers of OctoMap's scan files: mutated binary scan graphs (.graph) and text
logs (plain, bzip2, gzip) are read completely (and their clouds insert into a map) or raise
CaptureError naming the file; never another exception, a warning, a crash, a hang or an
allocation their size does not justify."""

import bz2
import gzip

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from fuzz_common import TEXT_NUMBERS, WORK, fuzz_settings, mutated
from octofuse.datasets import OctomapGraph, OctomapLog
from octofuse.datasets.octomap_graph import POSE, write_scan_graph
from test_fuzz_captures import check


def graph_seeds() -> list[bytes]:
    rng = np.random.default_rng(0)
    s = np.sqrt(0.5)
    one = write_scan_graph(WORK / "seed.graph", [
        (rng.normal(size=(6, 3)), (0.5, 0, 0.25), (s, 0, 0, s)),
        (rng.normal(size=(0, 3)), (0, 0, 0), (1, 0, 0, 0)),
        (rng.normal(size=(4, 3)) * 3, (-1, 2, 0), (0.5, 0.5, 0.5, 0.5))]).read_bytes()
    # with an edge, as log2graph writes one between consecutive nodes
    edge = np.zeros(1, POSE)
    edge["vtag"], edge["t"], edge["qtag"], edge["q"] = 3, (1, 0, 0), 4, (1, 0, 0, 0)
    edged = (one[:-4] + np.uint32(1).tobytes() + np.uint32(0).tobytes()
             + np.uint32(1).tobytes() + edge.tobytes() + np.float64(1.0).tobytes())
    return [one, edged]


GRAPH_SEEDS = graph_seeds()


@fuzz_settings
@given(st.sampled_from(GRAPH_SEEDS).flatmap(mutated))
def test_octomap_graph(data):
    path = WORK / "fuzz.graph"
    path.write_bytes(data)
    check("octomap_graph", path, data, OctomapGraph)


LOG_LINES = ["NODE 0 0 0 0 0 0", "NODE 1.5 -2 0.25 0.1 -1.5707963 3.14159", "1 2 3",
             "-0.5 0.25 4e-3", "1 2 3 17 extra", " 4 5 6", "# comment", "", "\t7 8 9\r"]


@st.composite
def octomap_logs(draw):
    lines = []
    for _ in range(draw(st.integers(1, 8))):
        words = draw(st.sampled_from(LOG_LINES)).split(" ")
        for _ in range(draw(st.integers(0, 2))):
            words[draw(st.integers(0, len(words) - 1))] = draw(st.sampled_from(TEXT_NUMBERS))
        lines.append(" ".join(words))
    text = ("\n".join(lines) + draw(st.sampled_from(["\n", ""]))).encode("utf-8",
                                                                         "surrogateescape")
    packing = draw(st.sampled_from(["plain", "bz2", "gz"]))
    if packing == "bz2":
        text = bz2.compress(text)
    elif packing == "gz":
        text = gzip.compress(text, mtime=0)
    return draw(mutated(text, max_ops=2))


class LineByLineLog(OctomapLog):
    """The reader without its fast path for blocks of point lines."""

    def _point_block(self, block, line_no):
        return False


def read_both_ways(path):
    """The log read as usual; read line by line, it must give the same scans and notes."""
    log = OctomapLog(path)
    slow = LineByLineLog(path)
    assert log.notes == slow.notes
    for (p, t, q), (p2, t2, q2) in zip(log.scans(), slow.scans(), strict=True):
        assert p.tobytes() == p2.tobytes() and t.tobytes() == t2.tobytes()
        assert q.tobytes() == q2.tobytes()
    return log


@fuzz_settings
@given(octomap_logs())
def test_octomap_log(data):
    path = WORK / "fuzz_scans.log"
    path.write_bytes(data)
    check("octomap_log", path, data, read_both_ways)
