"""``workbench ARGV`` run inside the test process, for the tests of a verb's behaviour.

A subprocess of the CLI imports torch, ManiSkill and SAPIEN again: about 5 s of CPU a call,
most of what a short verb costs on these 2 cores (docs/benchmarks.md, "The test suite"). What
tests the process itself keeps a real one: the crash tests' killed runs and resumes (their
uninterrupted references run here), the thread line, the environment at import, the numeric paths.
"""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
from unittest import mock

import torch

from workbench import cli
from workbench.system import threads


def run_cli(*args: str) -> subprocess.CompletedProcess:
    """``workbench ARGS`` through :func:`workbench.cli.main`, its exit status and its captured
    stdout and stderr as a subprocess would give them. The verb's thread policy is not applied
    (``threads.apply`` would set this test process's torch threads and register it as a peer of
    the processes started after it); the environment and torch's thread count are restored."""
    environ, torch_threads = dict(os.environ), torch.get_num_threads()
    out, err = io.StringIO(), io.StringIO()
    try:
        with (
            mock.patch.object(threads, "apply", lambda *a, **k: None),
            contextlib.redirect_stdout(out),
            contextlib.redirect_stderr(err),
        ):
            try:
                code = cli.main(list(args))
            except SystemExit as exc:  # tyro's usage errors
                code = exc.code if isinstance(exc.code, int) else 1
    finally:
        os.environ.clear()
        os.environ.update(environ)
        torch.set_num_threads(torch_threads)
    return subprocess.CompletedProcess(list(args), code, out.getvalue(), err.getvalue())
