"""The drawer experts: open the cabinet drawer by its handle, and pick the object from the open drawer.

Both square the base up to the cabinet's axis (:func:`drawer_axis_yaw`) before the arm closes
on the handle or the object; they are built from the phases of :mod:`.phases` and the builders
of :mod:`.manipulation`.
"""

from __future__ import annotations

import numpy as np

from workbench.action_spec import wrap_angle
from workbench.scenes.experts.base import GRIPPER_CLOSE, GRIPPER_OPEN
from workbench.scenes.experts.ik import forward_rotation
from workbench.scenes.experts.manipulation import (
    ABOVE_DRAWER,
    GraspPlanner,
    ManipulationExpert,
    PickExpert,
    above_pregrasp,
    along_approach,
    approach_distance,
    offset_pre,
    reachable,
    retreat_and_tuck,
    tuck_phases,
    untuck_phases,
)
from workbench.scenes.experts.phases import (
    PREGRASP,
    Approach,
    ArmTo,
    BackOut,
    Gripper,
    HoldBase,
    full_qpos,
    planning_phase,
)


def drawer_axis_yaw(env) -> float:
    """The base yaw that faces the cabinet square on (its front's outward normal, reversed): what
    both drawer experts turn the base to in front of the cabinet."""
    return float(wrap_angle(env.unwrapped.layout.cabinet.yaw + np.pi))


class PickFromDrawerExpert(PickExpert):
    """Pick the object from the open drawer: square up to the cabinet's axis and drive up to it
    (the start may be 0.35 m back), grasp from above (pitched where the tray is low), lift clear of
    the drawer, tuck.

    Squared up to the axis, not facing the object, because open_drawer starts in front of the same
    cabinet and squares up to the axis: where the base faced the object here, a six-mode policy ran
    this mode's approach in front of the shut drawer, its hand closing nearer the object behind
    the drawer front than the handle (evidence: docs/findings.md, "The drawer experts square up
    to the cabinet axis")."""

    mode = "pick_from_drawer"

    def build_phases(self, env):
        obj = self.object_point
        axis_yaw = drawer_axis_yaw(env)
        return [
            Approach(
                "approach",
                yaw_fn=lambda env: axis_yaw,
                distance_fn=approach_distance(obj, self.reach, 0.45),
                arm_phases=untuck_phases(),
            ),
            GraspPlanner("plan grasp", obj),
            # the joint line from PRE_TUCK straight to the pregrasp sweeps the fingers through the
            # drawer's walls and pushes it shut (contacts drawer/r_gripper_finger_link, 0.28 ->
            # 0.13 m); arrive high above the pregrasp first, then go down on a straight line
            ArmTo("above drawer", target_fn=above_pregrasp(ABOVE_DRAWER), max_speed=1.0, tol=0.03),
            ArmTo("pregrasp", target_fn=offset_pre(along_approach(-PREGRASP)), max_speed=0.6, tol=0.02, cartesian=True),
            ArmTo("descend", target_fn=along_approach(0.0), max_speed=0.4, tol=0.01, settle=2, cartesian=True),
            Gripper("close", command=GRIPPER_CLOSE, hold=6),
            *retreat_and_tuck(lift=0.22),
        ]


HANDLE_REACH = 0.65  # handle this far ahead of the base centre when grasping it (handles >= 0.5 m);
#: 0.70 left the arm fully stretched and short of some handles
#: (docs/findings.md, "The open-drawer expert's pull and tuck")


def handle_reach(height: float) -> float:
    """How far ahead of the base centre to grasp a handle at ``height`` (world z): lower handles
    need the base closer (a 0.41 m handle 0.70 m ahead is 1.6 cm out of the arm's reach)."""
    return float(np.clip(HANDLE_REACH - 0.8 * (0.5 - height), 0.6, HANDLE_REACH))


# pull until the drawer is this far open (OPEN_MIN = 0.28, travel 0.35): the learned policy lets go
# a few cm before the demos do, so the demos pull to 1 cm short of the stop, which made the early
# releases rarer (evidence: docs/findings.md, "The open-drawer expert's pull and tuck")
PULL_OPENING = 0.34
#: The wrist roll the open-drawer tuck passes its waypoints with. Without it the tuck that ends
#: open_drawer and the unfold that starts pick_from_drawer run the same joint path in front of
#: the same open drawer in opposite directions, and a policy reading positions cannot tell them
#: apart: learned open-drawer episodes released the handle, then drove in and reached into the
#: drawer like pick_from_drawer, pushing it back shut
#: (evidence: docs/findings.md, "The open-drawer expert's pull and tuck").
#: Rolled by a quarter turn the two paths differ in one joint until the arm is within the tuck
#: tolerance, where open_drawer has succeeded.
OPEN_DRAWER_TUCK_ROLL = np.pi / 2


class OpenDrawerExpert(ManipulationExpert):
    """Open the drawer: square up to the cabinet axis (so backing up pulls straight), set the
    distance, grasp the vertical bar handle with a horizontal (or pitched) gripper, back the
    base out until the drawer is open, release, back the hand off, tuck."""

    mode = "open_drawer"

    def build_phases(self, env):
        axis_yaw = drawer_axis_yaw(env)

        def handle(env):
            return env.unwrapped.handle_world()

        chosen = {}

        axis = np.array([np.cos(axis_yaw), np.sin(axis_yaw)])

        def ahead_of_base(env):  # the handle's distance ahead along the axis the base squares up to
            return float((handle(env)[:2] - env.unwrapped.base_pose()[:2]) @ axis)

        def choose_reach(env, ex):
            """The stand-off (handle distance ahead of the base) at which IK reaches the handle
            with margin, tested on the base squared up and shifted there before it moves (the arm's reach for a
            horizontal grasp depends on the handle height: a fixed 0.70 m or 0.65 m each left
            some handles ~1.5 cm out of reach)."""
            u = env.unwrapped
            h, b = handle(env), u.base_pose()
            ahead = ahead_of_base(env)
            for reach in (handle_reach(h[2]), 0.70, 0.66, 0.62, 0.58):
                q = full_qpos(env)  # the base where the approach leaves it: squared up, moved along the axis
                q[u._base_idx.numpy()] = [*(b[:2] + axis * float(np.clip(ahead - reach, -0.2, 0.2))), axis_yaw]
                for pitch in (0.0, 0.35, 0.7, 0.9):
                    rot = forward_rotation(axis_yaw, pitch)
                    grasp = h - rot[:, 0] * 0.01
                    if reachable(ex, env, grasp - rot[:, 0] * PREGRASP, grasp, rot, q_full=q, strict=0.004):
                        chosen["reach"], chosen["pitch"] = reach, pitch
                        return True
            chosen["reach"], chosen["pitch"] = handle_reach(h[2]), 0.0
            return True  # nothing reaches with margin: try the default; the grasp plan decides

        def dist(env):
            return float(np.clip(ahead_of_base(env) - chosen["reach"], -0.2, 0.2))

        def plan(env, ex):
            h = handle(env)
            # the pitch the stand-off was chosen for first: a pitch that passes here only
            # barely (the arm's start differs from the chooser's) can fail the later waypoints
            pitches = [chosen["pitch"]] + [p for p in (0.0, 0.35, 0.7, 0.9) if p != chosen["pitch"]]
            for strict in (0.004, None):
                for pitch in pitches:
                    rot = forward_rotation(axis_yaw, pitch)
                    grasp = h - rot[:, 0] * 0.01
                    pre = grasp - rot[:, 0] * PREGRASP
                    if reachable(ex, env, pre, grasp, rot, strict=strict):
                        ex.grasp_rotation, ex.grasp_point = rot, grasp
                        return True
            return False

        chooser = planning_phase("choose stand-off", choose_reach)

        planner = planning_phase("plan handle grasp", plan)

        def released_point(env, ex):  # back the hand off the handle along the approach axis
            rot = ex.grasp_rotation
            p = env.unwrapped.finger_center() - rot[:, 0] * 0.10
            return p, [rot]

        def raise_point(env, ex):
            rot = ex.grasp_rotation
            p = env.unwrapped.finger_center() + np.array([0, 0, 0.12])
            return p, [rot, None]

        return [
            chooser,
            Approach(
                "square up, set distance",
                yaw_fn=lambda env: axis_yaw,
                distance_fn=dist,
                arm_phases=untuck_phases(),
                yaw_tol=0.006,
            ),
            planner,
            # the handle grasp flexes the wrist the other way (~3.3 rad of wrist travel, ~110 steps)
            HoldBase(
                "pregrasp",
                inner=ArmTo(
                    "pregrasp", target_fn=offset_pre(along_approach(-PREGRASP)), max_speed=1.0, tol=0.02, max_steps=170
                ),
                yaw_fn=lambda env: axis_yaw,
                perturbed=True,
            ),
            ArmTo("reach handle", target_fn=along_approach(0.0), max_speed=0.4, tol=0.01, settle=2, cartesian=True),
            Gripper("close", command=GRIPPER_CLOSE, hold=6),
            BackOut("pull", until_fn=lambda env: env.unwrapped.drawer_opening() >= PULL_OPENING, max_steps=200),
            Gripper("release", command=GRIPPER_OPEN, hold=5),
            ArmTo("back off", target_fn=released_point, max_speed=0.4, tol=0.03, cartesian=True),
            # after a low handle the lifted pose can lie on another IK branch (wrist flex ~1.9 rad
            # away, measured): room for that swing, not the 120 steps of a short lift
            ArmTo("raise", target_fn=raise_point, max_speed=0.8, tol=0.05, cartesian=True, max_steps=240),
            *tuck_phases(wrist_roll=OPEN_DRAWER_TUCK_ROLL),
        ]
