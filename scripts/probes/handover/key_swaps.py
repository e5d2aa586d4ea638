"""At the nav-place end the policy alone reaches after STEPS steps against a place start in the same
layout: each observation key swapped alone between the two contexts, and the mean |arm command| of
16 policy samples (a place chunk moves the arm, a navigation chunk does not); then the end with a
still context, with the start's arm-derived keys, and the same scene with the arm re-tucked and at
the exact stand pose.

    .venv/bin/python scripts/probes/handover/key_swaps.py --run-dir runs/tables-cpu 600

Needs a run folder with a policy (``<run>/policy``), e.g. the committed agent after ``workbench
restore --archive results/cpu/tables-cpu3-so-far --run-dir runs/verify``. Layout 0, start seed
100,000,000 (results/cpu/probes-handover/README.md).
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

#: The keys that follow the arm's pose.
ARM_GROUP = [
    "arm_qpos",
    "tcp_pos",
    "object_pos",
    "object_rel_tcp",
    "target_rel_object",
    "target_rel_tcp",
    "handle_rel_tcp",
]


def batch(ctx: dict) -> dict:
    """A decision context (numpy, (context, ...) per key) as the policy's batch of one."""
    return {k: torch.as_tensor(v, dtype=torch.float32).unsqueeze(0) for k, v in ctx.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-dir", type=Path, required=True, help="run folder with a policy")
    ap.add_argument("steps", type=int, help="steps of the policy alone on nav-place before the swaps")
    a = ap.parse_args()
    torch.set_num_threads(1)
    try:
        actor = build_actor("single", a.run_dir, "nav-place", ActorOptions(num_candidates=1))
    except FileNotFoundError as exc:
        sys.exit(str(exc))
    ag = actor.agent

    def arm(ctx):
        c = ag.policy.sample(batch(ctx), num_samples=16).detach().numpy()[0]
        return float(np.abs(c[:, :, 2:9]).mean())

    env = make_env("place", layout_seed=0, obs_mode="state_dict")
    o, _ = env.reset(seed=100000000, options={"layout_seed": 0})
    actor.reset(env, o, 0)
    P = ag.current_context()
    env2 = make_env("nav-place", layout_seed=0, obs_mode="state_dict")
    o, _ = env2.reset(seed=100000000, options={"layout_seed": 0})
    actor.reset(env2, o, 0)
    for _ in range(a.steps):
        act = actor.act(env2, o)
        o, *_ = env2.step(np.asarray(act, np.float32))
    N = ag.current_context()
    print("place start", arm(P), "nav-place end", arm(N))
    for k in ag.policy.config.state_keys:
        print(
            f"{k:18s} end<-start {arm({**N, k: P[k]}):.3f}  start<-end {arm({**P, k: N[k]}):.3f}",
            np.round(N[k][-1], 2).tolist()[:7],
            np.round(P[k][-1], 2).tolist()[:7],
        )
    still = {k: np.stack([v[-1], v[-1]]) for k, v in N.items()}
    print("end, still context", arm(still))
    print("end with the start's arm-derived keys", arm({**N, **{k: P[k] for k in ARM_GROUP}}))
    print(
        "end with the start's arm-derived keys + base_scan", arm({**N, **{k: P[k] for k in ARM_GROUP + ["base_scan"]}})
    )
    print("start with the end's arm-derived keys", arm({**P, **{k: N[k] for k in ARM_GROUP}}))
    u = env2.unwrapped
    print("arm error at the end", np.round(u.arm_qpos() - ARM_TUCKED, 3))
    z = np.zeros(10, np.float32)
    z[9] = -1.0
    for _ in range(2):
        b = u.base_pose()
        u.set_robot(b, ARM_TUCKED, gripper=u.agent.robot.get_qpos()[0, -1].item())
        u.hold_object()
        o, *_ = env2.step(z)
        actor.reset(env2, o, 0)
        print("same scene, arm re-tucked, fresh context: hold", u.is_holding(), "arm", arm(ag.current_context()))
        g = u.place_stand_pose()
        u.set_robot(g, ARM_TUCKED, gripper=u.agent.robot.get_qpos()[0, -1].item())
        u.hold_object()
        o, *_ = env2.step(z)
        actor.reset(env2, o, 0)
        print("same scene, exact stand pose + tuck: hold", u.is_holding(), "arm", arm(ag.current_context()))
    env.close()
    env2.close()


if __name__ == "__main__":
    main()
