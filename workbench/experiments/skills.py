"""The skills table: every behaviour mode evaluated on its own, one row per mode, one column per method.

``workbench experiment skills`` trains what the methods need (the main agent's policy and
uncertainty critic, one BC skill per mode) with the stages of :mod:`workbench.experiments.run`,
then runs each (mode, method, split) cell as a ``workbench eval --task <mode>``: the method
starts from that sub-task's start distribution (held-out start states: episode seeds from
``EVAL_EPISODE_SEED_START``, disjoint from the demos' seed blocks) and succeeds when the
sub-task's own check holds (the step limit is the sub-task envs' 1200, twice the experts'). Splits: the training
layouts (new placements in the houses the demos came from) and unseen layouts (houses never
trained on). Every cell reports successes / episodes and a 95 % Wilson interval; failed
episodes keep the sub-task env's failure reason, summarised per cell.

Outputs: ``<run>/tables/skills.md``, ``skills.csv``, ``skills.json``.
"""

from __future__ import annotations

import csv
import io
from collections import Counter
from pathlib import Path

from workbench.experiments.work import TableWork
from workbench.presets import EXPERIMENT_PRESETS, MODE_MAX_STEPS
from workbench.reporting.rates import reason_kind, wilson_interval
from workbench.runners.evaluation import MODES, EvalSpec, layouts_of_run
from workbench.system.atomic import atomic_write_json, atomic_write_text
from workbench.vocabulary import TASKS

#: Columns of the table: the method, the policy alone, the oracle-BC skill and the scripted expert.
SKILL_METHODS = ("ours", "single", "oracle-bc", "oracle-expert")
SPLITS = ("seen", "unseen")
#: Held-out start states per (mode, method, split) cell.
EPISODES_PER_CELL = {"smoke": 1, "cpu": 50, "paper": 200}
MODE_TITLES = {
    "nav_to_pick": "Navigate to pick",
    "pick": "Pick",
    "open_drawer": "Open drawer",
    "pick_from_drawer": "Pick from drawer",
    "nav_to_place": "Navigate to place",
    "place": "Place",
}


def skill_spec(mode: str, method: str, split: str, episodes: int, num_layouts: int, scale: str) -> EvalSpec:
    """The evaluation of one cell (one seed: the episodes are the sample; the method's noise is seeded)."""
    return EvalSpec(
        task=mode,
        method=method,
        seeds=[0],
        episodes=episodes,
        unseen_layouts=split == "unseen",
        num_layouts=num_layouts,
        max_steps=MODE_MAX_STEPS,
        scale=scale,
    )


def cell_summary(results: dict) -> dict:
    """successes, episodes, rate, Wilson interval and failure reasons (grouped) of one eval."""
    eps = results["episodes"]
    k, n = sum(bool(e["success"]) for e in eps), len(eps)
    lo, hi = wilson_interval(k, n)
    reasons = Counter(reason_kind(e["failure_reason"]) for e in eps if not e["success"])
    return {
        "successes": k,
        "episodes": n,
        "rate": 100.0 * k / max(n, 1),
        "wilson_low": lo,
        "wilson_high": hi,
        "mean_steps": results.get("mean_steps"),
        "failure_reasons": dict(reasons.most_common()),
    }


def skills_markdown(cells: dict, scale: str, note: str = "") -> str:
    out = io.StringIO()
    w = out.write
    # the four methods, then any other labelled column the cells hold (an ablation, a variant)
    methods = list(SKILL_METHODS) + [m for m in dict.fromkeys(me for (_, me, _) in cells) if m not in SKILL_METHODS]
    for split in SPLITS:
        title = "training layouts (held-out start states)" if split == "seen" else "unseen layouts"
        w(f"### {title}\n\n| Mode | " + " | ".join(methods) + " |\n|---|" + "---|" * len(methods) + "\n")
        for mode in MODES:
            row = []
            for method in methods:
                c = cells.get((mode, method, split))
                row.append(
                    "--"
                    if c is None
                    else f"{c['rate']:.0f} [{c['wilson_low']:.0f}, {c['wilson_high']:.0f}] ({c['successes']}/{c['episodes']})"
                )
            w(f"| {MODE_TITLES[mode]} | " + " | ".join(row) + " |\n")
        w("\n")
    w("Failure reasons (episodes), per cell:\n\n")
    for (mode, method, split), c in cells.items():
        if c and c["failure_reasons"]:
            reasons = "; ".join(f"{r} x{n}" for r, n in c["failure_reasons"].items())
            w(f"- {mode} / {method} / {split}: {reasons}\n")
    w(
        f"\nSuccess rate (%) [95 % Wilson interval] (successes/episodes); scale `{scale}`; step limit "
        f"{MODE_MAX_STEPS}. {note}\n"
    )
    return out.getvalue()


def skills_csv(cells: dict) -> str:
    out = io.StringIO()
    wr = csv.writer(out)
    wr.writerow(["mode", "method", "split", "successes", "episodes", "rate", "wilson_low", "wilson_high"])
    for (mode, method, split), c in cells.items():
        wr.writerow(
            [
                mode,
                method,
                split,
                c["successes"],
                c["episodes"],
                f"{c['rate']:.1f}",
                f"{c['wilson_low']:.1f}",
                f"{c['wilson_high']:.1f}",
            ]
        )
    return out.getvalue()


def write_skills_table(run_dir: Path, cells: dict, scale: str, meta: dict | None = None) -> Path:
    d = Path(run_dir) / "tables"
    md = d / "skills.md"
    atomic_write_text(md, skills_markdown(cells, scale))
    atomic_write_text(d / "skills.csv", skills_csv(cells))
    atomic_write_json(
        d / "skills.json",
        {
            "scale": scale,
            "meta": meta or {},
            "cells": [{"mode": m, "method": me, "split": s, **c} for (m, me, s), c in cells.items()],
        },
    )
    return md


def run_skills(
    run_dir: Path,
    scale: str,
    device: str = "cpu",
    progress: bool = True,
    methods: tuple[str, ...] = SKILL_METHODS,
    episodes: int | None = None,
    modes: tuple[str, ...] = MODES,
) -> Path:
    """Train what the methods need (skipping what exists), evaluate every cell (resumable), write the
    table. ``episodes``: start states per cell (default :data:`EPISODES_PER_CELL` of the scale);
    ``modes``: the rows (default all six; the others print "--")."""
    from workbench.runners.evaluation import evaluate_method

    st = TableWork(run_dir, scale, device, progress)
    if {"ours", "single"} & set(methods):
        st.main_agent()
    if "oracle-bc" in methods:
        for task in TASKS:  # their plans cover all six modes
            st.bc_skills(task)
    episodes = episodes or EPISODES_PER_CELL[scale]
    layouts = layouts_of_run(run_dir) or 4
    s = EXPERIMENT_PRESETS[scale]
    cells = {}
    for mode in modes:
        for method in methods:
            for split in SPLITS:
                spec = skill_spec(mode, method, split, episodes, layouts, scale)
                res = evaluate_method(
                    spec,
                    run_dir,
                    device=device,
                    num_candidates=s.num_candidates,
                    progress=progress,
                    workers=s.eval_workers if device == "cpu" else 1,
                )
                cells[(mode, method, split)] = cell_summary(res)
    return write_skills_table(
        run_dir,
        cells,
        scale,
        {"episodes_per_cell": episodes, "num_layouts": layouts, "num_candidates": s.num_candidates},
    )


__all__ = [
    "EPISODES_PER_CELL",
    "SKILL_METHODS",
    "cell_summary",
    "run_skills",
    "skill_spec",
    "skills_markdown",
    "write_skills_table",
]
