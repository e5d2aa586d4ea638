"""Waiting on processes in the crash tests: poll for the condition, never sleep a fixed time."""

from __future__ import annotations

import time

from workbench.system.procs import pid_running


def survivors_after(pids, seconds: float) -> list[int]:
    """The processes of ``pids`` still running once all are gone or ``seconds`` have passed."""
    deadline = time.time() + seconds
    while True:
        alive = [p for p in pids if pid_running(p)]
        if not alive or time.time() >= deadline:
            return alive
        time.sleep(0.1)
