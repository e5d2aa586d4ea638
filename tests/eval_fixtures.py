"""Tiny trained models for the evaluation tests (seconds): a flow-matching policy and two critics
fitted for a few steps on a synthetic dataset in the real on-disk format, at 16x16 depth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from spec_keys import with_spec_keys

from workbench.data.episodes import Episode

DEPTH = 16


def synthetic_episodes(n: int = 4, length: int = 24, seed: int = 0) -> list[Episode]:
    rng = np.random.default_rng(seed)
    eps = []
    for i in range(n):
        obs = {
            "object_pos": rng.normal(size=(length + 1, 3)).astype(np.float32),
            "target_pos": rng.normal(size=(length + 1, 3)).astype(np.float32),
            "arm_qpos": rng.normal(size=(length + 1, 7)).astype(np.float32),
            "is_grasped": (rng.random((length + 1, 1)) < 0.5).astype(np.float32),
            "head_depth": rng.uniform(0.2, 4.0, (length + 1, DEPTH, DEPTH)).astype(np.float32),
            "hand_depth": rng.uniform(0.2, 4.0, (length + 1, DEPTH, DEPTH)).astype(np.float32),
        }
        with_spec_keys(obs)
        actions = rng.uniform(-1, 1, (length, 10)).astype(np.float32)
        rewards = np.zeros(length, np.float32)
        if i % 2 == 0:
            rewards[-1] = 1.0
        eps.append(Episode(obs=obs, actions=actions, rewards=rewards, episode_id=i))
    return eps


def make_tiny_run(run_dir: Path, aggregations=("uncertainty", "softmax"), steps: int = 5) -> Path:
    """``run_dir/policy`` and ``run_dir/critic-<agg>`` trained for ``steps`` batches each."""
    from workbench.data.samples import build_sample_index, gather
    from workbench.models.critic import Critic, CriticConfig
    from workbench.models.policy import FlowMatchingPolicy, FlowPolicyConfig, obs_to_torch, save_policy_checkpoint

    torch.manual_seed(0)
    eps = synthetic_episodes()
    cfg = FlowPolicyConfig(
        depth_shape=(DEPTH, DEPTH), cnn_channels=(8, 8), d_model=32, num_heads=2, denoiser_layers=1, integration_steps=2
    )
    policy = FlowMatchingPolicy(cfg)
    policy.fit_normalization(eps)
    index = build_sample_index(eps, cfg.context, cfg.horizon)
    opt = torch.optim.Adam(policy.parameters(), 1e-3)
    rng = np.random.default_rng(0)
    for _ in range(steps):
        batch = gather(eps, index, rng.choice(len(index), 16))
        loss = policy.loss({"obs": obs_to_torch(batch["obs"], "cpu"), "actions": torch.as_tensor(batch["actions"])})
        opt.zero_grad()
        loss.backward()
        opt.step()
    save_policy_checkpoint(Path(run_dir) / "policy", policy.eval(), step=steps)
    for agg in aggregations:
        ccfg = CriticConfig(depth_shape=(DEPTH, DEPTH), cnn_channels=(8, 8), d_model=16, hidden_dim=32, aggregation=agg)
        critic = Critic(ccfg)
        critic.fit_normalization(eps)
        copt = torch.optim.Adam(critic.parameters(), 1e-3)
        for _ in range(steps):
            batch = gather(eps, index, rng.choice(len(index), 16))
            q = critic.forward_normalised(obs_to_torch(batch["obs"], "cpu"), torch.as_tensor(batch["actions"])[:, None])
            loss = (q - 1.0).pow(2).mean()
            copt.zero_grad()
            loss.backward()
            copt.step()
        critic.eval().save(Path(run_dir) / f"critic-{agg}" / "checkpoints", step=0)
    return Path(run_dir)


def make_tiny_baselines(run_dir: Path, steps: int = 5) -> Path:
    """Tiny BC skills (the tiny policy copied per mode, so each mode has its own checkpoint
    folder) and a tiny Skill Transformer for every task, trained on synthetic skill labels."""
    import shutil

    from workbench.models.baselines.bc import bc_skill_dir
    from workbench.models.baselines.skill_transformer import (
        SkillTransformerConfig,
        skill_transformer_dir,
        train_skill_transformer,
    )
    from workbench.scenes.tasks import BEHAVIOR_MODES, TASK_MODES

    run_dir = Path(run_dir)
    for mode in BEHAVIOR_MODES:
        dst = bc_skill_dir(run_dir, mode) / "policy"
        if not dst.exists():
            shutil.copytree(run_dir / "policy", dst)
    eps = synthetic_episodes()
    for task, modes in TASK_MODES.items():
        labels = {
            ep.episode_id: np.array([modes[min(t * len(modes) // ep.length, len(modes) - 1)] for t in range(ep.length)])
            for ep in eps
        }
        # the method's inputs of the cpu preset (range scan, path keys, log-scaled positions) beside depth
        cfg = SkillTransformerConfig(
            context=2,
            depth_shape=(DEPTH, DEPTH),
            cnn_channels=(8, 8),
            d_model=32,
            num_heads=2,
            layers=1,
            steps=steps,
            batch_size=16,
            state_keys=(
                "object_pos",
                "target_pos",
                "arm_qpos",
                "is_grasped",
                "base_scan",
                "pick_goal",
                "pick_waypoint",
                "place_goal",
                "place_waypoint",
            ),
            position_log_m=0.1,
            log_angles=True,
        )
        train_skill_transformer(eps, labels, cfg, skill_transformer_dir(run_dir, task), progress=False)
    return run_dir
