"""The K = 16 decision as episodes make it: the policy's K samples plus the critic's pick.

    .venv/bin/python benchmarks/decision_latency.py --run-dir runs/demo            # after `make run`
    .venv/bin/python benchmarks/decision_latency.py --run-dir runs/ro-push --threads 1 2

Loads the run's trained policy and uncertainty critic (the newest step, as ``workbench eval``
does), takes decision contexts from the run's demos (``--contexts`` of them, spread over the
episodes), and times :meth:`workbench.runners.agent.ChunkAgent.decide` for the policy alone
(``single``: one sample, as ``workbench eval --method single``), the paper's argmax (pessimism 0) and the gate at 1 and 3 standard deviations, at
each ``--threads`` torch thread count. Prints the median and the minimum ms per decision, and the
1-minute load average: on shared cores the minimum is the better estimate of what the code costs.
The target of the critic issue is <= 60 ms a decision on these 2 cores.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import torch

from workbench.data.demos import find_trajectory, load_episodes
from workbench.data.samples import context_window
from workbench.runners.actors import load_critic, load_policy
from workbench.runners.agent import ChunkAgent
from workbench.system import environment
from workbench.vocabulary import RunPaths

#: (row, selector, pessimism, K): `single` samples one chunk, as `workbench eval --method single` does
RULES = (("single", "single", 0.0, 1), ("argmax", "uncertainty", 0.0, None), ("gate 1", "uncertainty", 1.0, None),
         ("gate 3", "uncertainty", 3.0, None))  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--run-dir", type=Path, required=True)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--contexts", type=int, default=20, help="decisions timed per rule (after 3 warm-up ones)")
    ap.add_argument("--num-candidates", type=int, default=16)
    args = ap.parse_args()
    if not (RunPaths(args.run_dir).root / "policy").is_dir():
        sys.exit(f"--run-dir {args.run_dir}: no policy/ (train one first, e.g. `make run`)")
    policy = load_policy(args.run_dir, "cpu")
    critic = load_critic(args.run_dir, "uncertainty", "cpu")
    episodes = load_episodes(find_trajectory(args.run_dir))
    c = int(policy.config.context)
    picks = [(ep, t) for ep in episodes for t in range(0, ep.length, max(1, ep.length // 3))]
    step = max(1, len(picks) // (args.contexts + 3))
    contexts = [context_window(ep, t, c) for ep, t in picks[::step]][: args.contexts + 3]
    print(f"{args.run_dir}: K = {args.num_candidates}, {len(contexts) - 3} decisions a rule, "
          f"load {os.getloadavg()[0]:.2f}")  # fmt: skip
    print(f"{'threads':>7} | {'rule':>7} | {'median ms':>9} | {'min ms':>7}")
    for threads in args.threads:
        torch.set_num_threads(threads)
        for name, selector, pessimism, k in RULES:
            agent = ChunkAgent(policy, critic, selector=selector, num_candidates=k or args.num_candidates,
                               pessimism=pessimism)  # fmt: skip
            times = []
            for i, ctx in enumerate(contexts):
                t0 = time.perf_counter()
                agent.decide(ctx)
                if i >= 3:
                    times.append(1000 * (time.perf_counter() - t0))
            print(f"{threads:>7} | {name:>7} | {statistics.median(times):>9.1f} | {min(times):>7.1f}")


if __name__ == "__main__":
    environment.prepare()  # the verbs' thread defaults and numeric mode, before torch computes
    main()
