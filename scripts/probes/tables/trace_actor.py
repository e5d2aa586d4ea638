"""Trace one held-out episode of any method: every 50 steps the base's distance and yaw error to
the next stand pose, the arm's distance from the tuck, the object's height and distance to the
target, whether it is held, and the action's base command, largest arm delta and gripper.

python results/cpu/probes-tables/trace_actor.py runs/tables-cpu3 skill-transformer nav-place 0 [max_steps]
"""
import sys
from pathlib import Path

import numpy as np
import torch

from workbench.runners.actors import ActorOptions, build_actor
from workbench.scenes.home_env import ARM_TUCKED, wrap_angle
from workbench.scenes.make import make_env

torch.set_num_threads(1)
run, method, task, j = Path(sys.argv[1]), sys.argv[2], sys.argv[3], int(sys.argv[4])
max_steps = int(sys.argv[5]) if len(sys.argv) > 5 else 900
layout, seed = j % 47, 100_000_000 + j  # the run's 47 training houses (layouts_of_run)
actor = build_actor(method, run, task, ActorOptions(num_candidates=16))
env = make_env(task, layout_seed=layout, obs_mode="state_dict")
obs, _ = env.reset(seed=seed, options={"layout_seed": layout})
actor.reset(env, obs, 0)
u = env.unwrapped
for t in range(max_steps):
    a = np.asarray(actor.act(env, obs), np.float32)
    obs, r, term, trunc, info = env.step(a)
    if t % 50 == 0 or bool(info["success"]):
        b, held = u.base_pose(), u.is_holding()
        goal = u.place_stand_pose() if held else u.pick_stand_pose()
        d, yaw = np.linalg.norm(b[:2] - goal[:2]), abs(wrap_angle(b[2] - goal[2]))
        obj = u.object_world()
        tgt = np.asarray(u.target_world()) if hasattr(u, "target_world") else np.full(3, np.nan)
        print(f"t={t:4d} d_stand={d:.2f} yaw={yaw:.2f} held={held} arm_err={u.arm_error(ARM_TUCKED):.3f} "
              f"obj_z={obj[2]:.2f} obj_to_target={np.linalg.norm(obj - tgt):.2f} base={np.round(a[:2], 2)} "
              f"arm={np.abs(a[2:9]).max():.3f} grip={a[9]:+.2f}")
    if bool(info["success"]):
        print("success at", t); break
print("end:", actor.failure_reason(env) if hasattr(actor, "failure_reason") else "")
