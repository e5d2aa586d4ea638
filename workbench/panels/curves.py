"""Live training curves: the TensorBoard scalars of a run's training jobs, plotted in the page.

Read with the tensorboard package's own ``EventAccumulator`` (no hand-written event parser);
a chart is re-read only when its event files changed (count, size, mtime), so a page left open
beside a running ``train-policy`` costs a stat() per poll. Charts: the policy's train and
validation loss and samples/s; the critic's loss per update and, per planning iteration, the
mean return target, the fraction of non-zero targets and the planning gain over plain returns.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

#: where the trainers write their event files, relative to a run folder
TB_GLOBS = ("policy/tb", "critic-*/tb", "baselines/*/*/policy/tb", "baselines/*/policy/tb")
#: chart title -> the scalar tags it overlays
CHARTS = {
    "policy loss": ("train/loss", "val/loss"),
    "policy samples/s": ("train/samples_per_s",),
    "critic loss": ("critic/loss",),
    "return targets per planning iteration": ("returns/mean", "returns/nonzero_fraction", "planning/gain_over_plain"),
}
_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd")


def tensorboard_dirs(run_dir: Path | str) -> dict[str, Path]:
    """Label (path relative to the run) -> TensorBoard folder, for every training of the run."""
    run_dir = Path(run_dir)
    out = {}
    for pattern in TB_GLOBS:
        for d in sorted(run_dir.glob(pattern)):
            if d.is_dir() and any(d.glob("events.out.tfevents.*")):
                out[str(d.parent.relative_to(run_dir))] = d
    return out


def event_signature(tb_dir: Path) -> tuple:
    files = sorted(Path(tb_dir).glob("events.out.tfevents.*"))
    stats = [f.stat() for f in files]
    return len(files), sum(s.st_size for s in stats), max((s.st_mtime for s in stats), default=0.0)


def read_scalars(tb_dir: Path | str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """tag -> (steps, values) of every scalar in the folder's event files (all points kept)."""
    from tensorboard.backend.event_processing.event_accumulator import SCALARS, EventAccumulator

    acc = EventAccumulator(str(tb_dir), size_guidance={SCALARS: 0})
    acc.Reload()
    out = {}
    for tag in acc.Tags().get(SCALARS, []):
        events = acc.Scalars(tag)
        out[tag] = (np.array([e.step for e in events], np.float64), np.array([e.value for e in events], np.float64))
    return out


def chart_data(scalars: dict, tags: tuple[str, ...]) -> tuple[tuple[np.ndarray, ...], tuple[str, ...]] | None:
    """uPlot's aligned data for ``tags`` (one x axis, NaN where a series has no point), or None."""
    present = [t for t in tags if t in scalars and len(scalars[t][0])]
    if not present:
        return None
    xs = np.unique(np.concatenate([scalars[t][0] for t in present]))
    cols = []
    for t in present:
        steps, values = scalars[t]
        col = np.full(len(xs), np.nan)
        col[np.searchsorted(xs, steps)] = values
        cols.append(col)
    return (xs, *cols), tuple(present)


class CurvesPanel:
    """A folder of the Jobs tab: pick a training of the run, see its curves, refreshed while it runs."""

    def __init__(self, gui, run_dir: Path):
        self.gui = gui
        self.run_dir = Path(run_dir)
        self._signature = None
        self._plots: dict[str, object] = {}
        with gui.add_folder("Training curves"):
            self.source = gui.add_dropdown(
                "Training",
                ["-"],
                initial_value="-",
                hint="TensorBoard scalars of this run's train-policy / train-critic jobs",
            )
            self.info = gui.add_markdown("*no training logs in this run yet*")
            self._container = gui.add_folder("Charts", expand_by_default=True)
        self.source.on_update(lambda _: self.refresh(force=True))

    def on_run_changed(self, run_dir: Path) -> None:
        self.run_dir = Path(run_dir)
        self.refresh(force=True)

    def refresh(self, force: bool = False) -> None:
        """Re-read the chosen training's event files if they changed (called by the Jobs poll)."""
        import viser.uplot as uplot

        dirs = tensorboard_dirs(self.run_dir)
        labels = list(dirs) or ["-"]
        if list(self.source.options) != labels:
            self.source.options = labels
        if self.source.value not in dirs:
            if not dirs:
                self.info.content = "*no training logs in this run yet*"
                return
            self.source.value = labels[0]
        tb = dirs[self.source.value]
        sig = (str(tb), event_signature(tb))
        if sig == self._signature and not force:
            return
        self._signature = sig
        scalars = read_scalars(tb)
        last = {t: v[1][-1] for t, v in scalars.items() if len(v[1])}
        step = max((int(v[0][-1]) for v in scalars.values() if len(v[0])), default=0)
        self.info.content = f"`{self.source.value}` · step {step} · " + " · ".join(
            f"{t} {last[t]:.4g}" for t in ("train/loss", "val/loss", "critic/loss", "returns/mean") if t in last
        )
        for title, tags in CHARTS.items():
            got = chart_data(scalars, tags)
            handle = self._plots.get(title)
            if got is None:
                if handle is not None:
                    handle.visible = False
                continue
            data, present = got
            series = (uplot.Series(label="step"),) + tuple(
                uplot.Series(label=t, stroke=_COLORS[i % len(_COLORS)], width=2, spanGaps=True)
                for i, t in enumerate(present)
            )
            if handle is None or len(handle.series) != len(series):
                if handle is not None:
                    handle.remove()
                with self._container:
                    self._plots[title] = self.gui.add_uplot(data, series, title=title, aspect=1.6)
            else:
                handle.data = data
                handle.series = series
                handle.visible = True


__all__ = ["CHARTS", "CurvesPanel", "TB_GLOBS", "chart_data", "event_signature", "read_scalars", "tensorboard_dirs"]
