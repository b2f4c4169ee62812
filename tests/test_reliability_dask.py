"""Distributed runs whose workers die: a run that finishes gives the serial bytes, one that
cannot ends with one line (exit 2), and none hangs (octofuse.distributed's watchdog)."""

import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import OCTOFUSE, ROOT
from octofuse import OccupancyMap
from octofuse.config import MappingConfig
from octofuse.pipeline import build_map

pytest.importorskip("distributed", reason="needs octofuse[distributed]")
from distributed import Client, LocalCluster  # noqa: E402

from octofuse import distributed  # noqa: E402
from octofuse.distributed import ClusterError, _Watchdog  # noqa: E402

EXAMPLES = ROOT / "data" / "examples"


def update_slices(origin) -> list:
    m = OccupancyMap(0.1)
    with m.recording() as sets:
        pts = np.array([[1.0, 0.2, 0.3], [0.5, 1.0, 0.1], [-0.7, 0.4, 0.9]]) + origin
        m.insert_point_cloud(pts, origin)
    return [(keys, log_odds) for keys, log_odds in sets]


def in_a_fresh_process(body: str, timeout: float = 120) -> None:
    """Runs ``body`` (a function of this module) in a new Python: an in-process cluster of
    its own, whatever the test process has done before (a long test process has been seen
    to lose a local cluster's worker before its first task), and a timeout instead of a
    hang."""
    import sys
    here = Path(__file__).resolve().parent
    code = (f"import sys; sys.path.insert(0, {str(here)!r}); "
            f"import test_reliability_dask as t; t.{body}()")
    try:
        r = subprocess.run([sys.executable, "-c", code], cwd=here, capture_output=True,
                           text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{body} did not finish within {timeout} s")
    assert r.returncode == 0, r.stderr[-3000:]


def test_a_map_recomputed_after_a_worker_died_is_the_serial_one():
    in_a_fresh_process("map_recomputed_after_a_worker_died")


def test_the_watchdog_gives_up_on_a_stalled_run_and_on_a_cluster_without_workers():
    in_a_fresh_process("watchdog_gives_up")


def map_recomputed_after_a_worker_died():
    """A reduce used to change its input map in place: Dask kept that input (a future held
    it) and, once the worker with the next map died, rebuilt the next map from it, applying
    the same slices twice."""
    config = MappingConfig(resolution=0.1)
    parts = [update_slices(np.array(o, float)) for o in ((0, 0, 0), (0.3, 0, 0), (0, 0.3, 0))]
    expected = distributed.reduce_group(None, config, *parts).to_bytes("ot")
    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=":0",
                      silence_logs=50) as cluster, Client(cluster) as client:
        client.wait_for_workers(2, timeout=60)
        a, b = sorted(client.nthreads())
        s0 = client.submit(distributed.reduce_group, None, config, parts[0], workers=[b],
                           pure=False)
        s1 = client.submit(distributed.reduce_group, s0, config, parts[1], workers=[b],
                           pure=False)
        s2 = client.submit(distributed.reduce_group, s1, config, parts[2], workers=[a],
                           allow_other_workers=True, pure=False)
        s2.result(timeout=60)
        del s1  # released: rebuilt from s0 when needed again
        time.sleep(0.3)
        os.kill(client.run(os.getpid, workers=[a])[a], signal.SIGKILL)
        assert s2.result(timeout=30).to_bytes("ot") == expected
        assert s0.result(timeout=60).to_bytes("ot") == distributed.reduce_group(
            None, config, parts[0]).to_bytes("ot")


def watchdog_gives_up():
    with LocalCluster(n_workers=1, threads_per_worker=1, dashboard_address=":0",
                      silence_logs=50) as cluster, Client(cluster) as client:
        client.wait_for_workers(1, timeout=60)
        stuck = client.submit(time.sleep, 30, pure=False)
        start = time.monotonic()
        with pytest.raises(ClusterError, match=r"^the Dask cluster made no progress: no task "
                                               r"finished for 1.5 s; rerun"):
            _Watchdog(client, stall_timeout=1.5).wait([stuck])
        assert time.monotonic() - start < 4
        cluster.scale(0)  # its workers gone for good
        start = time.monotonic()
        with pytest.raises(ClusterError, match=r"^the Dask cluster lost workers: none left; "
                                               r"rerun or use more memory$"):
            _Watchdog(client, stall_timeout=60).wait([client.submit(sum, [1, 2])])
        assert time.monotonic() - start < 15


def workers_of(pid: int) -> list:
    """The worker processes a local cluster's nannies started (children of ``pid``)."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            cmdline = Path(f"/proc/{entry}/cmdline").read_bytes()
        except OSError:
            continue
        if int(stat.rsplit(")", 1)[1].split()[1]) == pid and b"spawn_main" in cmdline:
            found.append(int(entry))
    return found


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    """80 depth frames (the Kinect example moved along a path) and their serial map."""
    from octofuse.io.npz import load_npz, save_npz
    from octofuse.poses import planar_pose

    frames = load_npz(EXAMPLES / "kinect_sequence.npz")
    moved = [type(f)(f.depth, f.camera, planar_pose(0.02 * i, 0.01 * (i % 7), 0.03 * i) @ f.pose,
                     float(i)) for i, f in ((i, frames[i % len(frames)]) for i in range(80))]
    path = tmp_path_factory.mktemp("seq") / "seq.npz"
    save_npz(path, moved)
    serial = build_map(MappingConfig(resolution=0.05, inputs=[str(path)])).map.to_bytes("bt")
    return path, serial


def convert_killing_workers(sequence, out: Path, kills: int, period: float):
    """convert --scheduler local:2 --progress, killing its workers (SIGKILL, every
    ``period`` s, at most ``kills`` times) once the first frames are done; (exit code, the
    lines of stderr but the progress report, kills done)."""
    import threading

    path, _ = sequence
    p = subprocess.Popen([*OCTOFUSE, "convert", str(path), "-o", str(out), "--scheduler",
                          "local:2", "--batch", "1", "--progress"], stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE)
    said = []
    reader = threading.Thread(target=lambda: said.extend(iter(lambda: p.stderr.read(1), b"")),
                              daemon=True)
    reader.start()
    while p.poll() is None and b"\r" not in said:  # no frame done yet
        time.sleep(0.02)
    done = 0
    while p.poll() is None and done < kills:
        for worker in workers_of(p.pid):
            os.kill(worker, signal.SIGKILL)
        done += 1
        time.sleep(period)
    try:
        p.wait(timeout=90)  # no hang: well within the watchdog's bounds
    except subprocess.TimeoutExpired:
        p.kill()
        pytest.fail(f"convert hung after {done} kills")
    reader.join(10)
    p.stderr.close()
    text = b"".join(said).decode()
    # (the progress report and the inputs' note lines, what read them, left out)
    lines = [line for line in text.split("\n")
             if line and not line.startswith(("\r", "octofuse: note:"))]
    return p.returncode, lines, done


def test_a_run_whose_workers_die_a_few_times_gives_the_serial_bytes(tmp_path, sequence):
    out = tmp_path / "dist.bt"
    code, err, kills = convert_killing_workers(sequence, out, kills=2, period=1.5)
    assert (code, err) == (0, []) and kills == 2
    assert out.read_bytes() == sequence[1]


def test_a_run_whose_workers_keep_dying_ends_in_one_line(tmp_path, sequence):
    out = tmp_path / "dist.bt"
    code, err, kills = convert_killing_workers(sequence, out, kills=100, period=0.7)
    if code == 0:  # it got through: then with the serial bytes
        assert err == [] and out.read_bytes() == sequence[1]
        return
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith("octofuse: error: the Dask cluster lost workers: ")
    assert err[0].endswith("; rerun or use more memory")
    assert not out.exists()
