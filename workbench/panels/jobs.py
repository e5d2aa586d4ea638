"""Jobs panel: ``workbench <verb> ...`` as background processes that outlive the page.

Each job is a record ``<run>/jobs/<id>.json`` plus its log ``<id>.log`` and, once it ends, its
exit status ``<id>.rc``. The process is started through this module's own small runner
(``python -m workbench.panels.jobs run <record>``) in a new session, so it survives a browser
reload *and* a server restart; the runner writes the exit status file, which is how a restarted
server learns how a job it did not start ended. Progress is the last tqdm percentage in the log.

Only the verbs in :data:`JOB_VERBS` can be started and every argument comes from a fixed GUI
choice (numbers, dropdowns, the validated run folder): nothing typed is executed.
"""
from __future__ import annotations

import csv
import dataclasses
import io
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

from workbench.atomic import atomic_write_json, atomic_write_text
from workbench.vocabulary import AGGREGATIONS, SCALES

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
    """The dataclass field names of a verb's CLI, or None when the verb is not built yet."""
    import importlib

    from workbench.cli import VERBS

    mod_name, cls_name = VERBS[verb]
    try:
        mod = importlib.import_module(f"workbench.commands.{mod_name}")
    except ModuleNotFoundError:
        return None
    return {f.name for f in dataclasses.fields(getattr(mod, cls_name))}


def build_argv(verb: str, run_dir: Path, scale: str = "smoke", aggregation: str = "uncertainty",
               num_targets: int = 1, fields: set[str] | None = None, task: str | None = None,
               method: str | None = None) -> list[str]:
    """``[verb, --run-dir, RUN, ...]`` with only the flags that verb has (from its dataclass).
    An eval writes its results JSON inside the run folder (``--out <run>/eval/results_<task>_<method>_t<n>.json``),
    never into the server's working directory."""
    if verb not in JOB_VERBS:
        raise ValueError(f"job verb must be one of {JOB_VERBS}, got {verb!r}")
    if scale not in SCALES:
        raise ValueError(f"scale must be one of {SCALES}, got {scale!r}")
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
        from workbench.evaluation import METHODS, TASKS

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
        return b"workbench.panels.jobs" in cmd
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
                [sys.executable, "-m", "workbench.panels.jobs", "run", str(self._path(job_id, ".json")),
                 "--", *self.exe, *argv],
                stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True, env=env)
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


def _md_table(head: list[str], rows: list[list[str]]) -> str:
    cell = lambda x: str(x).replace("|", "/").replace("\n", " ")  # noqa: E731
    md = ["| " + " | ".join(cell(h) for h in head) + " |", "|" + "---|" * len(head)]
    md += ["| " + " | ".join(cell(c) for c in list(r) + [""] * (len(head) - len(r))) + " |" for r in rows]
    return "\n".join(md)


def _pct(mean, std=None) -> str:
    if mean is None or (isinstance(mean, float) and mean != mean):
        return "--"
    return f"{mean:.1f} %" if std is None else f"{mean:.1f} ± {std:.1f} %"


def eval_results_markdown(d: dict, name: str = "results.json", max_episodes: int = 12) -> str:
    """A ``workbench eval`` results dict (schema in :mod:`workbench.evaluation`) as the tables a
    researcher reads: the headline success rate over seeds, success up to each chained target,
    one row per seed, the failure reasons and the first episodes."""
    n = int(d.get("num_targets") or 1)
    seeds = d.get("seeds") or []
    split = "unseen layouts" if d.get("unseen_layouts") else "training layouts"
    title = (f"**{d.get('task', '?')} · {d.get('label') or d.get('method', '?')}** · `{name}` · scale {d.get('scale', '?')} · "
             f"{len(seeds)} seed{'s' if len(seeds) != 1 else ''} × {d.get('episodes_per_seed', '?')} episodes · "
             f"{n} target{'s' if n != 1 else ''} · {split} · max {d.get('max_steps', '?')} steps")
    tr_mean, tr_std = d.get("targets_rate_mean") or [], d.get("targets_rate_std") or []
    head = ["success (mean ± std over seeds)"]
    row = [_pct(d.get("success_rate_mean"), d.get("success_rate_std", 0.0))]
    if n > 1:
        head += [f"≥ {k} target{'s' if k > 1 else ''}" for k in range(1, len(tr_mean) + 1)]
        row += [_pct(m, s) for m, s in zip(tr_mean, tr_std + [0.0] * len(tr_mean))]
    mean_steps = d.get("mean_steps")
    head += ["mean steps", "wall"]
    row += ["--" if mean_steps is None or mean_steps != mean_steps else f"{mean_steps:.0f}",
            f"{float(d.get('wall_s') or 0.0):.0f} s"]
    parts = [title, _md_table(head, [row])]
    per_seed = d.get("per_seed") or []
    if per_seed:
        shead = ["seed", "episodes", "success"] + ([f"≥ {k}" for k in range(1, n + 1)] if n > 1 else [])
        srows = [[str(p.get("seed")), str(p.get("episodes")), _pct(p.get("success_rate"))]
                 + ([_pct(x) for x in p.get("targets_rate", [])] if n > 1 else []) for p in per_seed]
        parts += ["**per seed**", _md_table(shead, srows)]
    reasons = d.get("failure_reasons") or {}
    if reasons:
        parts += ["**failures**", _md_table(["reason", "episodes"], [[_fmt(k), str(v)] for k, v in reasons.items()])]
    eps = d.get("episodes") or []
    if eps:
        erows = [[str(e.get("seed")), str(e.get("episode_index")), str(e.get("layout_seed", "")),
                  "✓" if e.get("success") else "✗", f"{e.get('targets_done', 0)}/{e.get('num_targets', n)}",
                  str(e.get("steps")), _fmt(e.get("failure_reason") or "")] for e in eps[:max_episodes]]
        more = f" (first {max_episodes} of {len(eps)})" if len(eps) > max_episodes else ""
        parts += [f"**episodes{more}**", _md_table(["seed", "ep", "layout", "success", "targets", "steps", "failure"], erows)]
    return "\n\n".join(parts)


def results_markdown(path: Path | str, max_rows: int = 20) -> str:
    """A result file as markdown tables: a ``workbench eval`` results.json (its schema, see
    :func:`eval_results_markdown`), else a CSV, a list of flat dicts or one dict as key/value rows."""
    path = Path(path)
    try:
        if path.suffix == ".csv":
            rows = list(csv.reader(io.StringIO(path.read_text())))
        else:
            obj = json.loads(path.read_text())
            if isinstance(obj, dict) and str(obj.get("schema", "")).startswith("workbench.eval/"):
                return eval_results_markdown(obj, path.name)
            if isinstance(obj, dict) and all(not isinstance(v, (dict, list)) for v in obj.values()):
                rows = [["key", "value"]] + [[str(k), _fmt(v)] for k, v in obj.items()]
            elif isinstance(obj, list) and obj and all(isinstance(r, dict) for r in obj):
                keys = list(dict.fromkeys(k for r in obj for k in r))
                rows = [keys] + [[_fmt(r.get(k, "")) for k in keys] for r in obj]
            elif isinstance(obj, dict):
                rows = [["key", "value"]] + [[str(k), _fmt(v)] for k, v in obj.items()]
            else:
                return f"`{path.name}`: not a table"
    except (OSError, json.JSONDecodeError, csv.Error) as exc:
        return f"`{path.name}`: unreadable ({exc})"
    if not rows:
        return f"`{path.name}`: empty"
    head, body = rows[0], rows[1 : max_rows + 1]
    md = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    md += ["| " + " | ".join(r + [""] * (len(head) - len(r))) + " |" for r in body]
    return f"**{path.name}**\n\n" + "\n".join(md)


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    s = json.dumps(v) if isinstance(v, (dict, list)) else str(v)
    return s[:60].replace("|", "/")


# ------------------------------------------------------------------------------------ panel
class JobsPanel:
    def __init__(self, app, container, workbench_exe: str | None = None):
        self.app = app
        gui = app.server.gui
        self.manager = JobManager(app.run_dir, [workbench_exe] if workbench_exe else None)
        self._selected: str | None = None
        self._stop = threading.Event()
        with container:
            gui.add_markdown("Jobs run as background processes (`workbench <verb>`); they keep running "
                             "when the page or the server closes.")
            self.smoke_btn = gui.add_button("Run smoke pipeline", icon="rocket", color="blue",
                                            hint="collect -> train-policy -> train-critic at --scale smoke")
            self.smoke_progress = gui.add_progress_bar(0.0)
            self.smoke_info = gui.add_markdown("<small>smoke pipeline: not started</small>")
            with gui.add_folder("New job", expand_by_default=False):
                self.verb = gui.add_dropdown("Verb", JOB_VERBS, initial_value="train-policy")
                self.scale = gui.add_dropdown("Scale", SCALES, initial_value="smoke")
                self.aggregation = gui.add_dropdown("Aggregation", AGGREGATIONS, initial_value="uncertainty",
                                                    hint="train-critic and eval")
                from workbench.evaluation import METHODS, TASKS

                self.eval_task = gui.add_dropdown("Eval task", TASKS, initial_value="nav-pick-nav-place", hint="eval only")
                self.eval_method = gui.add_dropdown("Eval method", METHODS, initial_value="ours", hint="eval only")
                self.targets = gui.add_slider("Eval targets", 1, 5, 1, 1, hint="1 = single target, >1 = chained")
                self.start_btn = gui.add_button("Start job", icon="player-play")
            self.job = gui.add_dropdown("Job", ["-"], initial_value="-")
            self.progress = gui.add_progress_bar(0.0)
            self.job_info = gui.add_markdown("*no jobs yet*")
            self.cancel_btn = gui.add_button("Cancel job", icon="x", color="red", disabled=True)
            with gui.add_folder("Log"):
                self.log = gui.add_markdown("")
            with gui.add_folder("Results"):
                self.results = gui.add_markdown("")
            from workbench.panels.curves import CurvesPanel

            self.curves = CurvesPanel(gui, app.run_dir)
        self.smoke_btn.on_click(lambda _: self.start_job(["pipeline", "--run-dir", str(self.manager.run_dir), "--scale", "smoke"]))
        self.start_btn.on_click(lambda _: self._start_from_form())
        self.cancel_btn.on_click(lambda _: self._cancel())
        self.job.on_update(lambda _: self._select(str(self.job.value)))
        self._thread = threading.Thread(target=self._poll, name="jobs-poll", daemon=True)
        self._thread.start()

    def on_run_changed(self, run_dir: Path) -> None:
        self.manager = JobManager(run_dir, self.manager.exe)
        self._selected = None
        self.curves.on_run_changed(run_dir)
        self.update()

    def stop(self) -> None:
        self._stop.set()

    def _start_from_form(self) -> None:
        try:
            argv = build_argv(str(self.verb.value), self.manager.run_dir, str(self.scale.value),
                              str(self.aggregation.value), int(self.targets.value),
                              task=str(self.eval_task.value), method=str(self.eval_method.value))
        except ValueError as exc:
            self.job_info.content = f"⚠️ {exc}"
            return
        self.start_job(argv)

    def start_job(self, argv: list[str]) -> None:
        """Start ``workbench <argv>`` as a job of this run (a verb of JOB_VERBS) and select it."""
        if argv[0] == "pipeline" and verb_fields("pipeline") is None:
            self.job_info.content = "⚠️ `workbench pipeline` is not available in this checkout"
            return
        rec = self.manager.start(argv)
        self._selected = rec.id
        self.update()

    def _cancel(self) -> None:
        if self._selected:
            self.manager.cancel(self._selected)
            self.update()

    def _select(self, label: str) -> None:
        job_id = label.split(" · ")[0]
        if job_id and job_id != "-":
            self._selected = job_id
            self.update()

    def _poll(self) -> None:
        while not self._stop.wait(1.0):
            try:
                self.update()
            except Exception:  # noqa: BLE001 - polling must go on
                import traceback

                traceback.print_exc()

    def update(self) -> None:
        self.curves.refresh()  # re-reads the event files only when they changed
        jobs = self.manager.list()
        if not jobs:
            return
        labels = [r.label() for r in jobs]
        if self._selected not in {r.id for r in jobs}:
            self._selected = jobs[0].id
        rec = next(r for r in jobs if r.id == self._selected)
        if list(self.job.options) != labels:
            self.job.options = labels
        if self.job.value != rec.label():
            self.job.value = rec.label()
        pct = self.manager.progress(rec)
        self.progress.value = pct if pct is not None else 0.0
        self.progress.animated = rec.status == "running"
        self.progress.color = {"done": "green", "failed": "red", "cancelled": "gray", "lost": "orange"}.get(rec.status)
        took = (rec.ended or time.time()) - rec.started
        rc = "" if rec.returncode is None else f" · exit {rec.returncode}"
        self.job_info.content = (f"**{rec.verb}** · {rec.status}{rc} · {took:.0f} s · "
                                 f"{'' if pct is None else f'{pct:.0f}% · '}`workbench {' '.join(rec.argv)}`")
        self.cancel_btn.disabled = rec.status != "running"
        tail = self.manager.log_tail(rec, 25)
        self.log.content = f"```\n{tail}\n```" if tail else "*empty log*"
        self.results.content = ("\n\n".join(results_markdown(p) for p in rec.results) if rec.results
                                else ("*no result files*" if rec.status in ("done", "failed") else "*running*"))
        pipes = [r for r in jobs if r.verb == "pipeline"]
        if pipes:
            p = pipes[0]
            v = self.manager.progress(p)
            self.smoke_info.content = f"<small>smoke pipeline {p.id}: {p.status}</small>"
            self.smoke_progress.value = v if v is not None else (100.0 if p.status == "done" else 5.0)
            self.smoke_progress.animated = p.status == "running"
            self.smoke_progress.color = "green" if p.status == "done" else ("red" if p.status == "failed" else None)


# ------------------------------------------------------------------------------------ runner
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
        print("usage: python -m workbench.panels.jobs run <record.json> -- <command ...>", file=sys.stderr)
        sys.exit(2)
    sys.exit(_run(Path(sys.argv[2]), sys.argv[4:]))
