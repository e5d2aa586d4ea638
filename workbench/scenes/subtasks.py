"""The six sub-task envs (one per behaviour mode), the success check every mode shares, and the
env that samples any of them.

Sub-task envs (``workbench/Sub<Mode>-v0``) each starts from its own start distribution and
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
Two things the chain hands over to the place lay outside its starts: a learned pick leaves the
object a few centimetres from the finger centre (the starts snap it there), and the longest task
leaves the drawer open (the place starts shut it). The reset options ``hold_offset_std`` (the
nav_to_place and place starts, and Nav-Place) and ``open_drawer_share`` (the place starts) widen
the starts to cover both (``workbench.scenes.home_env.HOLD_OFFSET_OPTION``); they are absent unless
a collection asks for them (``workbench collect --hold-offset-std --open-drawer-share``).

:func:`mode_success` is the one definition of "this mode is done": a sub-task env ends its
episode on it, and the oracle-BC plan hands over to the next skill on it. Its reference
(:class:`ModeStart`: the support height of a pick, the stand pose of nav_to_pick, the placements
before a place) is fixed when the mode starts.

``workbench/AnyEpisode-v0`` (:class:`AnyEpisodeEnv`) takes the episode kind as a reset option
``{"episode": <mode or task>}`` and samples exactly what ``workbench/Sub<Mode>-v0`` (or the task
env) samples for the same seeds, so a dataset that mixes all six modes names one env and is
still replayable by ManiSkill's replay tool (one env per trajectory file).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from mani_skill.utils.registration import register_env

from workbench.presets import MODE_MAX_STEPS
from workbench.scenes.home_env import ARM_TUCKED, PLACE_TOLERANCE_XY, wrap_angle
from workbench.scenes.layout import DRAWER_TRAVEL
from workbench.scenes.tasks import (
    ARM_TOL,
    LIFT,
    MAX_STEPS,
    NAV_TOL_XY,
    NAV_TOL_YAW,
    OPEN_MIN,
    NavOpenPickNavPlaceEnv,
    NavPickNavPlaceEnv,
    NavPlaceEnv,
    RearrangeEnv,
    noisy,
)
from workbench.vocabulary import MODES


# ---------------------------------------------------------------------------------- mode checks
@dataclass(frozen=True)
class ModeStart:
    """What a mode's success is measured against, fixed when the mode starts."""

    mode: str
    support_height: float = 0.0
    """pick, pick_from_drawer: height of the surface the object is lifted from."""
    stand_pose: np.ndarray | None = None
    """nav_to_pick: the pick stand pose when the mode began."""
    targets_goal: int = 1
    """place: the placement count at which the mode is done (one more than at its start; a
    sub-task place env with chained targets needs all of them, as its task reward does)."""


def mode_start(env: RearrangeEnv, mode: str) -> ModeStart:
    """The reference of ``mode`` in the env's current state (a sub-task env's start, or an oracle
    plan handing over to the mode in a full-task env)."""
    if mode not in MODES:
        raise ValueError(f"unknown behaviour mode {mode!r}; expected one of {MODES}")
    support, stand = 0.0, None
    if mode == "pick":
        p = env.object_world()
        rec = env.receptacle_under(p)
        support = rec.height if rec is not None else float(p[2]) - env.object_spec.rest_height
    elif mode == "pick_from_drawer":
        support = env.layout.cabinet.tray_height
    elif mode == "nav_to_pick":
        stand = env.pick_stand_pose()
    return ModeStart(mode, support_height=float(support), stand_pose=stand, targets_goal=env.targets_done + 1)


def mode_success(env: RearrangeEnv, start: ModeStart) -> bool:
    """Whether the mode begun at ``start`` is done (the table in the module docstring)."""
    m = start.mode
    if m == "nav_to_pick":
        return env.base_near(start.stand_pose)
    if m in ("pick", "pick_from_drawer"):
        lifted = env.object_world()[2] > start.support_height + env.object_spec.rest_height + LIFT
        return bool(env.is_holding() and lifted and env.arm_near(ARM_TUCKED))
    if m == "open_drawer":
        return bool(env.drawer_opening() >= OPEN_MIN and not env.holding_handle() and env.arm_near(ARM_TUCKED))
    if m == "nav_to_place":
        return bool(env.base_near(env.place_stand_pose()) and env.is_holding())
    if m == "place":
        return env.targets_done >= start.targets_goal
    raise ValueError(f"unknown behaviour mode {m!r}; expected one of {MODES}")


# ---------------------------------------------------------------------------------- sub-task envs
class SubTaskEnv(RearrangeEnv):
    mode: str = ""
    # twice the experts' collection limit (600): a learned skill may be slower than its expert
    # (learned open_drawer episodes were cut off at 600 mid-pull or mid-tuck: docs/findings.md,
    # "The sub-task step limit of 1,200"), and the sub-task eval asks whether the skill succeeds.
    # The full tasks keep the paper's 5000 for the whole chain.
    MAX_STEPS = MODE_MAX_STEPS
    start: ModeStart  # set by each env's _sample_episode
    # (each _sample_episode names its mode as a literal: AnyEpisodeEnv runs them on itself)

    def _subtask_success(self, info):
        return mode_success(self, self.start)

    def failure_reason(self, ever_grasped: bool) -> str:
        """Why the sub-task's success check does not hold now (for eval records)."""
        raise NotImplementedError

    def _nav_reason(self, goal: np.ndarray) -> str:
        b = self.base_pose()
        return (
            f"base {np.linalg.norm(b[:2] - goal[:2]):.2f} m / {abs(wrap_angle(b[2] - goal[2])):.2f} rad "
            f"from the stand pose (tolerance {NAV_TOL_XY} m / {NAV_TOL_YAW} rad)"
        )

    def _pick_reason(self, ever_grasped: bool, support_height: float) -> str:
        if not self.is_holding():
            gap = np.linalg.norm(self.finger_center() - self.object_world())
            return (
                "object dropped after a grasp" if ever_grasped else "object never grasped"
            ) + f" (hand {gap:.2f} m from it)"
        lift = self.object_world()[2] - (support_height + self.object_spec.rest_height)
        if lift <= LIFT:
            return f"held, lifted {lift:.3f} m < {LIFT} m"
        return "held and lifted, " + self._tuck_reason()

    def _tuck_reason(self) -> str:
        return f"arm not tucked (max joint error {self.arm_error(ARM_TUCKED):.2f} rad > {ARM_TOL})"


@register_env("workbench/SubNavToPick-v0", max_episode_steps=SubTaskEnv.MAX_STEPS)
class SubNavToPickEnv(SubTaskEnv):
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
        self.start = mode_start(self, "nav_to_pick")

    def failure_reason(self, ever_grasped):
        return self._nav_reason(self.start.stand_pose)


@register_env("workbench/SubPick-v0", max_episode_steps=SubTaskEnv.MAX_STEPS)
class SubPickEnv(SubTaskEnv):
    mode = "pick"

    def _sample_episode(self, rng, options):
        src, dst = self._two_receptacles(rng)
        self.set_drawer(0.0)
        p = self.object_on_receptacle(rng, src)
        self.set_object_pose(p, float(rng.uniform(-np.pi, np.pi)))
        self.set_robot(noisy(self.layout.receptacles[src].stand_pose(p[:2]), rng), ARM_TUCKED)
        self.set_target(dst, rng)
        # the receptacle it was put on (receptacle_under could pick a neighbour's overlapping footprint)
        self.start = ModeStart("pick", support_height=self.layout.receptacles[src].height)

    def failure_reason(self, ever_grasped):
        return self._pick_reason(ever_grasped, self.start.support_height)


@register_env("workbench/SubOpenDrawer-v0", max_episode_steps=SubTaskEnv.MAX_STEPS)
class SubOpenDrawerEnv(SubTaskEnv):
    mode = "open_drawer"

    def _sample_episode(self, rng, options):
        dst = int(rng.integers(len(self.layout.receptacles)))
        self.set_drawer(0.0)
        self.set_object_pose(self.object_in_drawer(rng), self.layout.cabinet.yaw)
        self.set_robot(noisy(self.layout.cabinet.open_stand_pose(), rng), ARM_TUCKED)
        self.set_target(dst, rng)
        self.start = mode_start(self, "open_drawer")

    def failure_reason(self, ever_grasped):
        if self.drawer_opening() < OPEN_MIN:
            how = "handle held" if self.holding_handle() else "handle not held"
            return f"drawer open {self.drawer_opening():.2f} m < {OPEN_MIN} m ({how})"
        if self.holding_handle():
            return "drawer open, handle still held"
        return "drawer open, " + self._tuck_reason()


@register_env("workbench/SubPickFromDrawer-v0", max_episode_steps=SubTaskEnv.MAX_STEPS)
class SubPickFromDrawerEnv(SubTaskEnv):
    mode = "pick_from_drawer"

    def _sample_episode(self, rng, options):
        dst = int(rng.integers(len(self.layout.receptacles)))
        cab = self.layout.cabinet
        opening = float(rng.uniform(OPEN_MIN, DRAWER_TRAVEL))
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
        self.start = mode_start(self, "pick_from_drawer")

    def failure_reason(self, ever_grasped):
        return self._pick_reason(ever_grasped, self.start.support_height)


@register_env("workbench/SubNavToPlace-v0", max_episode_steps=SubTaskEnv.MAX_STEPS)
class SubNavToPlaceEnv(SubTaskEnv):
    mode = "nav_to_place"

    def _sample_episode(self, rng, options):
        NavPlaceEnv._sample_episode(self, rng, options)  # the Nav-Place task's start: anywhere, holding
        self.start = mode_start(self, "nav_to_place")

    def failure_reason(self, ever_grasped):
        if not self.is_holding():
            return "object dropped on the way"
        return self._nav_reason(self.place_stand_pose())


@register_env("workbench/SubPlace-v0", max_episode_steps=SubTaskEnv.MAX_STEPS)
class SubPlaceEnv(SubTaskEnv):
    mode = "place"

    def _sample_episode(self, rng, options):
        _, dst = self._two_receptacles(rng)
        self.start_drawer(options, (OPEN_MIN, DRAWER_TRAVEL))  # shut unless OPEN_DRAWER_OPTION
        self.set_target(dst, rng)
        self.set_robot(noisy(self.place_stand_pose(), rng), ARM_TUCKED)
        self.start_holding(options)
        self.start = ModeStart("place", targets_goal=self.num_targets)

    def failure_reason(self, ever_grasped):
        if self.is_holding():
            return "still holding the object (not released)"
        gap = np.linalg.norm(self.object_world()[:2] - self._target_xyz[:2])
        return f"object released {gap:.2f} m from the target (tolerance {PLACE_TOLERANCE_XY} m)"


# ---------------------------------------------------------------------------------- any episode
ANY_EPISODE_ENV_ID = "workbench/AnyEpisode-v0"
#: reset option key that selects the episode kind (a behaviour mode or a task name)
EPISODE_OPTION = "episode"
_KIND_CLASSES = {
    "nav_to_pick": SubNavToPickEnv,
    "pick": SubPickEnv,
    "open_drawer": SubOpenDrawerEnv,
    "pick_from_drawer": SubPickFromDrawerEnv,
    "nav_to_place": SubNavToPlaceEnv,
    "place": SubPlaceEnv,
    "nav-place": NavPlaceEnv,
    "nav-pick-nav-place": NavPickNavPlaceEnv,
    "nav-open-pick-nav-place": NavOpenPickNavPlaceEnv,
}


@register_env(ANY_EPISODE_ENV_ID, max_episode_steps=MAX_STEPS)
class AnyEpisodeEnv(RearrangeEnv):
    """Any sub-task or task start distribution, chosen per reset by ``options["episode"]``
    (it persists until changed); ``info["success"]`` is that kind's success check."""

    kind = "nav-pick-nav-place"

    def _sample_episode(self, rng, options):
        kind = options.get(EPISODE_OPTION, self.kind)
        if kind not in _KIND_CLASSES:
            raise ValueError(f"reset option {EPISODE_OPTION!r}={kind!r}; expected one of {list(_KIND_CLASSES)}")
        self.kind = kind
        _KIND_CLASSES[kind]._sample_episode(self, rng, options)

    def _subtask_success(self, info):
        return _KIND_CLASSES[self.kind]._subtask_success(self, info)


__all__ = [
    "ANY_EPISODE_ENV_ID",
    "AnyEpisodeEnv",
    "EPISODE_OPTION",
    "ModeStart",
    "SubTaskEnv",
    "mode_start",
    "mode_success",
]
