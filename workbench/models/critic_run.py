"""A run folder's critic training: the presets of each scale, the policy it reads, the config.

``workbench train-critic`` (flags) and :mod:`workbench.stages` (presets) both call
:func:`train_run_critic`; the planning loop itself is :func:`workbench.models.train_critic.train_critic`.
Reads ``<run>/demos`` (observations, actions and the sparse task reward; never the behaviour
labels) and the policy in ``<run>/policy`` (its candidates, its context and chunk shapes);
writes ``<run>/critic-<aggregation>/``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from workbench.presets import CRITIC_PRESETS, check_scale

if TYPE_CHECKING:
    from workbench.models.critic import CriticConfig


@dataclass
class CriticOverrides:
    """CriticConfig values over a scale's preset (None: the preset's); the others are always the
    run's. ``train-critic`` takes each as a flag of the same name."""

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
    """The discount, per chunk or per control step (``--discount``)."""
    discount: Literal["per_chunk", "per_step"] = "per_chunk"
    """per_chunk (the paper's recursion: gamma once per context-chunk sample) or per_step (gamma
    every control step, the earlier setting)."""
    stride: int | None = None
    """Steps between critic samples; must divide the policy's horizon (default: the preset's)."""
    flow_steps: int | None = None
    """ODE steps of the policy per candidate batch (default: the preset's, else the policy's own)."""
    resample_candidates: bool = False
    """Fresh policy candidates every planning iteration (default: iteration 1's are sampled once and
    reused, as SfBC does; sampling them is nearly all of a cpu-scale critic's time, so each fresh
    set costs that again: docs/benchmarks.md, "Timings behind the presets and defaults")."""
    negatives: tuple[str, ...] = ()
    """Graded negatives beside every demo chunk: some of noise, gripper, truncate (default none: the
    paper's critic; workbench/models/critic/negatives.py)."""
    negative_beta: float = 3.0
    """A negative's target: the demo's R * max(0, 1 - beta * distance)."""
    ranking_weight: float = 1.0
    """Weight of the pairwise hinge demo over negative."""
    seed: int = 0
    """Seed of candidates, dropout, shuffling and initialisation."""

    def values(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None}


def build_config(
    scale: str, policy_config, aggregation: str = "uncertainty", overrides: CriticOverrides | None = None
) -> "CriticConfig":
    """The critic config of ``scale``'s preset with ``overrides``, and the policy's shapes."""
    from workbench.models.critic import CriticConfig

    check_scale(scale)
    overrides = overrides or CriticOverrides()
    values = {**CRITIC_PRESETS[scale], **overrides.values(), "aggregation": aggregation}
    if overrides.stride is None:  # a preset's stride never breaks the policy's horizon
        values["stride"] = math.gcd(values["stride"], policy_config.horizon)
    return CriticConfig(
        context=policy_config.context,
        horizon=policy_config.horizon,
        depth_keys=tuple(policy_config.depth_keys),
        depth_shape=tuple(policy_config.depth_shape),
        state_keys=tuple(policy_config.state_keys),
        depth_max_m=policy_config.depth_max_m,
        position_log_m=policy_config.position_log_m,
        log_angles=policy_config.log_angles,
        base_action_log=policy_config.base_action_log,
        extra={"scale": scale},
        **values,
    )


def train_run_critic(
    run_dir: Path,
    scale: str = "smoke",
    aggregation: str = "uncertainty",
    device: str = "cpu",
    resume: bool = False,
    progress: bool = True,
    overrides: CriticOverrides | None = None,
):
    """Train the ``aggregation`` critic of ``run_dir`` on its demos and policy; returns the critic."""
    import torch

    from workbench.data.demos import find_trajectory, load_episodes
    from workbench.models.policy import FlowMatchingPolicy
    from workbench.models.train_critic import (
        adopt_candidates,
        finished_iterations,
        output_dir,
        read_returns,
        returns_path,
        train_critic,
    )
    from workbench.vocabulary import AGGREGATIONS

    run_dir = Path(run_dir)
    if device == "cuda" and not torch.cuda.is_available():
        raise ValueError("device cuda: no CUDA device is available here")
    policy_dir = run_dir / "policy"
    try:
        policy = FlowMatchingPolicy.from_checkpoint(policy_dir, device)
    except FileNotFoundError:
        raise FileNotFoundError(
            f"{policy_dir}: no policy checkpoint (run `workbench train-policy --run-dir {run_dir}` first)"
        ) from None
    config = build_config(scale, policy.config, aggregation, overrides)
    config = replace(
        config,
        extra={**config.extra, "policy": str(policy_dir), "policy_step": int(getattr(policy, "checkpoint_step", -1))},
    )
    trajectory = find_trajectory(run_dir)
    episodes = load_episodes(trajectory, depth_shape=config.depth_shape if config.depth_keys else None)
    if not any(float(ep.rewards.sum()) > 0 for ep in episodes):
        print(f"warning: {trajectory}: no demonstration reaches the task reward; every return target will be 0")
    out = output_dir(run_dir, aggregation)
    sampler = None if aggregation == "none" else policy
    for other in AGGREGATIONS:
        if (
            sampler is not None
            and other != aggregation
            and adopt_candidates(output_dir(run_dir, other), out, config, episodes)
        ):
            print(
                f"critic ({aggregation}): the K candidates of {output_dir(run_dir, other)} (same policy step, demos "
                "and sampling settings) are reused"
            )
            break
    critic = train_critic(episodes, sampler, config, out, device=device, resume=resume, progress=progress)

    done = finished_iterations(out)
    _, last = read_returns(returns_path(out, done[-1]))
    all_returns = np.concatenate([r.returns for r in last.values()])
    print(f"critic ({aggregation}) after iteration {done[-1]}: {out}")
    print(
        f"  return targets: mean {all_returns.mean():.4f}, non-zero {np.mean(all_returns > 0):.1%} of "
        f"{len(all_returns)} samples"
    )
    return critic


__all__ = ["CriticOverrides", "build_config", "train_run_critic"]
