"""octofuse's benchmark suite: one command, ratios measured in the same run.

    python bench/run.py [--bindings] [--repeat 3] [--quick]

(a) one synthetic 640x480 Kinect frame (and one URG-04LX scan) into a fresh tree at
    0.05/0.1/0.2 m, with and without discretize;
(b) a 30-frame synthetic mapping run at 0.05 m (steady state: frames 5..29);
(c) the 37 real TUM fr1/xyz frames in ../shared/data (skipped when absent);
(d) one frame into a plain, a colour (ColorOcTree, with its RGB image), a stamped
    (OcTreeStamped) map and a plain one with change detection, exact and projective
    (``--kinds`` runs only this part).
Each through native OctoMap C++ (tests/native/octomap_reference.cpp built at -O3 against
Debian's liboctomap), octofuse exact on 1 thread and on all cores, octofuse's projective
depth path, and, with --bindings, octomap-python and pyoctomap installed into
build/bench-venv. Ratios are times divided by native's (lower is faster). Also tree memory,
.bt sizes, peak RSS, and the projective path's state agreement with the exact one.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT / "tests"))
from synthetic import back_project, kinect_frame  # noqa: E402

from octofuse import KINECT_V1, URG_04LX, OccupancyMap  # noqa: E402

TUM = ROOT.parent / "shared" / "data" / "tum_fr1_xyz"
CORES = os.cpu_count() or 1


def build_native(work: Path) -> Path:
    exe = work / "octomap_reference"
    subprocess.run(["g++", "-O3", "-DNDEBUG", "-std=c++17",
                    str(ROOT / "tests/native/octomap_reference.cpp"), "-o", str(exe),
                    "-loctomap", "-loctomath"], check=True)
    return exe


def native_run(exe, work, frames, resolution, discretize):
    from conftest import write_frames
    f = write_frames(work / "frames.bin", frames)
    out = subprocess.run([str(exe), str(f), repr(resolution), "-1", str(int(discretize)),
                          str(work / "n.bt"), str(work / "n.ot")], check=True,
                         capture_output=True, text=True).stdout
    return [float(line.split()[2]) for line in out.splitlines()], (work / "n.bt").stat().st_size


def octofuse_cloud_run(frames, resolution, discretize, threads):
    m = OccupancyMap(resolution, threads=threads)
    times = []
    for points, origin in frames:
        t = time.perf_counter()
        m.insert_point_cloud(points, origin, discretize=discretize)
        times.append((time.perf_counter() - t) * 1e3)
    return times, m


def octofuse_depth_run(depth_frames, resolution, camera, method, threads=0):
    m = OccupancyMap(resolution, threads=threads)
    times = []
    for depth, pose in depth_frames:
        t = time.perf_counter()
        m.insert_depth_image(depth, camera=camera, pose=pose, method=method)
        times.append((time.perf_counter() - t) * 1e3)
    return times, m


def kinds_run(depth, pose, resolution, kind, method, repeat):
    """Median ms of one Kinect frame into a fresh map of a kind: plain, color, stamped,
    changes (a plain map with change detection on)."""
    rgb = np.stack([(depth * 60) % 256, (depth * 90) % 256, np.full_like(depth, 128)],
                   -1).astype(np.uint8)
    times = []
    for _ in range(repeat):
        m = OccupancyMap(resolution, color=kind == "color", stamped=kind == "stamped")
        m.change_detection = kind == "changes"
        extra = {"rgb": rgb} if kind == "color" else {}
        t = time.perf_counter()
        m.insert_depth_image(depth, camera=KINECT_V1, pose=pose, method=method, **extra)
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times)


def kinds_table(depth, pose, repeat):
    rows = []
    for res in (0.05, 0.1):
        for method in ("exact", "projective"):
            plain = kinds_run(depth, pose, res, "plain", method, repeat)
            row = [res, method, fmt(plain)]
            for kind in ("color", "stamped", "changes"):
                ms = kinds_run(depth, pose, res, kind, method, repeat)
                row += [fmt(ms), fmt(ms / plain, 2)]
            rows.append(row)
    table(f"(d) one 640x480 Kinect frame into a fresh map of each kind, {CORES} threads (ms, "
          f"median of {repeat}; ratio to the plain map)",
          ["res", "method", "plain", "colour", "ratio", "stamped", "ratio", "change det.",
           "ratio"], rows)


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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bindings", action="store_true",
                    help="also time octomap-python and pyoctomap (installed into build/bench-venv)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="fewer frames (a smoke run)")
    ap.add_argument("--kinds", action="store_true",
                    help="only (d): plain vs colour vs stamped vs change detection")
    args = ap.parse_args()
    n_frames = 8 if args.quick else 30

    depth0, pose0 = kinect_frame(seed=0)
    if args.kinds:
        kinds_table(depth0, pose0, args.repeat)
        return
    cloud0 = (back_project(depth0, pose0).astype(np.float32), pose0[:3, 3])
    seq = [kinect_frame(seed=i, yaw=0.02 * i, x=0.02 * i) for i in range(n_frames)]
    seq_clouds = [(back_project(d, p).astype(np.float32), p[:3, 3]) for d, p in seq]
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        exe = build_native(work)
        print(f"octofuse benchmark: {CORES} cores, one synthetic Kinect frame = {len(cloud0[0])} "
              f"points; ratio = time / native OctoMap C++ (lower is faster)")

        # (a) single frames
        rows, configs = [], []
        for res in (0.05, 0.1, 0.2):
            for disc in (False, True):
                nat = statistics.median(native_run(exe, work, [cloud0], res, disc)[0][0]
                                        for _ in range(args.repeat))
                one = statistics.median(octofuse_cloud_run([cloud0], res, disc, 1)[0][0]
                                        for _ in range(args.repeat))
                many = statistics.median(octofuse_cloud_run([cloud0], res, disc, 0)[0][0]
                                         for _ in range(args.repeat))
                proj = None if disc else statistics.median(
                    octofuse_depth_run([(depth0, pose0)], res, KINECT_V1, "projective")[0][0]
                    for _ in range(args.repeat))
                name = f"frame {res} {'disc' if disc else 'full'}"
                configs.append({"name": name, "resolution": res, "discretize": disc, "frames": [0]})
                rows.append([res, "yes" if disc else "no", fmt(nat), fmt(one), fmt(one / nat, 2),
                             fmt(many), fmt(many / nat, 2), fmt(proj),
                             fmt(proj / nat, 2) if proj else "-"])
        native_rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss // 1024
        extra = {}
        if args.bindings:
            extra = bindings(work, {0: cloud0}, configs)
        header = ["res", "discretize", "native ms", "1 thread", "ratio", f"{CORES} threads",
                  "ratio", "projective", "ratio"]
        if extra:
            header += ["octomap-python", "ratio", "pyoctomap", "ratio", "octofuse/best binding"]
            for r, c in zip(rows, configs):
                nat = float(r[2])
                op, po = extra["octomap"].get(c["name"]), extra["pyoctomap"].get(c["name"])
                best = min(float(r[3]), float(r[5]))
                r += [fmt(op), fmt(op / nat, 2), fmt(po), fmt(po / nat, 2),
                      fmt(best / min(op, po), 2)]
        table("(a) one 640x480 Kinect frame into a fresh tree (ms, median of "
              f"{args.repeat})", header, rows)

        scan = np.random.default_rng(0).uniform(0.5, 3.9, URG_04LX.beams)
        t = time.perf_counter()
        for _ in range(200):
            OccupancyMap(0.05).insert_scan(scan, scanner=URG_04LX, pose=np.eye(4))
        print(f"\none URG-04LX scan (682 beams) into a fresh tree at 0.05 m: "
              f"{(time.perf_counter() - t) / 200 * 1e6:.0f} us")

        # (b) and (c) mapping runs
        def mapping(title, clouds, depth_frames, camera, res=0.05):
            steady = slice(5, None)
            nat, nat_bt = native_run(exe, work, clouds, res, False)
            natd, _ = native_run(exe, work, clouds, res, True)
            one, m1 = octofuse_cloud_run(clouds, res, False, 1)
            many, m2 = octofuse_cloud_run(clouds, res, False, 0)
            ex_d, m_ex = octofuse_depth_run(depth_frames, res, camera, "exact")
            proj, m_pr = octofuse_depth_run(depth_frames, res, camera, "projective")
            rows = []
            for name, times, m in (("native OctoMap", nat, None), ("native, discretized", natd, None),
                                   ("octofuse exact, 1 thread", one, m1),
                                   (f"octofuse exact, {CORES} threads", many, m2),
                                   ("octofuse depth image, exact", ex_d, m_ex),
                                   ("octofuse depth image, projective", proj, m_pr)):
                ms = statistics.median(times[steady])
                rows.append([name, fmt(ms), fmt(1000 / ms), fmt(ms / statistics.median(nat[steady]), 2),
                             "-" if m is None else m.stats.memory_bytes // 1024,
                             "-" if m is None else len(m.to_bytes("bt")) // 1024])
            rows[0][5] = nat_bt // 1024
            table(title, ["run", "ms/frame", "fps", "ratio", "tree KiB", ".bt KiB"], rows)
            print(f"projective vs exact: {agreement(m_ex, m_pr):.4f} state agreement over the "
                  f"union of known voxels; exact depth path == cloud path: "
                  f"{m_ex.to_bytes('ot') == m1.to_bytes('ot')}")

        mapping(f"(b) {n_frames}-frame synthetic mapping run at 0.05 m (steady state, frames 5+)",
                seq_clouds, seq, KINECT_V1)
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
            mapping(f"(c) {len(frames)} real TUM fr1/xyz frames at 0.05 m (steady state)", clouds,
                    depths, ds.camera)
        else:
            print(f"\n(c) skipped: {TUM} not found")
        kinds_table(depth0, pose0, args.repeat)
        print(f"\npeak RSS: native OctoMap inserting one frame {native_rss} MiB; this process "
              f"(octofuse, with all frames of (a)-(c) in memory) "
              f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024} MiB")


if __name__ == "__main__":
    main()
