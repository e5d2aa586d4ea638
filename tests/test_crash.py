"""kill -9 of `workbench eval --workers 2` (and of the skills table and the rollouts) at a seeded
random point after the first durable write: no worker outlives the parent, the resumed run loses
nothing and equals an uninterrupted one. The killed run and its resume are real processes; the
uninterrupted reference runs in the test process (tests/in_process.py), since its records do not
depend on the process (that is what the comparison checks)."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

from in_process import run_cli
from processes import survivors_after

from workbench.experiments.skills import run_skills
from workbench.system.procs import child_pids

EVAL = [
    "eval",
    "--task",
    "place",
    "--method",
    "oracle-expert",
    "--seeds",
    "1",
    "--episodes",
    "4",
    "--num-layouts",
    "2",
    "--no-progress",
]


def _records(run: Path) -> dict[str, dict]:
    eps = sorted((run / "eval").glob("*/episodes/*.json"))
    return {str(p.relative_to(run)): {k: v for k, v in json.loads(p.read_text()).items() if k != "wall_s"} for p in eps}


def test_eval_workers_killed_mid_run_resume_to_the_uninterrupted_result(tmp_path):
    cli = [sys.executable, "-m", "workbench.cli"]
    whole = tmp_path / "whole"
    whole.mkdir()
    # the uninterrupted reference in this process (tests/in_process.py): the oracle's records do
    # not depend on the process or its threads, and the kill and the resume below are real processes
    ran = run_cli(*EVAL, "--run-dir", str(whole), "--out", str(tmp_path / "whole.json"))
    assert ran.returncode == 0, ran.stderr[-2000:]
    killed = tmp_path / "killed"
    killed.mkdir()
    kill_after = random.Random(16).randint(1, 3)  # records on disk when the kill comes (of 4)
    proc = subprocess.Popen(
        cli + EVAL + ["--workers", "2", "--run-dir", str(killed), "--out", str(tmp_path / "killed.json")],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 600
    workers: set[int] = set()
    while time.time() < deadline and proc.poll() is None:
        workers |= child_pids(proc.pid)
        if len(_records(killed)) >= kill_after:
            break
        time.sleep(0.1)
    assert proc.poll() is None, "the eval finished before the kill point"
    workers |= child_pids(proc.pid)
    assert len(workers) >= 2, "no pool workers seen"
    done_before = _records(killed)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert survivors_after(workers, 5) == [], "pool workers outlived their parent"
    assert not (tmp_path / "killed.json").exists()
    # the resume in one process: records do not depend on the worker count (test_eval.py), and
    # two more workers would only import torch and SAPIEN again
    subprocess.run(
        cli + EVAL + ["--run-dir", str(killed), "--out", str(tmp_path / "killed.json")],
        check=True,
        capture_output=True,
        timeout=600,
    )
    after = _records(killed)
    assert all(after[k] == v for k, v in done_before.items())  # nothing finished before the kill was lost
    assert after == _records(whole)  # and the resumed run equals the uninterrupted one


def test_skills_experiment_killed_mid_table_resumes_to_the_uninterrupted_table(tmp_path):
    """The experiment machinery (work + cells + table writer) at smoke scale, oracle column only, two
    of the six modes, the two shortest (the machinery is the same for every row; each row costs its
    envs)."""
    table_args = dict(progress=False, methods=("oracle-expert",), modes=("pick", "place"))
    code = (  # the same table in a process of its own, to kill and to resume
        "import sys; from pathlib import Path; from workbench.experiments.skills import run_skills; "
        f"run_skills(Path(sys.argv[1]), 'smoke', **{table_args!r})"
    )
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    run_skills(whole, "smoke", **table_args)  # the uninterrupted reference, in this process
    kill_after = random.Random(18).randint(1, 3)  # of the 4 cells' records
    proc = subprocess.Popen(
        [sys.executable, "-c", code, str(killed)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    deadline = time.time() + 900
    while time.time() < deadline and proc.poll() is None and len(_records(killed)) < kill_after:
        time.sleep(0.1)
    assert proc.poll() is None, "the table finished before the kill point"
    done_before = _records(killed)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (killed / "tables" / "skills.json").exists()
    subprocess.run([sys.executable, "-c", code, str(killed)], check=True, capture_output=True, timeout=900)
    after = _records(killed)
    assert all(after[k] == v for k, v in done_before.items()) and after == _records(whole)
    table = lambda run: json.loads((run / "tables" / "skills.json").read_text())["cells"]  # noqa: E731
    assert table(killed) == table(whole)


ROLLOUTS = ["rollouts", "--envs", "place", "--episodes", "4", "--max-steps", "24", "--no-progress"]


def _rollout_episodes(run: Path) -> dict[str, dict]:
    """Every finished rollout episode's arrays, its record without the wall time."""
    from workbench.runners.explore import read_episode

    out = {}
    for p in sorted((run / "rollouts" / "episodes").glob("*.npz")):
        d = read_episode(p)
        d["record"] = {k: v for k, v in d["record"].items() if k != "wall_s"}
        out[p.name] = {k: (v.tobytes() if hasattr(v, "tobytes") else v) for k, v in d.items()}
    return out


def test_rollouts_killed_mid_run_resume_without_losing_or_duplicating_a_decision(tmp_path):
    from eval_fixtures import make_tiny_run

    cli = [sys.executable, "-m", "workbench.cli"]
    whole = make_tiny_run(tmp_path / "whole", ("uncertainty",))
    killed = make_tiny_run(tmp_path / "killed", ("uncertainty",))
    ran = run_cli(*ROLLOUTS, "--run-dir", str(whole))  # the reference in this process (one torch thread an episode)
    assert ran.returncode == 0, ran.stderr[-2000:]
    kill_after = random.Random(40).randint(1, 2)
    proc = subprocess.Popen(
        cli + ROLLOUTS + ["--workers", "2", "--run-dir", str(killed)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline, workers = time.time() + 600, set()
    while time.time() < deadline and proc.poll() is None:
        workers |= child_pids(proc.pid)
        if len(list((killed / "rollouts" / "episodes").glob("*.npz"))) >= kill_after:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the rollouts finished before the kill point"
    done_before = _rollout_episodes(killed)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert survivors_after(workers, 3) == [], "pool workers outlived their parent"
    subprocess.run(
        cli + ROLLOUTS + ["--run-dir", str(killed), "--resume"],  # in one process, as the eval's resume above
        check=True,
        capture_output=True,
        timeout=600,
    )
    after = _rollout_episodes(killed)
    assert all(after[k] == v for k, v in done_before.items())  # nothing recorded before the kill was lost
    assert after == _rollout_episodes(whole)  # and none duplicated or changed: the uninterrupted rollouts
    assert not list((killed / "rollouts" / "episodes").glob("*.tmp*"))
