"""Trace one oracle-bc episode of a task: every 50 steps the plan's mode, the base's distance and
yaw error to that mode's goal, the arm's distance from the tuck and the held object's height.

python results/cpu/probes-tables/trace_oracle_bc.py runs/tables-cpu3 nav-pick-nav-place 0 [max_steps]
"""
import sys
from pathlib import Path

import numpy as np
import torch

from workbench.runners.actors import ActorOptions, build_actor
from workbench.scenes.home_env import ARM_TUCKED, wrap_angle
from workbench.scenes.make import make_env

torch.set_num_threads(1)
run, task, j = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3])
max_steps = int(sys.argv[4]) if len(sys.argv) > 4 else 1800
layout, seed = j % 47, 100_000_000 + j  # the run's 47 training houses (layouts_of_run)
actor = build_actor("oracle-bc", run, task, ActorOptions(num_candidates=1))
env = make_env(task, layout_seed=layout, obs_mode="state_dict")
obs, _ = env.reset(seed=seed, options={"layout_seed": layout})
actor.reset(env, obs, 0)
u = env.unwrapped
for t in range(max_steps):
    a = actor.act(env, obs)
    obs, r, term, trunc, info = env.step(np.asarray(a, np.float32))
    mode = actor.sequence[min(actor.index, len(actor.sequence) - 1)]
    if t % 50 == 0 or term or trunc:
        b = u.base_pose()
        goal = u.place_stand_pose() if "place" in mode else u.pick_stand_pose()
        d = np.linalg.norm(b[:2] - goal[:2]); yaw = abs(wrap_angle(b[2] - goal[2]))
        arm = u.arm_error(ARM_TUCKED)
        print(f"t={t:4d} mode={mode:13s} idx={actor.index} d_goal={d:.2f} yaw={yaw:.2f} "
              f"holding={u.is_holding()} obj_z={u.object_world()[2]:.2f} arm_err={arm:.3f} "
              f"act_base={np.round(a[:2], 2)} act_arm={np.abs(a[2:9]).max():.3f}")
    if bool(info["success"]) or actor.gave_up():
        print("end", t, "success", bool(info["success"]), actor.failure_reason(env)); break
