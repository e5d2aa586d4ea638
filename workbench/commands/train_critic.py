"""`workbench train-critic`: train the critic Q(s, a) by in-sample planning on a run's demos.

Reads ``<run>/demos`` (observations, actions and the sparse task reward; never the behaviour
labels) and the policy in ``<run>/policy`` (its candidates, its context and chunk shapes);
writes ``<run>/critic-<aggregation>/`` (checkpoints per planning iteration, the return targets
of every sample per iteration in ``returns/iter_<i>.npz``, TensorBoard logs). See
:mod:`workbench.models.train_critic` for the folder layout and :mod:`workbench.models.planning`
for the target equation.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal

import tyro

from workbench.models.critic_run import CriticOverrides
from workbench.vocabulary import Aggregation, Scale


@dataclass
class TrainCriticArgs:
    """Train the critic with in-sample planning (uncertainty-weighted, softmax, or no planning)."""

    run_dir: Path
    """Run folder with demos/ (from `workbench collect`) and policy/ (from `workbench train-policy`)."""
    aggregation: Aggregation = "uncertainty"
    """V of the next context from the policy's candidates: uncertainty (1/variance of MC dropout,
    the method), softmax (SfBC), none (plain discounted returns, no planning)."""
    scale: Scale = "smoke"
    """Preset of iterations, epochs, K, network width (smoke: minutes on CPU, cpu: hours, paper: GPU)."""
    overrides: Annotated[CriticOverrides, tyro.conf.OmitArgPrefixes] = field(default_factory=CriticOverrides)
    """Planning and critic values over the preset (``--iterations``, ``--gamma``, ...: the fields of
    workbench.models.critic_run.CriticOverrides, flags without a prefix)."""
    device: Literal["cpu", "cuda"] = "cpu"
    """Torch device for policy and critic."""
    resume: bool = False
    """Continue an interrupted run in the same folder (finished iterations are kept)."""
    progress: bool = True
    """Show tqdm progress bars."""
    refit: bool = False
    """Instead of planning: refit the finished critic on its demos plus the agent's own rollouts
    (``workbench rollouts``) with Monte-Carlo returns, saved as its next checkpoint
    (workbench/models/critic/refit.py)."""
    rollouts: Path | None = None
    """Rollout folder of ``--refit`` (default <run>/rollouts); refused when another policy made it."""
    refit_epochs: int = 3
    """Passes of ``--refit`` over the rollout decisions."""
    rollout_fraction: float = 0.5
    """Share of every ``--refit`` batch taken from the rollout decisions."""
    pushdown_weight: float = 1.0
    """``--refit``: weight of the push-down of an unexecuted candidate to the decision's Monte-Carlo
    return (0: none)."""
    rank_weight: float = 1.0
    """``--refit``: weight of the ranking loss between the candidates of a branched release decision
    (``workbench rollouts --branch-decisions``; 0: none)."""


def run(args: TrainCriticArgs) -> None:
    from workbench.commands.flags import FlagErrors
    from workbench.models.critic_run import train_run_critic
    from workbench.system.checks import check_run_dir

    check_run_dir(args.run_dir)
    if args.refit:
        from workbench.models.critic.refit import RefitConfig, refit_critic
        from workbench.runners.explore import rollouts_dir

        config = RefitConfig(
            epochs=args.refit_epochs,
            rollout_fraction=args.rollout_fraction,
            pushdown_weight=args.pushdown_weight,
            rank_weight=args.rank_weight,
        )
        refit_critic(
            args.run_dir,
            args.rollouts or rollouts_dir(args.run_dir),
            args.aggregation,
            config,
            args.device,
            args.progress,
        )
        return
    with FlagErrors(TrainCriticArgs, CriticOverrides, "CriticConfig"):
        train_run_critic(
            Path(args.run_dir),
            args.scale,
            args.aggregation,
            args.device,
            resume=args.resume,
            progress=args.progress,
            overrides=args.overrides,
        )
