"""Maps on a Dask cluster (``dask.distributed``): one map from many captures, byte for byte
the map one process builds; many maps at once; sweeps of models and resolutions.

One map (:func:`build_map`), in four steps:

1. **map** — workers read windows of frames from the inputs themselves (the client sends
   paths and frame numbers, never data) and turn each frame into its *update set*: the
   voxel keys its insertion changes, each once, with their log-odds changes. An update set
   does not depend on the map, so frames are independent.
2. **shuffle** — each update set is cut by shard (subtrees ~1 m wide,
   :func:`octofuse.map.shard_levels_of`) into groups; shards go to groups by a hash.
3. **reduce** — each group's map applies its slices in capture order; the early aborts
   (a voxel already clamped) are decided there, against the group's own map, as one map
   would decide them.
4. **compose** — the group maps, which hold disjoint shards, are joined into one
   (:meth:`OccupancyMap.compose`); the nodes above the shards are settled as serial
   updates leave them. The result is the serial tree, node for node (docs/design.md).

Frames are taken in waves of one window per worker thread; a wave's update sets are
dropped once its reduces have run and at most two waves are in flight, so a worker's
memory holds a group map and two waves' slices, however long the recording.

    from octofuse.config import MappingConfig
    from octofuse import distributed

    with distributed.connect("local:2") as client:           # or "tcp://scheduler:8786"
        result = distributed.build_map(MappingConfig(resolution=0.05), ["rgbd_dataset/"],
                                       client)
    result.map.save("map.bt")
"""

from __future__ import annotations

import gc
import itertools
import json
import logging
import time
from collections import OrderedDict, deque
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, Optional, Sequence

import numpy as np

from octofuse._support.extras import require
from octofuse.config import MappingConfig
from octofuse.datasets.registry import count
from octofuse.map import OccupancyMap, shard_levels_of
from octofuse.pipeline import (InputError, MappingResult, input_line, insert_capture,
                               open_inputs, survey)

#: frames per map task unless told
DEFAULT_BATCH = 8
#: how often a task may be on a worker that dies before the run fails (Dask's
#: ``distributed.scheduler.allowed-failures``, set for local clusters; a remote scheduler's
#: own config rules there)
ALLOWED_FAILURES = 3
#: a run fails when none of its tasks finishes for this long (seconds; a map task is
#: ``batch`` frames) ...
STALL_SECONDS = 600.0
#: ... or when a local cluster has had no worker for this long (seconds; its nannies
#: restart a killed worker within a few), or at once when its nannies gave up
NO_WORKER_SECONDS = 15.0


class ClusterError(RuntimeError):
    """The Dask cluster could not finish a run: its workers died more often than a task
    may be retried (ALLOWED_FAILURES), it has no workers left, or nothing finished for
    the stall timeout. The message is one line; the run may be started again."""
_HASH = np.uint64(0x9E3779B97F4A7C15)  # Fibonacci hashing: neighbouring shards spread out


@contextmanager
def connect(scheduler: str) -> Iterator:
    """A Dask client for ``scheduler``: ``local:N`` starts N worker processes on this
    machine (one thread each), anything else is a scheduler address (``tcp://host:8786``).
    Closed (and a local cluster stopped) when the block ends."""
    require("distributed", "a Dask scheduler")
    from distributed import Client, LocalCluster

    if scheduler.startswith("local:"):
        text = scheduler[len("local:"):]
        if not text.isdigit() or not 1 <= int(text) <= 256:
            raise ValueError(f"scheduler {scheduler!r}: local:N needs N workers, 1 to 256")
        import dask

        # the outcome of a worker's death is reported by the run (ClusterError): Dask's own
        # log lines and tracebacks about it are not printed
        with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES}):
            try:
                cluster = LocalCluster(n_workers=int(text), threads_per_worker=1,
                                       processes=True, dashboard_address=":0",
                                       silence_logs=logging.CRITICAL)
            except (RuntimeError, OSError, TimeoutError) as e:
                raise ClusterError(f"the Dask cluster lost workers while it started ({e}); "
                                   "rerun or use more memory") from None
        client = Client(cluster)
        try:
            yield client
        finally:
            _close_quietly(client, cluster)
        return
    try:
        client = Client(scheduler, timeout="20s")
    except (OSError, TimeoutError, ValueError) as e:
        raise ValueError(f"cannot reach the Dask scheduler at {scheduler!r}: {e}") from None
    try:
        yield client
    finally:
        _close_quietly(client)


def _close_quietly(client, cluster=None) -> None:
    """Closes the client (and a local cluster) within seconds, even when workers died;
    what asyncio says of the client's waits cut short (never-retrieved AllExit) is not
    printed."""
    asyncio_log = logging.getLogger("asyncio")
    level = asyncio_log.level
    asyncio_log.setLevel(logging.CRITICAL)
    try:
        for closing in (client, cluster):
            if closing is None:
                continue
            try:
                closing.close(timeout=10)
            except Exception:  # a cluster that lost its workers may fail to close cleanly
                pass
        gc.collect()  # the cut-short waits go now, while asyncio is quiet
    finally:
        asyncio_log.setLevel(level)


def _cluster_error(e: BaseException) -> Optional[ClusterError]:
    """The ClusterError a Dask failure means, or None for a task's own error."""
    from distributed import KilledWorker
    from distributed.comm import CommClosedError

    if isinstance(e, KilledWorker):
        task = str(getattr(e, "task", "") or "").split("-")[0] or "a task"
        return ClusterError(f"the Dask cluster lost workers: {task} was on {ALLOWED_FAILURES + 1}"
                            " workers that died (the retries allowed are used up); rerun or "
                            "use more memory")
    if isinstance(e, CommClosedError):
        return ClusterError(f"the Dask cluster lost workers: a connection closed ({e}); rerun "
                            "or use more memory")
    if type(e).__name__ in ("FutureCancelledError", "CancelledError"):
        return ClusterError("the Dask cluster lost workers: the run's tasks were cancelled; "
                            "rerun or use more memory")
    return None


class _Watchdog:
    """Waits for a run's futures and raises ClusterError when the run stops progressing:
    no future finished for ``stall_timeout`` seconds, or no worker for NO_WORKER_SECONDS.
    A task's own error (an InputError) is raised as it is."""

    def __init__(self, client, stall_timeout: float = STALL_SECONDS,
                 no_worker_timeout: float = NO_WORKER_SECONDS) -> None:
        self.client = client
        self.stall_timeout = float(stall_timeout)
        self.no_worker_timeout = float(no_worker_timeout)
        self.last_progress = time.monotonic()
        self.without_workers_since: Optional[float] = None

    def _check_workers(self, now: float) -> None:
        """A local cluster without workers (a remote one may be scaling: its stall
        timeout tells)."""
        nannies = getattr(getattr(self.client, "cluster", None), "workers", None)
        if not isinstance(nannies, dict):
            return
        try:
            workers = len(self.client.nthreads())
        except Exception:  # the scheduler itself is unreachable
            workers = 0
        if workers:
            self.without_workers_since = None
            return
        gave_up = all(str(getattr(n, "status", "")).split(".")[-1] in ("closed", "failed")
                      for n in nannies.values())
        if self.without_workers_since is None:
            self.without_workers_since = now
        if gave_up or now - self.without_workers_since > self.no_worker_timeout:
            raise ClusterError("the Dask cluster lost workers: none left"
                               + ("" if gave_up else f" for {self.no_worker_timeout:g} s")
                               + "; rerun or use more memory")

    def wait(self, futures: Sequence) -> None:
        from distributed import wait

        pending = list(futures)
        while pending:
            now = time.monotonic()
            still = []
            for f in pending:
                if not f.done():
                    still.append(f)
                elif f.status != "finished":
                    self._raise(f)
            if len(still) < len(pending):
                self.last_progress = now
            pending = still
            if not pending:
                return
            if now - self.last_progress > self.stall_timeout:
                raise ClusterError(f"the Dask cluster made no progress: no task finished "
                                   f"for {self.stall_timeout:g} s; rerun (or allow longer)")
            self._check_workers(now)
            try:
                wait(pending, timeout=1.0, return_when="FIRST_COMPLETED")
            except TimeoutError:
                pass
            except Exception as e:
                raise _cluster_error(e) or e

    def results(self, futures: Sequence) -> list:
        """The futures' results, waited for under the watchdog (a result whose worker
        died before it arrived is waited for again, as Dask computes it again)."""
        while True:
            self.wait(futures)
            try:
                return [f.result(timeout=5) for f in futures]
            except TimeoutError:
                continue  # lost on the way: its task runs again
            except Exception as e:
                error = _cluster_error(e)
                if error is None:
                    raise
                raise error from None

    def _raise(self, future) -> None:
        try:
            e = future.exception(timeout=5)
        except Exception as got:  # a cancelled future raises here
            e = got
        error = _cluster_error(e) if e is not None else None
        if error is not None:
            raise error from None
        future.result()


def shard_groups(keys: np.ndarray, levels: int, groups: int) -> np.ndarray:
    """The group (0..groups-1) of each key's shard (the key's bits above ``levels``)."""
    k = np.asarray(keys, np.uint64) >> np.uint64(levels)
    code = (k[:, 0] << np.uint64(32)) | (k[:, 1] << np.uint64(16)) | k[:, 2]
    return ((code * _HASH) >> np.uint64(32)) % np.uint64(groups)


@dataclass(frozen=True)
class Window:
    """Frames ``start..stop-1`` of one input; ``first`` is the run's number (1-based, over
    all inputs, as in error messages) of frame ``start``; the frames taken are those the
    config's ``every``/``limit`` select, listed in ``take``."""

    input: str
    start: int
    stop: int
    first: int
    take: tuple


_OPENED: "OrderedDict[tuple, object]" = OrderedDict()


def _open(config: MappingConfig, name: str):
    """An input's captures, opened once per worker process (opening a layout reads its
    index files: tenths of a second that every window of it would pay again)."""
    try:
        changed = Path(name).stat().st_mtime_ns  # a long-lived worker sees new recordings
    except OSError:
        changed = None  # open_input says what is wrong
    key = (name, changed, config.input.dataloader,
           json.dumps(config.dataloader_options(), sort_keys=True, default=str))
    if key not in _OPENED:
        [(_, _OPENED[key])] = open_inputs(config, [name])
        while len(_OPENED) > 8:
            _OPENED.popitem(last=False)
    _OPENED.move_to_end(key)
    return _OPENED[key]


def _survey(config: MappingConfig, name: str) -> tuple:
    """(frame count, what the input's line says of it: pipeline.survey) of one input, read
    where it lies."""
    opened = _open(config, name)
    n = count(opened.captures)
    if n is None:
        n = sum(1 for _ in opened.captures)
    return n, survey(name, opened)


def plan(config: MappingConfig, counts: Sequence[tuple], batch: int) -> list:
    """The windows of a run: ``counts`` is (input, frame count) in order; each window holds
    up to ``batch`` of the frames that ``every`` and ``limit`` select, as build_map takes
    them."""
    windows, taken, first = [], 0, 1
    every, limit = config.input.every, config.input.limit
    for name, n in counts:
        selected = []
        for local in range(n):
            g = first + local
            if (g - 1) % every == 0 and not (limit and taken >= limit):
                selected.append(local)
                taken += 1
        for i in range(0, len(selected), batch):
            chunk = selected[i:i + batch]
            windows.append(Window(name, chunk[0], chunk[-1] + 1, first + chunk[0], tuple(chunk)))
        first += n
    return windows


def _frames(captures, start: int, stop: int):
    """Frames start..stop-1: the source's own window when it has one (depth folders read
    only those images), else by skipping."""
    window = getattr(captures, "window", None)
    if window is not None:
        return iter(window(start, stop))
    return itertools.islice(iter(captures), start, stop)


def _recorder(config: MappingConfig) -> OccupancyMap:
    return OccupancyMap(config.map.resolution, threads=1, **config.map_model())


def map_window(config: MappingConfig, window: Window, levels: int, groups: int) -> tuple:
    """The map step: (per group, the list of its slices of the window's update sets, in
    order; the window's totals)."""
    captures = _open(config, window.input).captures
    m = _recorder(config)
    totals = dict(frames=0, hits=0, free_rays=0, no_information=0, dropped=0)
    take = set(window.take)
    with m.recording() as sets:
        for local, capture in zip(range(window.start, window.stop),
                                  _frames(captures, window.start, window.stop)):
            if local not in take:
                continue
            try:
                r = insert_capture(m, capture, config)
            except ValueError as e:
                raise InputError(f"{window.input}: frame {window.first + local - window.start}: "
                                 f"{e}") from None
            totals["frames"] += 1
            for key in ("hits", "free_rays", "no_information", "dropped"):
                totals[key] += getattr(r, key)
    out = [[] for _ in range(groups)]
    for keys, log_odds in sets:
        g = shard_groups(keys, levels, groups)
        order = np.argsort(g, kind="stable")
        bounds = np.searchsorted(g[order], np.arange(groups + 1, dtype=np.uint64))
        for i in range(groups):
            idx = order[bounds[i]:bounds[i + 1]]
            if len(idx):
                out[i].append((keys[idx], log_odds[idx]))
    return out, totals


def _group_slices(mapped: tuple, group: int) -> list:
    return mapped[0][group]


def _totals(mapped: tuple) -> dict:
    return mapped[1]


def reduce_group(state: Optional[OccupancyMap], config: MappingConfig, *slices) -> OccupancyMap:
    """The reduce step: a group's map after its slices (each a list of per-frame update-set
    slices), in capture order; a new map (``state`` is not changed).

    ``state`` is not changed because Dask hands a task the very object a worker holds:
    changed in place, a map that Dask keeps (a future still refers to it) would hold the
    next map's contents, and recomputing a later map from it after a worker died would
    apply slices twice."""
    state = _recorder(config) if state is None else state.copy()
    for frame_slices in slices:
        for keys, log_odds in frame_slices:
            state.apply_update_set(keys, log_odds)
    return state


def compose_groups(levels: int, *states) -> OccupancyMap:
    """The compose step: one map from the group maps (emptied)."""
    parts = [s for s in states if s is not None]
    return OccupancyMap.compose(parts, levels)


def _worker_threads(client) -> int:
    return max(1, sum(client.nthreads().values()))


def build_map(config: MappingConfig, inputs: Optional[Sequence[str]], client,
              batch: int = DEFAULT_BATCH, groups: Optional[int] = None,
              on_frame: Optional[Callable[[str], None]] = None,
              stall_timeout: float = STALL_SECONDS) -> MappingResult:
    """:func:`octofuse.pipeline.build_map` on a Dask cluster: the same map, byte for byte
    (module docstring). Inputs must be readable by the workers at the same paths (a shared
    file system). ``batch`` frames per map task; ``groups`` shard groups (default twice
    the workers' threads). ``on_frame(input name)`` is called per inserted frame.

    Tasks whose workers die are run again (at most ALLOWED_FAILURES times on a local
    cluster), and a run that finishes gives the same bytes. ClusterError (one line) when
    the retries are used up, the cluster has had no worker for NO_WORKER_SECONDS, or no
    task finished for ``stall_timeout`` seconds."""
    if batch < 1:
        raise ValueError(f"batch must be >= 1, got {batch}")
    names = [str(n) for n in (config.input.inputs if inputs is None else inputs)]
    threads = _worker_threads(client)
    groups = 2 * threads if groups is None else int(groups)
    if groups < 1:
        raise ValueError(f"groups must be >= 1, got {groups}")
    levels = shard_levels_of(config.map.resolution)
    paths = [str(Path(n).resolve()) for n in names]  # the workers' working folders differ
    watchdog = _Watchdog(client, stall_timeout)
    surveyed = watchdog.results([client.submit(_survey, config, p, pure=False) for p in paths])
    result = MappingResult(OccupancyMap(config.map.resolution, **config.map_model()))
    result.dataloaders = [said["dataloader"] for _, said in surveyed]
    windows = plan(config, [(p, c) for p, (c, _) in zip(paths, surveyed)], batch)
    inserted = dict.fromkeys(paths, 0)

    start = time.perf_counter()
    states: list = [None] * groups
    in_flight: deque = deque()

    def finish(wave) -> None:
        totals_futures, reduces, wave_windows = wave
        for w, totals in zip(wave_windows, watchdog.results(totals_futures)):
            for key, value in totals.items():
                setattr(result, key, getattr(result, key) + value)
            inserted[w.input] += totals["frames"]
            if on_frame is not None:
                for _ in range(totals["frames"]):
                    on_frame(Path(w.input).name)
        watchdog.wait(reduces)  # the group maps stay on the workers; only errors come back

    for i in range(0, len(windows), threads):
        wave_windows = windows[i:i + threads]
        mapped = [client.submit(map_window, config, w, levels, groups, pure=False)
                  for w in wave_windows]
        totals = [client.submit(_totals, m, pure=False) for m in mapped]
        for g in range(groups):
            slices = [client.submit(_group_slices, m, g, pure=False) for m in mapped]
            states[g] = client.submit(reduce_group, states[g], config, *slices, pure=False)
        in_flight.append((totals, list(states), wave_windows))
        del mapped, slices
        if len(in_flight) >= 2:
            finish(in_flight.popleft())
    while in_flight:
        finish(in_flight.popleft())
    composed = client.submit(compose_groups, levels, *states, pure=False)
    del states
    [result.map] = watchdog.results([composed])
    result.map.threads = config.insertion.threads
    result.seconds = time.perf_counter() - start
    result.notes = [input_line(name, inserted[p], **said)
                    for name, p, (_, said) in zip(names, paths, surveyed)]
    return result


# -- many maps, and sweeps ------------------------------------------------------------------
def _one_map(config: MappingConfig, output: Optional[str], scene: Optional[str]) -> dict:
    """Builds one map where the task runs, saves it (if ``output``), scores it (if
    ``scene``): one row of a sweep."""
    from octofuse.pipeline import build_map as serial_build_map

    result = serial_build_map(config)
    m = result.map
    row = {"frames": result.frames, "seconds": round(result.seconds, 3),
           "frames_per_second": round(result.frames / result.seconds, 2)
           if result.seconds > 0 else None, **m.voxel_counts()}
    if output:
        config.save_with_map(output, m.to_bytes(Path(output).suffix.lstrip(".") or "bt"),
                             result.notes)
        row["output"] = output
    if scene:
        from octofuse.eval.metrics import grid_of, occupancy_scores
        from octofuse.eval.scenes import Scene, voxelize

        gt = voxelize(Scene.load(scene), config.map.resolution)
        scores = occupancy_scores(grid_of(m, gt), gt)
        row.update({k: scores[k] for k in ("precision", "recall", "f1", "free_recall",
                                            "known_fraction", "error_count")})
    return row


def _model_name(model) -> str:
    if model is None:
        return "sensor's own"
    if isinstance(model, str):
        return Path(model).name
    return f"{model[0]:g},{model[1]:g}"


def sweep(base: MappingConfig, inputs: Sequence[str], client,
          resolutions: Sequence[float] = (), camera_models: Sequence = (),
          laser_models: Sequence = (), scene: Optional[str] = None,
          maps_dir: Optional[str] = None,
          on_row: Optional[Callable[[dict], None]] = None) -> list:
    """One map per (input, resolution, camera model, laser model), each built by one task
    on the cluster (empty lists: the base config's value), scored against ``scene``'s
    ground truth when given; returns the table's rows in order. A model is (hit, miss) or
    a noise-model .json path. ``maps_dir``: the workers save every map there."""
    combos = list(itertools.product(inputs, resolutions or [base.map.resolution],
                                    camera_models or [base.sensors.camera_model],
                                    laser_models or [base.sensors.laser_model]))
    futures, rows = [], []
    for n, (name, res, cam, laser) in enumerate(combos):
        config = base.replace(inputs=[str(name)], resolution=float(res), camera_model=cam,
                              laser_model=laser, threads=1)
        output = None
        if maps_dir:
            output = str(Path(maps_dir) / f"{n:03d}_{Path(str(name)).stem}_{res:g}.bt")
        row = {"input": str(name), "resolution": float(res), "camera_model": _model_name(cam),
               "laser_model": _model_name(laser)}
        rows.append(row)
        futures.append(client.submit(_one_map, config, output, scene, pure=False))
    from distributed import as_completed

    index = {f.key: i for i, f in enumerate(futures)}
    for future in as_completed(futures):
        i = index[future.key]
        try:
            row = future.result()
        except Exception as e:
            error = _cluster_error(e)
            if error is None:
                raise
            raise error from None
        rows[i].update(row)
        if on_row is not None:
            on_row(rows[i])
    return rows
