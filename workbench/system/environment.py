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

#: Names the thread variables a :func:`prepare` up the process tree defaulted, so a child process
#: (a spawned worker, a pytest-xdist worker, a job) does not take them for the user's.
DEFAULTED_VAR = "WORKBENCH_DEFAULTED_ENV"

_given: frozenset | None = None


def _user_given() -> frozenset:
    defaulted = set(os.environ.get(DEFAULTED_VAR, "").split(","))
    return frozenset(k for k in THREAD_DEFAULTS if os.environ.get(k) and k not in defaulted)


def prepare() -> frozenset:
    """Set the defaults (once per process) and return the thread variables the user gave."""
    global _given
    if _given is None:
        _given = _user_given()
        defaulted = [k for k in THREAD_DEFAULTS if k not in _given]
        for key in defaulted:
            os.environ.setdefault(key, THREAD_DEFAULTS[key])
        os.environ[DEFAULTED_VAR] = ",".join(defaulted)
        numeric.prepare_environment()
    return _given


def given() -> frozenset:
    """The thread variables the user set (told apart from :func:`prepare`'s defaults)."""
    return _user_given() if _given is None else _given


__all__ = ["DEFAULTED_VAR", "THREAD_DEFAULTS", "given", "prepare"]
