"""Runs a call in a forked child under a time and a memory limit.

What the tests of bounded operations need: a loop in the core that never ends cannot be
interrupted from Python, and an allocation without bound would take the whole machine. The
child inherits everything the caller built (maps, arrays: copy-on-write), runs ``call()``
with an address-space limit and an alarm, and sends back its result or its exception.
"""

from __future__ import annotations

import os
import pickle
import resource
import signal
import traceback


class LimitExceeded(AssertionError):
    """The call ran past its time (the alarm killed it) or died of a signal."""


def _address_space() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")


def _send(fd: int, payload) -> None:
    try:
        data = pickle.dumps(payload)
    except Exception as e:  # a result or an exception that does not pickle
        kind, value = payload[0], payload[1]
        what = "result" if kind == "ok" else "exception"
        data = pickle.dumps(("raised", RuntimeError(
            f"the call's {what} does not pickle ({e}): {type(value).__name__}: {value}"),
            payload[2]))
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def run_forked(call, seconds: float = 10.0, memory_mb: int = 1024):
    """``call()`` in a child process: returns its result or raises its exception (with the
    child's traceback as a note). Raises LimitExceeded if it ran longer than ``seconds`` or
    died of a signal; an allocation beyond ``memory_mb`` more than the caller's address
    space raises MemoryError in the child, which is raised here."""
    read_end, write_end = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: never returns
        code = 0
        try:
            os.close(read_end)
            limit = _address_space() + memory_mb * 2 ** 20
            hard = resource.getrlimit(resource.RLIMIT_AS)[1]
            if hard != resource.RLIM_INFINITY:  # under a limit already (scripts/fuzz.sh)
                limit = min(limit, hard)
            resource.setrlimit(resource.RLIMIT_AS, (limit, hard))
            signal.signal(signal.SIGALRM, signal.SIG_DFL)  # the alarm ends the process
            signal.setitimer(signal.ITIMER_REAL, seconds)
            try:
                payload = ("ok", call(), "")
            except BaseException as e:  # noqa: BLE001 - everything goes back to the caller
                payload = ("raised", e, traceback.format_exc())
            signal.setitimer(signal.ITIMER_REAL, 0)
            _send(write_end, payload)
        except BaseException:  # noqa: BLE001
            code = 3
        finally:
            os._exit(code)
    os.close(write_end)
    chunks = []
    with os.fdopen(read_end, "rb") as f:
        while chunk := f.read(1 << 16):
            chunks.append(chunk)
    _, status = os.waitpid(pid, 0)
    if os.WIFSIGNALED(status):
        sig = os.WTERMSIG(status)
        what = (f"ran longer than {seconds} s" if sig == signal.SIGALRM
                else f"died of signal {signal.Signals(sig).name}")
        raise LimitExceeded(f"the call {what}")
    if not chunks:
        raise LimitExceeded(f"the child ended (exit {os.WEXITSTATUS(status)}) without a result")
    kind, value, child_traceback = pickle.loads(b"".join(chunks))
    if kind == "ok":
        return value
    if hasattr(value, "add_note"):  # Python 3.11+
        value.add_note(f"in the child process:\n{child_traceback}")
    raise value
