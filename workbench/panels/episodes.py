"""Episodes panel: open any evaluated episode of the run in the scene and replay it.

Lists every ``results.json`` under the run folder (``workbench eval``'s cells, the tables'
cells and the skills table's), then a file's episodes with their outcome and failure reason
(failed ones first, since "why did this fail" is the question). *Open in scene* rebuilds that
episode in the shared session (:meth:`~workbench.panels.scene.SceneSession.open_episode`: layout,
start seed, chained targets, step limit, and the agent as eval ran it), so the Scene, Candidates
and Depth tabs then step through it decision by decision with every candidate and score.
*Replay to the end* runs it out and compares the outcome and the end state with the record.
"""

from __future__ import annotations

import threading
from pathlib import Path

#: results files listed at most (a run with many cells lists the newest first)
MAX_FILES = 200


def find_results(run_dir: Path | str) -> list[Path]:
    """Every ``results.json`` under ``run_dir`` (newest first), at most :data:`MAX_FILES`."""
    root = Path(run_dir)
    if not root.is_dir():
        return []
    files = [p for p in root.rglob("results.json") if p.is_file()]
    files.sort(key=lambda p: p.stat().st_mtime, reverse=True)
    return files[:MAX_FILES]


def load_episode_records(path: Path | str) -> list[dict]:
    """The per-episode records of a results file, failed ones first (then by seed and index).
    One-line ValueError for a file that is not a results file."""
    from workbench.runners.evaluation import load_results

    try:
        res = load_results(path)
    except (OSError, ValueError, KeyError) as exc:
        raise ValueError(f"{path}: not a readable results file ({str(exc).splitlines()[0]})") from None
    return sorted(res["episodes"], key=lambda r: (bool(r["success"]), int(r["seed"]), int(r["episode_index"])))


def episode_label(rec: dict) -> str:
    """One line for the episode list: seed, index, outcome, steps, reason."""
    outcome = "✓" if rec["success"] else "✗"
    reason = "" if rec["success"] else f" · {rec.get('failure_reason') or 'failed'}"
    return (
        f"seed {rec['seed']} ep {rec['episode_index']:04d} {outcome} {rec['steps']} steps "
        f"(L{rec['layout_seed']}/E{rec['episode_seed']}){reason}"
    )[:160]


def report_markdown(report: dict) -> str:
    """The replay against its record, for the panel."""
    ok = "✓ matches the record" if report["matches"] else "✗ differs from the record"
    lines = [f"**Replay {ok}**", "", "| | replay | record |", "|---|---|---|"]
    for key in ("steps", "success", "targets_done"):
        mine, theirs = report[key]
        lines.append(f"| {key} | {mine} | {theirs} |")
    for key in ("base_pose_diff_m", "object_diff_m"):
        if key in report:
            lines.append(f"| {key.replace('_diff_m', '')} end difference | {report[key] * 1000:.2f} mm | |")
    return "\n".join(lines)


class EpisodesPanel:
    def __init__(self, app, container):
        self.app = app
        gui = app.server.gui
        self.records: list[dict] = []
        self.report: dict | None = None
        with container:
            gui.add_markdown("Open an evaluated episode in the scene: it replays exactly as `workbench eval` ran it.")
            self.file = gui.add_dropdown("Results file", ("(none)",), hint="every results.json under the run")
            self.refresh_btn = gui.add_button("Refresh list", icon="refresh")
            self.episode = gui.add_dropdown("Episode", ("(none)",), hint="failed episodes first")
            self.detail = gui.add_markdown("")
            self.open_btn = gui.add_button(
                "Open in scene", icon="player-play", hint="rebuild its layout and start; Step replays its decisions"
            )
            self.replay_btn = gui.add_button("Replay to the end", icon="player-track-next")
            self.out = gui.add_markdown("")
        self.refresh_btn.on_click(lambda _: self.refresh())
        self.file.on_update(lambda _: self.load_file())
        self.episode.on_update(lambda _: self._show_detail())
        self.open_btn.on_click(lambda _: self.open_selected())
        self.replay_btn.on_click(
            lambda _: threading.Thread(target=self.replay_selected, daemon=True, name="episode-replay").start()
        )
        self.refresh()

    def on_run_changed(self, run_dir: Path) -> None:
        self.refresh()

    # ------------------------------------------------------------------ lists
    def _relative(self, path: Path) -> str:
        try:
            return str(path.relative_to(self.app.run_dir))
        except ValueError:
            return str(path)

    def refresh(self) -> None:
        files = find_results(self.app.run_dir)
        self._files = {self._relative(p): p for p in files}
        self.file.options = tuple(self._files) or ("(none)",)
        self.file.value = self.file.options[0]
        self.load_file()

    def load_file(self) -> None:
        path = self._files.get(str(self.file.value))
        self.records = []
        if path is None:
            self.episode.options = ("(none)",)
            self.detail.content = "*no results.json under this run yet (run `workbench eval`)*"
            return
        try:
            self.records = load_episode_records(path)
        except ValueError as exc:
            self.episode.options = ("(none)",)
            self.detail.content = f"⚠️ {exc}"
            return
        labels = [episode_label(r) for r in self.records]
        self._by_label = dict(zip(labels, self.records))
        self.episode.options = tuple(labels) or ("(none)",)
        self.episode.value = self.episode.options[0]
        self._show_detail()

    def selected(self) -> dict | None:
        return getattr(self, "_by_label", {}).get(str(self.episode.value))

    def select(self, results_file: Path, index: int = 0) -> dict:
        """Choose ``results_file`` and its ``index``-th listed episode (what the dropdowns do)."""
        self.refresh()
        self.file.value = self._relative(Path(results_file))
        self.load_file()
        self.episode.value = self.episode.options[index]
        self._show_detail()
        return self.selected()

    def _show_detail(self) -> None:
        rec = self.selected()
        if rec is None:
            return
        actor = rec.get("actor") or {}
        self.detail.content = (
            f"`{rec['task']}` · method `{rec['method']}` · layout {rec['layout_seed']} · "
            f"episode seed {rec['episode_seed']} · agent seed {rec['seed']} · "
            f"K {actor.get('num_candidates', '?')} · step limit {rec['max_steps']}  \n"
            f"{'success' if rec['success'] else rec.get('failure_reason') or 'failed'} "
            f"after {rec['steps']} steps"
        )

    # ------------------------------------------------------------------ actions
    def open_selected(self) -> bool:
        rec = self.selected()
        if rec is None:
            self.out.content = "⚠️ choose an episode first"
            return False
        try:
            self.app.session.call(lambda s: s.open_episode(rec), timeout=900)
        except (ValueError, KeyError, TimeoutError) as exc:
            self.out.content = f"⚠️ {exc}"
            return False
        self.report = None
        self.out.content = (
            f"opened: seed {rec['seed']} episode {rec['episode_index']} at t = 0; "
            "Step (Scene tab) replays its decisions"
        )
        return True

    def replay_selected(self) -> dict | None:
        """Open the selected episode if it is not the one in the scene, run it to the end, show
        and return the comparison with its record."""
        rec = self.selected()
        if rec is None:
            self.out.content = "⚠️ choose an episode first"
            return None
        if self.app.session.replaying != rec and not self.open_selected():
            return None
        self.out.content = "replaying ..."
        try:
            self.report = self.app.session.call(lambda s: s.replay_to_end(), timeout=3600)
        except (ValueError, TimeoutError) as exc:
            self.out.content = f"⚠️ {exc}"
            return None
        self.out.content = report_markdown(self.report)
        return self.report


__all__ = ["EpisodesPanel", "episode_label", "find_results", "load_episode_records", "report_markdown"]
