"""The three rearrangement tasks, their shared base env and the mode tolerances.

Tasks (sparse reward, success after ``num_targets`` placements):

* ``workbench/NavPlace-v0``: starts holding the object anywhere in the house.
* ``workbench/NavPickNavPlace-v0``: the object rests on a receptacle.
* ``workbench/NavOpenPickNavPlace-v0``: the object lies in the closed drawer.

The six sub-task envs, one per behaviour mode, and the success check of every mode are in
:mod:`workbench.scenes.subtasks`; the mode tolerances (``NAV_TOL``, ``LIFT``, ``OPEN_MIN``, ...) are
here because the tasks' start states and the experts share them.
"""

from __future__ import annotations

import numpy as np
from mani_skill.utils.registration import register_env

from workbench.presets import PAPER_STEP_LIMIT
from workbench.scenes.home_env import ARM_TUCKED, HomeEnv, wrap_angle
from workbench.scenes.layout import DRAWER_STANDOFF
from workbench.vocabulary import MODES, TASKS

NAV_TOL_XY = 0.05
NAV_TOL_YAW = 0.08
START_NOISE_XY = 0.08
START_NOISE_YAW = 0.12
LIFT = 0.05
ARM_TOL = 0.25
OPEN_MIN = 0.28
MAX_STEPS = PAPER_STEP_LIMIT  # the paper's full-task episode limit (control steps)

BEHAVIOR_MODES = MODES  # (the name the scene side has always used)
TASK_ENV_IDS = dict(
    zip(TASKS, ("workbench/NavPlace-v0", "workbench/NavPickNavPlace-v0", "workbench/NavOpenPickNavPlace-v0"))
)
SUBTASK_ENV_IDS = dict(
    zip(
        MODES,
        (
            "workbench/SubNavToPick-v0",
            "workbench/SubPick-v0",
            "workbench/SubOpenDrawer-v0",
            "workbench/SubPickFromDrawer-v0",
            "workbench/SubNavToPlace-v0",
            "workbench/SubPlace-v0",
        ),
    )
)
#: Behaviour modes each task needs (the paper's task-specific repertoire, table 3).
TASK_MODES = {
    "nav-place": ("nav_to_place", "place"),
    "nav-pick-nav-place": ("nav_to_pick", "pick", "nav_to_place", "place"),
    "nav-open-pick-nav-place": ("nav_to_pick", "open_drawer", "pick_from_drawer", "nav_to_place", "place"),
}


def env_id_for(name: str) -> str:
    """Env id of a task name (``nav-place`` ...) or behaviour mode (``pick`` ...); one-line error otherwise."""
    if name in TASK_ENV_IDS:
        return TASK_ENV_IDS[name]
    if name in SUBTASK_ENV_IDS:
        return SUBTASK_ENV_IDS[name]
    if name in TASK_ENV_IDS.values() or name in SUBTASK_ENV_IDS.values():
        return name
    raise ValueError(f"unknown task {name!r}; expected one of {sorted(TASK_ENV_IDS) + sorted(SUBTASK_ENV_IDS)}")


#: What an inactive path reads (the pick path while the object is held, the place path while it
#: is not): the goal at the base with no yaw to turn, nothing left to go; what an arrival reads,
#: so a path switching off at its goal (the grasp, the release) does not jump.
INACTIVE_PATH_GOAL = np.array([0.0, 0.0, 0.0, 1.0])
INACTIVE_PATH_WAYPOINT = np.zeros(3)


def noisy(
    pose: np.ndarray, rng: np.random.Generator, xy: float = START_NOISE_XY, yaw: float = START_NOISE_YAW
) -> np.ndarray:
    return np.array(
        [pose[0] + rng.uniform(-xy, xy), pose[1] + rng.uniform(-xy, xy), wrap_angle(pose[2] + rng.uniform(-yaw, yaw))]
    )


class RearrangeEnv(HomeEnv):
    """Shared start-state pieces of tasks and sub-task envs, and the path observation."""

    def _initialize_episode(self, env_idx, options):
        self._paths: dict[str, tuple[np.ndarray, np.ndarray]] = {}  # "pick"/"place" -> (goal pose, path)
        super()._initialize_episode(env_idx, options)

    def get_obs(self, info=None, unflattened=False):
        obs = super().get_obs(info, unflattened)
        if obs:
            obs.update(self.path_observation())
        return obs

    def path_observation(self) -> dict:
        """``pick_goal``, ``pick_waypoint``, ``place_goal``, ``place_waypoint`` (workbench.obs_spec)
        in the base frame. The pick path is read while the object is not held, the place path
        while it is; the other one reads "arrived" (goal at the base, nothing left to go,
        :data:`INACTIVE_PATH_GOAL`) and its cache is dropped, so a path is planned from where the
        robot stands when it becomes active, and re-planned when its goal moves (>2 cm / 0.05 rad).

        Why not keep the inactive path: a path read long after it was planned encodes where the
        episode began, not where the robot is. The pick path planned at the start of a
        nav_to_place demo, left behind as the robot drove off, read 8.9 m to go at that demo's
        end, where a place demo (whose path is planned at its first frame) read 4.3; the policy
        keyed the mode on that: at the end of a learned nav-place drive, at the stand pose, its
        16 candidates moved the arm 0.017 a step; with the place start's ``pick_waypoint``
        swapped in (every other key kept) 0.219, a place chunk."""
        import torch

        from workbench.obs_spec import NAV_LOOKAHEAD_M
        from workbench.scenes.paths import lookahead_on_path, plan_path

        base = self.base_pose()
        c, s_ = np.cos(base[2]), np.sin(base[2])

        def to_base(xy):
            return np.array(
                [c * (xy[0] - base[0]) + s_ * (xy[1] - base[1]), -s_ * (xy[0] - base[0]) + c * (xy[1] - base[1])]
            )

        holding = self.is_holding()
        out = {}
        for which in ("pick", "place"):
            if (which == "place") != holding:
                self._paths.pop(which, None)
                out[f"{which}_goal"], out[f"{which}_waypoint"] = INACTIVE_PATH_GOAL, INACTIVE_PATH_WAYPOINT
                continue
            cached = self._paths.get(which)
            goal = self.pick_stand_pose() if which == "pick" else self.place_stand_pose()
            if (
                cached is None
                or np.abs(cached[0][:2] - goal[:2]).max() > 0.02
                or abs(wrap_angle(cached[0][2] - goal[2])) > 0.05
            ):
                try:
                    path = plan_path(self.layout, base[:2], goal[:2])
                except RuntimeError:  # unreachable goal: the straight line is all there is to say
                    path = np.stack([base[:2], goal[:2]])
                self._paths[which] = cached = (np.asarray(goal, float), path)
            point, remaining = lookahead_on_path(cached[1], base[:2], NAV_LOOKAHEAD_M)
            dyaw = wrap_angle(goal[2] - base[2])
            out[f"{which}_goal"] = np.concatenate([to_base(goal[:2]), [np.sin(dyaw), np.cos(dyaw)]])
            out[f"{which}_waypoint"] = np.concatenate([to_base(point), [remaining]])
        return {k: torch.as_tensor(v, dtype=torch.float32)[None] for k, v in out.items()}

    def _two_receptacles(self, rng):
        n = len(self.layout.receptacles)
        src = int(rng.integers(n))
        dst = int(rng.choice([i for i in range(n) if i != src]))
        return src, dst

    def _free_pose(self, rng):
        return self.layout.sample_free_pose(rng)

    def pick_stand_pose(self) -> np.ndarray:
        """Where to stand to pick the object: in front of its receptacle, or of the drawer."""
        p = self.object_world()
        rec = self.receptacle_under(p)
        if rec is None:
            return self.layout.cabinet.open_stand_pose()
        return rec.stand_pose(p[:2])

    def place_stand_pose(self) -> np.ndarray:
        return self.current_target_receptacle().stand_pose(self._target_xyz[:2])

    def receptacle_under(self, p: np.ndarray):
        for rec in self.layout.receptacles:
            local = np.array([(p[:2] - rec.center_xy) @ rec.front, (p[:2] - rec.center_xy) @ rec.side])
            if abs(local[0]) <= rec.depth / 2 and abs(local[1]) <= rec.length / 2:
                return rec
        return None

    def base_near(self, goal: np.ndarray) -> bool:
        b = self.base_pose()
        return bool(np.linalg.norm(b[:2] - goal[:2]) < NAV_TOL_XY and abs(wrap_angle(b[2] - goal[2])) < NAV_TOL_YAW)

    def arm_error(self, q: np.ndarray) -> float:
        """Largest wrapped joint distance (rad) of the arm from the pose ``q``."""
        return float(np.max(np.abs(wrap_angle(self.arm_qpos() - q))))

    def arm_near(self, q: np.ndarray) -> bool:
        return self.arm_error(q) < ARM_TOL


# ---------------------------------------------------------------------------------- tasks
@register_env("workbench/NavPlace-v0", max_episode_steps=MAX_STEPS)
class NavPlaceEnv(RearrangeEnv):
    def _sample_episode(self, rng, options):
        _, dst = self._two_receptacles(rng)
        self.set_drawer(0.0)
        self.set_robot(self._free_pose(rng), ARM_TUCKED)
        self.set_target(dst, rng)
        self.start_holding(options)  # at the finger centre unless HOLD_OFFSET_OPTION


@register_env("workbench/NavPickNavPlace-v0", max_episode_steps=MAX_STEPS)
class NavPickNavPlaceEnv(RearrangeEnv):
    def _sample_episode(self, rng, options):
        src, dst = self._two_receptacles(rng)
        self.set_drawer(0.0)
        self.set_object_pose(self.object_on_receptacle(rng, src), float(rng.uniform(-np.pi, np.pi)))
        self.set_robot(self._free_pose(rng), ARM_TUCKED)
        self.set_target(dst, rng)


@register_env("workbench/NavOpenPickNavPlace-v0", max_episode_steps=MAX_STEPS)
class NavOpenPickNavPlaceEnv(RearrangeEnv):
    def _sample_episode(self, rng, options):
        dst = int(rng.integers(len(self.layout.receptacles)))
        self.set_drawer(0.0)
        self.set_object_pose(self.object_in_drawer(rng), float(rng.uniform(-0.3, 0.3)) + self.layout.cabinet.yaw)
        self.set_robot(self._free_pose(rng), ARM_TUCKED)
        self.set_target(dst, rng)


__all__ = [
    "BEHAVIOR_MODES",
    "DRAWER_STANDOFF",
    "RearrangeEnv",
    "SUBTASK_ENV_IDS",
    "TASK_ENV_IDS",
    "TASK_MODES",
    "env_id_for",
    "noisy",
]
