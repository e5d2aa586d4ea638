"""Navigation expert: A* on the layout's inflated occupancy grid, pure pursuit, final turn in place.

The arm stays tucked (the P-controller keeps pulling it to ``ARM_TUCKED``) and the gripper keeps
its state: closed while carrying (opening would release a magic grasp), open otherwise.

Planning: :func:`workbench.scenes.paths.plan_path` (A* on the inflated grid, keeping to the
middle of doorways), once at reset.

Following: pure pursuit on the path with a look-ahead point, turning in place first when the
heading error is large; within ``goal_radius`` of the goal the base stops and turns in place to
the goal yaw. ``done`` once the pose is within ``xy_tol`` / ``yaw_tol`` (tighter than the
sub-task env's NAV_TOL, so noise never tips a finished demo out of success).
"""

from __future__ import annotations

import numpy as np

from workbench.action_spec import wrap_angle
from workbench.scenes.experts.base import (
    GRIPPER_CLOSE,
    GRIPPER_OPEN,
    ExpertBase,
    arm_error,
    compose_action,
    hold_tucked,
)
from workbench.scenes.home_env import ARM_TUCKED
from workbench.scenes.paths import lookahead_on_path, plan_path  # noqa: F401  (plan_path: re-exported)

ARM_SETTLED = 0.01  # rad: the largest joint error from the tuck a finished drive may leave


class NavigationExpert(ExpertBase):
    """Drive the base to a goal pose (x, y, yaw). ``goal`` is read at reset from
    ``env.pick_stand_pose()`` (mode ``nav_to_pick``) or ``env.place_stand_pose()``
    (``nav_to_place``), or given explicitly."""

    def __init__(
        self,
        mode: str = "nav_to_pick",
        goal: np.ndarray | None = None,
        max_speed: float = 0.6,
        max_turn: float = 1.6,
        lookahead: float = 0.3,
        goal_radius: float = 0.02,
        xy_tol: float = 0.03,
        yaw_tol: float = 0.03,
        **kw,
    ):
        super().__init__(**kw)
        if mode not in ("nav_to_pick", "nav_to_place"):
            raise ValueError(f"navigation mode must be nav_to_pick or nav_to_place, got {mode!r}")
        self.mode = mode
        self.fixed_goal = goal
        self.max_speed, self.max_turn, self.lookahead = max_speed, max_turn, lookahead
        self.goal_radius, self.xy_tol, self.yaw_tol = goal_radius, xy_tol, yaw_tol
        self.path = np.zeros((0, 2))
        self.goal = np.zeros(3)

    def reset(self, env, seed: int | None = None) -> None:
        super().reset(env, seed)
        u = env.unwrapped
        if self.fixed_goal is not None:
            self.goal = np.asarray(self.fixed_goal, float)
        else:
            self.goal = u.pick_stand_pose() if self.mode == "nav_to_pick" else u.place_stand_pose()
        base = u.base_pose()
        try:
            self.path = plan_path(u.layout, base[:2], self.goal[:2])
        except RuntimeError:
            self.path = np.zeros((0, 2))
            self._failed = True
        self._progress = 0
        self._final_turn = False

    def _lookahead_point(self, xy: np.ndarray) -> tuple[np.ndarray, float]:
        """Look-ahead point on the remaining path and the remaining path length."""
        d = np.linalg.norm(self.path[self._progress :] - xy, axis=1)
        self._progress += int(np.argmin(d[:20]))  # only move forward along the path
        return lookahead_on_path(self.path[self._progress :], xy, self.lookahead, nearest=False)

    def act(self, env) -> np.ndarray:
        u = env.unwrapped
        self.steps += 1
        base = u.base_pose()
        q = u.arm_qpos()
        gripper = GRIPPER_CLOSE if u.is_holding() else GRIPPER_OPEN
        arm = hold_tucked(q)
        if self._failed:
            return compose_action(0.0, 0.0, arm, gripper)
        to_goal = self.goal[:2] - base[:2]
        dist = float(np.linalg.norm(to_goal))
        v = omega = 0.0
        if dist < self.goal_radius or (self._final_turn and dist < self.xy_tol):
            self._final_turn = True
            err = wrap_angle(self.goal[2] - base[2])
            omega = float(np.clip(3.0 * err, -self.max_turn, self.max_turn))
            if abs(err) < self.yaw_tol:
                omega = 0.0
                qvel = u.agent.robot.get_qvel()[0, :3].cpu().numpy()
                # the arm back in the tuck too: a late arm burst (carry_arm_scale) must not end the demo
                if np.abs(qvel).max() < 0.05 and arm_error(env, ARM_TUCKED) < ARM_SETTLED:
                    self._done = True
        else:
            self._final_turn = False
            target, remaining = self._lookahead_point(base[:2])
            if remaining < self.lookahead:
                target = self.goal[:2]
            heading = np.arctan2(target[1] - base[1], target[0] - base[0])
            err = wrap_angle(heading - base[2])
            vmax = self.max_speed * self.speed
            # slow down to a stop at the goal: v ~ sqrt(2 a d), a ~ 0.6 m/s^2, and near it P-control
            v_stop = min(np.sqrt(2 * 0.6 * max(remaining - 0.01, 0.0)), 2.0 * remaining)
            if abs(err) > 0.7:
                v = 0.0  # turn in place first
            else:
                v = min(vmax, v_stop) * np.cos(err) ** 2
            omega = float(np.clip(2.5 * err, -self.max_turn, self.max_turn))
        action = compose_action(v, omega, arm, gripper)
        moving = not self._final_turn and v > 0.05
        # turning in place (the final turn, or before driving on): perturb the turn only, which the
        # turn corrects (a push off the stand position would not be, and the demo would fail)
        return self.noisy(action, base_moving=moving, arm_moving=False, turning=not moving, hold_arm=True)
