"""`workbench train-critic`: train the critic Q(s, a) by in-sample planning on a run's demos.

Reads ``<run>/demos`` (observations, actions and the sparse task reward; never the behaviour
labels) and the policy in ``<run>/policy`` (its candidates, its context and chunk shapes);
writes ``<run>/critic-<aggregation>/`` (checkpoints per planning iteration, the return targets
of every sample per iteration in ``returns/iter_<i>.npz``, TensorBoard logs). See
:mod:`workbench.models.train_critic` for the folder layout and :mod:`workbench.models.planning`
for the target equation.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

from workbench.vocabulary import Aggregation, Scale

#: Preset values per ``--scale``; any flag given explicitly overrides its preset. The critic's
#: depth CNN is narrower than the policy's on CPU: it encodes every next context once per
#: planning iteration, and the task reward is mostly a function of the low-dim state.
SCALES: dict[str, dict] = {
    # a minute or two on 2 CPU cores with a smoke-scale run
    "smoke": dict(iterations=2, epochs_per_iteration=2, num_candidates=8, mc_passes=8, hidden_dim=128, d_model=32,
                  cnn_channels=(8, 16, 32, 32), stride=2, flow_steps=4, batch_size=128, value_batch_size=64),
    # ~10-15 min on 2 CPU cores with the cpu demos (critic samples every 4th step: ~25k)
    "cpu": dict(iterations=2, epochs_per_iteration=3, num_candidates=16, mc_passes=8, hidden_dim=128, d_model=64,
                cnn_channels=(8, 16, 32, 32), stride=4, flow_steps=None, batch_size=256, value_batch_size=128),
    # GPU
    "paper": dict(iterations=5, epochs_per_iteration=20, num_candidates=16, mc_passes=8, hidden_dim=512, d_model=128,
                  cnn_channels=(16, 32, 64, 64), stride=1, flow_steps=None, batch_size=512, value_batch_size=1024),
}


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


def build_config(args: TrainCriticArgs, policy_config) -> "CriticConfig":
    """The critic config of these flags: preset, explicit overrides, and the policy's shapes."""
    from workbench.models.critic import CriticConfig

    if args.scale not in SCALES:
        raise ValueError(f"--scale must be one of {tuple(SCALES)}, got {args.scale!r}")
    values = dict(SCALES[args.scale])
    for name in ("iterations", "epochs_per_iteration", "num_candidates", "mc_passes", "stride", "flow_steps"):
        if getattr(args, name) is not None:
            values[name] = getattr(args, name)
    values.update(aggregation=args.aggregation, dropout=args.dropout, softmax_temperature=args.softmax_temperature,
                  gamma=args.gamma, resample_candidates=args.resample_candidates, seed=args.seed)
    if args.stride is None:  # a preset's stride never breaks the policy's horizon
        values["stride"] = math.gcd(values["stride"], policy_config.horizon)
    try:
        return CriticConfig(context=policy_config.context, horizon=policy_config.horizon,
                            depth_keys=tuple(policy_config.depth_keys), depth_shape=tuple(policy_config.depth_shape),
                            state_keys=tuple(policy_config.state_keys),
                            depth_max_m=policy_config.depth_max_m, position_log_m=policy_config.position_log_m,
                            log_angles=policy_config.log_angles, base_action_log=policy_config.base_action_log,
                            extra={"scale": args.scale}, **values)
    except ValueError as exc:
        raise ValueError(f"train-critic flags: {exc}") from None


def run(args: TrainCriticArgs) -> None:
    import numpy as np
    import torch

    from workbench.data.demos import find_trajectory, load_episodes
    from workbench.models.policy import FlowMatchingPolicy
    from workbench.models.train_critic import output_dir, train_critic

    run_dir = Path(args.run_dir)
    from workbench.atomic import check_run_dir

    check_run_dir(run_dir)
    if args.device == "cuda" and not torch.cuda.is_available():
        raise ValueError("--device cuda: no CUDA device is available here")
    policy_dir = run_dir / "policy"
    try:
        policy = FlowMatchingPolicy.from_checkpoint(policy_dir, args.device)
    except FileNotFoundError:
        raise FileNotFoundError(f"{policy_dir}: no policy checkpoint (run `workbench train-policy --run-dir {run_dir}` "
                                "first)") from None
    config = build_config(args, policy.config)
    config = replace(config, extra={**config.extra, "policy": str(policy_dir),
                                    "policy_step": int(getattr(policy, "checkpoint_step", -1))})
    trajectory = find_trajectory(run_dir)
    episodes = load_episodes(trajectory, depth_shape=config.depth_shape if config.depth_keys else None)
    if not any(float(ep.rewards.sum()) > 0 for ep in episodes):
        print(f"warning: {trajectory}: no demonstration reaches the task reward; every return target will be 0")
    out = output_dir(run_dir, args.aggregation)
    sampler = None if args.aggregation == "none" else policy
    train_critic(episodes, sampler, config, out, device=args.device, resume=args.resume, progress=args.progress)

    from workbench.models.train_critic import finished_iterations, read_returns, returns_path

    done = finished_iterations(out)
    _, last = read_returns(returns_path(out, done[-1]))
    all_returns = np.concatenate([r.returns for r in last.values()])
    print(f"critic ({args.aggregation}) after iteration {done[-1]}: {out}")
    print(f"  return targets: mean {all_returns.mean():.4f}, non-zero {np.mean(all_returns > 0):.1%} of "
          f"{len(all_returns)} samples")
