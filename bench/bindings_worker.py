"""Runs inside the bench's own virtualenv (octomap-python, pyoctomap): times
insertPointCloud on frames saved by bench/run.py and prints JSON. Not imported by octofuse.

    python bindings_worker.py FRAMES.npz
"""

import json
import sys
import time

import numpy as np


def main() -> None:
    data = np.load(sys.argv[1])
    configs = json.loads(str(data["configs"]))
    out = {}
    for module_name in ("octomap", "pyoctomap"):
        try:
            module = __import__(module_name)
        except ImportError as e:
            out[module_name] = {"error": str(e)}
            continue
        results = {}
        for c in configs:
            frames = [(data[f"points_{i}"].astype(np.float64), data[f"origin_{i}"].astype(np.float64))
                      for i in c["frames"]]
            tree = module.OcTree(c["resolution"])
            start = time.perf_counter()
            for pts, origin in frames:
                tree.insertPointCloud(pts, origin, -1.0, False, bool(c["discretize"]))
            results[c["name"]] = (time.perf_counter() - start) * 1e3
        out[module_name] = results
    print(json.dumps(out))


if __name__ == "__main__":
    main()
