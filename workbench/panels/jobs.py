"""Jobs tab: start ``workbench <verb>`` jobs in the run (:mod:`workbench.system.jobs` runs and persists
them), follow their progress and log, their TensorBoard curves, and a finished job's results as
tables (:mod:`workbench.reporting.markdown`)."""

from __future__ import annotations

import threading
import time
import traceback
from pathlib import Path

from workbench.reporting.markdown import results_markdown
from workbench.system.jobs import JOB_VERBS, JobManager, build_argv, verb_fields
from workbench.vocabulary import AGGREGATIONS, SCALES


class JobsPanel:
    def __init__(self, app, container, workbench_exe: str | None = None):
        self.app = app
        gui = app.server.gui
        self.manager = JobManager(app.run_dir, [workbench_exe] if workbench_exe else None)
        self._selected: str | None = None
        self._stop = threading.Event()
        with container:
            gui.add_markdown(
                "Jobs run as background processes (`workbench <verb>`); they keep running "
                "when the page or the server closes."
            )
            self.smoke_btn = gui.add_button(
                "Run smoke pipeline",
                icon="rocket",
                color="blue",
                hint="collect -> train-policy -> train-critic at --scale smoke",
            )
            self.smoke_progress = gui.add_progress_bar(0.0)
            self.smoke_info = gui.add_markdown("<small>smoke pipeline: not started</small>")
            with gui.add_folder("New job", expand_by_default=False):
                self.verb = gui.add_dropdown("Verb", JOB_VERBS, initial_value="train-policy")
                self.scale = gui.add_dropdown("Scale", SCALES, initial_value="smoke")
                self.aggregation = gui.add_dropdown(
                    "Aggregation", AGGREGATIONS, initial_value="uncertainty", hint="train-critic and eval"
                )
                from workbench.runners.evaluation import METHODS, TASKS

                self.eval_task = gui.add_dropdown(
                    "Eval task", TASKS, initial_value="nav-pick-nav-place", hint="eval only"
                )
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
        self.smoke_btn.on_click(
            lambda _: self.start_job(["pipeline", "--run-dir", str(self.manager.run_dir), "--scale", "smoke"])
        )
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
            argv = build_argv(
                str(self.verb.value),
                self.manager.run_dir,
                str(self.scale.value),
                str(self.aggregation.value),
                int(self.targets.value),
                task=str(self.eval_task.value),
                method=str(self.eval_method.value),
            )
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
        self.job_info.content = (
            f"**{rec.verb}** · {rec.status}{rc} · {took:.0f} s · "
            f"{'' if pct is None else f'{pct:.0f}% · '}`workbench {' '.join(rec.argv)}`"
        )
        self.cancel_btn.disabled = rec.status != "running"
        tail = self.manager.log_tail(rec, 25)
        self.log.content = f"```\n{tail}\n```" if tail else "*empty log*"
        self.results.content = (
            "\n\n".join(results_markdown(p) for p in rec.results)
            if rec.results
            else ("*no result files*" if rec.status in ("done", "failed") else "*running*")
        )
        pipes = [r for r in jobs if r.verb == "pipeline"]
        if pipes:
            p = pipes[0]
            v = self.manager.progress(p)
            self.smoke_info.content = f"<small>smoke pipeline {p.id}: {p.status}</small>"
            self.smoke_progress.value = v if v is not None else (100.0 if p.status == "done" else 5.0)
            self.smoke_progress.animated = p.status == "running"
            self.smoke_progress.color = "green" if p.status == "done" else ("red" if p.status == "failed" else None)
