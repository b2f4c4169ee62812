"""Atomic file writes: a temporary file in the target's folder, then a rename.

The temporary file is ``.NAME.PID-XXXXXXXX.tmp.EXT`` beside the target (the suffix kept:
some writers choose the format by it). A process killed during a write leaves it behind;
the next write of the same target removes such files whose process is gone. A target
that is a symbolic link is written through it (the link stays, its target is replaced),
and an existing target keeps its permission bits.
"""

from __future__ import annotations

import os
import re
import secrets
import stat
import time
from pathlib import Path
from typing import Callable

# Left-overs older than this are removed even when their PID is alive again (PIDs are
# reused), or when they come from another host (the PID then means nothing here).
STALE_SECONDS = 24 * 3600


class OutputError(OSError):
    """A file that could not be written (disk full, read-only, no permission): the message
    names the file and the reason."""

    def __str__(self) -> str:
        return str(self.strerror)


def _default_mode() -> int:
    """The permission bits a newly created file gets (0o666 less the umask)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # e.g. EPERM: it exists, run by someone else
        return True
    return True


def remove_stale_temporaries(target: Path) -> list[Path]:
    """Removes this module's left-over temporary files of ``target`` (from writes that were
    killed): those whose process is gone, and any older than a day. Returns them."""
    folder = target.parent if str(target.parent) else Path(".")
    pattern = re.compile(re.escape(f".{target.stem}.") + r"(?:(\d+)-)?[A-Za-z0-9_]{8}" +
                         re.escape(f".tmp{target.suffix}") + "$")
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    now = time.time()
    for entry in entries:
        match = pattern.match(entry.name)
        if not match:
            continue
        try:
            st = entry.stat(follow_symlinks=False)
            if not stat.S_ISREG(st.st_mode):
                continue
            pid = match.group(1)
            old = now - st.st_mtime > STALE_SECONDS
            if old or (pid is not None and int(pid) != os.getpid() and not _pid_alive(int(pid))):
                os.unlink(entry.path)
                removed.append(Path(entry.path))
        except (OSError, ValueError):
            continue
    return removed


def write_atomic(path: str | os.PathLike, write: Callable[[Path], None]) -> Path:
    """Calls ``write(tmp)`` on a temporary path beside ``path``, then renames it over ``path``.

    On any failure the temporary file is removed and an existing ``path`` is left intact;
    an OSError while writing names ``path`` (not the temporary file).
    """
    target = Path(path)
    if target.is_symlink():  # write through the link: the file it points to is replaced
        target = Path(os.path.realpath(target))
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise FileNotFoundError(f"{target}: folder {folder} does not exist")
    try:
        mode = stat.S_IMODE(os.stat(target).st_mode)
    except OSError:
        mode = _default_mode()
    tmp = None
    try:
        for _ in range(100):
            candidate = folder / f".{target.stem}.{os.getpid()}-{secrets.token_hex(4)}.tmp{target.suffix}"
            try:
                fd = os.open(candidate, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            except FileExistsError:
                continue
            os.close(fd)
            tmp = candidate
            break
        else:
            raise FileExistsError(f"{target}: no free temporary file name in {folder}")
        write(tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, target)
    except BaseException as e:
        if tmp is not None:
            try:
                tmp.unlink(missing_ok=True)
            except OSError:
                pass
        if isinstance(e, OSError) and not isinstance(e, (OutputError, FileNotFoundError)):
            raise OutputError(e.errno, f"{target}: cannot write ({e.strerror or e})") from None
        raise
    remove_stale_temporaries(target)
    return target


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> Path:
    """Writes ``data`` to ``path`` atomically."""
    return write_atomic(path, lambda tmp: tmp.write_bytes(data))
