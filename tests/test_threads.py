"""The thread policy and the worker hygiene of workbench/threads.py and workbench/procs.py."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest
from processes import survivors_after

from workbench.system import procs, threads


@pytest.fixture
def registry(tmp_path, monkeypatch):
    monkeypatch.setenv("WORKBENCH_PROC_DIR", str(tmp_path / "procs"))
    monkeypatch.delenv("WORKBENCH_TORCH_THREADS", raising=False)
    monkeypatch.delenv("WORKBENCH_WORKERS", raising=False)
    return tmp_path / "procs"


def test_torch_threads_are_shared_among_live_workbench_processes(registry, monkeypatch):
    monkeypatch.setattr(threads, "usable_cores", lambda: 4)
    alone = threads.choose(sample_s=0)
    assert alone.torch_threads == 4 and alone.peers == 0 and alone.omp_wait_policy == "PASSIVE"
    assert alone.lavapipe_threads == 4
    registry.mkdir()
    (registry / str(os.getppid())).write_text("serve")  # a live process
    (registry / "999999999").write_text("eval")  # a dead one: removed, not counted
    shared = threads.choose(sample_s=0)
    assert shared.peers == 1 and shared.torch_threads == 2 and shared.lavapipe_threads == 2
    assert not (registry / "999999999").exists()


def test_busy_cores_cap_the_threads_and_the_environment_overrides(registry, monkeypatch):
    monkeypatch.setattr(threads, "usable_cores", lambda: 2)
    monkeypatch.setattr(threads, "busy_cores", lambda sample_s: 1.0)
    assert threads.choose().torch_threads == 1
    monkeypatch.setenv("WORKBENCH_TORCH_THREADS", "2")
    monkeypatch.setenv("WORKBENCH_WORKERS", "1")
    p = threads.choose()
    assert p.torch_threads == 2 and p.max_workers == 1
    assert p.lavapipe_threads == 1  # the cores left idle, whatever torch was told
    assert "WORKBENCH_TORCH_THREADS" in p.overrides and "WORKBENCH_TORCH_THREADS" in p.line()
    monkeypatch.setenv("WORKBENCH_TORCH_THREADS", "0")
    with pytest.raises(ValueError, match="WORKBENCH_TORCH_THREADS: must be >= 1"):
        threads.choose()


def test_a_verb_prints_its_thread_line(registry):
    out = subprocess.run(
        [sys.executable, "-m", "workbench.cli", "eval", "--run-dir", "/nonexistent-run"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2 and "threads: torch" in out.stderr and "OMP_WAIT_POLICY PASSIVE" in out.stderr
    assert "numeric record (MKL_CBWR=AVX2" in out.stderr  # the numeric mode of runs of record (numeric.py)


def test_orphan_tmp_files_are_removed_but_a_live_writers_are_kept(tmp_path):
    live = tmp_path / f"shard_00000.tmp{os.getppid()}.h5"
    dead = tmp_path / "shard_00001.tmp999999999.h5"
    anonymous = tmp_path / "shard_00002.h5.tmp"
    for p in (live, dead, anonymous):
        p.write_text("x")
    removed = procs.remove_orphan_tmp(tmp_path)
    assert set(removed) == {dead, anonymous} and live.exists()


def test_pool_workers_die_within_seconds_of_a_kill_9_of_their_parent(tmp_path):
    pids = tmp_path / "pids"
    parent = textwrap.dedent(f"""
        import multiprocessing as mp, os, time
        from workbench.system import threads

        def work(i):
            open({str(pids)!r}, "a").write(f"{{os.getpid()}}\\n")
            time.sleep(120)

        if __name__ == "__main__":
            with mp.get_context("spawn").Pool(2, initializer=threads.apply_in_worker) as pool:
                pool.map(work, range(2))
    """)
    script = tmp_path / "parent.py"
    script.write_text(parent)
    proc = subprocess.Popen([sys.executable, str(script)], cwd=tmp_path)
    deadline = time.time() + 60
    while time.time() < deadline and (not pids.exists() or len(pids.read_text().split()) < 2):
        time.sleep(0.2)
    workers = [int(p) for p in pids.read_text().split()]
    assert len(workers) == 2 and all(procs.pid_alive(p) for p in workers)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    alive = survivors_after(workers, 5)
    assert alive == [], f"workers {alive} outlived their parent"
