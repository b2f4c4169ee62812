"""Atomic file writes: a temporary file in the target's folder, then a rename.

The temporary file is ``.NAME.PID-HOST-XXXXXXXX.octofuse-tmp.EXT`` beside the target (the
suffix kept: some writers choose the format by it; NAME shortened so that the whole name
fits the folder's name limit, ``PC_NAME_MAX``). A process killed during a write leaves it
behind; the next write into the same folder removes such files whose process is gone (and
any older than a day). A target that is a symbolic link is written through it (the link
stays, its target is replaced); a link that cannot be resolved (a loop) is refused. An
existing target keeps its permission bits.

:func:`write_together` writes several files (a map and its config) so that an error leaves
all of them as they were: every temporary is written first, then they are renamed in turn,
and a failed rename puts the ones already renamed back.
"""

from __future__ import annotations

import errno
import hashlib
import os
import re
import secrets
import socket
import stat
import time
from pathlib import Path
from typing import Callable, Sequence

# Left-overs older than this are removed even when their PID is alive again (PIDs are
# reused), or when they come from another host (the PID then means nothing here).
STALE_SECONDS = 24 * 3600
#: the mark of this module's temporary files
TEMP_MARK = ".octofuse-tmp"
_HOST = hashlib.sha1(socket.gethostname().encode()).hexdigest()[:4]
# .NAME.PID-HOST-RANDOM.octofuse-tmp[.EXT]
_TEMPORARY = re.compile(r"\.(?:.*\.)?(\d+)-([0-9a-f]{4})-[0-9a-f]{8}"
                        + re.escape(TEMP_MARK) + r"(?:\.[^.]*)?")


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


def name_limit(folder: Path) -> int:
    """The longest file name (bytes) the folder's file system takes (255 if it does not say)."""
    try:
        limit = os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError):
        return 255
    return limit if limit and limit > 0 else 255


def _fit(text: str, size: int) -> str:
    """``text`` cut to at most ``size`` bytes in the file system's encoding (whole
    characters only)."""
    while len(os.fsencode(text)) > size:
        text = text[:-1]
    return text


def temporary_name(target: Path, limit: int = 255) -> str:
    """A temporary's name for ``target``: recognisable (:data:`TEMP_MARK`), with the
    writer's PID and host, and at most ``limit`` bytes long (the target's stem shortened)."""
    tag = f".{os.getpid()}-{_HOST}-{secrets.token_hex(4)}{TEMP_MARK}"
    suffix = target.suffix
    room = limit - len(os.fsencode("." + tag + suffix))
    if room < 0:  # a suffix longer than the name limit allows beside the tag
        suffix = _fit(suffix, len(os.fsencode(suffix)) + room)
        room = 0
    return "." + _fit(target.stem, room) + tag + suffix


def remove_stale_temporaries(target: Path) -> list[Path]:
    """Removes left-over temporary files in ``target``'s folder (from writes that were
    killed): those of this host whose process is gone, and any older than a day (also the
    older ``.NAME.PID-XXXXXXXX.tmp.EXT`` form of ``target``'s own). Returns them."""
    folder = target.parent if str(target.parent) else Path(".")
    legacy = re.compile(re.escape(f".{target.stem}.") + r"(?:(\d+)-)?[A-Za-z0-9_]{8}" +
                        re.escape(f".tmp{target.suffix}"))
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    now = time.time()
    for entry in entries:
        if not entry.name.startswith("."):
            continue
        match = _TEMPORARY.fullmatch(entry.name)
        if match:
            pid, host = match.group(1), match.group(2)
            if host != _HOST:
                pid = None  # another host's process: only its age tells
        else:
            match = legacy.fullmatch(entry.name)
            if not match:
                continue
            pid = match.group(1)
        try:
            st = entry.stat(follow_symlinks=False)
            if not stat.S_ISREG(st.st_mode):
                continue
            old = now - st.st_mtime > STALE_SECONDS
            if old or (pid is not None and int(pid) != os.getpid() and not _pid_alive(int(pid))):
                os.unlink(entry.path)
                removed.append(Path(entry.path))
        except (OSError, ValueError):
            continue
    return removed


def _resolve_target(path: str | os.PathLike) -> Path:
    """The file a write of ``path`` replaces: ``path``, or the file its link points to."""
    given = Path(path)
    _check_name_length(given)
    target = given
    if given.is_symlink():  # write through the link: the file it points to is replaced
        try:
            os.stat(given)
        except OSError as e:
            if e.errno == errno.ELOOP:
                raise OutputError(errno.ELOOP, f"{given}: is a symbolic link that leads back "
                                  "to itself (a loop); nothing written") from None
        target = Path(os.path.realpath(given))
        if target.is_symlink():  # realpath gave up on it
            raise OutputError(errno.ELOOP, f"{given}: is a symbolic link that cannot be "
                              "resolved; nothing written")
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise FileNotFoundError(f"{target}: folder {folder} does not exist")
    _check_name_length(target)
    return target


def _check_name_length(target: Path) -> None:
    folder = target.parent if str(target.parent) else Path(".")
    size = len(os.fsencode(target.name))
    limit = name_limit(folder) if folder.is_dir() else None
    if limit is not None and size > limit:
        raise OutputError(errno.ENAMETOOLONG, f"{target}: name too long ({size} bytes; the "
                          f"folder's file system allows {limit})")


def _as_output_error(e: BaseException, target: Path) -> BaseException:
    if isinstance(e, OSError) and not isinstance(e, (OutputError, FileNotFoundError)):
        return OutputError(e.errno, f"{target}: cannot write ({e.strerror or e})")
    return e


def _unlink_quietly(path) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass


def _create_temporary(target: Path) -> Path:
    folder = target.parent if str(target.parent) else Path(".")
    limit = name_limit(folder)
    for _ in range(100):
        candidate = folder / temporary_name(target, limit)
        try:
            fd = os.open(candidate, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        except FileExistsError:
            continue
        os.close(fd)
        return candidate
    raise FileExistsError(errno.EEXIST, f"{target}: no free temporary file name in {folder}")


def _sync_folder(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_together(items: Sequence[tuple]) -> list[Path]:
    """Writes several files, each ``(path, write)`` with ``write(tmp)`` filling a temporary
    beside ``path``; returns the targets.

    Every temporary is written (and synced) before any target is replaced, so an error
    while writing (a full disk) leaves every target as it was. The targets are then
    replaced in the order given; if one cannot be, those already replaced get their old
    contents back (or are removed, if they did not exist). A process killed between two
    renames leaves the first ones new: readers of a pair tell by what the second records
    (a map's config records the map's size and SHA-256). An OSError names its target.
    """
    targets = [_resolve_target(path) for path, _ in items]
    for target in dict.fromkeys(targets):
        remove_stale_temporaries(target)
    temporaries: list = []
    backups: list = []  # (target, backup or None) of the targets already replaced
    current = targets[0] if targets else None
    try:
        for target, (_, write) in zip(targets, items):
            current = target
            try:
                mode = stat.S_IMODE(os.stat(target).st_mode)
            except OSError:
                mode = _default_mode()
            tmp = _create_temporary(target)
            temporaries.append(tmp)
            write(tmp)
            with open(tmp, "rb+") as f:
                os.fsync(f.fileno())
            os.chmod(tmp, mode)
        for target, tmp in zip(targets, temporaries):
            current = target
            backup = None
            if len(targets) > 1 and os.path.lexists(target):
                backup = _create_temporary(target)  # a name; the old file is linked there
                os.unlink(backup)
                try:
                    os.link(target, backup)
                except OSError:  # no hard links here: a failure removes the new file
                    backup = None
            try:
                os.replace(tmp, target)
            except BaseException:
                if backup is not None:
                    _unlink_quietly(backup)
                raise
            backups.append((target, backup))
        for target in dict.fromkeys(targets):
            _sync_folder(target.parent if str(target.parent) else Path("."))
    except BaseException as e:
        for target, backup in reversed(backups):
            try:
                if backup is not None:
                    os.replace(backup, target)
                else:
                    os.unlink(target)
            except OSError:
                pass
        for tmp in temporaries:
            _unlink_quietly(tmp)
        error = _as_output_error(e, current)
        if error is e:
            raise
        raise error from None
    for _, backup in backups:
        if backup is not None:
            _unlink_quietly(backup)
    return targets


def write_atomic(path: str | os.PathLike, write: Callable[[Path], None]) -> Path:
    """Calls ``write(tmp)`` on a temporary path beside ``path``, then renames it over ``path``.

    On any failure the temporary file is removed and an existing ``path`` is left intact;
    an OSError while writing names ``path`` (not the temporary file).
    """
    return write_together([(path, write)])[0]


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> Path:
    """Writes ``data`` to ``path`` atomically."""
    return write_atomic(path, lambda tmp: tmp.write_bytes(data))
