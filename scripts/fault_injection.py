"""Fault injection: kill -9 long jobs at seeded random points and resume them; feed every verb bad input.

    .venv/bin/python scripts/fault_injection.py            # ~6 minutes on 2 cores
    .venv/bin/python scripts/fault_injection.py --seed 3 --points 4

Kill points, drawn from ``--seed`` after each job's first durable write (a shard, a checkpoint,
an episode record):
  * ``workbench collect`` (state-only smoke demos, 2 workers): killed after k shards;
  * ``workbench train-policy`` (tiny model on those demos): killed after its k-th checkpoint;
  * ``workbench eval --workers 2`` (oracle expert on place): killed after k episode records.
Each killed run is resumed and compared with an uninterrupted run of the same job: the same
demos (observations and actions), bit-identical final weights, the same episode records; what
was on disk before the kill must still be there unchanged ("lost" counts violations), and no
process of the killed job may be alive 5 s after the kill ("orphan").

Bad inputs: every case of ``tests/test_bad_input.py`` run through the CLI entry point; each
must be one line ``workbench: error: ...`` with exit code 2 and leave every input file
byte-identical.

Prints ``kill -9 at N points: N resumed, 0 lost, 0 orphan processes`` and
``bad inputs: N tried, N one-line errors, 0 files changed`` when all holds.
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from contextlib import redirect_stderr
from pathlib import Path

from workbench.system import environment
from workbench.system.procs import child_pids, pid_running

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "workbench.cli"]


def _snapshot(paths: list[Path]) -> dict[str, str]:
    return {str(p): hashlib.sha256(p.read_bytes()).hexdigest() for p in paths if p.is_file()}


def _run(argv: list[str]) -> str:
    return subprocess.run(CLI + argv, check=True, capture_output=True, text=True, timeout=1200, cwd=ROOT).stdout


def _kill_at(argv: list[str], durable, k: int) -> tuple[dict[str, str], int]:
    """Start ``argv``, kill -9 it once ``durable()`` lists >= k items; returns (snapshot of those
    files at the kill, processes of the job still alive 5 s later)."""
    proc = subprocess.Popen(CLI + argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT)
    seen: set[int] = set()
    deadline = time.time() + 1200
    while time.time() < deadline and proc.poll() is None:
        seen |= child_pids(proc.pid)
        if len(durable()) >= k:
            break
        time.sleep(0.05)
    if proc.poll() is not None:
        raise RuntimeError(f"{' '.join(argv)}: finished before the kill point ({k})")
    seen |= child_pids(proc.pid)
    snap = _snapshot(durable())
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    time.sleep(5)
    return snap, sum(pid_running(p) for p in seen)


# ------------------------------------------------------------------ the jobs
def job_collect(work: Path):
    argv = [
        "collect",
        "--scale",
        "smoke",
        "--modes",
        "place",
        "nav_to_place",
        "--per-mode",
        "3",
        "--depth",
        "False",
        "--workers",
        "2",
    ]

    def durable(run):
        return lambda: sorted(p for p in (run / "demos" / "shards").glob("*_0*.h5") if ".tmp" not in p.name)

    def result(run):
        from workbench.data.demos import find_trajectory, load_episodes

        eps = load_episodes(find_trajectory(run))
        return [(e.actions.tobytes(), {k: v.tobytes() for k, v in e.obs.items()}) for e in eps]

    return argv, durable, result, ["--resume"], (1, 4)


def job_train(work: Path, demos_from: Path):
    argv = [
        "train-policy",
        "--scale",
        "smoke",
        "--inputs",
        "state",
        "--steps",
        "60",
        "--checkpoint-every",
        "10",
        "--batch-size",
        "16",
        "--no-progress",
        "--threads",
        "1",
    ]

    def prepare(run):
        run.mkdir(parents=True, exist_ok=True)
        if not (run / "demos").exists():
            shutil.copytree(demos_from / "demos", run / "demos")

    def durable(run):
        # the latest checkpoint's files, once per 10 steps it holds (older ones are rotated
        # out by design, keep_last=2, so only the latest one must survive the kill)
        def latest():
            try:
                name = (run / "policy" / "LATEST").read_text().strip()
            except OSError:
                return []
            files = sorted((run / "policy" / name).glob("*.safetensors"))
            return files * (int(name.split("-")[-1]) // 10) if files else []

        return latest

    def result(run):
        from safetensors.torch import load_file

        last = (run / "policy" / "LATEST").read_text().strip()
        return {
            f.name: {k: v.numpy().tobytes() for k, v in load_file(str(f)).items()}
            for f in sorted((run / "policy" / last).glob("*.safetensors"))
        }

    return argv, durable, result, ["--resume"], (3, 9), prepare


def job_eval(work: Path):
    argv = [
        "eval",
        "--task",
        "place",
        "--method",
        "oracle-expert",
        "--seeds",
        "1",
        "--episodes",
        "6",
        "--num-layouts",
        "2",
        "--workers",
        "2",
        "--no-progress",
    ]

    def durable(run):
        return lambda: sorted((run / "eval").glob("*/episodes/*.json"))

    def result(run):
        return {
            p.name: {k: v for k, v in json.loads(p.read_text()).items() if k != "wall_s"}
            for p in sorted((run / "eval").glob("*/episodes/*.json"))
        }

    return argv, durable, result, [], (1, 5)


def kill_points(seed: int, points: int, work: Path) -> tuple[int, int, int, int]:
    rng = random.Random(seed)
    n = resumed = lost = orphans = 0
    ref_demos = work / "collect-ref"
    jobs = [("collect", job_collect(work)), ("train-policy", job_train(work, ref_demos)), ("eval", job_eval(work))]
    for name, spec in jobs:
        argv, durable, result, resume_flags, (lo, hi) = spec[:5]
        prepare = spec[5] if len(spec) > 5 else (lambda run: run.mkdir(parents=True, exist_ok=True))
        ref = work / f"{name}-ref"
        prepare(ref)
        out = ["--out", str(work / f"{name}-ref.json")] if name == "eval" else []
        _run(argv + ["--run-dir", str(ref)] + out)
        expected = result(ref)
        for i in range(points):
            k = rng.randint(lo, hi)
            run = work / f"{name}-kill{i}"
            prepare(run)
            out = ["--out", str(work / f"{name}-kill{i}.json")] if name == "eval" else []
            snap, alive = _kill_at(argv + ["--run-dir", str(run)] + out, durable(run), k)
            latest = run / "policy" / "LATEST"
            step_at_kill = int(latest.read_text().strip().split("-")[-1]) if latest.exists() else 0
            log = _run(argv + resume_flags + ["--run-dir", str(run)] + out)
            n += 1
            ok = result(run) == expected
            resumed += int(ok)
            if name == "train-policy":  # the checkpoints rotate: lost = resumed from an earlier step
                step = int(log.split("(step ")[1].split(")")[0]) if "(step " in log else 0
                point_lost = int(step < step_at_kill)
            else:
                point_lost = sum(_snapshot([Path(p)]).get(p) != h for p, h in snap.items())
            lost += point_lost
            orphans += alive
            print(
                f"  {name}: killed at point {k} (shards, 10-step checkpoints or records), resumed "
                f"{'= uninterrupted' if ok else 'DIFFERS'}, {point_lost} lost, {alive} orphan processes",
                flush=True,
            )
    return n, resumed, lost, orphans


def bad_inputs(work: Path) -> tuple[int, int, int]:
    sys.path.insert(0, str(ROOT / "tests"))
    import test_bad_input as cases

    from workbench.cli import main

    world = work / "bad_input"
    world.mkdir()
    cases.build_world(world)
    tried = one_line = changed = 0
    for _, argv, fragment in cases.CASES:
        argv = [a.replace(cases.E, str(world)) for a in argv]
        before = cases._hashes(world)
        err = io.StringIO()
        with redirect_stderr(err):
            rc = main(argv)
        lines = [ln for ln in err.getvalue().splitlines() if ln.strip() and not ln.startswith("threads:")]
        tried += 1
        one_line += int(
            rc == 2
            and len(lines) == 1
            and lines[0].startswith("workbench: error: ")
            and fragment.replace(cases.E, str(world)) in lines[0]
        )
        after = cases._hashes(world)
        changed += sum(after.get(k) != v for k, v in before.items())
    return tried, one_line, changed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=0, help="seed of the kill points")
    ap.add_argument("--points", type=int, default=4, help="kill points per job (3 jobs)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="workbench-faults-") as tmp:
        work = Path(tmp)
        n, resumed, lost, orphans = kill_points(args.seed, args.points, work)
        print(f"kill -9 at {n} points: {resumed} resumed, {lost} lost, {orphans} orphan processes")
        tried, ok, changed = bad_inputs(work)
        print(f"bad inputs: {tried} tried, {ok} one-line errors, {changed} files changed")
    sys.exit(0 if (resumed == n and lost == 0 and orphans == 0 and ok == tried and changed == 0) else 1)


if __name__ == "__main__":
    environment.prepare()  # the verbs' thread defaults and numeric mode, before torch computes
    main()
