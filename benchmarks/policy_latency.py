"""Decision latency and training throughput of the flow-matching policy.

    .venv/bin/python benchmarks/policy_latency.py            # default size, 2 threads, CPU
    .venv/bin/python benchmarks/policy_latency.py --device cuda --threads 16

Prints ms per decision (encode once + ``--steps`` integration steps, B=1 context, K
candidates) for K in {1, 8, 16, 32}, the encode-only time, a few integration variants at
K=16, and training samples/s (a model step on a fixed batch, and the full step with
``gather`` from in-memory episodes as the training loop does). Latency is the median over
``--reps`` repetitions, with the minimum and the process CPU time beside it: on a shared
machine the minimum is the better estimate of what the code costs, and with ``--threads 1``
the CPU time is what the decision costs when the core is not shared. Weights are random
(latency does not depend on them). The 1-minute load average is printed: with other jobs on
the cores the figures are inflated, with 2 threads badly so (OpenMP threads wait for each
other), so compare runs only at a similar load.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np
import torch

from workbench.data.episodes import ACTION_DIM, Episode
from workbench.data.samples import build_sample_index, gather
from workbench.models.policy import FlowMatchingPolicy, FlowPolicyConfig
from workbench.models.train_policy import PolicyTrainConfig, batch_to_torch, make_optimizer, update_ema
from workbench.obs_spec import STATE_DIMS
from workbench.system import environment


def random_episodes(n: int, length: int, depth_shape: tuple[int, int], seed: int = 0) -> list[Episode]:
    rng = np.random.default_rng(seed)
    eps = []
    for i in range(n):
        obs = {k: rng.normal(size=(length + 1, dim)) for k, dim in STATE_DIMS.items()}  # every key of the spec
        obs.update(
            is_grasped=rng.integers(0, 2, (length + 1, 1)),
            head_depth=rng.uniform(0.2, 6, (length + 1, *depth_shape)),
            hand_depth=rng.uniform(0.05, 2, (length + 1, *depth_shape)),
        )
        eps.append(
            Episode(
                {k: v.astype(np.float32) for k, v in obs.items()},
                rng.uniform(-1, 1, (length, ACTION_DIM)).astype(np.float32),
                np.zeros(length, np.float32),
                i,
            )
        )
    return eps


def timed(fn, reps: int, warmup: int = 3, sync=lambda: None, cpu: list | None = None) -> tuple[float, float]:
    """(median, min) wall time in ms; appends the median process CPU time (ms) to ``cpu``."""
    for _ in range(warmup):
        fn()
    sync()
    times, cpu_times = [], []
    for _ in range(reps):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        sync()
        times.append((time.perf_counter() - t0) * 1e3)
        cpu_times.append((time.process_time() - c0) * 1e3)
    if cpu is not None:
        cpu.append(statistics.median(cpu_times))
    return statistics.median(times), min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, default=2, help="torch CPU threads (the target is for 2 cores)")
    ap.add_argument("--reps", type=int, default=30)
    ap.add_argument("--steps", type=int, default=10, help="integration steps per decision")
    ap.add_argument("--ks", type=int, nargs="+", default=[1, 8, 16, 32])
    ap.add_argument("--train-batch", type=int, default=64)
    ap.add_argument("--train-steps", type=int, default=15)
    ap.add_argument("--d-model", type=int, default=None)
    ap.add_argument("--denoiser-layers", type=int, default=None)
    ap.add_argument("--ffn-mult", type=int, default=None)
    ap.add_argument("--depth", type=int, default=64, help="depth image side in pixels")
    args = ap.parse_args()

    torch.set_num_threads(args.threads)
    dev = torch.device(args.device)
    sync = (lambda: torch.cuda.synchronize()) if dev.type == "cuda" else (lambda: None)
    overrides = {
        k: v
        for k, v in (("d_model", args.d_model), ("denoiser_layers", args.denoiser_layers), ("ffn_mult", args.ffn_mult))
        if v
    }
    cfg = FlowPolicyConfig(depth_shape=(args.depth, args.depth), **overrides)
    eps = random_episodes(8, 60, cfg.depth_shape)
    torch.manual_seed(0)
    policy = FlowMatchingPolicy(cfg)
    policy.fit_normalization(eps)
    policy.to(dev).eval()
    n_params = sum(p.numel() for p in policy.parameters())
    index = build_sample_index(eps, cfg.context, cfg.horizon, cfg.stride)
    obs = batch_to_torch(gather(eps, index, np.array([10])), dev)["obs"]  # B = 1

    print(
        f"device {dev}, torch {torch.__version__}, {torch.get_num_threads()} threads, "
        f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cpus"
    )
    print(
        f"policy: d_model {cfg.d_model}, heads {cfg.num_heads}, condition layers {cfg.condition_layers}, "
        f"denoiser layers {cfg.denoiser_layers}, ffn x{cfg.ffn_mult}, C={cfg.context} H={cfg.horizon}, depth {cfg.depth_shape}, "
        f"{n_params / 1e6:.2f} M parameters"
    )
    print()
    enc_med, enc_min = timed(lambda: _encode(policy, obs), args.reps, sync=sync)
    print(f"{'K':>4} | {'ms/decision (median)':>20} | {'min':>7} | {'per step (median)':>17} | {'process CPU ms':>14}")
    print("-" * 75)
    for k in args.ks:
        cpu: list[float] = []
        med, mn = timed(lambda k=k: policy.sample(obs, k, steps=args.steps), args.reps, sync=sync, cpu=cpu)
        print(f"{k:>4} | {med:>20.1f} | {mn:>7.1f} | {(med - enc_med) / args.steps:>17.2f} | {cpu[0]:>14.1f}")
    print(
        f"encode once per decision: median {enc_med:.2f} ms, min {enc_min:.2f} ms  "
        f"({args.steps} {cfg.integrator} steps; per step = (decision - encode) / steps)"
    )
    print()
    print("K=16 variants:")
    for steps, integrator in ((5, "euler"), (10, "euler"), (5, "midpoint"), (10, "midpoint")):
        policy.config.integrator = integrator
        med, mn = timed(lambda steps=steps: policy.sample(obs, 16, steps=steps), args.reps, sync=sync)
        print(f"  {integrator:>8} {steps:>2} steps: median {med:6.1f} ms, min {mn:6.1f} ms")
    policy.config.integrator = cfg.integrator
    print()

    tcfg = PolicyTrainConfig(batch_size=args.train_batch)
    policy.train()
    ema = FlowMatchingPolicy(cfg).to(dev).eval().requires_grad_(False)
    opt = make_optimizer(policy, tcfg)
    rng = np.random.default_rng(0)
    fixed = batch_to_torch(gather(eps, index, rng.integers(0, len(index), args.train_batch)), dev)

    def model_step(batch):
        loss = policy.loss(batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), 1.0)
        opt.step()
        update_ema(ema, policy, 0.999)

    def full_step():
        model_step(batch_to_torch(gather(eps, index, rng.integers(0, len(index), args.train_batch)), dev))

    med, mn = timed(lambda: model_step(fixed), args.train_steps, sync=sync)
    print(
        f"training, batch {args.train_batch}: model step median {med:.0f} ms = {args.train_batch / med * 1e3:.0f} "
        f"samples/s (best {args.train_batch / mn * 1e3:.0f})"
    )
    med, mn = timed(full_step, args.train_steps, sync=sync)
    print(
        f"training, batch {args.train_batch}: with gather median {med:.0f} ms = {args.train_batch / med * 1e3:.0f} "
        f"samples/s (best {args.train_batch / mn * 1e3:.0f})"
    )


@torch.inference_mode()
def _encode(policy: FlowMatchingPolicy, obs: dict) -> None:
    policy.encode(obs)


if __name__ == "__main__":
    environment.prepare()  # the verbs' thread defaults and numeric mode, before torch computes
    main()
