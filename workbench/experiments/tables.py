"""The paper's four tables from evaluation results: cells with their 95 % Wilson intervals, the
paper's numbers beside them, and the paired comparisons (difference, exact McNemar p) of the
methods that ran the same episodes.

A cell is :func:`task_cell` of one ``results.json``: the pooled successes over every record
(``k / n``), the Wilson interval of that rate, and ``mean ± std`` over the evaluation's seeds
where it ran more than one (the paper's format). Outputs: ``<run>/tables/<name>.md``,
``<name>.csv`` and ``<name>.json`` (cells, comparisons, meta), each written to a temporary
file and renamed.
"""

from __future__ import annotations

import csv
import io
from collections import Counter
from pathlib import Path

from workbench.reporting.rates import PairedComparison, paired_comparison, reason_kind, wilson_interval
from workbench.runners.evaluation import format_rate
from workbench.system.atomic import atomic_write_json, atomic_write_text
from workbench.vocabulary import TASKS

TASK_TITLES = {
    "nav-place": "Nav-Place",
    "nav-pick-nav-place": "Nav-Pick-Nav-Place",
    "nav-open-pick-nav-place": "Nav-Open-Pick-Nav-Place",
}

#: The paper's numbers (Habitat 2.0), for the comparison columns: (mean, std).
PAPER = {
    "table1": {
        ("oracle-expert", "nav-place"): (100.0, 0.0),
        ("oracle-expert", "nav-pick-nav-place"): (95.7, 0.5),
        ("oracle-expert", "nav-open-pick-nav-place"): (93.0, 2.2),
        ("oracle-bc", "nav-place"): (97.0, 0.8),
        ("oracle-bc", "nav-pick-nav-place"): (80.3, 1.2),
        ("oracle-bc", "nav-open-pick-nav-place"): (70.0, 4.5),
        ("skill-transformer", "nav-place"): (91.0, 1.0),
        ("skill-transformer", "nav-pick-nav-place"): (65.6, 1.2),
        ("skill-transformer", "nav-open-pick-nav-place"): (58.5, 2.0),
        ("ours", "nav-place"): (89.3, 2.0),
        ("ours", "nav-pick-nav-place"): (75.3, 2.5),
        ("ours", "nav-open-pick-nav-place"): (68.5, 2.4),
    },
    "table2": {"single": (61.5, 2.4), "random": (62.0, 2.6), "softmax": (61.3, 1.7), "ours": (68.5, 2.3)},
    "table3": {
        ("task-specific", "nav-place"): (87.5, 2.1),
        ("full", "nav-place"): (89.3, 2.0),
        ("task-specific", "nav-pick-nav-place"): (78.5, 2.1),
        ("full", "nav-pick-nav-place"): (76.3, 1.5),
        ("task-specific", "nav-open-pick-nav-place"): (69.5, 0.7),
        ("full", "nav-open-pick-nav-place"): (68.5, 2.3),
    },
    "table4": {
        "oracle-expert": [(95.6, 0.5), (88.0, 1.7), (78.0, 3.6), (68.6, 2.8), (62.0, 1.7)],
        "oracle-bc": [(80.5, 0.7), (69.5, 0.7), (61.0, 1.4), (49.0, 4.2), (42.0, 5.0)],
        "skill-transformer": [(65.0, 1.4), (23.5, 2.1), (8.0, 2.8), (2.0, 1.4), (0.5, 0.7)],
        "ours": [(76.0, 2.8), (62.5, 4.9), (50.5, 0.7), (43.5, 3.5), (32.0, 4.2)],
    },
}
ROW_TITLES = {
    "oracle-expert": ("Oracle Planner + Expert Skills", "Oracle plan + scripted expert skills"),
    "oracle-bc": ("Oracle Planner + BC Skills", "Oracle plan + BC skill policies"),
    "skill-transformer": ("ST", "Skill-labeled full-task demos"),
    "ours": ("Ours", "Unlabeled sub-task demos"),
}
TABLE1_METHODS = ("oracle-expert", "oracle-bc", "skill-transformer", "ours")
TABLE2_ROWS = {
    "single": "Single candidate, no critic",
    "random": "Multiple candidates, random selection",
    "softmax": "Multiple candidates + softmax critic",
    "ours": "Multiple candidates + uncertainty-weighted critic (Ours)",
}
SPLIT_TITLES = {
    "seen": "training layouts (held-out start states)",
    "unseen": "unseen layouts (layout seeds >= 1,000,000)",
}


def task_cell(results: dict, target: int | None = None) -> dict:
    """One cell: success (or, with ``target`` k = 0..4, completing at least k + 1 chained
    targets) pooled over every record, its Wilson interval, and mean / std over seeds."""
    eps = results["episodes"]
    if target is None:
        wins = [bool(e["success"]) for e in eps]
        mean, std = results["success_rate_mean"], results["success_rate_std"]
    else:
        wins = [int(e["targets_done"]) >= target + 1 for e in eps]
        mean, std = results["targets_rate_mean"][target], results["targets_rate_std"][target]
    k, n = sum(wins), len(wins)
    lo, hi = wilson_interval(k, n)
    reasons = Counter(reason_kind(e["failure_reason"]) for e in eps if not e["success"])
    return {
        "successes": k,
        "episodes": n,
        "distinct_episodes": results["episodes_per_seed"],
        "seeds": len(results["seeds"]),
        "rate": 100.0 * k / max(n, 1),
        "wilson_low": lo,
        "wilson_high": hi,
        "seed_mean": mean,
        "seed_std": std,
        "mean_steps": results.get("mean_steps"),
        "wall_s": results.get("wall_s"),
        "episodes_wall_s": results.get("episodes_wall_s"),
        "failure_reasons": dict(reasons.most_common()),
    }


def format_cell(cell: dict | None) -> str:
    """``rate [low, high] (k/n)``; with several seeds ``mean ± std`` first (the paper's format)."""
    if cell is None:
        return "--"
    pooled = f"{cell['rate']:.0f} [{cell['wilson_low']:.0f}, {cell['wilson_high']:.0f}] ({cell['successes']}/{cell['episodes']})"
    return pooled if cell["seeds"] < 2 else f"{format_rate(cell['seed_mean'], cell['seed_std'])}; {pooled}"


def _paper(cell) -> str:
    return "--" if cell is None else format_rate(*cell)


def comparisons(pairs: list[tuple[str, str]], results: dict) -> list[PairedComparison]:
    """The paired comparison of every (a, b) in ``pairs`` whose two results both exist."""
    return [paired_comparison(a, results[a], b, results[b]) for a, b in pairs if a in results and b in results]


def comparisons_markdown(title: str, rows: list[PairedComparison]) -> str:
    if not rows:
        return ""
    out = [
        f"\n{title} (paired over the same episodes; exact McNemar p):\n",
        "| A | B | episodes | A solved | B solved | only A | only B | A - B (points) | p |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    out += [
        f"| {c.a} | {c.b} | {c.episodes} | {c.a_successes} | {c.b_successes} | {c.only_a} | {c.only_b} | "
        f"{c.difference:+.0f} | {c.p_value:.3g} |"
        for c in rows
    ]
    return "\n".join(out) + "\n"


def table_markdown(name: str, cells: dict, scale: str, pairs: list[PairedComparison] = (), note: str = "") -> str:
    """The paper's layout for ``name``: ``cells`` maps keys to :func:`task_cell` dicts (or None).
    Keys: table1 ``(split, method, task)``; table2 ``method``; table3 ``(agent, task)``;
    table4 ``(method, k)``."""
    out = io.StringIO()
    w = out.write
    paper = PAPER.get(name, {})
    if name == "table1":
        for split in ("seen", "unseen"):
            if not any(key[0] == split and c is not None for key, c in cells.items()):
                continue
            w(f"### {SPLIT_TITLES[split]}\n\n")
            w("| Method | Coordination / Supervision | " + " | ".join(TASK_TITLES[t] for t in TASKS) + " |\n")
            w("|---|---|---|---|---|\n")
            for section, methods in (
                ("Privileged explicit-skill systems", ("oracle-expert", "oracle-bc")),
                ("Task-specific full-task imitation", ("skill-transformer",)),
                ("Implicit behavior coordination", ("ours",)),
            ):
                w(f"| *{section}* | | | | |\n")
                for m in methods:
                    if m == "skill-transformer":  # one ST per task, filled on its own task (the paper's diagonal)
                        for t in TASKS:
                            vals = [format_cell(cells.get((split, m, u))) if u == t else "--" for u in TASKS]
                            w(f"| ST<sub>{TASK_TITLES[t]}</sub> | {ROW_TITLES[m][1]} | " + " | ".join(vals) + " |\n")
                    else:
                        w(
                            f"| {ROW_TITLES[m][0]} | {ROW_TITLES[m][1]} | "
                            + " | ".join(format_cell(cells.get((split, m, t))) for t in TASKS)
                            + " |\n"
                        )
            w("\n")
        w("Paper (Habitat 2.0; the oracle row is Oracle Planner + RL Skills):\n\n")
        w("| Method | " + " | ".join(TASK_TITLES[t] for t in TASKS) + " |\n|---|---|---|---|\n")
        for m in TABLE1_METHODS:
            w(f"| {ROW_TITLES[m][0]} | " + " | ".join(_paper(paper.get((m, t))) for t in TASKS) + " |\n")
    elif name == "table2":
        w("| Variant | Success Rate (%) [95 % CI] | Paper |\n|---|---|---|\n")
        for m, title in TABLE2_ROWS.items():
            w(f"| {title} | {format_cell(cells.get(m))} | {_paper(paper.get(m))} |\n")
    elif name == "table3":
        from workbench.scenes.tasks import TASK_MODES

        w(
            "| Task | Required Behavior Modes | Task-Specific Agent | Full-Repertoire Agent | Paper (task-specific / full) |\n"
        )
        w("|---|---|---|---|---|\n")
        for t in TASKS:
            w(
                f"| {TASK_TITLES[t]} | {len(TASK_MODES[t])} | {format_cell(cells.get(('task-specific', t)))} | "
                f"{format_cell(cells.get(('full', t)))} | {_paper(paper.get(('task-specific', t)))} / "
                f"{_paper(paper.get(('full', t)))} |\n"
            )
    elif name == "table4":
        w("| Method | " + " | ".join(f"{k} Target{'s' if k > 1 else ''}" for k in range(1, 6)) + " |\n")
        w("|---|---|---|---|---|---|\n")
        for m in TABLE1_METHODS:
            title = ROW_TITLES[m][0] + ("<sub>Nav-Pick-Nav-Place</sub>" if m == "skill-transformer" else "")
            w(f"| {title} | " + " | ".join(format_cell(cells.get((m, k))) for k in range(5)) + " |\n")
        w("\nPaper:\n\n| Method | 1 | 2 | 3 | 4 | 5 |\n|---|---|---|---|---|---|\n")
        for m in TABLE1_METHODS:
            w(f"| {ROW_TITLES[m][0]} | " + " | ".join(_paper(c) for c in paper[m]) + " |\n")
    else:
        raise ValueError(f"unknown table {name!r}")
    w(comparisons_markdown("Paired comparisons", list(pairs)))
    w(
        f"\nSuccess rate (%) [95 % Wilson interval] (successes/episodes); with several seeds mean ± std over seeds "
        f"first; scale `{scale}`. {note}\n"
    )
    return out.getvalue()


def table_csv(name: str, cells: dict) -> str:
    out = io.StringIO()
    wr = csv.writer(out)
    wr.writerow(
        [
            "table",
            "key",
            "successes",
            "episodes",
            "distinct_episodes",
            "seeds",
            "rate",
            "wilson_low",
            "wilson_high",
            "seed_mean",
            "seed_std",
        ]
    )
    for key, c in cells.items():
        k = "/".join(map(str, key)) if isinstance(key, tuple) else key
        if c is None:
            wr.writerow([name, k] + [""] * 9)
        else:
            wr.writerow(
                [
                    name,
                    k,
                    c["successes"],
                    c["episodes"],
                    c["distinct_episodes"],
                    c["seeds"],
                    f"{c['rate']:.1f}",
                    f"{c['wilson_low']:.1f}",
                    f"{c['wilson_high']:.1f}",
                    f"{c['seed_mean']:.1f}",
                    f"{c['seed_std']:.1f}",
                ]
            )
    return out.getvalue()


def write_table(
    run_dir: Path,
    name: str,
    cells: dict,
    scale: str,
    pairs: list[PairedComparison] = (),
    meta: dict | None = None,
    note: str = "",
) -> Path:
    d = Path(run_dir) / "tables"
    md = d / f"{name}.md"
    atomic_write_text(md, table_markdown(name, cells, scale, pairs, note))
    atomic_write_text(d / f"{name}.csv", table_csv(name, cells))
    atomic_write_json(
        d / f"{name}.json",
        {
            "scale": scale,
            "meta": meta or {},
            "cells": [{"key": list(k) if isinstance(k, tuple) else k, "cell": c} for k, c in cells.items()],
            "comparisons": [c.as_dict() for c in pairs],
        },
    )
    return md


__all__ = [
    "PAPER",
    "ROW_TITLES",
    "TABLE1_METHODS",
    "TABLE2_ROWS",
    "TASK_TITLES",
    "comparisons",
    "format_cell",
    "table_csv",
    "table_markdown",
    "task_cell",
    "write_table",
]
