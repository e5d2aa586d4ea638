"""Process hygiene for the workbench's worker pools: workers die with their parent, and a resume
removes only the temporary files of processes that are gone.

``kill -9`` of a parent skips every cleanup of ``multiprocessing.Pool``, so without this the
spawned workers run on for minutes (docs/findings.md, "Workers die with their parent") and a
``--resume`` started meanwhile would delete temporary files they still write. Two mechanisms,
since either alone has a gap: Linux's parent-death signal (``prctl(PR_SET_PDEATHSIG)``; it fires
when the *thread* that forked the worker ends) and a watchdog thread in the worker that exits
when its parent pid changes (re-parenting to init or a subreaper). Dependency-free, for the pool initialisers.
"""

from __future__ import annotations

import ctypes
import os
import re
import signal
import sys
import threading
import time
from pathlib import Path

_PR_SET_PDEATHSIG = 1
#: how often a worker's watchdog checks that its parent is alive (s)
WATCHDOG_PERIOD_S = 0.5
_TMP_PID = re.compile(r"\.tmp(\d+)")


def _set_parent_death_signal() -> None:
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):  # no prctl: the watchdog still covers it
        pass


def _watch_parent(parent: int) -> None:

    while True:
        time.sleep(WATCHDOG_PERIOD_S)
        if os.getppid() != parent:
            os._exit(1)


def die_with_parent() -> None:
    """Pool initialiser: end this worker when its parent process ends, however it ends."""
    parent = os.getppid()
    _set_parent_death_signal()
    if os.getppid() != parent:  # the parent died before the signal was armed
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True, name="parent-watchdog").start()


def pid_alive(pid: int) -> bool:
    """Whether a process with ``pid`` exists (a zombie counts as alive; it may still be reaped)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def pid_running(pid: int) -> bool:
    """Whether ``pid`` exists and is not a zombie (a zombie has ended; only its reaping is due)."""
    try:
        return pid_alive(pid) and Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


def child_pids(pid: int) -> set[int]:
    """The live children of ``pid`` (Linux ``/proc/<pid>/task/*/children``; empty elsewhere)."""
    out: set[int] = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out |= {int(c) for c in (task / "children").read_text().split()}
        except OSError:
            pass
    return out


def remove_orphan_tmp(folder: Path, pattern: str = "*.tmp*") -> list[Path]:
    """Delete the temporary files in ``folder`` whose writer is gone: names carrying ``.tmp<pid>``
    of a live process are kept (a worker of another, still running job may own them); names
    without a pid are removed. Returns what was removed."""
    removed = []
    for path in Path(folder).glob(pattern):
        m = _TMP_PID.search(path.name)
        if m and pid_alive(int(m.group(1))) and int(m.group(1)) != os.getpid():
            continue
        path.unlink(missing_ok=True)
        removed.append(path)
    return removed


__all__ = ["WATCHDOG_PERIOD_S", "child_pids", "die_with_parent", "pid_alive", "pid_running", "remove_orphan_tmp"]
