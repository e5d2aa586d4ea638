"""What does the critic pick at the place? One held-out episode of ``ours``: at every decision
while the object is held within 0.6 m (horizontal) of the target, how many of the K candidates
open the gripper within their chunk, whether the executed one does, and the critic's scores of
the executed candidate and of candidate 0 (the policy's own sample, which ``single`` executes).

python results/cpu/probes-tables/place_choices.py runs/tables-cpu3 nav-open-pick-nav-place 1 [layouts]
"""
import sys
from pathlib import Path

import numpy as np
import torch

from workbench.runners.actors import ActorOptions, build_actor
from workbench.scenes.make import make_env

torch.set_num_threads(1)
run, task, j = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3])
layouts = int(sys.argv[4]) if len(sys.argv) > 4 else 47
max_steps = {"nav-place": 900, "nav-pick-nav-place": 1800}.get(task, 2700)
layout, seed = j % layouts, 100_000_000 + j
actor = build_actor("ours", run, task, ActorOptions(num_candidates=16))
env = make_env(task, layout_seed=layout, obs_mode="state_dict")
obs, _ = env.reset(seed=seed, options={"layout_seed": layout})
actor.reset(env, obs, 0)
u, seen = env.unwrapped, None
for t in range(max_steps):
    a = np.asarray(actor.act(env, obs), np.float32)
    d = actor.agent.last_decision
    if d is not None and d is not seen:
        seen = d
        obj, tgt = u.object_world(), np.asarray(u.target_world())
        xy = float(np.linalg.norm(obj[:2] - tgt[:2]))
        if u.is_holding() and xy < 0.6:
            opens = (d.candidates[:, :, 9] > 0).any(axis=1)
            s = d.scores if d.scores is not None else np.full(len(opens), np.nan)
            print(f"t={t:4d} obj-target xy {xy:.3f} m, z {obj[2] - tgt[2]:+.3f} m | {int(opens.sum()):2d}/16 open | "
                  f"chosen {d.chosen:2d} opens={bool(opens[d.chosen])} score {s[d.chosen]:.3f} | "
                  f"cand 0 opens={bool(opens[0])} score {s[0]:.3f}")
    obs, r, term, trunc, info = env.step(a)
    if bool(info["success"]):
        print("success at", t)
        break
else:
    print("no success; object ends", np.round(u.object_world(), 3), "target", np.round(u.target_world(), 3))
