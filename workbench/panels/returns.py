"""Returns panel: one demonstration's per-step return targets before and after in-sample planning,
and the return map: every demo's path in the 3D house coloured by its target at the slider's
planning iteration (:mod:`workbench.reporting.return_map`), on one colour scale for every iteration.

Reads ``<run>/critic-<aggregation>/returns/iter_<i>.npz`` (written by train-critic; iteration 0
is the plain discounted return, i.e. "no planning") and the trajectory JSON of ``<run>/demos``
for episode lengths. The hidden behaviour label is read (``load_behavior_labels``) only to filter
and caption the list: a diagnostic, never an input of the method.
"""

from __future__ import annotations

import contextlib
import json
import threading
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from workbench.vocabulary import RunPaths

ALL = "(all)"
MAP_SCOPES = ["this layout", "all layouts"]
MAP_COLOR_SCALES = ("log", "linear")  # = workbench.reporting.return_map.COLOR_SCALES (kept here light; tested)


@dataclass
class DemoInfo:
    episode_id: int
    length: int
    label: str | None

    def option(self) -> str:
        lab = f" · {self.label}" if self.label else ""
        return f"demo {self.episode_id}{lab} · {self.length} steps"


@dataclass
class ReturnsData:
    """Everything the panel shows of one run (loaded once per refresh)."""

    run_dir: Path
    demos: list[DemoInfo] = field(default_factory=list)
    aggregations: list[str] = field(default_factory=list)
    iterations: dict[str, list[int]] = field(default_factory=dict)
    message: str = ""

    def filtered(
        self, label: str = ALL, min_len: int = 0, max_len: int | None = None, aggregation: str | None = None
    ) -> list[DemoInfo]:
        return [
            d
            for d in self.demos
            if (label == ALL or d.label == label) and d.length >= min_len and (max_len is None or d.length <= max_len)
        ]

    def labels(self) -> list[str]:
        return sorted({d.label for d in self.demos if d.label})


def load_returns_data(run_dir: Path | str) -> ReturnsData:
    from workbench.models.train_critic import return_iterations

    run_dir = Path(run_dir)
    data = ReturnsData(run_dir)
    for d in sorted(run_dir.glob("critic-*")):
        its = return_iterations(d)
        if its:
            agg = d.name.split("-", 1)[1]
            data.aggregations.append(agg)
            data.iterations[agg] = its
    labels: dict[int, str] = {}
    lengths: dict[int, int] = {}
    try:
        from workbench.data.demos import find_trajectory, load_behavior_labels

        traj = find_trajectory(run_dir)
        meta = json.loads(traj.with_suffix(".json").read_text())
        lengths = {int(e["episode_id"]): int(e.get("elapsed_steps", 0)) for e in meta.get("episodes", [])}
        labels = load_behavior_labels(traj)  # diagnostic only: filter and caption
    except (FileNotFoundError, ValueError, KeyError, json.JSONDecodeError) as exc:
        data.message = f"no demonstrations listed ({exc})"
    if not lengths and data.aggregations:
        # no trajectory JSON: take the episodes (and their last decision time) from a return file
        from workbench.models.train_critic import read_returns, returns_path

        agg = data.aggregations[0]
        _, eps = read_returns(returns_path(RunPaths(run_dir).critic(agg), data.iterations[agg][0]))
        lengths = {e: int(er.t.max()) + 1 for e, er in eps.items()}
    data.demos = [DemoInfo(e, n, labels.get(e)) for e, n in sorted(lengths.items())]
    if not data.aggregations:
        data.message = (
            data.message + "; " if data.message else ""
        ) + f"no return files under {run_dir}/critic-*/returns (run train-critic)"
    return data


def load_episode_iterations(run_dir: Path | str, aggregation: str, episode_id: int, iterations: list[int]) -> dict:
    """{iteration: EpisodeReturns} of one episode."""
    from workbench.models.train_critic import read_returns, returns_path

    out = {}
    for it in iterations:
        _, eps = read_returns(returns_path(RunPaths(run_dir).critic(aggregation), it))
        if episode_id in eps:
            out[it] = eps[episode_id]
    return out


class ReturnsPanel:
    def __init__(self, app, container):
        self.app = app
        gui = app.server.gui
        self._lock = threading.RLock()
        # setting a dropdown's options or value fires its callbacks: a reload that set them one by
        # one redrew the figure four times (seconds of the page's start: docs/benchmarks.md); inside
        # a reload the callbacks wait and the reload draws once
        self._quiet = 0
        self.data = ReturnsData(app.run_dir)
        with container:
            self.message = gui.add_markdown("")
            self.aggregation = gui.add_dropdown("Critic", ["-"], initial_value="-")
            with gui.add_folder("Filter demos"):
                self.label = gui.add_dropdown(
                    "Hidden label", [ALL], initial_value=ALL, hint="behaviour label, shown as a diagnostic only"
                )
                self.min_len = gui.add_number("Min length", 0, min=0, step=1)
                self.max_len = gui.add_number("Max length", 100000, min=0, step=1)
            self.demo = gui.add_dropdown("Demonstration", ["-"], initial_value="-")
            self.mode = gui.add_button_group("View", ["line", "heatmap", "map"])
            self.iteration = gui.add_slider("Planning iteration", 0, 1, 1, 0, hint="show iterations 0 .. this one")
            self.refresh = gui.add_button("Refresh", icon="refresh", hint="re-read the return files")
            with gui.add_folder("Return map in the house"):
                self.map_show = gui.add_checkbox(
                    "Show in the scene",
                    False,
                    hint="every demo's base path (and the arm's, where the base stands) "
                    "coloured by its return target at the slider's iteration",
                )
                self.map_scope = gui.add_dropdown(
                    "Demos of",
                    MAP_SCOPES,
                    initial_value=MAP_SCOPES[0],
                    hint="this layout: the demos of the scene's house; all layouts: "
                    "every demo in its own house's frame",
                )
                self.map_ee = gui.add_checkbox("End-effector paths", True)
                self.map_scale = gui.add_dropdown(
                    "Colour scale",
                    list(MAP_COLOR_SCALES),
                    initial_value="log",
                    hint="log: the small targets far from the reward stay visible",
                )
                self.map_poses = gui.add_button(
                    "Compute world poses",
                    icon="route",
                    hint="replay the demos once (a job: `workbench data world-poses`)",
                )
                self.map_caption = gui.add_markdown("")
            self.image = gui.add_image(np.full((8, 8, 3), 255, np.uint8), label="returns", format="png")
            self.caption = gui.add_markdown("")
        self._map_nodes: dict[str, object] = {}
        self._map_key = None
        self.rmap = None
        self._mode = "line"
        self.refresh.on_click(lambda _: self.reload())
        self.aggregation.on_update(self._unless_quiet(self._on_aggregation))
        for h in (self.label, self.min_len, self.max_len):
            h.on_update(self._unless_quiet(self._refilter))
        self.demo.on_update(self._unless_quiet(self.redraw))
        self.iteration.on_update(self._unless_quiet(self.redraw))
        self.mode.on_click(lambda ev: self._set_mode(str(ev.target.value)))
        for h in (self.map_show, self.map_scope, self.map_ee, self.map_scale):
            h.on_update(self._unless_quiet(self.redraw))
        self.map_poses.on_click(
            lambda _: self.app.jobs_panel.start_job(
                ["data", "world-poses", "--run-dir", str(self.app.run_dir), "--no-progress"]
            )
        )
        # the first figure is drawn beside the page's start, not before the simulator starts (the
        # tab is not the one a page opens on)
        self.message.content = "*reading the return files ...*"
        threading.Thread(target=self.reload, daemon=True, name="returns-first-load").start()

    def _unless_quiet(self, fn):
        def callback(_event) -> None:
            if not self._quiet:
                fn()

        return callback

    @contextlib.contextmanager
    def _setting_widgets(self):
        """Widgets set by the panel itself fire no callbacks: the caller draws once."""
        with self._lock:
            self._quiet += 1
            try:
                yield
            finally:
                self._quiet -= 1

    def on_run_changed(self, run_dir: Path) -> None:
        self.reload()

    def _set_mode(self, mode: str) -> None:
        self._mode = mode
        self.redraw()

    def on_scene_built(self) -> None:
        """The scene has a new house: "this layout" means another set of demos."""
        if self.map_show.value or self._mode == "map":
            self.redraw()

    def reload(self) -> None:
        with self._setting_widgets():
            self._map_key = None  # new return files or world poses: rebuild the map
            self.data = load_returns_data(self.app.run_dir)
            self.message.content = f"⚠️ {self.data.message}" if self.data.message else ""
            aggs = self.data.aggregations or ["-"]
            self.aggregation.options = aggs
            if self.aggregation.value not in aggs:
                self.aggregation.value = aggs[0]
            self.label.options = [ALL] + self.data.labels()
            if self.data.demos:
                self.max_len.value = max(d.length for d in self.data.demos)
            self._on_aggregation(draw=False)
        self.redraw()

    def _on_aggregation(self, draw: bool = True) -> None:
        its = self.data.iterations.get(str(self.aggregation.value), [0])
        top = max(its)
        with self._setting_widgets():
            self.iteration.max = max(top, 1)
            self.iteration.value = top
        self._refilter(draw)

    def _refilter(self, draw: bool = True) -> None:
        demos = self.data.filtered(str(self.label.value), int(self.min_len.value), int(self.max_len.value))
        options = [d.option() for d in demos] or ["-"]
        with self._setting_widgets():
            self.demo.options = options
            if self.demo.value not in options:
                self.demo.value = options[0]
        if draw:
            self.redraw()

    def selected_demo(self) -> DemoInfo | None:
        for d in self.data.demos:
            if d.option() == self.demo.value:
                return d
        return None

    def current_return_map(self):
        """The :class:`~workbench.reporting.return_map.ReturnMap` of the current filters (cached per filter
        set), or None with the reason in the map caption."""
        from workbench.reporting.return_map import build_return_map

        agg = str(self.aggregation.value)
        scope_layout = None
        if self.map_scope.value == MAP_SCOPES[0]:
            scope_layout = int(self.app.session.settings.layout_seed)
        label = None if self.label.value == ALL else str(self.label.value)
        scale = str(self.map_scale.value)
        key = (str(self.data.run_dir), agg, scope_layout, label, tuple(self.data.iterations.get(agg, [])), scale)
        if key != self._map_key:
            self._map_key, self.rmap = key, None
            try:
                self.rmap = build_return_map(self.data.run_dir, agg, scope_layout, label, scale=scale)
                self.map_caption.content = ""
            except (FileNotFoundError, ValueError, KeyError) as exc:
                self.map_caption.content = f"⚠️ {exc}"
        return self.rmap

    def current_figure(self):
        """The figure on screen (also what the Export panel writes), or None."""
        from workbench.reporting.figures import return_map_figure, returns_figure

        if self._mode == "map":
            rmap = self.current_return_map()
            if rmap is None:
                return None
            return return_map_figure(rmap, self.map_iteration(), bool(self.map_ee.value))
        demo = self.selected_demo()
        agg = str(self.aggregation.value)
        if demo is None or agg not in self.data.iterations:
            return None
        its = [i for i in self.data.iterations[agg] if i <= int(self.iteration.value)]
        per_it = load_episode_iterations(self.data.run_dir, agg, demo.episode_id, its)
        if not per_it:
            return None
        return returns_figure(per_it, demo.episode_id, mode=self._mode, label=demo.label, aggregation=agg)

    def map_iteration(self) -> int | None:
        """The iteration the map shows: the latest of the critic's at or below the slider."""
        if self.rmap is None:
            return None
        its = [i for i in self.rmap.iterations if i <= int(self.iteration.value)]
        return its[-1] if its else self.rmap.iterations[0]

    def _draw_map(self) -> None:
        """The map's line segments in the 3D scene (one node for the base paths, one for the arm)."""
        from workbench.reporting.return_map import manipulation_steps, segments

        scene = self.app.server.scene
        rmap = self.current_return_map() if self.map_show.value else None
        if rmap is None:
            for h in self._map_nodes.values():
                h.remove()
            self._map_nodes.clear()
            return
        it = self.map_iteration()
        parts: dict[str, list] = {"base": [], "ee": []}
        for path in rmap.paths:
            rgb = rmap.colors(it, path.episode_id)
            floor = np.column_stack([path.base[:, :2], np.full(len(path.base), 0.03)])  # just above the floor
            parts["base"].append(segments(floor, rgb))
            if self.map_ee.value:
                keep = manipulation_steps(path)
                seg, col = segments(path.tcp, rgb)
                parts["ee"].append((seg[keep], col[keep]))
        for name, chunks in parts.items():
            chunks = [c for c in chunks if len(c[0])]
            h = self._map_nodes.pop(name, None)
            if not chunks:
                if h is not None:
                    h.remove()
                continue
            seg = np.concatenate([c[0] for c in chunks]).astype(np.float32)
            col = (np.concatenate([c[1] for c in chunks]) * 255).astype(np.uint8)
            if h is not None and np.shape(h.points) == seg.shape:
                h.points, h.colors = seg, col
            else:
                if h is not None:
                    h.remove()
                h = scene.add_line_segments(
                    f"/return_map/{name}", seg, col, thickness=4 if name == "base" else 2, thickness_units="screen"
                )
            self._map_nodes[name] = h
        where = f"layout {rmap.layout_seed}" if rmap.layout_seed is not None else "every layout in its own frame"
        self.map_caption.content = (
            f"{len(rmap.paths)} demos ({where}) at planning iteration {it}; one {rmap.scale} "
            f"colour scale up to {rmap.vmax:.3g} for every iteration"
        )

    def map_colors(self) -> np.ndarray | None:
        """The colours of the map's base-path node in the scene (for tests and checks)."""
        h = self._map_nodes.get("base")
        return None if h is None else np.asarray(h.colors)

    def redraw(self) -> None:
        from workbench.reporting.figures import figure_to_rgb

        with self._lock:
            try:
                self._draw_map()
            except (FileNotFoundError, ValueError, KeyError) as exc:
                self.map_caption.content = f"⚠️ {exc}"
            try:
                fig = self.current_figure()
            except ValueError as exc:
                self.caption.content = f"⚠️ {exc}"
                return
            if fig is None:
                self.caption.content = "*nothing to show: pick a critic run with return files and a demonstration*"
                return
            self.image.image = figure_to_rgb(fig, dpi=120)
            if self._mode == "map":
                self.caption.content = (
                    f"return map at planning iteration {self.map_iteration()}; iteration 0 = plain returns, no planning"
                )
                return
            demo = self.selected_demo()
            self.caption.content = (
                f"demo {demo.episode_id}: return targets up to planning iteration "
                f"{int(self.iteration.value)} ({self._mode}); iteration 0 = plain returns, no planning"
            )
