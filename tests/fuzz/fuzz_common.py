"""What the fuzz targets share: the budget, seed inputs, mutations, and the rule that an
input either works or raises one of the documented error types.

Every target runs in the normal test run with a small fixed budget (``FUZZ_EXAMPLES``,
default 60 examples, derandomised so a run is reproducible) and in ``scripts/fuzz.sh``
with a large one. With ``OCTOFUSE_FUZZ_CORPUS`` set, each input is written to
``CORPUS/last-TARGET.bin`` before it runs (a crash leaves it there for fuzz.sh to keep) and
inputs that raise anything else than the allowed errors go to ``CORPUS/failures/``.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import traceback
from functools import lru_cache
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

EXAMPLES_DIR = Path(__file__).resolve().parents[2] / "data" / "examples"
CORPUS = os.environ.get("OCTOFUSE_FUZZ_CORPUS")
FUZZ_EXAMPLES = int(os.environ.get("OCTOFUSE_FUZZ_EXAMPLES", "60"))
LONG_RUN = "OCTOFUSE_FUZZ_EXAMPLES" in os.environ

# long runs: an example slower than 20 s is reported (a hang is ended by fuzz.sh's timeout)
fuzz_settings = settings(
    max_examples=FUZZ_EXAMPLES, deadline=20_000 if LONG_RUN else None,
    derandomize=not LONG_RUN, database=None, suppress_health_check=list(HealthCheck),
    print_blob=True)

WORK = Path(tempfile.mkdtemp(prefix="octofuse-fuzz-"))

# numbers that break arithmetic: overflow, underflow, rounding, signs, NaN
INTERESTING = [0.0, -0.0, 1.0, -1.0, 0.5, 1e-45, -1e-45, 1e-320, 1.18e-38, 3.4e38, 1.8e19,
               1e19, 1e-22, 1e30, -1e30, 1e300, -1e300, 1.8e308, float("inf"), float("-inf"),
               float("nan"), 32768.0, -32768.0, 65536.0, 3276.8, -3276.8, 2.0**31, -2.0**31,
               2.0**63, 1e-9, 1e9, 1e-10, 1e10, 0.1, 0.05, 4.0, 1000.0]
TEXT_NUMBERS = ["0", "-0", "1", "-1", "inf", "-inf", "nan", "1e308", "-1e308", "1e400",
                "1e-400", "4294967296", "-2147483649", "99999999999999999999", "0x10", "1_0",
                "", "a", "\xff", "1e", "--1", "3.4e38", "1e-45", "65536", "-32768"]


def numbers():
    return st.one_of(st.sampled_from(INTERESTING), st.floats(allow_nan=True, allow_infinity=True),
                     st.floats(-1e4, 1e4))


@st.composite
def mutated(draw, seed: bytes, max_ops: int = 6):
    """``seed`` with a few random edits: byte flips, cuts, repeats, inserted junk, text
    numbers swapped for interesting ones."""
    data = bytearray(seed)
    for _ in range(draw(st.integers(0, max_ops))):
        op = draw(st.integers(0, 6))
        n = len(data)
        at = draw(st.integers(0, max(n - 1, 0)))
        if op == 0 and n:  # flip bits
            data[at] ^= draw(st.integers(1, 255))
        elif op == 1:  # truncate
            del data[at:]
        elif op == 2 and n:  # delete a run
            del data[at:at + draw(st.integers(1, 64))]
        elif op == 3:  # insert junk
            data[at:at] = draw(st.binary(min_size=1, max_size=16))
        elif op == 4 and n:  # repeat a run
            run = data[at:at + draw(st.integers(1, 64))]
            data[at:at] = run * draw(st.integers(1, 4))
        elif op == 5:  # a text number somewhere
            data[at:at] = draw(st.sampled_from(TEXT_NUMBERS)).encode("utf-8", "surrogateescape")
        elif op == 6 and n:  # overwrite a little-endian number
            width = draw(st.sampled_from([1, 2, 4, 8]))
            value = draw(st.integers(0, 2 ** (8 * width) - 1))
            data[at:at + width] = value.to_bytes(width, "little")
    return bytes(data)


_RUN = {}


def count(target: str) -> None:
    """Counts the examples run; every 100th count goes to ``CORPUS/count-TARGET.txt``, so
    a run ended by fuzz.sh's time limit still says how many examples it ran."""
    if CORPUS:
        n = _RUN[target] = _RUN.get(target, 0) + 1
        if n % 100 == 0:
            (Path(CORPUS) / f"count-{target}.txt").write_text(f"{n}\n")


def record(target: str, data: bytes) -> None:
    """Keeps the input about to run (fuzz.sh saves it if the process dies)."""
    if CORPUS:
        Path(CORPUS).mkdir(parents=True, exist_ok=True)
        (Path(CORPUS) / f"last-{target}.bin").write_bytes(data)
        count(target)


def failure(target: str, data: bytes) -> None:
    """Keeps an input that raised an unexpected exception, with the traceback."""
    if CORPUS:
        folder = Path(CORPUS) / "failures"
        folder.mkdir(parents=True, exist_ok=True)
        name = f"{target}-{hashlib.sha1(data).hexdigest()[:12]}"
        (folder / f"{name}.bin").write_bytes(data)
        (folder / f"{name}.txt").write_text(traceback.format_exc())


def run_target(target: str, data: bytes, call, allowed: tuple):
    """Runs ``call()``; an exception outside ``allowed`` (a traceback for a user) fails the
    example and, in long runs, is kept in the corpus."""
    record(target, data)
    try:
        return call()
    except allowed:
        return None
    except Exception:  # not BaseException: hypothesis stops examples with its own
        failure(target, data)
        raise


@lru_cache(maxsize=None)
def seed_trees() -> dict:
    """Small .bt and .ot files of a real-looking map."""
    from octofuse import OccupancyMap

    m = OccupancyMap(0.2)
    rng = np.random.default_rng(0)
    d = rng.normal(size=(300, 3))
    points = d / np.linalg.norm(d, axis=1, keepdims=True) * 2.0
    m.insert_point_cloud(points, (0, 0, 0))
    colored = OccupancyMap(0.2, color=True)  # a ColorOcTree .ot: a colour after every value
    colored.insert_point_cloud(points, (0, 0, 0),
                               colors=rng.integers(0, 256, (300, 3)).astype(np.uint8))
    stamped = OccupancyMap(0.2, stamped=True)
    stamped.insert_point_cloud(points, (0, 0, 0))
    return {"bt": m.to_bytes("bt"), "ot": m.to_bytes("ot"), "color_ot": colored.to_bytes("ot"),
            "stamped_ot": stamped.to_bytes("ot")}


def exercise_map(m) -> None:
    """What users do with a map they loaded: every call must work or raise ValueError."""
    st_ = m.stats
    assert st_.nodes == len(m)
    m.to_bytes("bt")
    m.to_bytes("ot")
    m.classify([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]])
    try:
        m.leaves("all", expand=True, max_voxels=200_000)
    except ValueError:
        pass
    m.cast_ray([0.0, 0.0, 0.0], [[1.0, 0.0, 0.0]], max_range=10.0)
    m.insert_point_cloud([[1.0, 1.0, 1.0], [3e3, 0.0, 0.0]], (0.0, 0.0, 0.0), max_range=50.0)
    if m.color:
        m.colors([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]])
        m.colored_voxels("all")
    if m.stamped:
        m.stamps([[0.0, 0.0, 0.0]])
        m.decay(0, now=1)
