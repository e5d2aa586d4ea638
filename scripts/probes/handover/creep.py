"""The tucked arm under zero arm deltas for 300 steps, holding the object (a place start) and
empty-handed (a nav_to_pick start): the joint errors from the tuck every 100 steps.

    .venv/bin/python results/cpu/probes-handover/creep.py

Before the rigid magic hold (commit 617143d: gravity off and no finger contact while held), the held
object crept the forearm roll 0.014 rad / 100 steps; since, both rows read the same.
"""
import numpy as np

from workbench.data.collect import _make
from workbench.scenes.experts.base import GRIPPER_CLOSE, GRIPPER_OPEN, compose_action, wrapped_error
from workbench.scenes.home_env import ARM_TUCKED

cfg = dict(grasp_mode="magic", depth_resolution=64, noise=False, perturb=0.0, seed=0, step_limit=600)
env, _ = _make("state_dict", cfg)
for ep in ("place", "nav_to_pick"):
    env.reset(seed=5, options={"layout_seed": 3, "episode": ep})
    u = env.unwrapped
    gripper = GRIPPER_CLOSE if u.is_holding() else GRIPPER_OPEN
    print(ep, "holding", u.is_holding())
    for t in range(301):
        if t % 100 == 0:
            print(f"  step {t:3d}  joint error from the tuck (rad) {np.round(wrapped_error(ARM_TUCKED, u.arm_qpos()), 3).tolist()}")
        env.step(compose_action(0, 0, np.zeros(7), gripper))
env.close()
