"""Pieces the commands share: the user-error type, checked argument types, the sensor-model
options, output checks, and the map summary the commands print."""

from __future__ import annotations

import argparse
import errno
import os
import sys
import tempfile
from pathlib import Path
from typing import Sequence

import numpy as np

from octofuse._support.validate import check_sensor_model
from octofuse.map import OccupancyMap
from octofuse.sensors import XTION_PAPER_MODEL

EXIT_USAGE = 2


class UsageError(Exception):
    """A user error: reported in one line, exit code 2."""


class HelpFormatter(argparse.HelpFormatter):
    """argparse's help, with each option's default appended (except None and False, and
    where the help already says it: "default" or "(VALUE)")."""

    def _get_help_string(self, action):
        text = action.help or ""
        if ("%(default)" in text or not action.option_strings or action.default is None
                or action.default is False or action.default == argparse.SUPPRESS
                or "default" in text.lower() or f"({action.default})" in text):
            return text
        return f"{text} (default: %(default)s)"


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line ``octofuse: error: COMMAND: ...``, exit
    code 2, without the usage block (``--help`` prints that). Options are taken by their whole
    names only: an abbreviation can mean another option (``--range`` was ``--range-mode``)."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message: str):
        command = self.prog.split(" ", 1)[1] + ": " if " " in self.prog else ""
        fail(f"{command}{message} (see '{self.prog} --help')")
        sys.exit(EXIT_USAGE)

    def parse_args(self, args=None, namespace=None):
        args = _join_dash_values(sys.argv[1:] if args is None else list(args))
        # arguments a command does not take are left over by its own parser and reported by
        # the top one: report them as the command's, pointing to the command's help
        parsed, extras = self.parse_known_args(args, namespace)
        if extras:
            command = self._command_parser(parsed)
            (command or self).error(f"unrecognized arguments: {' '.join(extras)}")
        return parsed

    def _command_parser(self, parsed):
        for action in self._actions:
            if isinstance(action, argparse._SubParsersAction):
                return action.choices.get(getattr(parsed, action.dest, None))
        return None


class _FormerName(argparse.Action):
    """An option's former name: sets the option's value, and says in one warning line the
    name it has now."""

    def __init__(self, option_strings, dest, now: str, **kwargs) -> None:
        super().__init__(option_strings, dest, **kwargs)
        self.now = now

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        print(f"octofuse: warning: {option_string} is now {self.now}", file=sys.stderr)
        setattr(namespace, self.dest, values)


def add_former_name(parser, former: str, action: argparse.Action) -> None:
    """``former`` as a former name of ``action``'s option (one taking a value): it still
    works, hidden from the help, and warns."""
    parser.add_argument(former, action=_FormerName, now=action.option_strings[-1],
                        dest=action.dest, type=action.type, choices=action.choices,
                        nargs=action.nargs, metavar=action.metavar, default=argparse.SUPPRESS,
                        help=argparse.SUPPRESS)


#: options whose values start with a dash (argparse would read "--up -y" as two options)
DASH_VALUES = {"--up": ("-x", "-y", "-z")}


def _join_dash_values(args: list) -> list:
    """``--up -y`` as ``--up=-y``."""
    out = []
    for arg in map(str, args):
        if out and out[-1] in DASH_VALUES and arg.lower() in DASH_VALUES[out[-1]]:
            out[-1] = f"{out[-1]}={arg}"
        else:
            out.append(arg)
    return out


#: the longest line an error, warning or note is printed as (characters)
MAX_LINE = 300


def one_line(text: str) -> str:
    return "; ".join(part.strip() for part in str(text).splitlines() if part.strip())


def short_line(text: str, limit: int = MAX_LINE) -> str:
    """``text`` on one line of at most ``limit`` characters: a longer one keeps its start
    (the file it names) and its end (the reason), with `` ... `` between."""
    line = one_line(text)
    if len(line) <= limit:
        return line
    tail = limit // 4
    return line[:limit - tail - 5] + " ... " + line[-tail:]


def fail(message: str) -> int:
    """Prints ``octofuse: error: MESSAGE`` on one line (of at most MAX_LINE characters);
    returns the exit code 2."""
    print(short_line(f"octofuse: error: {message}"), file=sys.stderr)
    return EXIT_USAGE


_OS_ERRORS = {
    errno.ENOENT: "no such file or folder", errno.EEXIST: "exists already",
    errno.EISDIR: "is a folder", errno.ENOTDIR: "a part of the path is not a folder",
    errno.EACCES: "permission denied", errno.EPERM: "not permitted",
    errno.EROFS: "on a read-only file system", errno.ENOSPC: "no space left on the device",
    errno.EDQUOT: "disk quota exceeded", errno.ENAMETOOLONG: "name too long",
    errno.ELOOP: "too many symbolic links", errno.EMFILE: "too many open files",
    errno.EIO: "input/output error", errno.ENOTEMPTY: "folder not empty",
    errno.EXDEV: "on another file system",
}


def os_error_words(e: OSError) -> str:
    """An OSError in words: ``PATH: is a folder`` rather than ``[Errno 21] Is a directory``."""
    if e.errno is None:  # raised by octofuse with its own message
        return str(e)
    words = _OS_ERRORS.get(e.errno, (e.strerror or str(e)).lower())
    return f"{e.filename}: {words}" if e.filename else words


def _make_writable_folder(folder: Path, what: Path) -> None:
    """Creates ``folder`` (and its parents) and checks a file can be created in it."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=".octofuse-check.", dir=folder)
    except OSError as e:
        existing = next((p for p in (folder, *folder.parents) if p.exists()), Path("."))
        if not existing.is_dir():
            raise UsageError(f"{what}: {existing} is not a folder") from None
        why = {errno.EACCES: "permission denied", errno.EPERM: "not permitted",
               errno.EROFS: "a read-only file system", errno.ENOSPC: "no space left",
               errno.EDQUOT: "disk quota exceeded"}.get(e.errno)
        raise UsageError(f"{what}: cannot write into {existing}"
                         + (f" ({why})" if why else "")) from None
    os.close(fd)
    os.unlink(name)


def check_output_folder(folder: str | os.PathLike) -> Path:
    """An output folder: created if missing, and writable; else a UsageError in words."""
    out = Path(folder)
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out}: output exists and is a file, not a folder")
    _make_writable_folder(out, out)
    return out


def checked(convert, ok, what: str, kind: str = "number"):
    """An argparse type: ``convert`` the text, then require ``ok(value)`` ("must ``what``")."""
    def parse(text: str):
        try:
            value = convert(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a {kind}: {text!r}") from None
        if not ok(value):
            raise argparse.ArgumentTypeError(f"must {what}, got {value}")
        return value
    return parse


probability = checked(float, lambda v: 0.0 < v < 1.0, "lie in (0, 1)")
positive = checked(float, lambda v: bool(np.isfinite(v) and v > 0), "be > 0")
count_type = checked(int, lambda v: v >= 1, "be >= 1", "whole number")


def preset(lookup):
    """An argparse type: the name of a sensor preset, by ``lookup``
    (:func:`octofuse.sensors.camera_preset` or ``laser_preset``), which names the known ones
    when it is none of them; gives the preset's own name."""
    def parse(text: str) -> str:
        try:
            return lookup(text).name
        except ValueError as e:
            raise argparse.ArgumentTypeError(str(e)) from None
    return parse


MODEL_PRESETS = {"xtion_paper": XTION_PAPER_MODEL, "octomap": {"prob_hit": 0.7, "prob_miss": 0.4}}
MODEL_HELP = ("HIT,MISS probabilities or a preset: "
              + ", ".join(f"{k} ({v['prob_hit']},{v['prob_miss']})" for k, v in MODEL_PRESETS.items()))


def sensor_model(text: str):
    """``HIT,MISS`` probabilities, the name of a preset model (``xtion_paper``), or a noise
    model file (``FILE.json``, octofuse.sensors.noise: the range-dependent model), returned as its
    path once it has been read."""
    if text.lower().endswith(".json"):
        from octofuse.sensors.noise import NoiseModel

        try:
            NoiseModel.load(text)
        except (OSError, ValueError) as e:
            raise argparse.ArgumentTypeError(str(e)) from None
        return text
    if text in MODEL_PRESETS:
        return MODEL_PRESETS[text]["prob_hit"], MODEL_PRESETS[text]["prob_miss"]
    parts = text.split(",")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(
            f"expected HIT,MISS or one of {', '.join(MODEL_PRESETS)}, got {text!r}")
    return probability(parts[0]), probability(parts[1])


ALLOW_HELP = ("accept hit/miss models that cannot mark anything (hit <= 0.5, miss >= 0.5, or "
              "hit < miss); refused otherwise")


def check_model_options(hit=None, miss=None, camera_model=None, laser_model=None,
                        allow: bool = False, default=(0.7, 0.4)) -> None:
    """Refuses --prob-hit/--prob-miss/--camera-model/--laser-model combinations that cannot
    mark anything, naming the options (before any work is done)."""
    if allow:
        return
    for option, model in (("--camera-model", camera_model), ("--laser-model", laser_model),
                          (None, None)):
        if isinstance(model, str):  # a noise-model file: its own range-dependent model
            model = None
        h = hit if hit is not None else (model[0] if model else None)
        m = miss if miss is not None else (model[1] if model else None)
        if h is None and m is None:
            continue
        names = [n for n, v in ((option, model), ("--prob-hit", hit),
                                ("--prob-miss", miss)) if n and v is not None]
        try:
            check_sensor_model(default[0] if h is None else h, default[1] if m is None else m)
        except ValueError as e:
            text = str(e).split(" (allow")[0].replace("prob_hit", "hit").replace("prob_miss", "miss")
            raise UsageError(f"{' '.join(names)}: {text} (--allow-uninformative-model inserts "
                             "with it anyway)") from None


def check_output(output: str, suffixes: Sequence[str], inputs: Sequence[str] = ()) -> Path:
    """An output file: a known suffix, not an input, not a folder, its folder created and
    writable; else a UsageError in words."""
    out = Path(output)
    if out.suffix.lower() not in suffixes:
        raise UsageError(f"{out}: unknown output format {out.suffix or '(none)'!r}; "
                         f"use {' or '.join(suffixes)}")
    for name in inputs:
        if Path(name).exists() and os.path.realpath(name) == os.path.realpath(out):
            raise UsageError(f"{out}: refusing to overwrite an input")
    if out.is_dir():
        raise UsageError(f"{out}: output exists and is a folder")
    _make_writable_folder(out.parent, out)
    return out


COUNTS_NOTE = ("voxels: cells of the finest resolution (a pruned leaf counts as the voxels it "
               "covers); nodes and leaves: of the pruned tree as stored in the file "
               "(docs/formats.md)")


def map_summary(m: OccupancyMap) -> dict:
    """The counts ``info`` prints (and ``convert``, of the tree it saved): one meaning each,
    see COUNTS_NOTE."""
    st = m.stats
    bounds = m.bounds
    voxels = m.voxel_counts()
    return {
        "resolution": st.resolution, "occupied_voxels": voxels["occupied"],
        "free_voxels": voxels["free"], "nodes": st.nodes, "leaves": st.leaves,
        "occupied_leaves": st.occupied_leaves, "free_leaves": st.free_leaves,
        "occupied_volume_m3": round(st.occupied_volume, 6),
        "free_volume_m3": round(st.free_volume, 6), "memory_bytes": st.memory_bytes,
        "bounds_min": None if bounds is None else [round(v, 6) for v in bounds[0].tolist()],
        "bounds_max": None if bounds is None else [round(v, 6) for v in bounds[1].tolist()],
    }


def print_table(d: dict) -> None:
    width = max(len(k) for k in d)
    for k, v in d.items():
        print(f"  {k:<{width}}  {v}")


def read_poses(path: str) -> np.ndarray:
    """Body poses (F, 4, 4) from .npy, or text rows of 'x y yaw' or 16 numbers."""
    from octofuse.poses import as_pose, planar_pose

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such poses file")
    try:
        if p.suffix == ".npy":
            a = np.load(p, allow_pickle=False)
        else:
            a = np.loadtxt(p, ndmin=2, comments="#")
            if a.shape[1] == 3:
                a = np.stack([planar_pose(x, y, yaw) for x, y, yaw in a])
            elif a.shape[1] == 16:
                a = a.reshape(-1, 4, 4)
            else:
                raise ValueError(f"rows have {a.shape[1]} numbers, expected 3 or 16")
        a = np.asarray(a, float).reshape(-1, 4, 4)
        return np.stack([as_pose(q, f"pose {i + 1}") for i, q in enumerate(a)])
    except ValueError as e:
        raise UsageError(f"{p}: {e}") from None


