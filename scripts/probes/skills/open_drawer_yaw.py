"""Trace of one held-out open-drawer episode every 4 steps: the base's yaw off the drawer axis, the
base commands (v, omega), the arm's summed |delta| and the hand-handle distance
(results/skills/README.md, eighth run: the learned turn's drift through the pregrasp).

    .venv/bin/python scripts/probes/skills/open_drawer_yaw.py --run-dir runs/skills-roll --method single 1 240

Needs a run folder with the method's weights (``single``: ``<run>/policy``; ``ours``: and its
uncertainty critic). Episode j: start seed 100,000,000 + j, layout j % --num-layouts (the skills
runs' 46).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from workbench.action_spec import wrap_angle
from workbench.runners.actors import ActorOptions, build_actor
from workbench.scenes.experts.drawer import drawer_axis_yaw
from workbench.scenes.make import make_env


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-dir", type=Path, required=True, help="run folder with the method's weights")
    ap.add_argument("--method", default="single")
    ap.add_argument("start", type=int, help="held-out episode index j")
    ap.add_argument("steps", type=int, help="steps to trace")
    ap.add_argument("--num-layouts", type=int, default=46)
    a = ap.parse_args()
    torch.set_num_threads(1)
    j = a.start
    try:
        actor = build_actor(a.method, a.run_dir, "open_drawer", ActorOptions())
    except FileNotFoundError as exc:
        sys.exit(str(exc))
    env = make_env("open_drawer", layout_seed=j % a.num_layouts, obs_mode="state_dict")
    obs, info = env.reset(seed=100000000 + j, options={"layout_seed": j % a.num_layouts})
    actor.reset(env, obs, 0)
    u = env.unwrapped
    for step in range(a.steps):
        act = actor.act(env, obs)
        if step % 4 == 0:
            yerr = float(wrap_angle(drawer_axis_yaw(env) - u.base_pose()[2]))
            print(
                f"{step} yaw_err {yerr:+.4f} v {act[0]:+.3f} om {act[1]:+.3f} arm|a| {np.abs(act[2:9]).sum():.2f} "
                f"d {np.linalg.norm(obs['handle_rel_tcp'][0].numpy()):.3f}"
            )
        obs, r, term, trunc, info = env.step(np.asarray(act, np.float32))
    env.close()


if __name__ == "__main__":
    main()
