"""Seconds per in-sample planning iteration per 10k samples (K=16 candidates, M=8 MC-dropout passes).

One planning iteration here is what ``train_critic`` does between sampling the candidates and
training the critic: gather every distinct next context, encode it, score its K cached
candidates deterministically and with M dropout masks, aggregate V, and run the return
recursion. Synthetic episodes with 64x64 depth from both cameras, C=2, H=8, the default
CriticConfig. Optionally (``--policy-contexts N``) it also times the policy's candidate sampling
on N contexts with the default (untrained) FlowMatchingPolicy and scales it to 10k, since that
is the other per-iteration cost.

    .venv/bin/python benchmarks/planning_speed.py [--samples 10000] [--threads 2] [--device cpu]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

from workbench.data.episodes import Episode
from workbench.data.samples import build_sample_index
from workbench.models.critic import Critic, CriticConfig
from workbench.models.planning import (
    gather_contexts,
    plan_returns,
    planning_iteration,
    planning_levels,
    to_device,
    unique_next_contexts,
)
from workbench.obs_spec import DEPTH_KEYS, STATE_DIMS, STATE_KEYS
from workbench.system import environment

OBS_KEYS = STATE_KEYS + DEPTH_KEYS


def synthetic_episodes(num_samples: int, length: int, depth: int, seed: int = 0) -> list[Episode]:
    rng = np.random.default_rng(seed)
    eps = []
    for i in range(-(-num_samples // length)):
        n = length
        obs = {k: rng.normal(size=(n + 1, dim)) for k, dim in STATE_DIMS.items()}  # every key of the spec
        obs.update(
            is_grasped=rng.integers(0, 2, (n + 1, 1)),
            head_depth=rng.random((n + 1, depth, depth)) * 4,
            hand_depth=rng.random((n + 1, depth, depth)),
        )
        rewards = np.zeros(n)
        if i % 3 == 0:
            rewards[-1] = 1.0
        eps.append(
            Episode(
                {k: v.astype(np.float32) for k, v in obs.items()},
                rng.uniform(-1, 1, (n, 10)).astype(np.float32),
                rewards.astype(np.float32),
                i,
            )
        )
    return eps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=10_000)
    ap.add_argument("--episode-length", type=int, default=200)
    ap.add_argument("--candidates", type=int, default=16)
    ap.add_argument("--mc-passes", type=int, default=8)
    ap.add_argument("--hidden-dim", type=int, default=128, help="critic head width (cpu preset: 128)")
    ap.add_argument("--cnn-channels", default="8,16,32,32", help="critic depth CNN (cpu preset: 8,16,32,32)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument(
        "--policy-contexts",
        type=int,
        default=0,
        help="also time policy candidate sampling on this many contexts (0: skip)",
    )
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    eps = synthetic_episodes(args.samples, args.episode_length, 64)
    eps_n = len(eps)
    results = {}
    for aggregation in ("uncertainty", "softmax"):
        cfg = CriticConfig(
            aggregation=aggregation,
            num_candidates=args.candidates,
            mc_passes=args.mc_passes,
            context=2,
            horizon=8,
            hidden_dim=args.hidden_dim,
            cnn_channels=tuple(int(c) for c in args.cnn_channels.split(",")),
        )
        index = build_sample_index(eps, cfg.context, cfg.horizon, cfg.stride, cfg.gamma)
        levels = planning_levels(index)
        contexts = unique_next_contexts(index)
        critic = Critic(cfg)
        critic.fit_normalization(eps)
        critic = critic.to(args.device).eval()
        rng = np.random.default_rng(1)
        candidates = rng.uniform(-1, 1, (len(contexts), cfg.num_candidates, cfg.horizon, 10)).astype(np.float16)
        times, cpu_times = [], []
        for _ in range(args.repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            planning_iteration(critic, eps, index, contexts, candidates, OBS_KEYS, args.device, levels)
            if args.device.startswith("cuda"):
                torch.cuda.synchronize()
            times.append(time.perf_counter() - t0)
            cpu_times.append(time.process_time() - c0)
        t_rec = time.perf_counter()
        plan_returns(index, cfg.gamma, np.zeros(len(index), np.float32), levels)
        t_rec = time.perf_counter() - t_rec
        per10k = min(times) * 10_000 / len(index)
        results[aggregation] = per10k
        print(
            f"{aggregation:11s}: {min(times):6.2f} s for {len(index)} samples ({len(contexts)} next contexts, "
            f"{eps_n} episodes) -> {per10k:6.2f} s per planning iteration per 10k samples "
            f"(K={cfg.num_candidates}, M={cfg.mc_passes if aggregation == 'uncertainty' else 0}, "
            f"hidden {cfg.hidden_dim}, cnn {cfg.cnn_channels}); process CPU time "
            f"{min(cpu_times) * 10_000 / len(index):.2f} s per 10k; return recursion {t_rec * 1000:.1f} ms"
        )

    if args.policy_contexts > 0:
        from workbench.models.policy import FlowMatchingPolicy, FlowPolicyConfig

        policy = FlowMatchingPolicy(FlowPolicyConfig()).to(args.device).eval()
        policy.fit_normalization(eps)
        n = args.policy_contexts
        obs = to_device(gather_contexts(eps, contexts.episode[:n], contexts.t_end[:n], 2, OBS_KEYS), args.device)
        g = torch.Generator(device=args.device).manual_seed(0)
        t0, c0 = time.perf_counter(), time.process_time()
        for s in range(0, n, 128):
            policy.sample({k: v[s : s + 128] for k, v in obs.items()}, args.candidates, generator=g)
        dt, dc = time.perf_counter() - t0, time.process_time() - c0
        print(
            f"policy sampling: {dt:.2f} s for {n} contexts x K={args.candidates} "
            f"-> {dt * 10_000 / n:.1f} s per 10k next contexts, process CPU time {dc * 10_000 / n:.1f} s "
            f"(default FlowPolicyConfig, {policy.config.integration_steps} steps)"
        )
    print(
        f"threads={torch.get_num_threads()} device={args.device} load average={os.getloadavg()[0]:.1f} "
        f"(wall times stretch when other processes share the cores; CPU time less so)"
    )


if __name__ == "__main__":
    environment.prepare()  # the verbs' thread defaults and numeric mode, before torch computes
    main()
