"""A run folder's critic training: the presets of each scale, the policy it reads, the config.

``workbench train-critic`` (flags) and :mod:`workbench.stages` (presets) both call
:func:`train_run_critic`; the planning loop itself is :func:`workbench.models.train_critic.train_critic`.
Reads ``<run>/demos`` (observations, actions and the sparse task reward; never the behaviour
labels) and the policy in ``<run>/policy`` (its candidates, its context and chunk shapes);
writes ``<run>/critic-<aggregation>/``.
"""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

#: Preset values per scale; any field given explicitly overrides its preset. The critic's
#: depth CNN is narrower than the policy's on CPU: it encodes every next context once per
#: planning iteration, and the task reward is mostly a function of the low-dim state.
SCALES: dict[str, dict] = {
    # a minute or two on 2 CPU cores with a smoke-scale run
    "smoke": dict(iterations=2, epochs_per_iteration=2, num_candidates=8, mc_passes=8, hidden_dim=128, d_model=32,
                  cnn_channels=(8, 16, 32, 32), stride=2, flow_steps=4, batch_size=128, value_batch_size=64),
    # measured 48 min on 2 cores with the 600 cpu demos and the width-256 policy (results/skills,
    # the eleventh run): the K = 16 candidates at the 48,123 next contexts (every 4th step) take 46
    # of them, ~1 min a planning iteration and the critic's epochs the rest
    "cpu": dict(iterations=2, epochs_per_iteration=3, num_candidates=16, mc_passes=8, hidden_dim=128, d_model=64,
                cnn_channels=(8, 16, 32, 32), stride=4, flow_steps=None, batch_size=256, value_batch_size=128),
    # GPU
    "paper": dict(iterations=5, epochs_per_iteration=20, num_candidates=16, mc_passes=8, hidden_dim=512, d_model=128,
                  cnn_channels=(16, 32, 64, 64), stride=1, flow_steps=None, batch_size=512, value_batch_size=1024),
}


#: CriticConfig fields a caller may override over a preset (None: keep the preset's).
OVERRIDE_FIELDS = ("iterations", "epochs_per_iteration", "num_candidates", "mc_passes", "stride", "flow_steps",
                   "dropout", "softmax_temperature", "gamma", "resample_candidates", "seed")


def build_config(scale: str, policy_config, aggregation: str = "uncertainty", **overrides) -> "CriticConfig":
    """The critic config of ``scale``'s preset with ``overrides``, and the policy's shapes."""
    from workbench.models.critic import CriticConfig

    if scale not in SCALES:
        raise ValueError(f"scale must be one of {tuple(SCALES)}, got {scale!r}")
    unknown = set(overrides) - set(OVERRIDE_FIELDS)
    if unknown:
        raise ValueError(f"unknown critic fields {sorted(unknown)}; expected some of {OVERRIDE_FIELDS}")
    values = dict(SCALES[scale])
    values.update({k: v for k, v in overrides.items() if v is not None})
    values["aggregation"] = aggregation
    if overrides.get("stride") is None:  # a preset's stride never breaks the policy's horizon
        values["stride"] = math.gcd(values["stride"], policy_config.horizon)
    return CriticConfig(context=policy_config.context, horizon=policy_config.horizon,
                        depth_keys=tuple(policy_config.depth_keys), depth_shape=tuple(policy_config.depth_shape),
                        state_keys=tuple(policy_config.state_keys),
                        depth_max_m=policy_config.depth_max_m, position_log_m=policy_config.position_log_m,
                        log_angles=policy_config.log_angles, base_action_log=policy_config.base_action_log,
                        extra={"scale": scale}, **values)


def train_run_critic(run_dir: Path, scale: str = "smoke", aggregation: str = "uncertainty", device: str = "cpu",
                     resume: bool = False, progress: bool = True, **overrides):
    """Train the ``aggregation`` critic of ``run_dir`` on its demos and policy; returns the critic."""
    import numpy as np
    import torch

    from workbench.data.demos import find_trajectory, load_episodes
    from workbench.models.policy import FlowMatchingPolicy
    from workbench.models.train_critic import finished_iterations, output_dir, read_returns, returns_path, train_critic

    run_dir = Path(run_dir)
    if device == "cuda" and not torch.cuda.is_available():
        raise ValueError("device cuda: no CUDA device is available here")
    policy_dir = run_dir / "policy"
    try:
        policy = FlowMatchingPolicy.from_checkpoint(policy_dir, device)
    except FileNotFoundError:
        raise FileNotFoundError(f"{policy_dir}: no policy checkpoint (run `workbench train-policy --run-dir {run_dir}` "
                                "first)") from None
    config = build_config(scale, policy.config, aggregation, **overrides)
    config = replace(config, extra={**config.extra, "policy": str(policy_dir),
                                    "policy_step": int(getattr(policy, "checkpoint_step", -1))})
    trajectory = find_trajectory(run_dir)
    episodes = load_episodes(trajectory, depth_shape=config.depth_shape if config.depth_keys else None)
    if not any(float(ep.rewards.sum()) > 0 for ep in episodes):
        print(f"warning: {trajectory}: no demonstration reaches the task reward; every return target will be 0")
    out = output_dir(run_dir, aggregation)
    sampler = None if aggregation == "none" else policy
    critic = train_critic(episodes, sampler, config, out, device=device, resume=resume, progress=progress)

    done = finished_iterations(out)
    _, last = read_returns(returns_path(out, done[-1]))
    all_returns = np.concatenate([r.returns for r in last.values()])
    print(f"critic ({aggregation}) after iteration {done[-1]}: {out}")
    print(f"  return targets: mean {all_returns.mean():.4f}, non-zero {np.mean(all_returns > 0):.1%} of "
          f"{len(all_returns)} samples")
    return critic


__all__ = ["OVERRIDE_FIELDS", "SCALES", "build_config", "train_run_critic"]
