"""The observation the nav_to_place skill reads where the oracle plan hands over to it (after a BC
pick in nav-pick-nav-place) against nav-place's own start (the nav_to_place start distribution) in
the same layout, key by key; then which single key, swapped from the nav-place start into the
hand-over context, turns the BC skill's first chunk into a nav-place start's chunk.

python results/cpu/probes-tables/handover_obs.py runs/tables-cpu3 0
"""
import sys
from pathlib import Path

import numpy as np
import torch

from workbench.runners.actors import ActorOptions, build_actor
from workbench.scenes.make import make_env

torch.set_num_threads(1)
run, j = Path(sys.argv[1]), int(sys.argv[2])
layout, seed = j % 47, 100_000_000 + j  # the run's 47 training houses (layouts_of_run)
actor = build_actor("oracle-bc", run, "nav-pick-nav-place", ActorOptions(num_candidates=1))
env = make_env("nav-pick-nav-place", layout_seed=layout, obs_mode="state_dict")
obs, _ = env.reset(seed=seed, options={"layout_seed": layout})
actor.reset(env, obs, 0)
for t in range(1800):
    a = actor.act(env, obs)
    if actor.sequence[min(actor.index, 3)] == "nav_to_place":
        break
    obs, *_ = env.step(np.asarray(a, np.float32))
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
    g = torch.Generator().manual_seed(0)
    c = pol.sample(agent._torch_context(ctx), num_samples=16, generator=g) if "generator" in pol.sample.__code__.co_varnames \
        else pol.sample(agent._torch_context(ctx), num_samples=16)
    c = c.detach().numpy()[0]
    return np.round(c[:, :, :2].mean(axis=(0, 1)), 3), round(float(np.abs(c[:, :, 2:9]).mean()), 3)


print("chunk (base mean, |arm| mean): hand-over", chunk(hand), "nav-place start", chunk(start))
for k in pol.config.state_keys:
    print(f"  hand-over with nav-place's {k:22s}", chunk({**hand, k: start[k]}))
