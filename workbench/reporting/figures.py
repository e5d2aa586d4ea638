"""Publication figures (matplotlib) of a decision's candidates and of propagated returns.

Shared by the UI (rendered to images for the page), its Export panel and ``workbench export``.
Sizes are in inches for a two-column paper (full width 7 in), fonts 8 pt, fonts embedded as
TrueType in PDF and kept as text in SVG so the figures stay editable.
"""

from __future__ import annotations

import html
import io
from contextlib import contextmanager
from pathlib import Path
from typing import Mapping

import numpy as np

from workbench.system.atomic import atomic_path

CHOSEN_COLOR = "#de2dbe"  # the UI's highlight colour (candidates.CHOSEN_RGB)
PLAIN_COLOR = "0.45"
STYLE = {
    "font.size": 8,
    "axes.titlesize": 8.5,
    "axes.labelsize": 8,
    "legend.fontsize": 7,
    "xtick.labelsize": 7,
    "ytick.labelsize": 7,
    "axes.linewidth": 0.6,
    "lines.linewidth": 1.2,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "pdf.fonttype": 42,
    "ps.fonttype": 42,
    "svg.fonttype": "none",
    "savefig.bbox": "tight",
    "savefig.pad_inches": 0.03,
    "figure.dpi": 110,
}
FORMATS = ("png", "svg", "pdf")


@contextmanager
def paper_style():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    with plt.rc_context(STYLE):
        yield plt


# ------------------------------------------------------------------------------------ candidates
def candidates_figure(view, title: str | None = None, radius: float = 1.0):
    """Two panels: (a) top-down map around the robot with the K base paths (solid) and
    end-effector paths (dotted, projected) coloured by the critic score, the chosen one in magenta;
    (b) the K scores sorted, the chosen bar marked. ``view`` is a :class:`~workbench.panels.scene.DecisionView`."""
    from matplotlib import colormaps
    from matplotlib.collections import LineCollection
    from matplotlib.colors import Normalize

    from workbench.scenes.render import draw_layout

    with paper_style() as plt:
        fig, (ax, axb) = plt.subplots(
            1, 2, figsize=(7.0, 3.1), gridspec_kw={"width_ratios": [1.25, 1.0]}, layout="constrained"
        )
        k = len(view.candidates)
        scores = view.scores
        cmap = colormaps["viridis"]
        norm = (
            Normalize(
                float(np.min(scores)), float(np.max(scores)) if np.ptp(scores) > 0 else float(np.min(scores)) + 1e-6
            )
            if scores is not None
            else None
        )
        if view.layout is not None:
            draw_layout(ax, view.layout, view.base_pose, view.object_world[:2], view.target_world[:2], show_free=False)
        colors = [cmap(norm(s)) for s in scores] if scores is not None else ["#5a96dc"] * k
        others = [i for i in range(k) if i != view.chosen]
        ax.add_collection(
            LineCollection(
                [view.base_paths[i, :, :2] for i in others],
                colors=[colors[i] for i in others],
                linewidths=1.0,
                zorder=3,
            )
        )
        ax.add_collection(
            LineCollection(
                [view.ee_paths[i, :, :2] for i in others],
                colors=[colors[i] for i in others],
                linewidths=0.8,
                linestyles=":",
                zorder=3,
            )
        )
        c = view.chosen
        ax.plot(*view.base_paths[c, :, :2].T, color=CHOSEN_COLOR, lw=2.2, zorder=4, label="chosen: base")
        ax.plot(*view.ee_paths[c, :, :2].T, color=CHOSEN_COLOR, lw=1.6, ls=":", zorder=4, label="chosen: end effector")
        ax.scatter(view.ee_paths[:, -1, 0], view.ee_paths[:, -1, 1], s=6, c=colors, zorder=5, linewidths=0)
        x0, y0 = view.base_pose[:2]
        for artist in ax.texts + ax.patches:  # furniture labels far outside the zoom must not grow the figure
            artist.set_clip_on(True)
        ax.set_xlim(x0 - radius, x0 + radius)
        ax.set_ylim(y0 - radius, y0 + radius)
        ax.set_aspect("equal")
        ax.legend(loc="lower left", frameon=False)
        ax.set_title("(a) candidate chunks, top-down")
        if scores is not None:
            order = np.argsort(-scores)
            bar_colors = [colors[i] for i in order]
            bars = axb.bar(np.arange(k), scores[order], color=bar_colors, width=0.8)
            pos = int(np.where(order == c)[0][0])
            bars[pos].set_edgecolor(CHOSEN_COLOR)
            bars[pos].set_linewidth(1.8)
            axb.annotate(
                f"chosen #{c}",
                (pos, scores[c]),
                xytext=(0, 6),
                textcoords="offset points",
                ha="center",
                color=CHOSEN_COLOR,
                fontsize=7,
            )
            axb.set_xticks(np.arange(k), [str(i) for i in order], fontsize=6)
            pad = 0.1 * max(np.ptp(scores), 1e-3)
            axb.set_ylim(scores.min() - pad, scores.max() + 2 * pad)
            axb.set_xlabel("candidate (sorted by score)")
            axb.set_ylabel("critic score")
            sm = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
            fig.colorbar(sm, ax=ax, fraction=0.046, pad=0.02, label="critic score")
        else:
            axb.text(0.5, 0.5, "no critic: no scores", ha="center", va="center", transform=axb.transAxes)
            axb.set_axis_off()
        axb.set_title(f"(b) scores, selector: {view.selector}")
        s = view.settings
        fig.suptitle(
            title
            or f"{s.task} · layout {s.layout_seed} · episode {s.episode_seed} · decision {view.number} "
            f"at t = {view.t} · K = {k}",
            fontsize=8.5,
        )
        return fig


# ------------------------------------------------------------------------------------ returns
def returns_figure(
    iterations: Mapping[int, object],
    episode_id: int,
    mode: str = "line",
    upto: int | None = None,
    label: str | None = None,
    aggregation: str = "",
    title: str | None = None,
):
    """Per-step return targets of one demonstration. ``iterations``: {iteration: EpisodeReturns}
    (``workbench.models.train_critic.read_returns``); iteration 0 is the plain discounted return
    ("before planning"). ``mode``: ``line`` (one curve per iteration up to ``upto``) or
    ``heatmap`` (iterations x decision time). ``label``: the hidden behaviour label, a diagnostic."""
    from matplotlib import colormaps

    if mode not in ("line", "heatmap"):
        raise ValueError(f"mode must be 'line' or 'heatmap', got {mode!r}")
    its = sorted(i for i in iterations if upto is None or i <= upto)
    if not its:
        raise ValueError("returns_figure: no iteration to draw")
    with paper_style() as plt:
        fig, ax = plt.subplots(
            figsize=(3.4, 2.3) if mode == "line" else (3.4, 1.2 + 0.22 * len(its)), layout="constrained"
        )
        if mode == "line":
            cmap = colormaps["plasma"]
            for it in its:
                er = iterations[it]
                if it == 0:
                    ax.plot(er.t, er.returns, color=PLAIN_COLOR, ls="--", lw=1.1, label="no planning (iter 0)")
                else:
                    ax.plot(
                        er.t, er.returns, color=cmap(0.15 + 0.7 * (it / max(its))), lw=1.3, label=f"planning iter {it}"
                    )
            ax.set_xlabel("decision time t [steps]")
            ax.set_ylabel("return target $R_n$")
            ax.legend(frameon=False, loc="best")
        else:
            t = iterations[its[0]].t
            grid = np.full((len(its), len(t)), np.nan)
            for r, it in enumerate(its):
                er = iterations[it]
                m = min(len(er.returns), len(t))
                grid[r, :m] = er.returns[:m]
            im = ax.imshow(
                grid,
                aspect="auto",
                cmap="magma",
                origin="lower",
                interpolation="nearest",
                extent=(t[0] - 0.5, t[-1] + 0.5, -0.5, len(its) - 0.5),
            )
            ax.set_yticks(np.arange(len(its)), [f"iter {i}" for i in its])
            ax.set_xlabel("decision time t [steps]")
            fig.colorbar(im, ax=ax, label="return target", fraction=0.05, pad=0.02)
        lab = f" · {label} (hidden label, diagnostic)" if label else ""
        agg = f" · critic-{aggregation}" if aggregation else ""
        ax.set_title(title or f"demo {episode_id}{lab}{agg}")
        return fig


# ------------------------------------------------------------------------------------ return map
def return_map_figure(rmap, iteration: int, end_effector: bool = True, title: str | None = None):
    """Top-down return map (:mod:`workbench.reporting.return_map`): the base path of every demo (thick) and
    its end-effector path where the base stands still (thin), coloured by the return target at ``iteration`` on the map's fixed
    colour scale, over the layout when the map holds one layout."""
    from matplotlib import colormaps
    from matplotlib.collections import LineCollection

    from workbench.reporting.return_map import CMAP

    if iteration not in rmap.values:
        raise ValueError(f"return_map_figure: iteration {iteration} not in {rmap.iterations}")
    norm = rmap.norm()
    cmap = colormaps[CMAP]
    with paper_style() as plt:
        fig, ax = plt.subplots(figsize=(3.4, 3.0), layout="constrained")
        if rmap.layout_seed is not None:
            from workbench.scenes.layout import generate_layout
            from workbench.scenes.render import draw_layout

            draw_layout(ax, generate_layout(int(rmap.layout_seed)), show_free=True)
        from workbench.reporting.return_map import manipulation_steps

        lines: dict[str, tuple[list, list]] = {"base": ([], []), "ee": ([], [])}
        for path in rmap.paths:
            rgb = rmap.colors(iteration, path.episode_id)
            v = rmap.values[iteration][path.episode_id]
            still = manipulation_steps(path)
            for kind, pts, keep in (
                ("base", path.base[:, :2], np.ones(len(still), bool)),
                ("ee", path.tcp[:, :2], still),
            ):
                if kind == "ee" and not end_effector:
                    continue
                # one polyline per run of equal target (a decision's stride), not one per step
                cut = np.flatnonzero((np.diff(v[:-1]) != 0) | (np.diff(keep.astype(int)) != 0)) + 1
                for a, b in zip(np.r_[0, cut], np.r_[cut, len(keep)]):
                    if keep[a]:
                        lines[kind][0].append(pts[a : b + 1])
                        lines[kind][1].append(rgb[a])
        for kind, lw in (("base", 1.6), ("ee", 0.7)):
            polylines, colors = lines[kind]
            if polylines:
                lc = LineCollection(polylines, colors=colors, linewidths=lw, capstyle="round", joinstyle="round")
                lc.set_rasterized(len(polylines) > 5000)  # vector files stay small with every demo drawn
                ax.add_collection(lc)
        if rmap.layout_seed is None:
            ax.autoscale()
            ax.set_aspect("equal")
            ax.set_xlabel("x [m]")
            ax.set_ylabel("y [m]")
        sm = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
        fig.colorbar(sm, ax=ax, label=f"return target ({rmap.scale} scale)", fraction=0.046, pad=0.02)
        where = f"layout {rmap.layout_seed}" if rmap.layout_seed is not None else "all layouts, own frames"
        lab = f" · {rmap.label} (hidden label, diagnostic)" if rmap.label else ""
        plan = "no planning" if iteration == 0 else f"planning iteration {iteration}"
        ax.set_title(title or f"{len(rmap.paths)} demos · {where}{lab}\ncritic-{rmap.aggregation} · {plan}")
        return fig


def return_map_html(rmap, end_effector: bool = True) -> str:
    """One self-contained HTML page: the map's SVG at every planning iteration and a slider over
    them (no script beyond showing one of the inlined SVGs)."""

    import matplotlib.pyplot as plt

    svgs = []
    for it in rmap.iterations:
        fig = return_map_figure(rmap, it, end_effector)
        buf = io.StringIO()
        with plt.rc_context(STYLE):
            fig.savefig(buf, format="svg")
        plt.close(fig)
        svg = buf.getvalue()
        svgs.append(svg[svg.find("<svg") :])
    frames = "\n".join(
        f'<div class="frame" data-it="{it}"{"" if n == len(svgs) - 1 else " hidden"}>{svg}</div>'
        for n, (it, svg) in enumerate(zip(rmap.iterations, svgs))
    )
    title = html.escape(f"Return map · critic-{rmap.aggregation}")
    last = len(rmap.iterations) - 1
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><title>{title}</title>
<style>body{{font:14px sans-serif;margin:1em}} .frame svg{{max-width:720px;height:auto}}</style></head>
<body><h3>{title}</h3>
<label>planning iteration <input id="it" type="range" min="0" max="{last}" value="{last}" step="1">
<span id="itv">{rmap.iterations[-1]}</span></label>
<p>colour: return target on one {rmap.scale} scale for every iteration (up to {rmap.vmax:.3g})</p>
{frames}
<script>
const its = {list(rmap.iterations)};
document.getElementById("it").addEventListener("input", e => {{
  const n = Number(e.target.value);
  document.querySelectorAll(".frame").forEach((f, i) => f.hidden = i !== n);
  document.getElementById("itv").textContent = its[n];
}});
</script></body></html>
"""


# ------------------------------------------------------------------------------------ output
def figure_to_rgb(fig, dpi: int = 110) -> np.ndarray:
    """Render to an (H, W, 3) uint8 array (for the page) and close the figure."""
    import matplotlib.pyplot as plt

    fig.set_dpi(dpi)
    fig.canvas.draw()
    rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return rgb


def save_figure(fig, out_dir: Path | str, stem: str, formats=FORMATS, dpi: int = 300) -> list[Path]:
    """Write ``<out_dir>/<stem>.<fmt>`` for each format atomically (temp file + rename), close the figure."""
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    try:
        with plt.rc_context(STYLE):
            for fmt in formats:
                final = out_dir / f"{stem}.{fmt}"
                with atomic_path(final) as tmp:
                    fig.savefig(tmp, format=fmt, dpi=dpi)
                paths.append(final)
    finally:
        plt.close(fig)
    return paths
