"""`workbench experiment`: reproduce one of the paper's tables (or the return figure) in a run folder.

Runs what the table needs (collect, train, eval), skipping what the run folder already holds,
and writes ``<run>/tables/<name>.md`` (paper layout, mean ± std) and ``.csv``; see
:mod:`workbench.experiments` for the stages, the scales and their cost.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import tyro


@dataclass
class ExperimentArgs:
    """Reproduce a paper table end to end (resumable)."""

    name: tyro.conf.Positional[Literal["table1", "table2", "table3", "table4", "returns-figure"]]
    """table1: main comparison; table2: ablation; table3: repertoire scaling; table4: chained targets;
    returns-figure: returns along navigation demos with and without in-sample planning."""
    run_dir: Path = Path("runs/experiments")
    """Run folder holding (or receiving) demos, checkpoints, eval records and tables/."""
    scale: Literal["smoke", "cpu", "paper"] = "cpu"
    """smoke: minutes; cpu: ~3 h of evaluation on 2 cores (plus one-time training); paper: GPU, the paper's counts."""
    device: Literal["cpu", "cuda"] = "cpu"
    """Torch device of training and evaluation."""
    progress: bool = True
    """Show progress bars."""


def run(args: ExperimentArgs) -> None:
    from workbench.experiments import run_experiment

    out = run_experiment(args.name, args.run_dir, args.scale, args.device, args.progress)
    print(f"wrote {out}")
