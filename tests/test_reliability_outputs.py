"""Outputs that stay in step: a map and its config (``MAP.bt.yaml``) are written together,
the config records the map's size and SHA-256 so that a pair a killed run left out of step
is told apart, errors leave both as they were, and temporaries are named within the
folder's name limit and removed by the next write into the folder."""

import errno
import hashlib
import os
import random
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import OCTOFUSE, ROOT
from octofuse import OccupancyMap
from octofuse.cli import main
from octofuse.config import MappingConfig, sidecar_mismatch
from octofuse._support import files
from octofuse._support.files import (TEMP_MARK, OutputError, name_limit, remove_stale_temporaries,
                               temporary_name, write_atomic, write_together)

EXAMPLES = ROOT / "data" / "examples"
KINECT = EXAMPLES / "kinect_sequence.npz"
URG = EXAMPLES / "urg_sequence.npz"


def cli(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def temporaries(folder: Path) -> list:
    return sorted(p.name for p in folder.iterdir() if TEMP_MARK in p.name or ".tmp" in p.name)


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def dead_pid() -> int:
    return int(subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                              capture_output=True, text=True).stdout)


# -- the pair ------------------------------------------------------------------------------

def test_the_config_records_the_map_it_was_written_with(tmp_path, capsys):
    code, _, _ = cli(capsys, "convert", KINECT, "-o", tmp_path / "conv.bt")
    assert code == 0
    import yaml

    record = yaml.safe_load((tmp_path / "conv.bt.yaml").read_text())["map_file"]
    data = (tmp_path / "conv.bt").read_bytes()
    assert record == {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    assert sidecar_mismatch(tmp_path / "conv.bt.yaml") is None
    # the config still rebuilds the map (the record is not a config key)
    code, _, err = cli(capsys, "convert", "--config", tmp_path / "conv.bt.yaml",
                       "-o", tmp_path / "again.bt")
    assert code == 0 and "warning" not in err
    assert (tmp_path / "again.bt").read_bytes() == data


def test_info_and_convert_say_when_the_config_was_written_with_another_map(tmp_path, capsys):
    assert cli(capsys, "convert", KINECT, "-o", tmp_path / "conv.bt")[0] == 0
    assert cli(capsys, "convert", URG, "-o", tmp_path / "other.bt")[0] == 0
    os.replace(tmp_path / "other.bt", tmp_path / "conv.bt")  # the map of another run
    size = (tmp_path / "conv.bt").stat().st_size
    code, out, err = cli(capsys, "info", tmp_path / "conv.bt")
    assert code == 0 and "made by" not in out
    assert err.splitlines() == [
        f"octofuse: warning: conv.bt.yaml was written with another conv.bt (this one has "
        f"{size} bytes, not 10023): it may not say how this map was made (a run was stopped "
        "between writing the two, or one was replaced)"]
    code, out, err = cli(capsys, "info", tmp_path / "conv.bt", "--json")
    import json

    assert json.loads(out)["made_by"]["matches_map"] is False
    code, _, err = cli(capsys, "convert", "--config", tmp_path / "conv.bt.yaml",
                       "-o", tmp_path / "again.bt")
    assert code == 0 and err.splitlines()[0].startswith(
        "octofuse: warning: conv.bt.yaml was written with another conv.bt")
    # same size, other bytes: told by the SHA-256
    data = bytearray((tmp_path / "again.bt").read_bytes())
    data[-1] ^= 1
    (tmp_path / "again.bt").write_bytes(bytes(data))
    assert "another SHA-256" in sidecar_mismatch(tmp_path / "again.bt.yaml")


def test_a_run_killed_between_the_two_renames_leaves_a_pair_that_info_calls_out(tmp_path,
                                                                                 capsys):
    assert cli(capsys, "convert", URG, "-o", tmp_path / "conv.bt")[0] == 0
    old_map = (tmp_path / "conv.bt").read_bytes()
    # the process dies right after its first rename (the config's), as SIGKILL would
    die_after_first_rename = (
        "import os, sys\n"
        "real, calls = os.replace, []\n"
        "def replace(a, b):\n"
        "    calls.append(b)\n"
        "    if len(calls) == 2: os._exit(9)\n"
        "    real(a, b)\n"
        "os.replace = replace\n"
        "from octofuse.cli import main\n"
        "main(sys.argv[1:])\n")
    r = subprocess.run([sys.executable, "-c", die_after_first_rename, "convert", str(KINECT),
                        "-o", str(tmp_path / "conv.bt")], capture_output=True, text=True)
    assert r.returncode == 9
    assert (tmp_path / "conv.bt").read_bytes() == old_map  # the old map, the new config
    # the new map's temporary (never renamed) and the links to the old files kept for a
    # roll back, all named as temporaries of this process
    left = temporaries(tmp_path)
    assert sorted(n.rsplit(TEMP_MARK, 1)[1] for n in left) == [".bt", ".bt", ".yaml"]
    assert len({n.rsplit(".", 3)[1].split("-")[0] for n in left}) == 1  # one (dead) PID
    code, _, err = cli(capsys, "info", tmp_path / "conv.bt")
    assert code == 0 and "conv.bt.yaml was written with another conv.bt" in err
    # the next write into the folder removes the dead run's temporary
    assert cli(capsys, "convert", KINECT, "-o", tmp_path / "next.bt")[0] == 0
    assert temporaries(tmp_path) == []


def _state(folder: Path, names) -> tuple:
    """What a watcher sees change when a run starts writing: the files' identities and
    the folder's names."""
    def ident(p):
        try:
            st = os.stat(p)
        except OSError:
            return None
        return st.st_ino, st.st_mtime_ns

    return tuple(ident(folder / n) for n in names), tuple(sorted(os.listdir(folder)))


def test_convert_killed_at_random_times_leaves_pairs_in_step_or_says_so(tmp_path, capsys):
    """20 convert runs killed (SIGKILL) at random times: half at a random moment of the
    run, half a random 0-30 ms after the run starts writing into the folder (where a map
    used to be left beside the previous run's config). After each, the map and its config
    are from the same run, or info says they are not; the next complete run leaves no
    temporaries."""
    out = tmp_path / "conv.bt"
    maps = {}  # input -> the bytes a complete run writes
    for src in (KINECT, URG):
        start = time.monotonic()
        subprocess.run([*OCTOFUSE, "convert", str(src), "-o", str(out)], check=True,
                       capture_output=True)
        took = time.monotonic() - start
        maps[src.name] = out.read_bytes()
    rng = random.Random(7)
    outcomes = {"in step": 0, "told": 0}
    import yaml

    for i in range(20):
        src = (KINECT, URG)[i % 2]
        before = _state(tmp_path, ("conv.bt", "conv.bt.yaml"))
        p = subprocess.Popen([*OCTOFUSE, "convert", str(src), "-o", str(out)],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        if i % 4 < 2:
            time.sleep(took * rng.uniform(0.3, 1.05))
        else:
            deadline = time.monotonic() + 10 * took
            while p.poll() is None and time.monotonic() < deadline and \
                    _state(tmp_path, ("conv.bt", "conv.bt.yaml")) == before:
                pass
            time.sleep(rng.uniform(0, 0.03))
        p.kill()
        p.wait()
        config = yaml.safe_load((tmp_path / "conv.bt.yaml").read_text())
        made_from = Path(config["input"]["inputs"][0]).name
        code, _, err = cli(capsys, "info", out)
        assert code == 0
        if out.read_bytes() == maps[made_from]:
            assert "warning" not in err
            outcomes["in step"] += 1
        else:  # out of step: said
            assert "conv.bt.yaml was written with another conv.bt" in err, i
            outcomes["told"] += 1
    assert sum(outcomes.values()) == 20
    subprocess.run([*OCTOFUSE, "convert", str(KINECT), "-o", str(tmp_path / "last.bt")],
                   check=True, capture_output=True)
    assert temporaries(tmp_path) == []


def test_a_full_disk_while_writing_the_config_leaves_the_old_pair(tmp_path, capsys,
                                                                  monkeypatch):
    assert cli(capsys, "convert", URG, "-o", tmp_path / "d.bt")[0] == 0
    old = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    real_write_text = Path.write_text

    def full_disk(self, *args, **kwargs):
        if self.suffix == ".yaml":
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_write_text(self, *args, **kwargs)

    monkeypatch.setattr(Path, "write_text", full_disk)
    code, _, err = cli(capsys, "convert", KINECT, "-o", tmp_path / "d.bt")
    assert code == 2
    # (after the input's note line: what read it)
    assert [line for line in err.splitlines() if not line.startswith("octofuse: note:")] == [
        "octofuse: error: " + str(tmp_path / "d.bt.yaml") + ": cannot write (No space left on device)"]
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == old
    # without an old pair: nothing is left
    code, _, err = cli(capsys, "convert", KINECT, "-o", tmp_path / "new.bt")
    assert code == 2 and not (tmp_path / "new.bt").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.bt", "d.bt.yaml"]


def test_a_failed_rename_puts_back_what_was_already_replaced(tmp_path, monkeypatch):
    first, second, third = tmp_path / "a.bt.yaml", tmp_path / "a.bt", tmp_path / "b.txt"
    first.write_text("old config")
    second.write_bytes(b"old map")
    real_replace = os.replace

    def replace(src, dst):
        if Path(dst).name == "a.bt":
            raise OSError(errno.EIO, os.strerror(errno.EIO))
        real_replace(src, dst)

    monkeypatch.setattr(os, "replace", replace)
    with pytest.raises(OutputError, match=r"a.bt: cannot write \(Input/output error\)"):
        write_together([(first, lambda t: t.write_text("new config")),
                        (second, lambda t: t.write_bytes(b"new map"))])
    assert first.read_text() == "old config" and second.read_bytes() == b"old map"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.bt", "a.bt.yaml"]
    # a target that did not exist is removed again
    with pytest.raises(OutputError):
        write_together([(third, lambda t: t.write_text("new")),
                        (second, lambda t: t.write_bytes(b"new map"))])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.bt", "a.bt.yaml"]


def test_save_with_map_writes_both_or_neither(tmp_path):
    m = OccupancyMap(0.1)
    m.insert_point_cloud([[1.0, 0, 0]], (0, 0, 0))
    data = m.to_bytes("bt")
    config = MappingConfig(resolution=0.1, inputs=[str(KINECT)])
    map_path, config_path = config.save_with_map(tmp_path / "m.bt", data, ["a note"])
    assert map_path.read_bytes() == data and config_path.name == "m.bt.yaml"
    loaded = MappingConfig.load(config_path)
    assert loaded.map.resolution == 0.1 and Path(loaded.input.inputs[0]).resolve() == KINECT
    assert sidecar_mismatch(config_path) is None


# -- temporaries ---------------------------------------------------------------------------

def test_temporaries_are_recognisable_and_fit_the_name_limit(tmp_path):
    limit = name_limit(tmp_path)
    assert limit == os.pathconf(tmp_path, "PC_NAME_MAX")
    for name in ("m.bt", "a" * 237 + ".bt", "é" * 120 + ".bt", "x." + "y" * 250,
                 "b" * (limit - 3) + ".ot"):
        tmp = temporary_name(Path(name), limit)
        assert len(os.fsencode(tmp)) <= limit and TEMP_MARK in tmp, name
        assert tmp.startswith(".") and f".{os.getpid()}-" in tmp
    assert temporary_name(Path("m.npy"), limit).endswith(TEMP_MARK + ".npy")  # suffix kept


def test_a_legal_long_name_saves_and_an_overlong_one_is_refused_naming_it(tmp_path):
    m = OccupancyMap(0.1)
    long_name = tmp_path / ("a" * 237 + ".bt")  # 240 bytes: legal
    m.save(long_name)
    assert os.listdir(tmp_path) == [long_name.name]
    assert OccupancyMap.load(long_name).resolution == 0.1
    too_long = tmp_path / ("b" * 256 + ".bt")
    with pytest.raises(OutputError, match=r"b\.bt: name too long \(259 bytes; the folder's "
                                          r"file system allows 255\)") as e:
        m.save(too_long)
    assert e.value.errno == errno.ENAMETOOLONG
    assert os.listdir(tmp_path) == [long_name.name]


def test_a_symlink_loop_is_refused_and_stays_a_link(tmp_path, capsys):
    loop = tmp_path / "loop.bt"
    loop.symlink_to("loop.bt")
    with pytest.raises(OutputError, match="loop.bt: is a symbolic link that leads back to "
                                          "itself"):
        OccupancyMap(0.1).save(loop)
    assert loop.is_symlink() and os.readlink(loop) == "loop.bt"
    a, b = tmp_path / "a.bt", tmp_path / "b.bt"
    a.symlink_to(b)
    b.symlink_to(a)
    code, _, err = cli(capsys, "convert", KINECT, "-o", a)
    assert code == 2 and "a.bt: is a symbolic link that leads back to itself" in err
    assert a.is_symlink() and b.is_symlink() and temporaries(tmp_path) == []


def test_the_next_write_in_the_folder_removes_dead_runs_temporaries(tmp_path):
    host = files._HOST
    dead = tmp_path / f".conv.{dead_pid()}-{host}-0123abcd{TEMP_MARK}.bt"
    dead_config = tmp_path / f".conv.bt.{dead_pid()}-{host}-4567cdef{TEMP_MARK}.yaml"
    alive = tmp_path / f".conv.{os.getppid()}-{host}-89abcdef{TEMP_MARK}.bt"  # still running
    other_host = tmp_path / f".conv.{dead_pid()}-{'0000' if host != '0000' else '1111'}-" \
                            f"01234567{TEMP_MARK}.bt"
    old_other_host = tmp_path / f".x.{dead_pid()}-{'0000' if host != '0000' else '1111'}-" \
                                f"76543210{TEMP_MARK}.bt"
    not_ours = tmp_path / ".conv.123.tmp.bt"
    for p in (dead, dead_config, alive, other_host, old_other_host, not_ours):
        p.write_bytes(b"half")
    day_ago = time.time() - files.STALE_SECONDS - 60
    os.utime(old_other_host, (day_ago, day_ago))
    write_atomic(tmp_path / "unrelated.txt", lambda t: t.write_text("x"))
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [alive.name, other_host.name, not_ours.name, "unrelated.txt"])
    assert remove_stale_temporaries(tmp_path / "unrelated.txt") == []
