"""The process environment every verb runs under, set by :func:`prepare` (``workbench.cli.main``,
the test suite's conftest, each benchmark and probe) before torch, OpenMP or lavapipe start.
``import workbench`` changes nothing.

* one lavapipe rasteriser thread per process (``LP_NUM_THREADS=1``): at 64x64 depth the thread
  hand-off costs more than it saves, and collection and evaluation scale over processes instead
  (docs/benchmarks.md, "Rendering threads");
* OpenMP threads sleep between parallel regions (``OMP_WAIT_POLICY=PASSIVE``): a spinning torch
  thread takes the core another process needs (:mod:`workbench.system.threads` applies the rest
  of the thread policy per verb);
* the numeric mode of runs of record (:mod:`workbench.system.numeric`) pins MKL, ATen and oneDNN
  to one code path, which they read when torch first computes.

A value the user set in the environment always wins; spawned workers inherit what was set."""
from __future__ import annotations

import os

from workbench.system import numeric

#: The thread variables :func:`prepare` defaults, and their defaults.
THREAD_DEFAULTS = {"LP_NUM_THREADS": "1", "OMP_WAIT_POLICY": "PASSIVE"}

_given: frozenset | None = None


def prepare() -> frozenset:
    """Set the defaults (once per process) and return the thread variables the user gave."""
    global _given
    if _given is None:
        _given = frozenset(k for k in THREAD_DEFAULTS if os.environ.get(k))
        for key, value in THREAD_DEFAULTS.items():
            os.environ.setdefault(key, value)
        numeric.prepare_environment()
    return _given


def given() -> frozenset:
    """The thread variables the user set (told apart from :func:`prepare`'s defaults)."""
    if _given is None:
        return frozenset(k for k in THREAD_DEFAULTS if os.environ.get(k))
    return _given


__all__ = ["THREAD_DEFAULTS", "given", "prepare"]
