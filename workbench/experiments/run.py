"""The paper's four tables and the return-propagation figure, end to end (collect, train, eval).

``run_experiment(name, run_dir, scale)`` runs what a table needs, skipping what the run folder
already holds (every stage resumes: collection shards, policy/critic checkpoints, per-episode
eval records), then writes ``<run>/tables/<name>.md`` (the paper's layout: every cell's rate,
95 % Wilson interval and successes / episodes, ``mean ± std`` over seeds where there are several,
the paper's numbers beside ours, the paired comparisons) and ``<run>/tables/<name>.csv`` / ``.json``.

What each table needs (one main run folder; everything else lives inside it):

* table1: main run (6-mode demos, policy, uncertainty critic); BC skills per mode
  (``baselines/oracle-bc/<mode>``, on the main policy's normalisation statistics); full-task skill-labeled demos (``demos/full_task``) and one
  Skill Transformer per task; evals of oracle-expert, oracle-bc, skill-transformer, ours on 3 tasks.
* table2 (Nav-Open-Pick-Nav-Place): single, random, softmax (a softmax critic), ours.
* table3: a task-specific agent per task (``task-specific/<task>``: policy + critic trained only
  on the demos of the modes the task needs) vs the full-repertoire agent (= table1's ours).
* table4: chained targets (``num_targets=5``) on Nav-Pick-Nav-Place: oracle-expert, oracle-bc,
  skill-transformer, ours; the rate of completing up to each target.
* returns-figure: return targets along nav-to-place, nav-to-pick and place demos, plain returns
  (iteration 0) vs after in-sample planning (last iteration), from ``critic-uncertainty/returns``.
* skills: every behaviour mode on its own (:mod:`workbench.experiments.skills`): ours, single,
  oracle-bc and oracle-expert from each sub-task's start distribution, in training and unseen
  layouts, 50 start states a cell at ``cpu`` scale (``--episodes`` overrides).

Every cell of a table runs the same held-out episodes (episode j: layout ``j % layouts`` of the
training houses, or unseen house ``1,000,000 + j``, and episode seed ``100,000,000 + j``), so
methods pair episode by episode: tables 1, 2, 3 and 4 print the paired difference and the exact
McNemar p of their comparisons (:mod:`workbench.experiments.tables`, :mod:`workbench.reporting.rates`). Table 1 has a
second block on unseen layouts.

Scales: :data:`workbench.presets.EXPERIMENT_PRESETS` (smoke: 2 seeds x 1 episode; cpu: 1 x 50; paper: 3 x 100;
step limits 900 / 1800 / 2700 at smoke and cpu, the paper's 5,000 at paper).

A cpu cell is a binomial rate of 50 episodes with a 95 % Wilson interval of about +-13 points near
50 %: the paper's 4-10 point gaps need more episodes (the paper scale's 300 a cell; docs/findings.md,
"Statistics at cpu scale"). What each table costs on 2 cores, and why the set spans sessions
(``--archive``, :mod:`workbench.experiments.archive`): docs/benchmarks.md, "What each table costs on 2 cores".
"""

from __future__ import annotations

import csv
import io
from dataclasses import replace
from pathlib import Path

from workbench.experiments.tables import TABLE1_METHODS, TABLE2_ROWS
from workbench.experiments.work import ArchivedTableWork, TableWork
from workbench.presets import check_scale
from workbench.system.atomic import atomic_write_text
from workbench.vocabulary import TASKS

TABLES = ("table1", "table2", "table3", "table4", "returns-figure", "skills")


# ------------------------------------------------------------------------------------ tables
#: The pairs each table compares episode by episode (table 1: ours against each baseline, per task
#: and split; table 2: every pair of variants; table 3: the two agents per task).
TABLE2_PAIRS = [
    ("ours", "single"),
    ("ours", "random"),
    ("ours", "softmax"),
    ("softmax", "single"),
    ("random", "single"),
    ("softmax", "random"),
]


def run_table(
    name: str,
    run_dir: Path,
    scale: str,
    device: str = "cpu",
    progress: bool = True,
    video: bool = False,
    episodes: int | None = None,
    archive: Path | None = None,
    from_archive: bool = False,
) -> Path:
    from workbench.experiments.tables import comparisons, task_cell, write_table
    from workbench.reporting.rates import PairedComparison

    if from_archive and archive is None:
        raise ValueError("--from-archive needs --archive: the folder whose cells the tables are written from")
    st = (
        ArchivedTableWork(run_dir, scale, archive)
        if from_archive
        else TableWork(run_dir, scale, device, progress, video, archive)
    )
    cells: dict = {}
    pairs: list[PairedComparison] = []
    if name == "table1":
        st.main_agent()
        for t in TASKS:
            st.bc_skills(t)
            st.skill_transformer(t)
        for split in ("seen", "unseen"):
            for t in TASKS:
                res = {m: st.evaluate(t, m, unseen=split == "unseen") for m in TABLE1_METHODS}
                cells.update({(split, m, t): task_cell(r) for m, r in res.items()})
                pairs += [
                    _labelled(c, f"{t} {split}")
                    for c in comparisons([("ours", m) for m in TABLE1_METHODS if m != "ours"], res)
                ]
    elif name == "table2":
        t = "nav-open-pick-nav-place"
        st.softmax_critic()
        res = {m: st.evaluate(t, m) for m in TABLE2_ROWS}
        cells = {m: task_cell(r) for m, r in res.items()}
        pairs = comparisons(TABLE2_PAIRS, res)
    elif name == "table3":
        for t in TASKS:
            sub = st.task_specific_agent(t)
            res = {
                "task-specific": st.evaluate(t, "ours", label="task-specific", policy_run_dir=sub),
                "full": st.evaluate(t, "ours"),
            }
            cells.update({(a, t): task_cell(r) for a, r in res.items()})
            pairs += [_labelled(c, t) for c in comparisons([("task-specific", "full")], res)]
    elif name == "table4":
        t = "nav-pick-nav-place"
        st.main_agent()
        st.bc_skills(t)
        st.skill_transformer(t)
        res = {m: st.evaluate(t, m, num_targets=5) for m in TABLE1_METHODS}
        cells = {(m, k): task_cell(r, k) for m, r in res.items() for k in range(5)}
        pairs = comparisons(
            [("ours", m) for m in TABLE1_METHODS if m != "ours"], {m: _at_target(r, 4) for m, r in res.items()}
        )
    elif name == "returns-figure":
        return returns_figure(run_dir)
    elif name == "skills":
        from workbench.experiments.skills import run_skills

        return run_skills(run_dir, scale, device, progress, episodes=episodes)
    else:
        raise ValueError(f"unknown experiment {name!r}; expected one of {TABLES}")
    s = st.scale
    meta = {
        "seeds": s.seeds,
        "episodes": s.episodes,
        "num_candidates": s.num_candidates,
        "max_steps": dict(s.max_steps),
        "chained_max_steps": s.chained_max_steps,
    }
    return write_table(run_dir, name, cells, scale, pairs, meta)


def _labelled(c, where: str):
    """A comparison whose method names say where it was made (task, split)."""

    return replace(c, a=f"{c.a} ({where})", b=f"{c.b} ({where})")


def _at_target(results: dict, k: int) -> dict:
    """``results`` with success meaning "completed at least k + 1 chained targets" (for pairing)."""
    eps = [{**e, "success": int(e["targets_done"]) >= k + 1} for e in results["episodes"]]
    return {**results, "episodes": eps}


def demos_per_kind(episode_ids, labels: dict, kinds, max_demos: int) -> dict[str, list]:
    """The first ``max_demos`` episode ids of each behaviour kind (ascending ids)."""
    return {k: [e for e in sorted(episode_ids) if labels.get(e) == k][:max_demos] for k in kinds}


def returns_figure(run_dir: Path, max_demos: int = 3) -> Path:
    """Return targets along nav-to-place, nav-to-pick and place demos: iteration 0 (no in-sample
    planning) vs the last iteration (labels used only to pick which demos to plot: a diagnostic).
    PNG + CSV, each written to a temporary file and renamed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from workbench.data.demos import find_trajectory, load_behavior_labels
    from workbench.models.train_critic import finished_iterations, output_dir, read_returns, returns_path
    from workbench.reporting.figures import save_figure

    run_dir = Path(run_dir)
    out = output_dir(run_dir, "uncertainty")
    iters = finished_iterations(out)
    if len(iters) < 2:
        raise FileNotFoundError(f"{out}/returns: needs iteration 0 and a planning iteration (run train-critic)")
    labels = load_behavior_labels(find_trajectory(run_dir))
    _, first = read_returns(returns_path(out, iters[0]))
    _, last = read_returns(returns_path(out, iters[-1]))
    kinds = ("nav_to_place", "nav_to_pick", "place")
    chosen = demos_per_kind(last, labels, kinds, max_demos)
    fig, axes = plt.subplots(1, len(kinds), figsize=(4 * len(kinds), 3.2), sharey=True)
    d = run_dir / "tables"
    d.mkdir(parents=True, exist_ok=True)
    rows = [["episode", "behavior", "t", f"return_iter{iters[0]}", f"return_iter{iters[-1]}"]]
    for ax, k in zip(axes, kinds):
        for e in chosen[k]:
            ax.plot(first[e].t, first[e].returns, "--", color="0.6")
            ax.plot(last[e].t, last[e].returns, "-")
            rows += [
                [e, k, int(t), float(a), float(b)] for t, a, b in zip(last[e].t, first[e].returns, last[e].returns)
            ]
        ax.set_title(f"{k} demos")
        ax.set_xlabel("decision step t")
    axes[0].set_ylabel("return target")
    fig.suptitle(f"dashed: iteration {iters[0]} (no in-sample planning), solid: iteration {iters[-1]}", y=1.03)
    (png,) = save_figure(fig, d, "returns_figure", formats=("png",), dpi=120)
    out_csv = io.StringIO()
    csv.writer(out_csv).writerows(rows)
    atomic_write_text(d / "returns_figure.csv", out_csv.getvalue())
    return png


def run_experiment(
    name: str,
    run_dir: Path | str,
    scale: str = "cpu",
    device: str = "cpu",
    progress: bool = True,
    video: bool = False,
    episodes: int | None = None,
    archive: Path | str | None = None,
    from_archive: bool = False,
) -> Path:
    if name not in TABLES:
        raise ValueError(f"unknown experiment {name!r}; expected one of {TABLES}")
    check_scale(scale)
    Path(run_dir).mkdir(parents=True, exist_ok=True)
    if from_archive and name == "skills":
        raise ValueError(
            "--from-archive writes tables 1-4 (and the figure, from the run folder); `skills` has no archived cells"
        )
    out = run_table(
        name,
        Path(run_dir),
        scale,
        device,
        progress,
        video,
        episodes,
        None if archive is None else Path(archive),
        from_archive,
    )
    if archive is not None:  # the table itself (and the figure) travel too
        from workbench.experiments.archive import archive_run

        archive_run(run_dir, archive)
    return out


__all__ = ["TABLES", "returns_figure", "run_experiment", "run_table"]
