"""`workbench experiment`: reproduce one of the paper's tables (or the return figure) in a run folder.

Runs what the table needs (collect, train, eval), skipping what the run folder already holds,
and writes ``<run>/tables/<name>.md`` (paper layout: rate, 95 % Wilson interval, successes /
episodes, paired McNemar comparisons) with ``.csv`` and ``.json``; ``all`` runs the four tables
and the figure in one folder. See :mod:`workbench.experiments.run` for the stages, the scales and
their cost.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Optional

import tyro

from workbench.vocabulary import Scale


@dataclass
class ExperimentArgs:
    """Reproduce a paper table end to end (resumable)."""

    name: tyro.conf.Positional[Literal["all", "table1", "table2", "table3", "table4", "returns-figure", "skills"]]
    """all: the four tables and the return figure (table 3, the most training, last); table1: main comparison; table2: ablation; table3: repertoire scaling; table4: chained targets;
    returns-figure: returns along navigation and place demos with and without in-sample planning;
    skills: every behaviour mode on its own (ours, single, oracle-bc, oracle-expert; training and
    unseen layouts; 95 % Wilson intervals)."""
    run_dir: Path
    """Run folder holding (or receiving) demos, checkpoints, eval records and tables/ (required: a
    scale's tables train their own agents, so they never share the smoke demo's folder)."""
    scale: Scale = "cpu"
    """smoke: minutes to an hour; cpu: 50 distinct episodes a cell, hours on 2 cores (docs/benchmarks.md,
    "What each table costs on 2 cores"), resumable; paper: GPU, the paper's counts."""
    device: Literal["cpu", "cuda"] = "cpu"
    """Torch device of training and evaluation."""
    video: bool = False
    """Also write an mp4 per evaluated episode (head depth + top-down view) under <run>/eval/<name>/videos/
    (episodes already evaluated without video are not re-run; evaluation runs in one process)."""
    progress: bool = True
    """Show progress bars."""
    episodes: Optional[int] = None
    """skills only: held-out start states per cell (default: the scale's; cpu 50)."""
    archive: Optional[Path] = None
    """An archive folder (`workbench archive`) that carries the work between sessions: its weights are
    restored first (finished training is skipped), each of its cells is replayed (first episode) and
    seeded when it comes up, and every finished cell is archived into it (tables 1-4)."""
    from_archive: bool = False
    """With --archive: write tables 1-4 from the archive's finished cells alone (no training, no
    evaluation, no replay; a cell it lacks is an error naming it): for a set run over several
    sessions, whose re-trained weights need not match the bytes an archived cell came from."""


def run(args: ExperimentArgs) -> None:
    from workbench.experiments.run import run_experiment

    if args.episodes is not None and (args.name != "skills" or args.episodes < 1):
        raise ValueError(
            f"--episodes applies to `experiment skills` and must be >= 1 (got {args.episodes} for {args.name})"
        )
    names = ALL_TABLES if args.name == "all" else (args.name,)
    for name in names:  # --scale is a Literal: tyro rejects others before this
        out = run_experiment(
            name,
            args.run_dir,
            args.scale,
            args.device,
            args.progress,
            video=args.video,
            episodes=args.episodes,
            archive=args.archive,
            from_archive=args.from_archive,
        )
        print(f"wrote {out}")


#: What ``all`` runs, in this order: the tables that share the main agent first, table 3's three
#: task-specific agents (the most training) last.
ALL_TABLES = ("table1", "table2", "table4", "returns-figure", "table3")
