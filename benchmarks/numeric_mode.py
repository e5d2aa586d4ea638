"""What the numeric mode of runs of record costs (workbench/numeric.py): decision ms and training samples/s.

    .venv/bin/python benchmarks/numeric_mode.py                     # the committed cpu-scale agent
    .venv/bin/python benchmarks/numeric_mode.py --run-dir runs/x    # another run folder's agent

Each setting runs in a fresh process (the code paths are fixed when torch first computes):

* ``native, 2 threads``: the CPU's own paths at the thread policy's share of a quiet 2-core machine
  (what an unpinned serial eval ran at);
* ``native, 1 thread``: what one of two eval workers ran at;
* ``record``: MKL, ATen and oneDNN on AVX2, 1 thread in the episode, 2 in training.

The decision is the method's: K = 16 candidates from the policy, then the critic's pick with its
MC-dropout bounds (``ChunkAgent.decide``), on one fixed context; median and min over ``--reps``.
Training is the policy's loss, backward and AdamW step on a fixed batch of ``--batch``
contexts. Also printed: the hash of the decision's chunks, so the bits of the settings can be
compared. Ratios are to ``native, 2 threads`` of the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from workbench.system import environment

SETTINGS = {
    "native, 2 threads": {"WORKBENCH_NUMERIC": "native", "WORKBENCH_TORCH_THREADS": "2"},
    "native, 1 thread": {"WORKBENCH_NUMERIC": "native", "WORKBENCH_TORCH_THREADS": "1"},
    "record": {"WORKBENCH_NUMERIC": "record"},
}


def _timed(fn, reps: int) -> tuple[float, float]:
    fn()
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times), min(times)


def child(run_dir: Path, reps: int, batch: int) -> dict:
    import hashlib

    import numpy as np
    import torch

    from workbench.models.train_policy import PolicyTrainConfig, make_optimizer
    from workbench.obs_spec import STATE_DIMS
    from workbench.runners.actors import ActorOptions, build_actor
    from workbench.system import numeric

    numeric.configure_torch("episode", 2)
    actor = build_actor("ours", run_dir, "nav-pick-nav-place", ActorOptions())
    agent, policy = actor.agent, actor.agent.policy
    cfg = policy.config
    rng = np.random.default_rng(0)
    context = {k: rng.normal(size=(cfg.context, STATE_DIMS[k])).astype(np.float32) * 0.5 for k in cfg.state_keys}
    context.update(
        {k: rng.uniform(0.3, 3.0, (cfg.context, *cfg.depth_shape)).astype(np.float32) for k in cfg.depth_keys}
    )
    agent.generator.manual_seed(0)
    chunks = agent.decide(context).candidates
    decision = _timed(lambda: agent.decide(context), reps)
    decision_threads = torch.get_num_threads()

    numeric.configure_torch("training", 2)
    policy.train()
    opt = make_optimizer(policy, PolicyTrainConfig(batch_size=batch))
    obs = {k: torch.as_tensor(np.repeat(v[None], batch, 0)) for k, v in context.items()}
    actions = torch.as_tensor(rng.uniform(-1, 1, (batch, cfg.horizon, 10)).astype(np.float32))

    def step():
        loss = policy.loss({"obs": obs, "actions": actions})
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    train = _timed(step, max(5, reps // 3))
    return {
        "decision_ms": decision,
        "decision_threads": decision_threads,
        "train_ms": train,
        "train_threads": torch.get_num_threads(),
        "samples_per_s": batch / train[0] * 1e3,
        "bits": hashlib.sha256(chunks.tobytes()).hexdigest()[:12],
        "numeric": numeric.line(),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-dir", type=Path, default=Path("results/cpu/tables-cpu3-so-far"))
    ap.add_argument("--reps", type=int, default=30)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args.run_dir, args.reps, args.batch)))
        return
    if not (args.run_dir / "policy" / "LATEST").is_file():
        sys.exit(f"{args.run_dir}: no trained agent (policy/LATEST); pass --run-dir of a trained run")
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cpus; agent {args.run_dir}")
    rows = {}
    for name, env in SETTINGS.items():
        out = subprocess.run(
            [
                sys.executable,
                __file__,
                "--child",
                "--run-dir",
                str(args.run_dir),
                "--reps",
                str(args.reps),
                "--batch",
                str(args.batch),
            ],
            env={**os.environ, **env},
            capture_output=True,
            text=True,
            check=True,
        )
        rows[name] = json.loads(out.stdout.strip().splitlines()[-1])
    base = rows["native, 2 threads"]
    print(
        f"{'setting':<18} | {'K=16 decision ms (median / min)':>31} | {'threads':>7} | {'train samples/s':>15} | "
        f"{'threads':>7} | bits"
    )
    for name, r in rows.items():
        print(
            f"{name:<18} | {r['decision_ms'][0]:>14.1f} / {r['decision_ms'][1]:<14.1f} | {r['decision_threads']:>7} | "
            f"{r['samples_per_s']:>15.0f} | {r['train_threads']:>7} | {r['bits']}"
        )
    rec = rows["record"]
    one = rows["native, 1 thread"]
    print(
        f"record / native-2: decision x{rec['decision_ms'][0] / base['decision_ms'][0]:.2f}, "
        f"training throughput x{rec['samples_per_s'] / base['samples_per_s']:.2f}; record / native-1 (what an "
        f"eval worker ran at): decision x{rec['decision_ms'][0] / one['decision_ms'][0]:.2f}"
    )


if __name__ == "__main__":
    environment.prepare()  # the verbs' thread defaults and numeric mode, before torch computes
    main()
