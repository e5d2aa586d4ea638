"""Candidates panel: the K chunks of the current decision as ghost trajectories.

Each candidate is drawn twice in the 3D scene: its commanded base path on the floor and its
end-effector path (both from :func:`workbench.runners.kinematics.chunk_ghosts`), coloured by the
critic's score on a viridis scale (legend in the panel): the value the pick ranks, the lower bound
mean - p std of Q over the MC-dropout masks (p: ``ChunkAgent``'s ``pessimism``, default 3; the
critic's best replaces candidate 0, the policy's own sample, only where that bound clears
candidate 0's mean + p std); the chosen chunk is drawn thicker in magenta.
All K paths of a kind are one ``add_line_segments`` node whose ``points``/``colors`` are replaced
at each decision (cheap at K=16: docs/benchmarks.md, "Timings behind the presets and defaults").

The selector toggle re-runs the choice on the same candidates (``ChunkAgent.rescore``); before
any action of the chunk has run, the new choice is also what gets executed.
"""

from __future__ import annotations

import html
import time

import numpy as np

from workbench.panels.session import MAX_CANDIDATES, SELECTORS, DecisionView, SceneSession
from workbench.runners.agent import DEFAULT_PESSIMISM

CHOSEN_RGB = (222, 45, 190)  # magenta: outside the viridis range, readable on the grey floor
NO_SCORE_RGB = (90, 150, 220)
BASE_Z = 0.015  # base ghosts float just above the floor
COLORMAP = "viridis"


def score_colors(scores: np.ndarray | None, k: int) -> np.ndarray:
    """(K, 3) uint8 colours: viridis over [min, max] of the scores (flat blue without scores)."""
    if scores is None:
        return np.tile(np.array(NO_SCORE_RGB, np.uint8), (k, 1))
    from matplotlib import colormaps

    s = np.asarray(scores, np.float64)
    span = s.max() - s.min()
    u = (s - s.min()) / span if span > 1e-12 else np.full_like(s, 0.5)
    return (colormaps[COLORMAP](u)[:, :3] * 255).round().astype(np.uint8)


def path_segments(paths: np.ndarray, colors: np.ndarray, z_offset: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Polylines (K, P, 3) -> line segments (K*(P-1), 2, 3) and per-point colours (K*(P-1), 2, 3)."""
    p = np.asarray(paths, np.float32).copy()
    p[..., 2] += z_offset
    seg = np.stack([p[:, :-1], p[:, 1:]], axis=2).reshape(-1, 2, 3)
    col = np.repeat(np.asarray(colors, np.uint8)[:, None, None, :], p.shape[1] - 1, axis=1)
    col = np.broadcast_to(col, (p.shape[0], p.shape[1] - 1, 2, 3)).reshape(-1, 2, 3)
    return seg, np.ascontiguousarray(col)


def _swatch(rgb, kind: str = "line", width: int = 22, height: int = 4) -> str:
    r, g, b = (int(c) for c in rgb)
    if kind == "dot":
        return (
            f"<span style='display:inline-block;width:9px;height:9px;border-radius:50%;background:rgb({r},{g},{b});"
            "vertical-align:middle;margin:0 6px 0 7px'></span>"
        )
    return (
        f"<span style='display:inline-block;width:{width}px;height:{height}px;border-radius:2px;"
        f"background:rgb({r},{g},{b});vertical-align:middle;margin-right:6px'></span>"
    )


def legend_html(scores: np.ndarray | None) -> str:
    """What the colours and line styles of the ghosts mean (with the current score range)."""
    grey = (120, 120, 120)
    keys = (
        "<div style='display:grid;grid-template-columns:auto 1fr;row-gap:2px;align-items:center;margin-top:4px'>"
        f"<div>{_swatch(CHOSEN_RGB, height=6)}</div><div><b>chosen chunk</b> (executed next)</div>"
        f"<div>{_swatch(grey, height=3)}</div><div>base path, on the floor</div>"
        f"<div>{_swatch(grey, height=2)}</div><div>end-effector path (gripper)</div>"
        f"<div>{_swatch(grey, 'dot')}</div><div>end-effector at the end of the chunk</div></div>"
    )
    if scores is None:
        return (
            "<div style='font-size:0.85em;line-height:1.35;padding:0 0.75em;box-sizing:border-box'><div><b>no critic</b>: every candidate in "
            f"{_swatch(NO_SCORE_RGB, height=3)}</div>{keys}</div>"
        )
    from matplotlib import colormaps

    stops = ", ".join(
        "rgb({},{},{}) {:.0f}%".format(*(np.array(colormaps[COLORMAP](u)[:3]) * 255).astype(int), 100 * u)
        for u in np.linspace(0, 1, 6)
    )
    lo, hi = float(np.min(scores)), float(np.max(scores))
    return (
        "<div style='font-size:0.85em;line-height:1.35;padding:0 0.75em;box-sizing:border-box'>"
        "<div><b>colour = critic score</b> of each candidate (what the pick ranks: Q's MC-dropout mean "
        f"- {DEFAULT_PESSIMISM:g} std)</div>"
        f"<div style='height:12px;border-radius:3px;margin:2px 0;background:linear-gradient(90deg,{stops})'></div>"
        "<div style='display:flex;justify-content:space-between'>"
        f"<span>low {lo:.3f}</span><span>high {hi:.3f}</span></div>{keys}</div>"
    )


def scores_html(view: DecisionView, max_rows: int = 32) -> str:
    """The K scores, best first, each with a bar in its ghost's colour; the chosen row highlighted."""
    k = len(view.candidates)
    if view.scores is None:
        return f"<div>{k} candidates, no critic scores; chosen <b>#{view.chosen}</b> ({view.selector})</div>"
    colors = score_colors(view.scores, k)
    order = np.argsort(-view.scores)
    lo, hi = float(view.scores.min()), float(view.scores.max())
    rows = []
    for rank, i in enumerate(order[:max_rows], 1):
        frac = (view.scores[i] - lo) / (hi - lo) if hi > lo else 1.0
        r, g, b = (int(c) for c in colors[i])
        chosen = i == view.chosen
        style = (
            f"background:rgba({CHOSEN_RGB[0]},{CHOSEN_RGB[1]},{CHOSEN_RGB[2]},0.15);font-weight:600" if chosen else ""
        )
        mark = " ◀ chosen" if chosen else ""
        rows.append(
            f"<tr style='{style}'><td style='text-align:right'>{rank}</td><td>#{i}</td>"
            f"<td style='text-align:right;font-family:monospace'>{view.scores[i]:.4f}</td>"
            f"<td style='width:45%'><div style='height:9px;width:{8 + 92 * frac:.0f}%;background:rgb({r},{g},{b});"
            f"border-radius:2px'></div></td><td>{mark}</td></tr>"
        )
    head = "<tr><th>rank</th><th>cand.</th><th>Q</th><th></th><th></th></tr>"
    return "<table style='width:100%;font-size:0.82em;border-collapse:collapse'>" + head + "".join(rows) + "</table>"


def override_line(decision) -> str:
    """Whether the critic overrode the policy's own sample (candidate 0) at this decision, and by
    what margin over the score it had to clear (:attr:`workbench.runners.agent.Decision.margin`)."""
    margin = getattr(decision, "margin", None)
    if margin is None:
        return "the policy's own sample (#0) or a random pick: no critic override"
    if decision.overrode:
        return (
            f"<b>critic overrode</b> the policy's sample #0 by <b>{margin:+.4f}</b> "
            f"(best score over the bar #0 set, {decision.threshold:.4f})"
        )
    return f"the policy's sample #0 <b>stood</b>: the best candidate fell {-margin:.4f} short of overriding it"


def scale_cue(view: DecisionView) -> str:
    """How big a chunk is: its duration and the chosen chunk's base and hand travel in metres."""
    from workbench.scenes.home_env import CONTROL_HZ

    steps = view.candidates.shape[1]
    base = float(np.linalg.norm(np.diff(view.base_paths[view.chosen][:, :2], axis=0), axis=1).sum())
    hand = float(np.linalg.norm(np.diff(view.ee_paths[view.chosen], axis=0), axis=1).sum())
    return (
        f"a chunk: {steps} steps = {steps / CONTROL_HZ:.2f} s; the chosen one moves the base "
        f"{base:.2f} m and the hand {hand:.2f} m"
    )


class CandidatesPanel:
    def __init__(self, app, container):
        self.app = app
        server = app.server
        self.view: DecisionView | None = None
        self.last_update_ms = 0.0  # decision result -> scene nodes + GUI updated (benchmarked)
        self._handles: dict[str, object] = {}
        with container:
            self.notice = server.gui.add_markdown("")
            self.summary = server.gui.add_markdown("*no decision yet*")
            self.selector = server.gui.add_button_group(
                "Selector", list(SELECTORS), hint="re-runs the choice on the same candidates"
            )
            self.num_candidates = server.gui.add_number(
                "Candidates K",
                app.session.num_candidates,
                min=1,
                max=MAX_CANDIDATES,
                step=1,
                hint="applies from the next decision",
            )
            self.frame_btn = server.gui.add_button(
                "Frame the candidates",
                icon="focus-2",
                hint="camera at working distance on the robot and the K ghost paths",
            )
            self.show_base = server.gui.add_checkbox("Base paths", True)
            self.show_ee = server.gui.add_checkbox("End-effector paths", True)
            self.legend = server.gui.add_html(legend_html(None))
            with server.gui.add_folder("Scores", expand_by_default=True):
                self.table = server.gui.add_html("")
        self.selector.on_click(lambda ev: app.session.submit("set_selector", str(ev.target.value)))
        self.num_candidates.on_update(
            lambda _: app.session.submit("set_num_candidates", int(self.num_candidates.value))
        )
        self.frame_btn.on_click(lambda ev: app.aim_camera(ev.client, "candidates"))
        self.show_base.on_update(lambda _: self._set_visible())
        self.show_ee.on_update(lambda _: self._set_visible())
        app.session.add_listener(self)

    # listener hooks (worker thread)
    def on_scene_built(self, session: SceneSession) -> None:
        self._handles = {}  # the mirror cleared the scene's nodes of the old layout only; ours are re-made lazily
        self._clear()

    def on_state(self, session: SceneSession, state) -> None:
        if not session.agent_ready:
            driver = state.driver or "nothing (the robot stands still)"
            self.notice.content = (
                "⚠️ **No trained policy in this run**, so there are no candidates to show. "
                + html.escape(session.models.message)
                + f"\n\nMeanwhile the robot is driven by the {html.escape(driver)}: the task plan's "
                "privileged scripted experts (the `oracle-expert` baseline), not a learned policy. "
                "Start the smoke pipeline in the **Jobs** tab to train one."
            )
        elif set(session.available_selectors()) != set(SELECTORS):
            missing = [s for s in SELECTORS if s not in session.available_selectors()]
            self.notice.content = f"Selectors without a matching critic: {', '.join(missing)}"
        else:
            self.notice.content = ""
        if self.view is not None and state.t == 0 and session.decision is None:
            self.view = None
            self._clear()

    def on_decision(self, session: SceneSession, view: DecisionView) -> None:
        self.show(view)

    # drawing
    def _clear(self) -> None:
        for name in ("base", "ee", "chosen_base", "chosen_ee", "ee_dots"):
            h = self._handles.pop(name, None)
            if h is not None:
                h.remove()
        self.summary.content = "*no decision yet*"
        self.legend.content = ""  # no stale score range from the previous run; show() draws it again
        self.table.content = ""

    def _set_visible(self) -> None:
        for name, h in self._handles.items():
            h.visible = bool(self.show_ee.value if "ee" in name else self.show_base.value)

    def _lines(self, name: str, seg: np.ndarray, col: np.ndarray, thickness: float) -> None:
        """One line-segments node; ``thickness`` in screen pixels, so ghosts read at any zoom."""
        h = self._handles.get(name)
        if h is not None and np.shape(h.points) == seg.shape:
            h.points = seg
            h.colors = col
        else:
            if h is not None:
                h.remove()
            visible = bool(self.show_ee.value if "ee" in name else self.show_base.value)
            self._handles[name] = self.app.server.scene.add_line_segments(
                f"/candidates/{name}", seg, col, thickness=thickness, thickness_units="screen", visible=visible
            )

    def show(self, view: DecisionView) -> float:
        """Draw a decision; returns the milliseconds from ``view.result_time`` to the last update."""
        self.view = view
        k = len(view.candidates)
        colors = score_colors(view.scores, k)
        others = np.array([i for i in range(k) if i != view.chosen], int)
        scene = self.app.server.scene
        with self.app.server.atomic():
            if len(others):
                seg, col = path_segments(view.base_paths[others], colors[others], BASE_Z)
                self._lines("base", seg, col, 3.0)
                seg, col = path_segments(view.ee_paths[others], colors[others])
                self._lines("ee", seg, col, 2.0)
            chosen_rgb = np.array([CHOSEN_RGB], np.uint8)
            seg, col = path_segments(view.base_paths[[view.chosen]], chosen_rgb, BASE_Z + 0.002)
            self._lines("chosen_base", seg, col, 7.0)
            seg, col = path_segments(view.ee_paths[[view.chosen]], chosen_rgb)
            self._lines("chosen_ee", seg, col, 4.5)
            dots = view.ee_paths[:, -1].astype(np.float32)
            dot_col = colors.copy()
            dot_col[view.chosen] = CHOSEN_RGB
            h = self._handles.get("ee_dots")
            if h is not None and np.shape(h.points) == dots.shape:
                h.points, h.colors = dots, dot_col
            else:
                if h is not None:
                    h.remove()
                self._handles["ee_dots"] = scene.add_point_cloud(
                    "/candidates/ee_dots",
                    dots,
                    dot_col,
                    point_size=0.035,
                    point_shape="circle",
                    visible=bool(self.show_ee.value),
                )
            q = "" if view.scores is None else f" · Q = {view.scores[view.chosen]:.4f}"
            self.summary.content = (
                f"**Decision {view.number}** at t = {view.t} · K = {k} · "
                f"chosen **#{view.chosen}** by **{view.selector}**{q} · "
                f"decided in {view.decide_ms:.0f} ms<br>{override_line(view.raw)}"
                f"<br><small>{scale_cue(view)}</small>"
            )
            self.legend.content = legend_html(view.scores)
            self.table.content = scores_html(view)
        self.last_update_ms = (time.perf_counter() - view.result_time) * 1000.0 if view.result_time else 0.0
        if view.number == 1:  # an episode's first decision: every tab to working distance on the ghosts
            for client in self.app.server.get_clients().values():
                self.app.aim_camera(client, "candidates")
        return self.last_update_ms
