"""Trace one oracle-bc episode of a task: every 50 steps the plan's mode, the base's distance and
yaw error to that mode's goal, the arm's distance from the tuck and the held object's height.

    .venv/bin/python scripts/probes/tables/trace_oracle_bc.py --run-dir runs/tables-cpu3 nav-pick-nav-place 0 [--max-steps 1800]

Needs a run folder with the six BC skills (``<run>/baselines/oracle-bc/<mode>``). The archive
results/cpu/tables-cpu3-so-far does not hold them (docs/findings.md "Across sessions"): after ``workbench
restore --archive results/cpu/tables-cpu3-so-far --run-dir runs/tables-cpu3`` and ``workbench
collect --run-dir runs/tables-cpu3 --scale cpu --resume``, ``workbench experiment table1 --scale cpu
--run-dir runs/tables-cpu3`` trains them. Episode j of the tables: training house j % 47, start seed
100,000,000 + j. Made results/cpu/probes-tables/trace_oracle-bc_*.txt.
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-dir", type=Path, required=True, help="run folder with the BC skills")
    ap.add_argument("task")
    ap.add_argument("episode", type=int, help="episode index j of the tables")
    ap.add_argument("--max-steps", type=int, default=1800)
    ap.add_argument("--num-layouts", type=int, default=47, help="the run's training houses (layouts_of_run)")
    a = ap.parse_args()
    torch.set_num_threads(1)
    layout, seed = a.episode % a.num_layouts, 100_000_000 + a.episode
    try:
        actor = build_actor("oracle-bc", a.run_dir, a.task, ActorOptions(num_candidates=1))
    except FileNotFoundError as exc:
        sys.exit(str(exc))
    env = make_env(a.task, layout_seed=layout, obs_mode="state_dict")
    obs, _ = env.reset(seed=seed, options={"layout_seed": layout})
    actor.reset(env, obs, 0)
    u = env.unwrapped
    for t in range(a.max_steps):
        act = actor.act(env, obs)
        obs, r, term, trunc, info = env.step(np.asarray(act, np.float32))
        mode = actor.sequence[min(actor.index, len(actor.sequence) - 1)]
        if t % 50 == 0 or term or trunc:
            b = u.base_pose()
            goal = u.place_stand_pose() if "place" in mode else u.pick_stand_pose()
            d = np.linalg.norm(b[:2] - goal[:2])
            yaw = abs(wrap_angle(b[2] - goal[2]))
            arm = u.arm_error(ARM_TUCKED)
            print(
                f"t={t:4d} mode={mode:13s} idx={actor.index} d_goal={d:.2f} yaw={yaw:.2f} "
                f"holding={u.is_holding()} obj_z={u.object_world()[2]:.2f} arm_err={arm:.3f} "
                f"act_base={np.round(act[:2], 2)} act_arm={np.abs(act[2:9]).max():.3f}"
            )
        if bool(info["success"]) or actor.gave_up():
            print("end", t, "success", bool(info["success"]), actor.failure_reason(env))
            break
    env.close()


if __name__ == "__main__":
    main()
