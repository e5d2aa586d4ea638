"""The tucked arm under zero arm deltas for 300 steps, holding the object (a place start) and
empty-handed (a nav_to_pick start): the joint errors from the tuck every 100 steps.

    .venv/bin/python scripts/probes/handover/creep.py

Needs no run folder (the env alone), so it runs from a fresh checkout. The env is the one the
collection makes (the any-episode env, magic grasp, the low-poly Fetch). Before the rigid magic
hold (commit 617143d: gravity off and no finger contact while held), the held object crept the
forearm roll 0.014 rad / 100 steps; since, both rows read the same (results/cpu/probes-handover/README.md).
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

from workbench.scenes.experts import ANY_EPISODE_ENV_ID
from workbench.scenes.experts.base import GRIPPER_CLOSE, GRIPPER_OPEN, compose_action, wrapped_error
from workbench.scenes.fast_render import LOWPOLY_UID
from workbench.scenes.home_env import ARM_TUCKED


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--layout", type=int, default=3)
    a = ap.parse_args()
    env = gym.make(
        ANY_EPISODE_ENV_ID, obs_mode="state_dict", grasp_mode="magic", depth_resolution=64, robot_uids=LOWPOLY_UID
    )
    for ep in ("place", "nav_to_pick"):
        env.reset(seed=a.seed, options={"layout_seed": a.layout, "episode": ep})
        u = env.unwrapped
        gripper = GRIPPER_CLOSE if u.is_holding() else GRIPPER_OPEN
        print(ep, "holding", u.is_holding())
        for t in range(a.steps + 1):
            if t % 100 == 0:
                print(
                    f"  step {t:3d}  joint error from the tuck (rad) "
                    f"{np.round(wrapped_error(ARM_TUCKED, u.arm_qpos()), 3).tolist()}"
                )
            env.step(compose_action(0, 0, np.zeros(7), gripper))
    env.close()


if __name__ == "__main__":
    main()
