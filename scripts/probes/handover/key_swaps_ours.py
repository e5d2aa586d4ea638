"""At a nav-place scene teleported onto its place stand pose (object held, arm tucked) against a
place start in the same layout: each observation key swapped alone between the two contexts, and
the mean |arm command| of ``ours``' K = 16 candidates (a place chunk moves the arm, a navigation
chunk does not).

    .venv/bin/python scripts/probes/handover/key_swaps_ours.py --run-dir runs/skills-pfdaxis

Needs a run folder with the policy and its uncertainty critic (``ours``), e.g. the committed agent
after ``workbench restore --archive results/cpu/tables-cpu3-so-far --run-dir runs/verify``. On the
skills table's agent (``runs/skills-pfdaxis``, the old path keys) ``pick_waypoint`` alone moved it
0.017 -> 0.219 (results/cpu/probes-handover/README.md). Layout 0, start seed 100,000,000.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from workbench.runners.actors import ActorOptions, build_actor
from workbench.scenes.make import make_env
from workbench.scenes.tasks import ARM_TUCKED


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-dir", type=Path, required=True, help="run folder with the policy and its critic")
    a = ap.parse_args()
    torch.set_num_threads(2)
    try:
        actor = build_actor("ours", a.run_dir, "place", ActorOptions(num_candidates=16))
    except FileNotFoundError as exc:
        sys.exit(str(exc))
    ag = actor.agent

    def arm(ctx):
        d = ag.decide(ctx)
        return float(np.abs(d.candidates[:, :, 2:9]).mean())

    ctxs = {}
    for task in ("place", "nav-place"):
        env = make_env(task, layout_seed=0, obs_mode="state_dict")
        o, _ = env.reset(seed=100000000, options={"layout_seed": 0})
        u = env.unwrapped
        actor.reset(env, o, 0)
        if task == "nav-place":
            act = actor.act(env, o)
            u.set_robot(u.place_stand_pose(), ARM_TUCKED)
            u.hold_object()
            z = np.zeros(10, np.float32)
            z[9] = act[9]
            o, *_ = env.step(z)
            print("hold", u.is_holding(), "gripper cmd", act[9])
            actor.reset(env, o, 0)
        ctxs[task] = ag.current_context()
        env.close()
    P, N = ctxs["place"], ctxs["nav-place"]
    print("place", arm(P), "nav-place at stand pose", arm(N))
    keys = [k for k in P if k in ag.policy.config.state_keys]
    print("policy keys", keys)
    for k in keys:
        print(
            f"nav-place with place's {k:18s}: {arm({**N, k: P[k]}):.3f}   place with nav-place's: {arm({**P, k: N[k]}):.3f}",
            np.round(N[k][-1], 2).tolist()[:6],
            np.round(P[k][-1], 2).tolist()[:6],
        )


if __name__ == "__main__":
    main()
