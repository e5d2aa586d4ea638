"""Background jobs: ``workbench <verb> ...`` as processes that outlive the page (GUI-free; the
Jobs tab in :mod:`workbench.panels.jobs` drives it).

Each job is a record ``<run>/jobs/<id>.json`` plus its log ``<id>.log`` and, once it ends, its
exit status ``<id>.rc``. The process is started through this module's own small runner
(``python -m workbench.system.jobs run <record>``) in a new session, so it survives a browser
reload *and* a server restart; the runner writes the exit status file, which is how a restarted
server learns how a job it did not start ended. Progress is the last tqdm percentage in the log.

Only the verbs in :data:`JOB_VERBS` can be started and every argument comes from a fixed choice
(numbers, dropdowns, the validated run folder): nothing typed is executed.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from workbench.presets import check_scale
from workbench.system.atomic import atomic_write_json, atomic_write_text
from workbench.vocabulary import AGGREGATIONS

JOB_VERBS = ("pipeline", "train-policy", "train-critic", "eval", "data")
_PERCENT = re.compile(r"(\d{1,3})%\|")
RESULT_SUFFIXES = (".csv", ".json")


@dataclass
class JobRecord:
    id: str
    verb: str
    argv: list[str]
    run_dir: str
    started: float
    pid: int | None = None
    status: str = "starting"  # starting | running | done | failed | cancelled | lost
    returncode: int | None = None
    ended: float | None = None
    cancelled: bool = False
    results: list[str] = field(default_factory=list)

    def label(self) -> str:
        return f"{self.id} · {self.verb} · {self.status}"


def default_workbench_exe() -> list[str]:
    """``<venv>/bin/workbench`` beside the running interpreter, else ``python -m workbench.cli``."""
    exe = Path(sys.executable).with_name("workbench")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "workbench.cli"]


def verb_fields(verb: str) -> set[str] | None:
    """The flag names (dataclass fields) of a verb, or None when the verb is not built yet."""
    from workbench.cli import verb_fields as cli_verb_fields

    return cli_verb_fields(verb)


def build_argv(
    verb: str,
    run_dir: Path,
    scale: str = "smoke",
    aggregation: str = "uncertainty",
    num_targets: int = 1,
    fields: set[str] | None = None,
    task: str | None = None,
    method: str | None = None,
) -> list[str]:
    """``[verb, --run-dir, RUN, ...]`` with only the flags that verb has (from its dataclass).
    An eval writes its results JSON inside the run folder (``--out <run>/eval/results_<task>_<method>_t<n>.json``),
    never into the server's working directory."""
    if verb not in JOB_VERBS:
        raise ValueError(f"job verb must be one of {JOB_VERBS}, got {verb!r}")
    check_scale(scale)
    if aggregation not in AGGREGATIONS:
        raise ValueError(f"aggregation must be one of {AGGREGATIONS}, got {aggregation!r}")
    fields = verb_fields(verb) if fields is None else fields
    if fields is None:
        raise ValueError(f"`workbench {verb}` is not available in this checkout")
    if verb == "data":  # the one data job: replay the demos for the return map's world poses
        return ["data", "world-poses", "--run-dir", str(run_dir), "--no-progress"]
    argv = [verb, "--run-dir", str(run_dir)]
    if "scale" in fields:
        argv += ["--scale", scale]
    if verb in ("train-critic", "eval") and "aggregation" in fields:
        argv += ["--aggregation", aggregation]
    if verb == "eval":
        from workbench.runners.evaluation import METHODS, TASKS

        if task is not None and "task" in fields:
            if task not in TASKS:
                raise ValueError(f"eval task must be one of {TASKS}, got {task!r}")
            argv += ["--task", task]
        if method is not None and "method" in fields:
            if method not in METHODS:
                raise ValueError(f"eval method must be one of {METHODS}, got {method!r}")
            argv += ["--method", method]
        for name in ("num_targets", "targets", "max_targets"):
            if name in fields:
                argv += ["--" + name.replace("_", "-"), str(int(num_targets))]
                break
        if "out" in fields:
            stem = "_".join(["results", task or "task", method or "method", f"t{int(num_targets)}"])
            argv += ["--out", str(Path(run_dir) / "eval" / f"{stem}.json")]
    return argv


#: Seconds after a job's start in which a live pid counts as its runner whatever its command line:
#: between fork and exec the child still shows its parent's (a loaded machine stretches that).
EXEC_GRACE_S = 30.0


def _pid_is_runner(pid: int | None, started: float | None = None) -> bool:
    if not pid:
        return False
    try:
        os.kill(pid, 0)
    except (ProcessLookupError, PermissionError):
        return False
    try:  # a recycled pid belongs to something else
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ")
        if b" Z" in Path(f"/proc/{pid}/stat").read_bytes().split(b")")[-1][:3]:
            return False  # zombie: finished, waiting to be reaped
        if started is not None and time.time() - started < EXEC_GRACE_S:
            return True
        return b"workbench.system.jobs" in cmd
    except OSError:
        return True


class JobManager:
    """Start, list, cancel and read jobs of one run folder (safe to use from several threads)."""

    def __init__(self, run_dir: Path | str, workbench_exe: list[str] | None = None):
        self.run_dir = Path(run_dir)
        self.exe = workbench_exe or default_workbench_exe()
        self._lock = threading.Lock()
        self._children: dict[str, subprocess.Popen] = {}

    @property
    def jobs_dir(self) -> Path:
        return self.run_dir / "jobs"

    def _path(self, job_id: str, suffix: str) -> Path:
        if not re.fullmatch(r"[0-9A-Za-z_-]+", job_id):
            raise ValueError(f"bad job id {job_id!r}")
        return self.jobs_dir / f"{job_id}{suffix}"

    def save(self, rec: JobRecord) -> None:
        atomic_write_json(self._path(rec.id, ".json"), dataclasses.asdict(rec))

    def load(self, job_id: str) -> JobRecord:
        d = json.loads(self._path(job_id, ".json").read_text())
        return JobRecord(**{k: v for k, v in d.items() if k in {f.name for f in dataclasses.fields(JobRecord)}})

    def start(self, argv: list[str]) -> JobRecord:
        """Start ``workbench <argv>`` in the background; returns its record (already saved)."""
        verb = argv[0]
        if verb not in JOB_VERBS:
            raise ValueError(f"job verb must be one of {JOB_VERBS}, got {verb!r}")
        self.jobs_dir.mkdir(parents=True, exist_ok=True)
        with self._lock:
            job_id = time.strftime("%Y%m%d-%H%M%S") + f"-{verb}"
            n = 1
            while self._path(job_id, ".json").exists():
                n += 1
                job_id = time.strftime("%Y%m%d-%H%M%S") + f"-{verb}-{n}"
            rec = JobRecord(id=job_id, verb=verb, argv=list(argv), run_dir=str(self.run_dir), started=time.time())
            self.save(rec)
            log = open(self._path(job_id, ".log"), "ab")
            env = dict(os.environ, PYTHONUNBUFFERED="1")
            proc = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "workbench.system.jobs",
                    "run",
                    str(self._path(job_id, ".json")),
                    "--",
                    *self.exe,
                    *argv,
                ],
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                start_new_session=True,
                env=env,
            )
            log.close()
            self._children[job_id] = proc
            rec.pid, rec.status = proc.pid, "running"
            self.save(rec)
        return rec

    def refresh(self, rec: JobRecord) -> JobRecord:
        """Bring a record's status up to date (exit status file, live pid)."""
        if rec.status in ("done", "failed", "cancelled", "lost"):
            return rec
        child = self._children.get(rec.id)
        # poll() also reaps our own child, so its pid does not linger as a zombie
        own_child_running = child is not None and child.poll() is None
        rc_path = self._path(rec.id, ".rc")
        if rc_path.exists():
            try:
                rec.returncode = int(rc_path.read_text().strip() or "1")
            except ValueError:
                rec.returncode = 1
            rec.ended = rc_path.stat().st_mtime
            rec.status = "cancelled" if rec.cancelled else ("done" if rec.returncode == 0 else "failed")
            rec.results = [str(p) for p in self.result_files(rec)]
            self.save(rec)
        elif not own_child_running and not _pid_is_runner(rec.pid, rec.started):
            rec.status = "cancelled" if rec.cancelled else "lost"
            rec.ended = time.time()
            self.save(rec)
        return rec

    def list(self) -> list[JobRecord]:
        """All jobs of the run, newest first, statuses refreshed."""
        if not self.jobs_dir.exists():
            return []
        recs = []
        for p in self.jobs_dir.glob("*.json"):
            try:
                recs.append(self.refresh(self.load(p.stem)))
            except (ValueError, json.JSONDecodeError, TypeError, OSError):
                continue
        return sorted(recs, key=lambda r: r.started, reverse=True)

    def cancel(self, job_id: str) -> JobRecord:
        rec = self.load(job_id)
        if rec.status in ("running", "starting") and _pid_is_runner(rec.pid):
            rec.cancelled = True
            self.save(rec)
            try:
                os.killpg(rec.pid, signal.SIGTERM)  # the runner leads its own process group
            except ProcessLookupError:
                pass
        return self.refresh(rec)

    def log_tail(self, rec: JobRecord, lines: int = 20, max_bytes: int = 65536) -> str:
        path = self._path(rec.id, ".log")
        if not path.exists():
            return ""
        with open(path, "rb") as f:
            f.seek(max(0, path.stat().st_size - max_bytes))
            text = f.read().decode("utf-8", "replace")
        # tqdm redraws with \r: keep the last state of each line
        kept = [seg.split("\r")[-1] for seg in text.split("\n")]
        kept = [x for x in kept if x.strip()]
        return "\n".join(kept[-lines:])[-8000:]

    def progress(self, rec: JobRecord) -> float | None:
        """Last tqdm percentage in the log (0-100), 100 when done, None when unknown."""
        if rec.status == "done":
            return 100.0
        path = self._path(rec.id, ".log")
        if not path.exists():
            return None
        with open(path, "rb") as f:
            f.seek(max(0, path.stat().st_size - 16384))
            hits = _PERCENT.findall(f.read().decode("utf-8", "replace"))
        return float(min(100, int(hits[-1]))) if hits else None

    def result_files(self, rec: JobRecord) -> list[Path]:
        """CSV/JSON result files the job wrote in the run folder (modified after it started); a
        file with the same bytes as one already listed (eval's --out copy) is listed once."""
        out, seen = [], set()
        for p in self.run_dir.rglob("*"):
            if p.suffix not in RESULT_SUFFIXES or not p.is_file() or "jobs" in p.relative_to(self.run_dir).parts[:1]:
                continue
            name = p.name.lower()
            if not any(w in name for w in ("result", "eval", "summary", "metrics", "table")):
                continue
            try:
                if p.stat().st_mtime >= rec.started - 1:
                    out.append(p)
            except OSError:
                continue
        kept = []
        for p in sorted(out, key=lambda q: (len(q.parts), str(q)), reverse=True):  # eval/<name>/results.json first
            try:
                digest = hash(p.read_bytes())
            except OSError:
                continue
            if digest not in seen:
                seen.add(digest)
                kept.append(p)
        return sorted(kept)[:10]


def _run(record: Path, argv: list[str]) -> int:
    """The job runner: run ``argv``, forward SIGTERM to it, write the exit status beside ``record``."""
    child = subprocess.Popen(argv)

    def forward(signum, _frame):
        child.send_signal(signum)

    signal.signal(signal.SIGTERM, forward)
    signal.signal(signal.SIGINT, forward)
    rc = child.wait()
    rc_path = record.with_suffix(".rc")
    atomic_write_text(rc_path, f"{rc}\n")
    return rc


if __name__ == "__main__":
    if len(sys.argv) < 5 or sys.argv[1] != "run" or sys.argv[3] != "--":
        print("usage: python -m workbench.system.jobs run <record.json> -- <command ...>", file=sys.stderr)
        sys.exit(2)
    sys.exit(_run(Path(sys.argv[2]), sys.argv[4:]))
