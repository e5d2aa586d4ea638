"""The observation the nav_to_place skill reads where the oracle plan hands over to it (after a BC
pick in nav-pick-nav-place) against nav-place's own start (the nav_to_place start distribution) in
the same layout, key by key; then which single key, swapped from the nav-place start into the
hand-over context, turns the BC skill's first chunk into a nav-place start's chunk.

    .venv/bin/python scripts/probes/tables/handover_obs.py --run-dir runs/tables-cpu3 0

Needs a run folder with the six BC skills (``<run>/baselines/oracle-bc/<mode>``; not archived:
trace_oracle_bc.py says how to train them). Episode j of the tables: training house j % 47, start
seed 100,000,000 + j. Made the second part of
results/cpu/probes-tables/trace_oracle-bc_own-stats_nav-pick-nav-place_ep0.txt.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from workbench.runners.actors import ActorOptions, build_actor
from workbench.scenes.make import make_env


def batch(ctx: dict) -> dict:
    """A decision context (numpy, (context, ...) per key) as the policy's batch of one."""
    return {k: torch.as_tensor(v, dtype=torch.float32).unsqueeze(0) for k, v in ctx.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-dir", type=Path, required=True, help="run folder with the BC skills")
    ap.add_argument("episode", type=int, help="episode index j of the tables")
    ap.add_argument("--num-layouts", type=int, default=47, help="the run's training houses (layouts_of_run)")
    a = ap.parse_args()
    torch.set_num_threads(1)
    layout, seed = a.episode % a.num_layouts, 100_000_000 + a.episode
    try:
        actor = build_actor("oracle-bc", a.run_dir, "nav-pick-nav-place", ActorOptions(num_candidates=1))
    except FileNotFoundError as exc:
        sys.exit(str(exc))
    env = make_env("nav-pick-nav-place", layout_seed=layout, obs_mode="state_dict")
    obs, _ = env.reset(seed=seed, options={"layout_seed": layout})
    actor.reset(env, obs, 0)
    for t in range(1800):  # noqa: B007  (t is printed after the loop)
        act = actor.act(env, obs)
        if actor.sequence[min(actor.index, 3)] == "nav_to_place":
            break
        obs, *_ = env.step(np.asarray(act, np.float32))
    print("hand-over at step", t)
    agent = actor.agents["nav_to_place"]
    hand = {k: v.copy() for k, v in agent.current_context().items()}
    env2 = make_env("nav-place", layout_seed=layout, obs_mode="state_dict")
    o2, _ = env2.reset(seed=seed, options={"layout_seed": layout})
    agent.reset(o2, seed=0)
    start = {k: v.copy() for k, v in agent.current_context().items()}
    pol = agent.policy
    for k in pol.config.state_keys:
        print(f"{k:22s} hand-over {np.round(hand[k][-1], 2)}\n{'':22s} nav-place {np.round(start[k][-1], 2)}")

    def chunk(ctx):
        g = torch.Generator().manual_seed(0)  # the same noise for every context: only the key differs
        c = pol.sample(batch(ctx), num_samples=16, generator=g).detach().numpy()[0]
        return np.round(c[:, :, :2].mean(axis=(0, 1)), 3), round(float(np.abs(c[:, :, 2:9]).mean()), 3)

    print("chunk (base mean, |arm| mean): hand-over", chunk(hand), "nav-place start", chunk(start))
    for k in pol.config.state_keys:
        print(f"  hand-over with nav-place's {k:22s}", chunk({**hand, k: start[k]}))
    env.close()
    env2.close()


if __name__ == "__main__":
    main()
