"""What does the critic pick at the place? One held-out episode of ``ours``: at every decision
while the object is held within 0.6 m (horizontal) of the target, how many of the K candidates
open the gripper within their chunk, whether the executed one does, and the critic's scores of
the executed candidate and of candidate 0 (the policy's own sample, which ``single`` executes).

    .venv/bin/python scripts/probes/tables/place_choices.py --run-dir runs/tables-cpu3 nav-open-pick-nav-place 1

Needs a run folder with the policy and its uncertainty critic: ``workbench restore --archive
results/cpu/tables-cpu3-so-far --run-dir runs/tables-cpu3`` gives the committed agent. Episode j of
the tables: training house j % --num-layouts (47), start seed 100,000,000 + j. Made
results/cpu/probes-tables/place_choices_ours_nopnp_ep*_tail.txt.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from workbench.runners.actors import ActorOptions, build_actor
from workbench.scenes.make import make_env


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-dir", type=Path, required=True, help="run folder with the policy and its critic")
    ap.add_argument("task")
    ap.add_argument("episode", type=int, help="episode index j of the tables")
    ap.add_argument("--num-layouts", type=int, default=47, help="the run's training houses (layouts_of_run)")
    a = ap.parse_args()
    torch.set_num_threads(1)
    max_steps = {"nav-place": 900, "nav-pick-nav-place": 1800}.get(a.task, 2700)
    layout, seed = a.episode % a.num_layouts, 100_000_000 + a.episode
    try:
        actor = build_actor("ours", a.run_dir, a.task, ActorOptions(num_candidates=16))
    except FileNotFoundError as exc:
        sys.exit(str(exc))
    env = make_env(a.task, layout_seed=layout, obs_mode="state_dict")
    obs, _ = env.reset(seed=seed, options={"layout_seed": layout})
    actor.reset(env, obs, 0)
    u, seen = env.unwrapped, None
    for t in range(max_steps):
        act = np.asarray(actor.act(env, obs), np.float32)
        d = actor.agent.last_decision
        if d is not None and d is not seen:
            seen = d
            obj, tgt = u.object_world(), np.asarray(u.target_world())
            xy = float(np.linalg.norm(obj[:2] - tgt[:2]))
            if u.is_holding() and xy < 0.6:
                opens = (d.candidates[:, :, 9] > 0).any(axis=1)
                s = d.scores if d.scores is not None else np.full(len(opens), np.nan)
                print(
                    f"t={t:4d} obj-target xy {xy:.3f} m, z {obj[2] - tgt[2]:+.3f} m | {int(opens.sum()):2d}/16 open | "
                    f"chosen {d.chosen:2d} opens={bool(opens[d.chosen])} score {s[d.chosen]:.3f} | "
                    f"cand 0 opens={bool(opens[0])} score {s[0]:.3f}"
                )
        obs, r, term, trunc, info = env.step(act)
        if bool(info["success"]):
            print("success at", t)
            break
    else:
        print("no success; object ends", np.round(u.object_world(), 3), "target", np.round(u.target_world(), 3))
    env.close()


if __name__ == "__main__":
    main()
