"""Manipulation experts: the phase-list expert, the phase builders they share, pick and place.

The drawer experts (open the drawer, pick from the open drawer) are in :mod:`.drawer`; the phases
themselves in :mod:`.phases`.

Each is a short sequence of phases run one after another (a phase starts when the previous one
finished, so it reads the state it actually finds):

* the approach phase turns and drives at once (the base cannot move sideways) to put the object
  in the arm's comfortable reach (0.5-0.6 m ahead; top-down grasps reach 0.45-0.70 m), each a
  P-control of what is left to turn / to drive, while the arm unfolds;
* arm phases solve IK once at their start (damped least squares, :mod:`.ik`) and then run a
  joint-space P-controller ``clip((q_goal - q) / 0.1, -1, 1)`` to the solution;
* gripper phases hold the arm and set the gripper for a few steps.

Grasp geometry: the finger centre (what the magic grasp measures) is the ``gripper_link``
origin; the fingertip pads reach ``FINGERTIP_OFFSET`` further along the gripper's x axis, so
grasps put the origin ``GRASP_BACKOFF`` short of the object centre along the approach axis
(good for physical grasps, well inside ``MAGIC_GRASP_DIST`` for magic ones). Top-down grasps are
tried first; where IK cannot reach (low drawer trays) the approach pitches up in steps.

Arm transit: every expert leaves the tuck through TUCK_VIA to the raised pre-pose PRE_TUCK
(during the approach: fixed joint targets, which do not move with the base) and every pick/open expert
ends back in ``ARM_TUCKED`` (the next mode's start pose): it lifts straight up, swings the raised
arm to PRE_TUCK, then folds through TUCK_VIA. The direct PRE_TUCK -> ARM_TUCKED line jams the
fingers (and a held object) on the torso lift link; see TUCK_VIA.
"""

from __future__ import annotations

import numpy as np

from workbench.action_spec import wrap_angle
from workbench.scenes.experts.base import GRIPPER_CLOSE, GRIPPER_OPEN, ExpertBase, compose_action
from workbench.scenes.experts.ik import ArmIK, forward_rotation
from workbench.scenes.experts.phases import (
    GRASP_BACKOFF,
    LIFT_HEIGHT,
    PITCHES,
    PRE_TUCK,
    PREGRASP,
    REACH,
    TUCK_VIA,
    Approach,
    ArmTo,
    Gripper,
    HoldBase,
    Phase,
    full_qpos,
    planning_phase,
    solve_ik,
)
from workbench.scenes.home_env import ARM_TUCKED


class ManipulationExpert(ExpertBase):
    """Runs its phase list; ``done`` after the last phase, ``failed`` if a phase cannot start
    (no IK solution) or runs past its step budget."""

    def __init__(self, **kw):
        super().__init__(**kw)
        self.ik: ArmIK | None = None
        self._ik_robot = None

    def build_phases(self, env) -> list[Phase]:
        raise NotImplementedError

    def reset(self, env, seed: int | None = None) -> None:
        super().reset(env, seed)
        robot = env.unwrapped.agent.robot
        if self.ik is None or self._ik_robot is not robot:  # a reconfigured scene makes a new robot
            self.ik = ArmIK(robot)
            self._ik_robot = robot
        self.gripper = GRIPPER_CLOSE if env.unwrapped.is_holding() or env.unwrapped.holding_handle() else GRIPPER_OPEN
        self.last_solution = None
        self.phases = self.build_phases(env)
        self.index = -1
        self.phase_log: list[str] = []
        self._advance(env)

    def _advance(self, env) -> None:
        self.index += 1
        while self.index < len(self.phases):
            st = self.phases[self.index]
            st.steps = 0
            if not st.start(env, self):
                self._failed = True
                self.phase_log.append(f"{st.name}: cannot start")
                return
            return
        self._done = True

    def act(self, env) -> np.ndarray:
        self.steps += 1
        hold = np.zeros(7)
        if self._done or self._failed or self.index >= len(self.phases):
            return compose_action(0.0, 0.0, hold, self.gripper)
        st = self.phases[self.index]
        st.steps += 1
        out, finished = st.step(env, self)
        if "gripper" in out:
            self.gripper = out["gripper"]
        arm = out.get("arm", hold)
        action = compose_action(out.get("v", 0.0), out.get("omega", 0.0), arm, self.gripper)
        action = self.noisy(
            action,
            base_moving=out.get("base_moving", False),
            arm_moving=out.get("arm_moving", False),
            hold_channels=out.get("hold_channels", ()),
        )
        if finished:
            self._advance(env)
        elif st.steps >= st.max_steps:
            self._failed = True
            self.phase_log.append(f"{st.name}: over {st.max_steps} steps")
        return action


# ---------------------------------------------------------------------------------- shared phase builders
def face(point_fn):
    def yaw(env):
        b = env.unwrapped.base_pose()
        p = point_fn(env)
        return np.arctan2(p[1] - b[1], p[0] - b[0])

    return yaw


def approach_distance(point_fn, reach: float, max_move: float):
    def dist(env):
        b = env.unwrapped.base_pose()
        d = float(np.linalg.norm(point_fn(env)[:2] - b[:2]))
        return float(np.clip(d - reach, -max_move, max_move))

    return dist


def grasp_rotations(env, point: np.ndarray, closing_yaws=None) -> list[np.ndarray]:
    """Approach rotations toward ``point`` from the base: top-down (fingers along each closing
    yaw candidate) first, then pitched approaches along the base-to-point heading."""
    b = env.unwrapped.base_pose()
    heading = float(np.arctan2(point[1] - b[1], point[0] - b[0]))
    rots = []
    for pitch in PITCHES:
        rots.append(forward_rotation(heading, pitch))
        if closing_yaws is not None and pitch == PITCHES[0]:
            rots = [top_down(y) for y in closing_yaws] + rots
    return rots


def top_down(closing_yaw: float) -> np.ndarray:
    from workbench.scenes.experts.ik import top_down_rotation

    return top_down_rotation(closing_yaw)


def box_closing_yaws(env) -> list[float]:
    """Finger closing directions along the object's faces (boxes) nearest to the robot's
    sideways axis, so the wrist turns least."""
    u = env.unwrapped
    q = u.obj.pose.q[0].cpu().numpy()
    obj_yaw = 2 * np.arctan2(q[3], q[0])
    side = u.base_pose()[2] + np.pi / 2
    if u.object_spec.kind == "cylinder":
        return [side]
    cands = [obj_yaw + k * np.pi / 2 for k in range(4)]
    cands.sort(key=lambda y: abs(wrap_angle(2 * (y - side)) / 2))  # gripper is symmetric under pi
    return [side + wrap_angle(2 * (cands[0] - side)) / 2, side + wrap_angle(2 * (cands[1] - side)) / 2]


def along_approach(offset: float):
    """Target fn: the grasp point moved ``offset`` along the chosen approach axis (negative = back)."""

    def fn(env, ex):
        rot = ex.grasp_rotation
        return ex.grasp_point + rot[:, 0] * offset, [rot]

    return fn


def offset_pre(target_fn, axis_fn=None):
    """Target fn: ``target_fn``'s pre-pose moved by the episode's offset across the approach axis
    (:meth:`ExpertBase.pre_pose_offset`; the gripper x axis, or ``axis_fn(ex)``), where IK reaches
    it; else the pre-pose itself (an offset must never cost a demo)."""

    def fn(env, ex):
        position, rotations = target_fn(env, ex)
        axis = ex.grasp_rotation[:, 0] if axis_fn is None else axis_fn(ex)
        off = ex.pre_pose_offset(axis)
        if not off.any():
            return position, rotations
        moved = position + off
        for rot in rotations:
            if solve_ik(ex, env, moved, rot, ex.last_solution) is not None:
                return moved, rotations
        return position, rotations

    return fn


ABOVE_DRAWER = 0.15  # m above the pregrasp point: clear of the drawer walls during the arm transit


def above_pregrasp(height: float):
    """Target fn: ``height`` above the pregrasp point, in the grasp orientation if reachable."""

    def fn(env, ex):
        rot = ex.grasp_rotation
        return ex.grasp_point - rot[:, 0] * PREGRASP + np.array([0, 0, height]), [rot, None]

    return fn


def lift_phase(height: float):
    def fn(env, ex):
        return ex.grasp_point + np.array([0, 0, height]), [ex.grasp_rotation]

    return fn


def with_wrist_roll(q: np.ndarray, roll: float) -> np.ndarray:
    out = np.array(q, float)
    out[6] = roll
    return out


def tuck_phases(wrist_roll: float = 0.0) -> list[Phase]:
    """From a raised arm into ARM_TUCKED along the collision-free waypoints (see TUCK_VIA).
    The swing to PRE_TUCK is kept even after the drawer handle, where the wrist is flexed the
    other way (~3.3 rad of wrist travel, hence the larger step budget): going from the handle
    straight to TUCK_VIA jammed the hand on the open drawer
    (docs/findings.md, "The open-drawer expert's pull and tuck"). ``wrist_roll``: the
    wrist roll the two waypoints are passed with (see OPEN_DRAWER_TUCK_ROLL); the last leg rolls
    it back to the tuck's."""
    return [
        ArmTo("swing aside", joints=with_wrist_roll(PRE_TUCK, wrist_roll), max_speed=1.0, tol=0.1, max_steps=170),
        ArmTo("fold", joints=with_wrist_roll(TUCK_VIA, wrist_roll), max_speed=1.0, tol=0.1),
        ArmTo("tuck", joints=ARM_TUCKED, max_speed=1.0, tol=0.03),
    ]


def untuck_phases() -> list[Phase]:
    """Out of ARM_TUCKED to the raised pre-pose PRE_TUCK: the tuck path reversed."""
    return [
        ArmTo("unfold", joints=TUCK_VIA, max_speed=1.0, tol=0.1),
        ArmTo("pre-pose", joints=PRE_TUCK, max_speed=1.0, tol=0.1),
    ]


def retreat_and_tuck(lift: float = LIFT_HEIGHT) -> list[Phase]:
    return [ArmTo("lift", target_fn=lift_phase(lift), max_speed=0.5, tol=0.03, cartesian=True), *tuck_phases()]


def reachable(ex, env, pre, grasp, rot, q_full=None, strict: float | None = None) -> bool:
    """IK reaches ``pre`` and then ``grasp`` (from the pre solution); ``strict``: the grasp's
    position error must also be below this (m), a margin for the later waypoint solves."""
    a = solve_ik(ex, env, pre, rot, q_full=q_full)
    if a is None:
        return False
    b = solve_ik(ex, env, grasp, rot, a.arm_qpos, q_full=q_full)
    return b is not None and (strict is None or b.position_error < strict)


class GraspPlanner(Phase):
    """Choose the grasp: the approach rotation IK can reach and the grasp point."""

    def __init__(self, name, point_fn, backoff=GRASP_BACKOFF, closing=True):
        super().__init__(name, max_steps=2)
        self.point_fn, self.backoff, self.closing = point_fn, backoff, closing

    def start(self, env, ex):
        obj = self.point_fn(env)
        yaws = box_closing_yaws(env) if self.closing else None
        for rot in grasp_rotations(env, obj, yaws):
            grasp = obj - rot[:, 0] * self.backoff
            pre = grasp - rot[:, 0] * PREGRASP
            if reachable(ex, env, pre, grasp, rot):
                ex.grasp_rotation, ex.grasp_point = rot, grasp
                return True
        return False

    def step(self, env, ex):
        return dict(), True


# ---------------------------------------------------------------------------------- the experts


class PickExpert(ManipulationExpert):
    """Pick the object from a receptacle top: face it, set the distance, grasp, lift, tuck."""

    mode = "pick"
    reach = REACH

    def object_point(self, env):
        return env.unwrapped.object_world()

    def build_phases(self, env):
        obj = self.object_point
        return [
            Approach(
                "approach",
                yaw_fn=face(obj),
                distance_fn=approach_distance(obj, self.reach, 0.12),
                arm_phases=untuck_phases(),
            ),
            GraspPlanner("plan grasp", obj),
            ArmTo("pregrasp", target_fn=offset_pre(along_approach(-PREGRASP)), max_speed=1.0, tol=0.02),
            ArmTo("descend", target_fn=along_approach(0.0), max_speed=0.4, tol=0.01, settle=2, cartesian=True),
            Gripper("close", command=GRIPPER_CLOSE, hold=6),
            *retreat_and_tuck(),
        ]


class PlaceExpert(ManipulationExpert):
    """Place the held object at the target: face it, set the distance, carry the object above
    the target, lower it, release, lift the hand, tuck."""

    mode = "place"
    reach = REACH
    drop = 0.012  # release with the object this far above its resting height

    def build_phases(self, env):
        tgt = lambda env: env.unwrapped.target_world()  # noqa: E731

        def plan(env, ex):
            u = env.unwrapped
            t = full_qpos(env)
            g = ex.ik.ee_pose(t)
            # the held object's offset in the gripper frame (rigid for magic grasps)
            offset = g[:3, :3].T @ (u.object_world() - g[:3, 3])
            target = u.target_world() + np.array([0, 0, self.drop])
            side = u.base_pose()[2] + np.pi / 2
            b = u.base_pose()
            heading = float(np.arctan2(target[1] - b[1], target[0] - b[0]))
            cands = [top_down(side), top_down(side + np.pi)] + [forward_rotation(heading, p) for p in PITCHES[1:]]
            for rot in cands:
                place = target - rot @ offset
                pre = place + np.array([0, 0, 0.10])
                if reachable(ex, env, pre, place, rot):
                    ex.grasp_rotation, ex.grasp_point = rot, place
                    return True
            return False

        planner = planning_phase("plan place", plan)

        return [
            Approach(
                "approach",
                yaw_fn=face(tgt),
                distance_fn=approach_distance(tgt, self.reach, 0.12),
                arm_phases=untuck_phases(),
            ),
            planner,
            # lowered straight down: the offset lies in the horizontal plane
            HoldBase(
                "above target",
                inner=ArmTo(
                    "above target",
                    max_speed=0.6,
                    tol=0.02,
                    target_fn=offset_pre(lift_phase(0.10), lambda ex: np.array([0.0, 0.0, 1.0])),
                ),
                yaw_fn=face(tgt),
                distance_fn=approach_distance(tgt, self.reach, 0.12),
                perturbed=True,
            ),
            ArmTo("lower", target_fn=lift_phase(0.0), max_speed=0.4, tol=0.01, settle=2, cartesian=True),
            Gripper("release", command=GRIPPER_OPEN, hold=8),
            *retreat_and_tuck(lift=0.12),
        ]
