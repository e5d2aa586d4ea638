"""Trace one held-out episode of any method: every 50 steps the base's distance and yaw error to
the next stand pose, the arm's distance from the tuck, the object's height and distance to the
target, whether it is held, and the action's base command, largest arm delta and gripper.

    .venv/bin/python scripts/probes/tables/trace_actor.py --run-dir runs/tables-cpu3 skill-transformer nav-place 0 [--max-steps 900]

Needs a run folder with the method's weights, e.g. ``workbench restore --archive
results/cpu/tables-cpu3-so-far --run-dir runs/tables-cpu3`` (policy, critics and Skill
Transformers; ``oracle-bc``'s skills are not archived: trace_oracle_bc.py says how to train them).
Episode j: training house j % 47, start seed ``--episode-seed-start`` + j (default 200,000,000 + j, the
development block: diagnose there, never on the tables' episodes). Made, on the tables' episode 0
(``--episode-seed-start 100000000``, before that rule), results/cpu/probes-tables/trace_skill-transformer_nav-place_ep0.txt.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from workbench.runners.actors import ActorOptions, build_actor
from workbench.scenes.home_env import ARM_TUCKED, wrap_angle
from workbench.scenes.make import make_env
from workbench.vocabulary import DEV_EPISODE_SEED_START


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-dir", type=Path, required=True, help="run folder with the method's weights")
    ap.add_argument("method")
    ap.add_argument("task")
    ap.add_argument("episode", type=int, help="episode index j (house j %% --num-layouts)")
    ap.add_argument(
        "--episode-seed-start",
        type=int,
        default=DEV_EPISODE_SEED_START,
        help="start seed of episode 0 (default: the development block; the tables' episodes start at 100,000,000)",
    )
    ap.add_argument("--max-steps", type=int, default=900)
    ap.add_argument("--num-layouts", type=int, default=47, help="the run's training houses (layouts_of_run)")
    a = ap.parse_args()
    torch.set_num_threads(1)
    layout, seed = a.episode % a.num_layouts, a.episode_seed_start + a.episode
    try:
        actor = build_actor(a.method, a.run_dir, a.task, ActorOptions(num_candidates=16))
    except FileNotFoundError as exc:
        sys.exit(str(exc))
    env = make_env(a.task, layout_seed=layout, obs_mode="state_dict")
    obs, _ = env.reset(seed=seed, options={"layout_seed": layout})
    actor.reset(env, obs, 0)
    u = env.unwrapped
    for t in range(a.max_steps):
        act = np.asarray(actor.act(env, obs), np.float32)
        obs, r, term, trunc, info = env.step(act)
        if t % 50 == 0 or bool(info["success"]):
            b, held = u.base_pose(), u.is_holding()
            goal = u.place_stand_pose() if held else u.pick_stand_pose()
            d, yaw = np.linalg.norm(b[:2] - goal[:2]), abs(wrap_angle(b[2] - goal[2]))
            obj = u.object_world()
            tgt = np.asarray(u.target_world()) if hasattr(u, "target_world") else np.full(3, np.nan)
            print(
                f"t={t:4d} d_stand={d:.2f} yaw={yaw:.2f} held={held} arm_err={u.arm_error(ARM_TUCKED):.3f} "
                f"obj_z={obj[2]:.2f} obj_to_target={np.linalg.norm(obj - tgt):.2f} base={np.round(act[:2], 2)} "
                f"arm={np.abs(act[2:9]).max():.3f} grip={act[9]:+.2f}"
            )
        if bool(info["success"]):
            print("success at", t)
            break
    print("end:", actor.failure_reason(env) if hasattr(actor, "failure_reason") else "")
    env.close()


if __name__ == "__main__":
    main()
