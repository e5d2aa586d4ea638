"""`workbench train-critic`: train the critic Q(s, a) by in-sample planning on a run's demos.

Reads ``<run>/demos`` (observations, actions and the sparse task reward; never the behaviour
labels) and the policy in ``<run>/policy`` (its candidates, its context and chunk shapes);
writes ``<run>/critic-<aggregation>/`` (checkpoints per planning iteration, the return targets
of every sample per iteration in ``returns/iter_<i>.npz``, TensorBoard logs). See
:mod:`workbench.models.train_critic` for the folder layout and :mod:`workbench.models.planning`
for the target equation.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from workbench.models.critic_run import OVERRIDE_FIELDS, SCALES  # noqa: F401  (presets)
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
    iterations: int | None = None
    """Planning iterations after iteration 0 (default: the preset's)."""
    epochs_per_iteration: int | None = None
    """Critic training epochs per iteration (default: the preset's)."""
    num_candidates: int | None = None
    """K policy candidates per next context (default: the preset's)."""
    mc_passes: int | None = None
    """M Monte-Carlo dropout passes per candidate (default: the preset's)."""
    dropout: float = 0.1
    """Dropout probability of the critic head."""
    softmax_temperature: float = 1.0
    """Temperature of the softmax aggregation, in units of the return std."""
    gamma: float = 0.99
    """Per-step discount."""
    stride: int | None = None
    """Steps between critic samples; must divide the policy's horizon (default: the preset's)."""
    flow_steps: int | None = None
    """ODE steps of the policy per candidate batch (default: the preset's, else the policy's own)."""
    resample_candidates: bool = False
    """Fresh policy candidates every planning iteration (default: iteration 1's are sampled once and
    reused, as SfBC does; sampling them is ~96 % of a cpu-scale critic's time, 46 of 48 min for
    K = 16 at the 48,123 next contexts of 600 demos, so each fresh set costs that again)."""
    device: Literal["cpu", "cuda"] = "cpu"
    """Torch device for policy and critic."""
    resume: bool = False
    """Continue an interrupted run in the same folder (finished iterations are kept)."""
    seed: int = 0
    """Seed of candidates, dropout, shuffling and initialisation."""
    progress: bool = True
    """Show tqdm progress bars."""


def _overrides(args: TrainCriticArgs) -> dict:
    return {k: getattr(args, k) for k in OVERRIDE_FIELDS}


def build_config(args: TrainCriticArgs, policy_config) -> "CriticConfig":
    """The critic config of these flags: preset, explicit overrides, and the policy's shapes."""
    from workbench.commands.flags import FlagErrors
    from workbench.models.critic_run import build_config as library_config

    with FlagErrors(TrainCriticArgs, "CriticConfig"):
        return library_config(args.scale, policy_config, args.aggregation, **_overrides(args))


def run(args: TrainCriticArgs) -> None:
    from workbench.atomic import check_run_dir
    from workbench.commands.flags import FlagErrors
    from workbench.models.critic_run import train_run_critic

    check_run_dir(args.run_dir)
    with FlagErrors(TrainCriticArgs, "CriticConfig"):
        train_run_critic(Path(args.run_dir), args.scale, args.aggregation, args.device, resume=args.resume,
                         progress=args.progress, **_overrides(args))
