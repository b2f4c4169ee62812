"""octofuse's benchmark suite: one command, ratios measured in the same run.

    python bench/run.py [--bindings] [--repeat 3] [--quick]

(a) one synthetic 640x480 Kinect frame (and one URG-04LX scan) into a fresh tree: the room
    at 0.05/0.1/0.2 m and the long-ray hall (rays 5-8 m) at 0.05 m, with and without
    discretize; (a2) the exact path's stage times for each row, on 1 and 2 threads; (a3) each
    row's peak RSS, native's and octofuse's;
(b) a 30-frame synthetic mapping run at 0.05 m (steady state: frames 5..29);
(c) the 37 real TUM fr1/xyz frames in ../shared/data (skipped when absent); (b) and (c) give
    each run's peak RSS and the projective and the discretized (native's discretize=True)
    maps' state agreement with the exact one at 0.05 and 0.1 m;
(d) one frame into a plain, a colour (ColorOcTree, with its RGB image), a stamped
    (OcTreeStamped) map and a plain one with change detection, exact and projective
    (``--kinds`` runs only this part);
(e) one 64-beam LiDAR sweep (HDL-64E and OS1-64 range images of a 100 m x 100 m yard with
    a ground plane, ~130k / 65k points, rays to 50 m) at 0.1 and 0.2 m through the scanner ray
    source, exact and projective, against native insertPointCloud of the same points, with the
    projective map's state agreement with the exact one (``--lidar`` runs only this part).
The last lines print every goal (speed, agreement, memory) with its status, from values
measured in this run; a goal whose part was skipped prints "not measured (why)".
Each through native OctoMap C++ (tests/native/octomap_reference.cpp built at -O3 against
Debian's liboctomap), octofuse exact on 1 and on 2 threads, octofuse's projective depth
path, and, with --bindings, octomap-python and pyoctomap installed into build/bench-venv.
Ratios are times divided by native's (lower is faster); scaling is the 1-thread time over
the 2-thread one. Stage times are InsertResult's: trace (rays' keys into key sets;
projective: the frustum's voxels), partition (key sets merged into the update set, early
aborts, shard buckets), update (the shards' tree updates), compose (the nodes above the
shards), other (the rest: input conversion and checks). Also tree memory and .bt sizes.
Peak RSS: native's is its process's own (wait4's ru_maxrss, from a small launcher process:
"<=" marks a peak within the launcher's floor, ~8 MiB); octofuse's is this process's
VmHWM, reset before the insert (/proc/self/clear_refs), and what it added over the RSS just
before ("-" where /proc cannot tell).
"""

from __future__ import annotations

import argparse
import ctypes
import dataclasses
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT / "tests"))
from synthetic import back_project, hall_frame, kinect_frame  # noqa: E402

from octofuse import HDL_64E, KINECT_V1, OS1_64, URG_04LX, OccupancyMap, _core  # noqa: E402

TUM = ROOT.parent / "shared" / "data" / "tum_fr1_xyz"
CORES = os.cpu_count() or 1
STAGES = ("trace_ms", "partition_ms", "update_ms", "compose_ms")


def build_native(work: Path) -> Path:
    exe = work / "octomap_reference"
    subprocess.run(["g++", "-O3", "-DNDEBUG", "-std=c++17",
                    str(ROOT / "tests/native/octomap_reference.cpp"), "-o", str(exe),
                    "-loctomap", "-loctomath"], check=True)
    return exe


# Starts the native program, waits for it with wait4 and prints "rusage <its ru_maxrss>
# <this launcher's VmHWM>" (KiB) after its output. Waited for by the bench itself, the child's
# ru_maxrss would be at least the bench's own peak RSS: exec keeps the old address space's
# high-water mark in the process's maxrss (the kernel's exec_mmap), and subprocess's vfork
# makes that the bench's address space. A launcher without site (python -S, ~8 MiB) makes
# the floor its own; a child peak at or below that floor reads as "at most the floor".
_LAUNCHER = """\
import os, sys
pid = os.posix_spawn(sys.argv[1], sys.argv[1:], os.environ)
_, status, usage = os.wait4(pid, 0)
try:
    hwm = next(int(line.split()[1]) for line in open("/proc/self/status")
               if line.startswith("VmHWM:"))
except OSError:
    hwm = 0
print("rusage", usage.ru_maxrss, hwm, flush=True)
sys.exit(os.waitstatus_to_exitcode(status))
"""


class NativeRun(NamedTuple):
    ms: list          # per frame
    bt_bytes: int     # the .bt file's size
    peak_mib: float   # the native process's own peak RSS (wait4's ru_maxrss)
    at_floor: bool    # the peak is the launcher's floor: native's own is at most peak_mib


    def peak_text(self):
        return f"<={self.peak_mib:.1f}" if self.at_floor else fmt(self.peak_mib)


def native_run(exe, work, frames, resolution, discretize) -> NativeRun:
    from conftest import write_frames
    f = write_frames(work / "frames.bin", frames)
    out = subprocess.run([sys.executable, "-S", "-c", _LAUNCHER, str(exe), str(f),
                          repr(resolution), "-1", str(int(discretize)), str(work / "n.bt"),
                          str(work / "n.ot")], check=True, capture_output=True,
                         text=True).stdout.splitlines()
    _, maxrss_kib, floor_kib = out[-1].split()
    return NativeRun([float(line.split()[2]) for line in out[:-1]],
                     (work / "n.bt").stat().st_size, int(maxrss_kib) / 1024,
                     int(maxrss_kib) <= int(floor_kib))


class Peak(NamedTuple):
    added_mib: float  # this process's peak RSS during a call minus its RSS just before it
    peak_mib: float   # the peak itself (VmHWM), everything the bench holds included


def _status_kib(field):
    """A field of /proc/self/status (VmRSS, VmHWM) in KiB; None where there is none."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1])
    except OSError:
        pass
    return None


def with_peak(fn, *args):
    """(fn(*args), its Peak), the Peak None where /proc cannot reset or report the peak (not
    Linux, or Linux < 4.0)."""
    try:
        # freed heap pages back to the OS first, so that a call reusing them is not hidden
        # in the RSS before it
        ctypes.CDLL(None).malloc_trim(0)
    except (OSError, AttributeError):
        pass
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")  # resets VmHWM to the current RSS
        before = _status_kib("VmRSS")
    except OSError:
        before = None
    result = fn(*args)
    peak = _status_kib("VmHWM")
    if before is None or peak is None:
        return result, None
    return result, Peak((peak - before) / 1024, peak / 1024)


def largest(peaks):
    """The Peak of the repeats that added most; None when none was measured."""
    return max((p for p in peaks if p is not None), key=lambda p: p.added_mib, default=None)


class Run(list):
    """Per-frame milliseconds, with each frame's stage times (InsertResult.times() plus
    other_ms, the rest of the call) in .stages and the map in .map."""

    def __init__(self, m):
        super().__init__()
        self.map, self.stages = m, []

    def add(self, ms, result):
        self.append(ms)
        st = result.times()
        st["other_ms"] = max(0.0, ms - sum(st.values()))
        self.stages.append(st)

    def stage_means(self, frames=slice(None)):
        chosen = self.stages[frames]
        return {k: statistics.fmean(st[k] for st in chosen) for k in (*STAGES, "other_ms")}


def octofuse_cloud_run(frames, resolution, discretize, threads):
    run = Run(OccupancyMap(resolution, threads=threads))
    for points, origin in frames:
        t = time.perf_counter()
        r = run.map.insert_point_cloud(points, origin, discretize=discretize)
        run.add((time.perf_counter() - t) * 1e3, r)
    return run


def octofuse_depth_run(depth_frames, resolution, camera, method, threads=0):
    run = Run(OccupancyMap(resolution, threads=threads))
    for depth, pose in depth_frames:
        t = time.perf_counter()
        r = run.map.insert_depth_image(depth, camera=camera, pose=pose, method=method)
        run.add((time.perf_counter() - t) * 1e3, r)
    return run


def median_run(runs):
    """The run whose (single-frame) time is the median of the repeats'."""
    return sorted(runs, key=lambda r: r[0])[len(runs) // 2]


KINDS = ("plain", "color", "stamped", "changes")


def kinds_run(depth, pose, resolution, method, repeat):
    """Median ms of one Kinect frame into a fresh map of each kind: plain, color, stamped,
    changes (a plain map with change detection on). The kinds take turns, repeat after
    repeat, so that a shared host's slower spells fall on all of them alike."""
    rgb = np.stack([(depth * 60) % 256, (depth * 90) % 256, np.full_like(depth, 128)],
                   -1).astype(np.uint8)
    times = {kind: [] for kind in KINDS}
    for _ in range(repeat):
        for kind in KINDS:
            m = OccupancyMap(resolution, color=kind == "color", stamped=kind == "stamped")
            m.change_detection = kind == "changes"
            extra = {"rgb": rgb} if kind == "color" else {}
            t = time.perf_counter()
            m.insert_depth_image(depth, camera=KINECT_V1, pose=pose, method=method, **extra)
            times[kind].append((time.perf_counter() - t) * 1e3)
    return {kind: statistics.median(ts) for kind, ts in times.items()}


def kinds_table(depth, pose, repeat):
    # single frames of 8-50 ms move by a fifth between repeats on a shared host: the ratios
    # take the median of at least 9
    repeat = max(repeat, 9)
    rows, worst = [], {"color": 0.0, "stamped": 0.0}
    for res in (0.05, 0.1):
        for method in ("exact", "projective"):
            ms = kinds_run(depth, pose, res, method, repeat)
            plain = ms["plain"]
            row = [res, method, fmt(plain)]
            for kind in KINDS[1:]:
                row += [fmt(ms[kind]), fmt(ms[kind] / plain, 2)]
                if kind in worst:
                    worst[kind] = max(worst[kind], ms[kind] / plain)
            rows.append(row)
    table(f"(d) one 640x480 Kinect frame into a fresh map of each kind, {CORES} threads (ms, "
          f"median of {repeat}; ratio to the plain map)",
          ["res", "method", "plain", "colour", "ratio", "stamped", "ratio", "change det.",
           "ratio"], rows)
    return worst


def goal(text, value, bound, at_least=False, reason=None, digits=3):
    """One goal's status line: the measured value against its bound (lower is better, or
    higher with at_least); a value of None prints "not measured (reason)"."""
    if value is None:
        print(f"  goal {text}: not measured ({reason})")
        return
    met = value >= bound if at_least else value <= bound
    print(f"  goal {text}: {value:.{digits}f} ({'>=' if at_least else '<='} {bound}) "
          f"{'met' if met else 'not met'}")


def yard_sweep(scanner, height=1.8):
    """A sweep's range image of a scanner `height` m above flat ground in a 100 m x 100 m
    yard walled 10 m high (ranges beyond max range: no return)."""
    d = scanner.directions()
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.full(d.shape[:2], np.inf)
        t = np.where(d[..., 2] < 0, -height / d[..., 2], t)                       # ground
        for axis in (0, 1):
            for wall in (-50.0, 50.0):
                tw = wall / d[..., axis]
                z = height + tw * d[..., 2]
                t = np.where((tw > 0) & (z < 10.0) & (tw < t), tw, t)
    return np.where(t <= scanner.max_range, t, np.inf)


def lidar_table(exe, work, repeat):
    """(e): ms per sweep at 0.1 and 0.2 m; returns {scanner name: exact 2-thread ratio to
    native at 0.1 m} and {(scanner name, res): (projective time / exact time on 2 threads,
    the projected map's state agreement with exact)}. "projective" is method="projective"
    as a user gets it (its cost rule may trace the sweep), "projected" the projection itself
    (OCTOFUSE_ALWAYS_PROJECT), whose map the agreement is of."""
    rows, ratios, projective = [], {}, {}
    for scanner in (HDL_64E.replace(max_range=50.0), OS1_64.replace(max_range=50.0)):
        r = yard_sweep(scanner)
        returns = np.where(np.isfinite(r), r, np.nan)  # native gets the returns only
        layout = scanner.layout(r.shape)
        pose = np.eye(4)
        pose[2, 3] = 1.8
        opts = _core.InsertOptions(min_range=scanner.min_range, max_range=scanner.max_range)
        ends, _ = OccupancyMap(0.1)._map.scan_ends(np.ascontiguousarray(returns), layout, pose,
                                                   opts)
        for res in (0.1, 0.2):
            nat = statistics.median(native_run(exe, work, [(ends, pose[:3, 3])], res, False)[0][0]
                                    for _ in range(repeat))
            times, maps, path = {}, {}, {}
            for method, threads in (("exact", 1), ("exact", 2), ("projective", 2),
                                    ("projected", 2)):
                runs = []
                for _ in range(repeat):
                    m = OccupancyMap(res, threads=threads)
                    if method == "projected":
                        os.environ["OCTOFUSE_ALWAYS_PROJECT"] = "1"
                    t = time.perf_counter()
                    result = m.insert_scan(returns, scanner=scanner, pose=pose,
                                           method="exact" if method == "exact" else "projective")
                    runs.append((time.perf_counter() - t) * 1e3)
                    os.environ.pop("OCTOFUSE_ALWAYS_PROJECT", None)
                times[method, threads] = statistics.median(runs)
                maps[method], path[method] = m, result.projected
            agree = agreement(maps["exact"], maps["projected"])
            if res == 0.1:
                ratios[scanner.name] = times["exact", 2] / nat
            projective[scanner.name, res] = (times["projective", 2] / times["exact", 2], agree)
            one, two = times["exact", 1], times["exact", 2]
            proj, forced = times["projective", 2], times["projected", 2]
            rows.append([scanner.name, res, len(ends), fmt(nat), fmt(one), fmt(one / nat, 2),
                         fmt(two), fmt(two / nat, 2), fmt(proj), fmt(proj / nat, 2),
                         "projected" if path["projective"] else "traced", fmt(forced),
                         fmt(forced / nat, 2), f"{agree:.4f}"])
    table(f"(e) one LiDAR sweep (returns only, rays to 50 m) into a fresh tree (ms, median of "
          f"{repeat}; projective and projected on 2 threads; projective: method=\"projective\", "
          f"whose cost rule may trace the sweep (path); projected: the projection whatever the "
          f"cost (OCTOFUSE_ALWAYS_PROJECT); agreement: the projected map's state agreement with "
          f"the exact one over the union of their known voxels)",
          ["scanner", "res", "points", "native ms", "1 thread", "ratio", "2 threads", "ratio",
           "projective", "ratio", "path", "projected", "ratio", "agreement"], rows)
    return ratios, projective


def lidar_goals(ratios, projective, exact_text):
    """The LiDAR part's goal lines."""
    goal(exact_text, ratios["hdl_64e"], 0.10)
    goal("64-beam sweep at 0.1 m, projective / exact (2 threads; it traces when cheaper)",
         projective["hdl_64e", 0.1][0], 1.05)


def agreement(a, b):
    ca, _, _ = a.leaves("all", expand=True, max_voxels=10**9)
    cb, _, _ = b.leaves("all", expand=True, max_voxels=10**9)
    pts = np.unique(np.vstack([ca, cb]).round(6), axis=0)
    return float((a.classify(pts) == b.classify(pts)).mean())


def bindings(work: Path, frames: dict, configs: list) -> dict:
    venv = ROOT / "build" / "bench-venv"
    py = venv / "bin" / "python"
    if not py.exists():
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        subprocess.run([str(py), "-m", "pip", "install", "-q", "numpy", "octomap-python",
                        "pyoctomap"], check=True)
    arrays = {"configs": json.dumps(configs)}
    for i, (p, o) in frames.items():
        arrays[f"points_{i}"], arrays[f"origin_{i}"] = p, o
    np.savez(work / "bindings.npz", **arrays)
    out = subprocess.run([str(py), str(HERE / "bindings_worker.py"), str(work / "bindings.npz")],
                         check=True, capture_output=True, text=True).stdout
    return json.loads(out)


def table(title, header, rows):
    print(f"\n{title}")
    widths = [max(len(str(h)), *(len(str(r[i])) for r in rows)) for i, h in enumerate(header)]
    print("  ".join(str(h).rjust(w) for h, w in zip(header, widths)))
    for r in rows:
        print("  ".join(str(v).rjust(w) for v, w in zip(r, widths)))


def fmt(v, digits=1):
    return "-" if v is None else f"{v:.{digits}f}"


def cores_free() -> float:
    """How much of the machine's cores this process gets now: the time of one SHA-256 of 64
    MiB over the time of as many at once as there are cores, one per thread (hashlib drops
    the GIL). 1.0: every core ran one at full speed; on a shared host less (other sessions'
    work on the same cores), and the multi-thread rows are slower then."""
    import hashlib
    import threading
    data = bytes(64 << 20)
    t = time.perf_counter()
    hashlib.sha256(data).digest()
    one = time.perf_counter() - t
    threads = [threading.Thread(target=lambda: hashlib.sha256(data).digest())
               for _ in range(CORES)]
    t = time.perf_counter()
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    return min(1.0, one / (time.perf_counter() - t))


def print_cores_free(when: str) -> None:
    print(f"cores free {when}: {cores_free():.2f} (1.00: all {CORES} cores ran at full speed; "
          "less: other work shared them, and the 2-thread rows are slower)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bindings", action="store_true",
                    help="also time octomap-python and pyoctomap (installed into build/bench-venv)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="fewer frames (a smoke run)")
    ap.add_argument("--kinds", action="store_true",
                    help="only (d): plain vs colour vs stamped vs change detection")
    ap.add_argument("--lidar", action="store_true", help="only (e): one LiDAR sweep")
    args = ap.parse_args()
    n_frames = 8 if args.quick else 30

    depth0, pose0 = kinect_frame(seed=0)
    if args.kinds:
        worst = kinds_table(depth0, pose0, args.repeat)
        print("\ngoals (bench/run.py --kinds)")
        goal("colour map / plain, worst row", worst["color"], 1.2)
        goal("stamped map / plain, worst row", worst["stamped"], 1.1)
        return
    if args.lidar:
        with tempfile.TemporaryDirectory() as tmp:
            ratios, projective = lidar_table(build_native(Path(tmp)), Path(tmp), args.repeat)
        print("\ngoals (bench/run.py --lidar)")
        lidar_goals(ratios, projective,
                    "64-beam sweep, exact / native insertPointCloud (2 threads)")
        return
    cloud0 = (back_project(depth0, pose0).astype(np.float32), pose0[:3, 3])
    hall_depth, hall_pose = hall_frame(seed=0)
    hall_cloud = (back_project(hall_depth, hall_pose).astype(np.float32), hall_pose[:3, 3])
    # the hall's depths reach 8 m: the projective path gets a camera that keeps them all
    hall_camera = dataclasses.replace(KINECT_V1, max_range=12.0)
    seq = [kinect_frame(seed=i, yaw=0.02 * i, x=0.02 * i) for i in range(n_frames)]
    seq_clouds = [(back_project(d, p).astype(np.float32), p[:3, 3]) for d, p in seq]
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        exe = build_native(work)
        print_cores_free("at the start")
        print(f"octofuse benchmark: {CORES} cores, one synthetic Kinect frame = {len(cloud0[0])} "
              f"points (hall: {len(hall_cloud[0])}); ratio = time / native OctoMap C++ (lower is "
              f"faster)")

        # (a) single frames
        scenes = {"room": (0, cloud0, (depth0, pose0), KINECT_V1),
                  "hall": (1, hall_cloud, (hall_depth, hall_pose), hall_camera)}
        cases = [("room", res, disc) for res in (0.05, 0.1, 0.2) for disc in (False, True)]
        cases += [("hall", 0.05, disc) for disc in (False, True)]
        rows, configs, stage_rows, rss_rows = [], [], [], []
        single = {}  # per config name: what the goals take from (a)
        for scene, res, disc in cases:
            index, cloud, depth_frame, camera = scenes[scene]
            natives = [native_run(exe, work, [cloud], res, disc) for _ in range(args.repeat)]
            nat = statistics.median(n.ms[0] for n in natives)
            one = median_run([octofuse_cloud_run([cloud], res, disc, 1)
                              for _ in range(args.repeat)])
            measured = [with_peak(octofuse_cloud_run, [cloud], res, disc, 2)
                        for _ in range(args.repeat)]
            two = median_run([run for run, _ in measured])
            peak = largest(p for _, p in measured)
            native = max(natives, key=lambda n: n.peak_mib)
            proj = None if disc else statistics.median(
                octofuse_depth_run([depth_frame], res, camera, "projective")[0]
                for _ in range(args.repeat))
            name = f"{scene} {res} {'disc' if disc else 'full'}"
            configs.append({"name": name, "resolution": res, "discretize": disc,
                            "frames": [index]})
            single[name] = {"ratio": two[0] / nat, "best_ms": min(one[0], two[0]),
                            "native": native, "peak": peak}
            rows.append([scene, res, "yes" if disc else "no", fmt(nat), fmt(one[0]),
                         fmt(one[0] / nat, 2), fmt(two[0]), fmt(two[0] / nat, 2),
                         fmt(one[0] / two[0], 2), fmt(proj), fmt(proj / nat, 2) if proj else "-"])
            for threads, run in ((1, one), (2, two)):
                st = run.stages[0]
                stage_rows.append([scene, res, "yes" if disc else "no", threads, fmt(run[0]),
                                   *(fmt(st[k]) for k in (*STAGES, "other_ms"))])
            rss_rows.append([scene, res, "yes" if disc else "no", native.peak_text(),
                             fmt(peak and peak.added_mib), fmt(peak and peak.peak_mib),
                             fmt(peak and peak.added_mib / native.peak_mib, 2)])
        extra = {}
        if args.bindings:
            extra = bindings(work, {0: cloud0, 1: hall_cloud}, configs)
        header = ["scene", "res", "discretize", "native ms", "1 thread", "ratio", "2 threads",
                  "ratio", "scaling", "projective", "ratio"]
        if extra:
            header += ["octomap-python", "ratio", "pyoctomap", "ratio", "octofuse/best binding"]
            for r, c in zip(rows, configs):
                nat = float(r[3])
                op, po = extra["octomap"].get(c["name"]), extra["pyoctomap"].get(c["name"])
                ran = [ms for ms in (op, po) if ms is not None]  # None: the binding failed
                best = single[c["name"]]["best_ms"]
                single[c["name"]]["binding_ms"] = min(ran, default=None)
                r += [fmt(op), fmt(op and op / nat, 2), fmt(po), fmt(po and po / nat, 2),
                      fmt(best / min(ran), 2) if ran else "-"]
        table("(a) one 640x480 Kinect frame into a fresh tree (ms, median of "
              f"{args.repeat}; the hall's rays are 5-8 m long)", header, rows)
        table("(a2) where the exact path's time goes (ms, the median run of (a)): trace = rays' "
              "keys into key sets, partition = one update set + aborts + shard buckets, update "
              "= the shards, compose = above the shards, other = input conversion and checks",
              ["scene", "res", "discretize", "threads", "total", "trace", "partition", "update",
               "compose", "other"], stage_rows)
        table(f"(a3) peak RSS of each row of (a) (MiB, the largest of {args.repeat}): native = "
              "its process's peak (wait4; <=: at most the launcher's floor); octofuse on 2 "
              "threads, in this process: added = the peak (VmHWM, reset before the insert) minus "
              "the RSS just before, peak = VmHWM",
              ["scene", "res", "discretize", "native", "octofuse added", "octofuse peak",
               "added / native"], rss_rows)

        scan = np.random.default_rng(0).uniform(0.5, 3.9, URG_04LX.beams)
        t = time.perf_counter()
        for _ in range(200):
            OccupancyMap(0.05).insert_scan(scan, scanner=URG_04LX, pose=np.eye(4))
        print(f"\none URG-04LX scan (682 beams) into a fresh tree at 0.05 m: "
              f"{(time.perf_counter() - t) / 200 * 1e6:.0f} us")

        # (b) and (c) mapping runs
        def mapping(title, clouds, depth_frames, camera, res=0.05):
            """Prints the run's table; returns what the goals take from it."""
            steady = slice(5, None)
            nat = native_run(exe, work, clouds, res, False)
            natd = native_run(exe, work, clouds, res, True)
            one, one_peak = with_peak(octofuse_cloud_run, clouds, res, False, 1)
            two, two_peak = with_peak(octofuse_cloud_run, clouds, res, False, 2)
            ex_d, ex_d_peak = with_peak(octofuse_depth_run, depth_frames, res, camera, "exact")
            proj, proj_peak = with_peak(octofuse_depth_run, depth_frames, res, camera,
                                        "projective")
            nat_ms = statistics.median(nat.ms[steady])
            rows = []
            for name, native in (("native OctoMap", nat), ("native, discretized", natd)):
                ms = statistics.median(native.ms[steady])
                rows.append([name, fmt(ms), fmt(1000 / ms), fmt(ms / nat_ms, 2), "-", "-",
                             native.peak_text(), "-"])
            rows[0][5] = nat.bt_bytes // 1024
            for name, run, peak in (("octofuse exact, 1 thread", one, one_peak),
                                    ("octofuse exact, 2 threads", two, two_peak),
                                    ("octofuse depth image, exact", ex_d, ex_d_peak),
                                    ("octofuse depth image, projective", proj, proj_peak)):
                ms = statistics.median(run[steady])
                rows.append([name, fmt(ms), fmt(1000 / ms), fmt(ms / nat_ms, 2),
                             run.map.stats.memory_bytes // 1024,
                             len(run.map.to_bytes("bt")) // 1024,
                             fmt(peak and peak.peak_mib), fmt(peak and peak.added_mib)])
            table(title, ["run", "ms/frame", "fps", "ratio", "tree KiB", ".bt KiB", "peak MiB",
                          "added MiB"], rows)
            print("peak MiB: native's, its process's peak RSS (wait4; <=: at most the "
                  "launcher's floor); octofuse's, this process's (VmHWM, reset before the run, "
                  "with all of the bench's frames in memory); added: that peak minus the RSS "
                  "just before the run")
            print(f"scaling of the exact path, 1 -> 2 threads: "
                  f"{statistics.median(one[steady]) / statistics.median(two[steady]):.2f}x")
            print("stages (ms/frame, mean over the steady state): trace / partition / update / "
                  "compose / other")
            for name, run in (("exact, 1 thread", one), ("exact, 2 threads", two),
                              ("depth image, projective", proj)):
                st = run.stage_means(steady)
                print(f"  {name:>24}: " + " / ".join(fmt(st[k]) for k in (*STAGES, "other_ms")))
            # the projective path's and native's discretized agreement with the exact map, at
            # this and at 0.1 m; octofuse's discretize=True insert makes native's discretized
            # map byte for byte (tests/test_native_identity.py), so it stands in for native's
            coarse = 0.1 if res != 0.1 else 0.05
            ex_c = octofuse_depth_run(depth_frames, coarse, camera, "exact")
            proj_c = octofuse_depth_run(depth_frames, coarse, camera, "projective")
            disc = octofuse_cloud_run(clouds, res, True, 2)
            disc_c = octofuse_cloud_run(clouds, coarse, True, 2)
            agree = {res: agreement(ex_d.map, proj.map), coarse: agreement(ex_c.map, proj_c.map)}
            print(f"projective vs exact, state agreement over the union of known voxels: "
                  f"{agree[res]:.4f} at {res} m, {agree[coarse]:.4f} at {coarse} m (projective "
                  f"{statistics.median(proj_c[steady]):.1f} ms/frame there); exact depth path == "
                  f"cloud path: {ex_d.map.to_bytes('ot') == one.map.to_bytes('ot')}")
            print(f"native discretized vs exact, the same agreement: "
                  f"{agreement(ex_d.map, disc.map):.4f} at {res} m, "
                  f"{agreement(ex_c.map, disc_c.map):.4f} at {coarse} m")
            return {"exact": statistics.median(two[steady]) / nat_ms,
                    "projective": statistics.median(proj[steady])
                    / statistics.median(natd.ms[steady]),
                    "agreement": agree}

        synth = mapping(f"(b) {n_frames}-frame synthetic mapping run at 0.05 m (steady state, "
                        "frames 5+)", seq_clouds, seq, KINECT_V1)
        tum = None
        if TUM.is_dir():
            from octofuse.datasets import TumRgbd
            ds = TumRgbd(TUM)
            frames = list(ds)[: n_frames + 7]
            clouds, depths = [], []
            for f in frames:
                v, u = np.nonzero(f.depth)
                z = f.depth[v, u] / ds.camera.depth_scale
                keep = (z >= ds.camera.min_range) & (z <= ds.camera.max_range)
                c = ds.camera
                pts = np.stack([(u - c.cx) * z / c.fx, (v - c.cy) * z / c.fy, z], -1)[keep]
                clouds.append(((pts @ f.pose[:3, :3].T + f.pose[:3, 3]).astype(np.float32),
                               f.pose[:3, 3]))
                depths.append((f.depth, f.pose))
            tum = mapping(f"(c) {len(frames)} real TUM fr1/xyz frames at 0.05 m (steady state)",
                          clouds, depths, ds.camera)
        else:
            print(f"\n(c) skipped: {TUM} not found")
        worst = kinds_table(depth0, pose0, args.repeat)
        lidar, lidar_projective = lidar_table(exe, work, args.repeat)

    print()
    print_cores_free("at the end")
    no_tum = f"{TUM} not found"
    print("\ngoals (this run's measurements; ratios are times over native's, on 2 threads)")
    goal("exact / native, room 0.05 full frame", single["room 0.05 full"]["ratio"], 0.083)
    goal(f"exact / native, {n_frames}-frame run (b), steady-state median ms/frame",
         synth["exact"], 0.083)
    goal("exact / native, TUM run (c), steady-state median ms/frame", tum and tum["exact"],
         0.083, reason=no_tum)
    goal("exact / native, hall 0.05 full frame", single["hall 0.05 full"]["ratio"], 0.10)
    goal("discretized / native discretized, room 0.05", single["room 0.05 disc"]["ratio"], 0.10)
    # octofuse's faster of 1 and 2 threads, as (a)'s "octofuse/best binding" column
    speedups = [r["binding_ms"] / r["best_ms"] for r in single.values() if r.get("binding_ms")]
    goal("best binding / octofuse, worst row of (a)",
         min(speedups) if len(speedups) == len(single) else None, 5, at_least=True,
         reason="run with --bindings" if not args.bindings else "a binding failed in some row")
    goal(f"projective / native discretized, {n_frames}-frame room run (b), steady state",
         synth["projective"], 0.5)
    goal("projective / native discretized, TUM run (c), steady state",
         tum and tum["projective"], 0.5, reason=no_tum)
    goal("projective vs exact state agreement, TUM run (c) at 0.05 m",
         tum and tum["agreement"][0.05], 0.998, at_least=True, reason=no_tum, digits=4)
    goal("projective vs exact state agreement, TUM run (c) at 0.1 m",
         tum and tum["agreement"][0.1], 0.995, at_least=True, reason=no_tum, digits=4)
    goal("colour map / plain, worst row", worst["color"], 1.2)
    goal("stamped map / plain, worst row", worst["stamped"], 1.1)
    lidar_goals(lidar, lidar_projective, "64-beam sweep, exact / native insertPointCloud")
    room = single["room 0.05 full"]
    peak, native = room["peak"], room["native"]
    goal("peak RSS inserting one frame, octofuse added / native's peak (room 0.05 full frame, "
         f"2 threads: {fmt(peak and peak.added_mib)} / {native.peak_text()} MiB)",
         None if native.at_floor else peak and peak.added_mib / native.peak_mib, 1.0,
         reason="native's peak is within the launcher's floor" if native.at_floor else
         "/proc/self/clear_refs or VmHWM unavailable")

if __name__ == "__main__":
    main()
