"""The three rearrangement tasks and the six sub-task envs (one per behaviour mode).

Tasks (sparse reward, success after ``num_targets`` placements):

* ``workbench/NavPlace-v0``: starts holding the object anywhere in the house.
* ``workbench/NavPickNavPlace-v0``: the object rests on a receptacle.
* ``workbench/NavOpenPickNavPlace-v0``: the object lies in the closed drawer.

Sub-task envs (``workbench/Sub<Mode>-v0``): each starts from its own start distribution and
succeeds on its own check; their reward is still the sparse *task* reward (1 when the object
rests at the target), which is what the critic learns from. How each start distribution covers
the end states of the mode before it (the overlap that lets the critic stitch demos):

==================  ========================================  ===========================================
mode                start distribution                        success (= the next mode's start)
==================  ========================================  ===========================================
nav_to_pick         any free pose, arm tucked, object on a    base within NAV_TOL of the pick stand pose
                    receptacle or (1/3) in the closed drawer  (drawer: the open-drawer stand pose)
pick                pick stand pose + START_NOISE, tucked     held, lifted LIFT above the surface, arm
                                                              within ARM_TOL of ARM_TUCKED
open_drawer         open-drawer stand pose + START_NOISE,     drawer open >= OPEN_MIN, handle released,
                    drawer closed, object inside              arm within ARM_TOL of ARM_TUCKED
pick_from_drawer    facing the open drawer (0.28-0.35 m) from held, lifted LIFT above the tray, arm
                    the stand pose up to 0.35 m further back  within ARM_TOL of ARM_TUCKED
nav_to_place        any free pose, holding, arm tucked        base within NAV_TOL of the target's stand pose
place               target stand pose + START_NOISE, holding  object resting at the target, released
==================  ========================================  ===========================================

START_NOISE (+-0.08 m, +-0.12 rad) is wider than NAV_TOL (0.05 m, 0.08 rad), and "any free pose"
covers wherever the previous mode ended, so every end state lies inside the next start set.
"""
from __future__ import annotations

import numpy as np
from mani_skill.utils.registration import register_env

from workbench.scenes.home_env import ARM_TUCKED, PLACE_TOLERANCE_XY, HomeEnv, wrap_angle
from workbench.scenes.layout import DRAWER_STANDOFF
from workbench.vocabulary import MODES, TASKS

NAV_TOL_XY = 0.05
NAV_TOL_YAW = 0.08
START_NOISE_XY = 0.08
START_NOISE_YAW = 0.12
LIFT = 0.05
ARM_TOL = 0.25
OPEN_MIN = 0.28
MAX_STEPS = 5000  # the paper's full-task episode limit (control steps)

BEHAVIOR_MODES = MODES  # (the name the scene side has always used)
TASK_ENV_IDS = dict(zip(TASKS, ("workbench/NavPlace-v0", "workbench/NavPickNavPlace-v0",
                                 "workbench/NavOpenPickNavPlace-v0")))
SUBTASK_ENV_IDS = dict(zip(MODES, ("workbench/SubNavToPick-v0", "workbench/SubPick-v0", "workbench/SubOpenDrawer-v0",
                                    "workbench/SubPickFromDrawer-v0", "workbench/SubNavToPlace-v0",
                                    "workbench/SubPlace-v0")))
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


def noisy(pose: np.ndarray, rng: np.random.Generator, xy: float = START_NOISE_XY, yaw: float = START_NOISE_YAW) -> np.ndarray:
    return np.array([pose[0] + rng.uniform(-xy, xy), pose[1] + rng.uniform(-xy, xy), wrap_angle(pose[2] + rng.uniform(-yaw, yaw))])


class _Rearrange(HomeEnv):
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
        in the base frame. A path is planned when its goal appears or moves (>2 cm / 0.05 rad);
        the pick goal is frozen while the object is held (it moves with the hand)."""
        import torch

        from workbench.obs_spec import NAV_LOOKAHEAD_M
        from workbench.scenes.paths import lookahead_on_path, plan_path

        base = self.base_pose()
        c, s_ = np.cos(base[2]), np.sin(base[2])
        to_base = lambda xy: np.array([c * (xy[0] - base[0]) + s_ * (xy[1] - base[1]),  # noqa: E731
                                       -s_ * (xy[0] - base[0]) + c * (xy[1] - base[1])])
        out = {}
        for which in ("pick", "place"):
            cached = self._paths.get(which)
            if which == "pick":
                goal = cached[0] if cached is not None and self.is_holding() else self.pick_stand_pose()
            else:
                goal = self.place_stand_pose()
            if cached is None or np.abs(cached[0][:2] - goal[:2]).max() > 0.02 or \
                    abs(wrap_angle(cached[0][2] - goal[2])) > 0.05:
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

    def held_lifted_and_tucked(self, info, support_height: float) -> bool:
        """The end state of every pick mode: held, LIFT above its support, arm back in the tuck."""
        lifted = self.object_world()[2] > support_height + self.object_spec.rest_height + LIFT
        return bool(info["is_grasped"][0]) and lifted and self.arm_near(ARM_TUCKED)


# ---------------------------------------------------------------------------------- tasks
@register_env("workbench/NavPlace-v0", max_episode_steps=MAX_STEPS)
class NavPlaceEnv(_Rearrange):
    def _sample_episode(self, rng, options):
        _, dst = self._two_receptacles(rng)
        self.set_drawer(0.0)
        self.set_robot(self._free_pose(rng), ARM_TUCKED)
        self.set_target(dst, rng)
        self.hold_object()


@register_env("workbench/NavPickNavPlace-v0", max_episode_steps=MAX_STEPS)
class NavPickNavPlaceEnv(_Rearrange):
    def _sample_episode(self, rng, options):
        src, dst = self._two_receptacles(rng)
        self.set_drawer(0.0)
        self.set_object_pose(self.object_on_receptacle(rng, src), float(rng.uniform(-np.pi, np.pi)))
        self.set_robot(self._free_pose(rng), ARM_TUCKED)
        self.set_target(dst, rng)


@register_env("workbench/NavOpenPickNavPlace-v0", max_episode_steps=MAX_STEPS)
class NavOpenPickNavPlaceEnv(_Rearrange):
    def _sample_episode(self, rng, options):
        dst = int(rng.integers(len(self.layout.receptacles)))
        self.set_drawer(0.0)
        self.set_object_pose(self.object_in_drawer(rng), float(rng.uniform(-0.3, 0.3)) + self.layout.cabinet.yaw)
        self.set_robot(self._free_pose(rng), ARM_TUCKED)
        self.set_target(dst, rng)


# ---------------------------------------------------------------------------------- sub-task envs
class _SubTask(_Rearrange):
    mode: str = ""
    # twice the experts' collection limit (600): a learned skill may be slower than its expert
    # (the perturbed open_drawer demos take 490-570 steps; a learned open_drawer that succeeded
    # took 495-586, and 7 of 20 were cut off at 600 mid-pull or mid-tuck), and the sub-task eval
    # asks whether the skill succeeds. The full tasks keep the paper's 5000 for the whole chain.
    MAX_STEPS = 1200

    def failure_reason(self, ever_grasped: bool) -> str:
        """Why the sub-task's success check does not hold now (for eval records)."""
        raise NotImplementedError

    def _nav_reason(self, goal: np.ndarray) -> str:
        b = self.base_pose()
        return (f"base {np.linalg.norm(b[:2] - goal[:2]):.2f} m / {abs(wrap_angle(b[2] - goal[2])):.2f} rad "
                f"from the stand pose (tolerance {NAV_TOL_XY} m / {NAV_TOL_YAW} rad)")

    def _pick_reason(self, ever_grasped: bool, support_height: float) -> str:
        if not self.is_holding():
            gap = np.linalg.norm(self.finger_center() - self.object_world())
            return ("object dropped after a grasp" if ever_grasped else "object never grasped") + \
                f" (hand {gap:.2f} m from it)"
        lift = self.object_world()[2] - (support_height + self.object_spec.rest_height)
        if lift <= LIFT:
            return f"held, lifted {lift:.3f} m < {LIFT} m"
        return "held and lifted, " + self._tuck_reason()

    def _tuck_reason(self) -> str:
        return f"arm not tucked (max joint error {self.arm_error(ARM_TUCKED):.2f} rad > {ARM_TOL})"


@register_env("workbench/SubNavToPick-v0", max_episode_steps=_SubTask.MAX_STEPS)
class SubNavToPickEnv(_SubTask):
    mode = "nav_to_pick"

    def _sample_episode(self, rng, options):
        src, dst = self._two_receptacles(rng)
        in_drawer = rng.random() < 1 / 3
        self.set_drawer(0.0)
        if in_drawer:
            self.set_object_pose(self.object_in_drawer(rng), self.layout.cabinet.yaw)
        else:
            self.set_object_pose(self.object_on_receptacle(rng, src), float(rng.uniform(-np.pi, np.pi)))
        self.set_robot(self._free_pose(rng), ARM_TUCKED)
        self.set_target(dst, rng)
        self.goal_pose = self.pick_stand_pose()

    def _subtask_success(self, info):
        return self.base_near(self.goal_pose)

    def failure_reason(self, ever_grasped):
        return self._nav_reason(self.goal_pose)


@register_env("workbench/SubPick-v0", max_episode_steps=_SubTask.MAX_STEPS)
class SubPickEnv(_SubTask):
    mode = "pick"

    def _sample_episode(self, rng, options):
        src, dst = self._two_receptacles(rng)
        self.set_drawer(0.0)
        p = self.object_on_receptacle(rng, src)
        self.set_object_pose(p, float(rng.uniform(-np.pi, np.pi)))
        self.support_height = self.layout.receptacles[src].height
        self.set_robot(noisy(self.layout.receptacles[src].stand_pose(p[:2]), rng), ARM_TUCKED)
        self.set_target(dst, rng)

    def _subtask_success(self, info):
        return self.held_lifted_and_tucked(info, self.support_height)

    def failure_reason(self, ever_grasped):
        return self._pick_reason(ever_grasped, self.support_height)


@register_env("workbench/SubOpenDrawer-v0", max_episode_steps=_SubTask.MAX_STEPS)
class SubOpenDrawerEnv(_SubTask):
    mode = "open_drawer"

    def _sample_episode(self, rng, options):
        dst = int(rng.integers(len(self.layout.receptacles)))
        self.set_drawer(0.0)
        self.set_object_pose(self.object_in_drawer(rng), self.layout.cabinet.yaw)
        self.set_robot(noisy(self.layout.cabinet.open_stand_pose(), rng), ARM_TUCKED)
        self.set_target(dst, rng)

    def _subtask_success(self, info):
        return self.drawer_opening() >= OPEN_MIN and not self.holding_handle() and self.arm_near(ARM_TUCKED)

    def failure_reason(self, ever_grasped):
        if self.drawer_opening() < OPEN_MIN:
            how = "handle held" if self.holding_handle() else "handle not held"
            return f"drawer open {self.drawer_opening():.2f} m < {OPEN_MIN} m ({how})"
        if self.holding_handle():
            return "drawer open, handle still held"
        return "drawer open, " + self._tuck_reason()


@register_env("workbench/SubPickFromDrawer-v0", max_episode_steps=_SubTask.MAX_STEPS)
class SubPickFromDrawerEnv(_SubTask):
    mode = "pick_from_drawer"

    def _sample_episode(self, rng, options):
        dst = int(rng.integers(len(self.layout.receptacles)))
        cab = self.layout.cabinet
        opening = float(rng.uniform(OPEN_MIN, 0.35))
        self.set_drawer(0.0)
        p = self.object_in_drawer(rng)
        p[:2] += cab.front * opening  # rides in the tray as the drawer opens
        self.set_drawer(opening)
        self.set_object_pose(p, cab.yaw + float(rng.uniform(-0.3, 0.3)))
        stand = cab.open_stand_pose()
        back = rng.uniform(-0.05, 0.35)
        stand[:2] = stand[:2] + cab.front * back
        self.set_robot(noisy(stand, rng), ARM_TUCKED)
        self.set_target(dst, rng)

    def _subtask_success(self, info):
        return self.held_lifted_and_tucked(info, self.layout.cabinet.tray_height)

    def failure_reason(self, ever_grasped):
        return self._pick_reason(ever_grasped, self.layout.cabinet.tray_height)


@register_env("workbench/SubNavToPlace-v0", max_episode_steps=_SubTask.MAX_STEPS)
class SubNavToPlaceEnv(_SubTask):
    mode = "nav_to_place"

    def _sample_episode(self, rng, options):
        _, dst = self._two_receptacles(rng)
        self.set_drawer(0.0)
        self.set_robot(self._free_pose(rng), ARM_TUCKED)
        self.set_target(dst, rng)
        self.hold_object()

    def _subtask_success(self, info):
        return self.base_near(self.place_stand_pose()) and bool(info["is_grasped"][0])

    def failure_reason(self, ever_grasped):
        if not self.is_holding():
            return "object dropped on the way"
        return self._nav_reason(self.place_stand_pose())


@register_env("workbench/SubPlace-v0", max_episode_steps=_SubTask.MAX_STEPS)
class SubPlaceEnv(_SubTask):
    mode = "place"

    def _sample_episode(self, rng, options):
        _, dst = self._two_receptacles(rng)
        self.set_drawer(0.0)
        self.set_target(dst, rng)
        self.set_robot(noisy(self.place_stand_pose(), rng), ARM_TUCKED)
        self.hold_object()

    def _subtask_success(self, info):
        return bool(info["task_success"][0])

    def failure_reason(self, ever_grasped):
        if self.is_holding():
            return "still holding the object (not released)"
        gap = np.linalg.norm(self.object_world()[:2] - self._target_xyz[:2])
        return f"object released {gap:.2f} m from the target (tolerance {PLACE_TOLERANCE_XY} m)"


__all__ = ["BEHAVIOR_MODES", "TASK_ENV_IDS", "SUBTASK_ENV_IDS", "TASK_MODES", "env_id_for", "DRAWER_STANDOFF"]
