"""`workbench pipeline`: collect -> train-policy -> train-critic (uncertainty) -> rollouts -> refit-critic,
skipping finished stages.

The stages are :mod:`workbench.stages` (the library layer the verbs share), run in-process at
this verb's ``--scale`` (and ``--device``); a stage whose output is complete is skipped, an
interrupted one is resumed. The UI's smoke button calls this.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from workbench.vocabulary import Aggregation, Scale


@dataclass
class PipelineArgs:
    """Run the method's whole training pipeline in one run folder, skipping what is done."""

    run_dir: Path
    """Run folder (created if missing): demos/, policy/, critic-uncertainty/, rollouts/."""
    scale: Scale = "smoke"
    """Preset passed to every stage (smoke: minutes on CPU, cpu: hours, paper: GPU)."""
    device: Literal["cpu", "cuda"] = "cpu"
    """Torch device of the training stages."""
    aggregation: Aggregation = "uncertainty"
    """Critic aggregation of the train-critic stage (the method: uncertainty)."""
    progress: bool = True
    """Show the stages' progress bars."""


def run(args: PipelineArgs) -> None:
    from workbench.stages import run_stages

    ran = run_stages(args.run_dir, args.scale, args.device, args.aggregation, progress=args.progress)
    print(f"pipeline: {args.run_dir} complete ({', '.join(ran) if ran else 'nothing left to run'})")
