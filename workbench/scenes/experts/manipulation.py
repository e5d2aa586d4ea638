"""Manipulation experts: pick from a receptacle, open the drawer, pick from the open drawer, place.

Each is a short sequence of stages run one after another (a stage starts when the previous one
finished, so it reads the state it actually finds):

* the approach stage turns and drives at once (the base cannot move sideways) to put the object
  in the arm's comfortable reach (0.5-0.6 m ahead; top-down grasps reach 0.45-0.70 m), each a
  P-control of what is left to turn / to drive, while the arm unfolds;
* arm stages solve IK once at their start (damped least squares, :mod:`.ik`) and then run a
  joint-space P-controller ``clip((q_goal - q) / 0.1, -1, 1)`` to the solution;
* gripper stages hold the arm and set the gripper for a few steps.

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

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from workbench.action_spec import wrap_angle
from workbench.scenes.experts.base import (ARM_SCALE, GRIPPER_CLOSE, GRIPPER_OPEN, ExpertBase, compose_action,
                                            wrapped_error)
from workbench.scenes.experts.ik import ArmIK, forward_rotation
from workbench.scenes.home_env import ARM_TUCKED

GRASP_BACKOFF = 0.015  # origin this far short of the object centre along the approach axis
CART_STEP = 0.03  # m between IK waypoints on straight gripper moves
PREGRASP = 0.12  # m: approach from this far back along the approach axis
LIFT_HEIGHT = 0.15  # m above the grasp point before retracting
REACH = 0.56  # m ahead of the base centre where the object should be for grasping
#: approach pitches tried in order: straight down first, flatter where the arm cannot reach
PITCHES = (np.pi / 2, 1.25, 1.0, 0.75, 0.5)
#: IK seeds / null-space rest postures: reaching forward and down, and reaching straight ahead
REACH_DOWN = np.array([0.0, 0.35, 0.0, 1.1, 0.0, 0.12, 0.0])
REACH_AHEAD = np.array([0.0, 0.2, 0.0, 0.6, 0.0, -0.8, 0.0])
ROLL = np.array([False, False, True, False, True, False, True])


def solve_ik(ex, env, position, rotation, seed_q=None, q_full=None):
    """Best IK solution over a few seeds: converged, least roll and least joint motion.
    ``q_full``: the robot's full joint vector to solve from (default: the current one; a shifted
    base lets a planner test a stand-off before driving there)."""
    q_full = _full_qpos(env) if q_full is None else q_full
    current = q_full[ex.ik.arm_index].copy()
    seeds = [s for s in (seed_q, current, REACH_DOWN, REACH_AHEAD) if s is not None]
    best, best_cost = None, np.inf
    for s in seeds:
        q = q_full.copy()
        q[ex.ik.arm_index] = s
        rest = np.where(ROLL, 0.0, s)
        res = ex.ik.solve(q, position, rotation, rest=rest)
        if not res.converged:
            continue
        motion = wrapped_error(res.arm_qpos, current)
        cost = float(np.sum(motion ** 2) + 2.0 * np.sum(res.arm_qpos[ROLL] ** 2))
        if cost < best_cost:
            best, best_cost = res, cost
        if seed_q is not None and s is seed_q:
            break  # continuing from the previous solution keeps the motion smooth
    return best


#: arm raised and swung to the tucked side, the waypoint between any lifted pose and the tuck
PRE_TUCK = np.array([1.32, -0.4, -0.2, 1.72, 0.0, 1.66, 0.0])
#: Collision-free transit into / out of Fetch's tight tuck (found by sweeping joint-space lines
#: with and without a held object, teleporting the arm and reading PhysX contacts): the
#: straight line PRE_TUCK -> ARM_TUCKED lowers the shoulder with the wrist folded and drives the
#: fingers (and a held object) into the torso lift link near shoulder_lift ~0.25; passing through
#: TUCK_VIA (wrist half unfolded, shoulder half lowered) keeps the hand clear of the torso.
TUCK_VIA = np.array([1.32, 0.6, -0.2, 1.72, 0.0, 0.6, 0.0])


def _full_qpos(env) -> np.ndarray:
    return env.unwrapped.agent.robot.get_qpos()[0].cpu().numpy().astype(np.float64)


def _base_to_world(env, p_base: np.ndarray) -> np.ndarray:
    """A point given in the base's heading frame (x ahead, y left) with a world height."""
    x, y, yaw = env.unwrapped.base_pose()
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([x + c * p_base[0] - s * p_base[1], y + s * p_base[0] + c * p_base[1], p_base[2]])


@dataclass
class Stage:
    """One step of a manipulation script. ``start`` runs when the stage begins; ``step``
    returns (action in physical units, finished)."""

    name: str
    max_steps: int = 120
    steps: int = 0

    def start(self, env, ex: "ManipulationExpert") -> bool:
        return True  # False: the expert fails (e.g. IK found no solution)

    def step(self, env, ex: "ManipulationExpert"):
        raise NotImplementedError


@dataclass
class Approach(Stage):
    """Turn to ``yaw_fn(env)`` and drive ``distance_fn(env)`` metres along that heading at the
    same time, while the arm runs ``arm_stages`` (the untuck, whose joint targets do not depend
    on where the base stands).

    Why one stage and not turn, drive, turn again: every base label is then a P-control of an
    error the policy observes (the yaw still to turn, the distance still to drive), and the arm's
    labels do not wait for the base. With the stages in sequence the label switched from a turn
    to a drive when the yaw error crossed the turn's tolerance (6-10 mrad): the learned policy
    drove where the demo turned (0.1 action units of v where the label was 0, measured on the
    demos' own states) and carried 0.1-0.16 rad of yaw error into the handle grasp. Measured with
    the same policy preset (results/skills, fifth run): open_drawer 11 -> 15 and pick_from_drawer
    16 -> 20 of 20 held-out starts, 95 -> 108 of 120 over the six modes (unseen layouts 97 -> 110).
    ``yaw_fn`` is re-read every step (facing a point changes as the base moves toward it)."""

    yaw_fn: Callable = None
    distance_fn: Callable = None
    arm_stages: list = field(default_factory=list)
    yaw_tol: float = 0.01
    dist_tol: float = 0.004
    max_speed: float = 0.3
    max_steps: int = 300

    def start(self, env, ex):
        if any(getattr(st, "joints", None) is None for st in self.arm_stages):
            raise ValueError(f"{self.name}: arm stages must move to fixed joints (an IK target moves with the base)")
        b = env.unwrapped.base_pose()
        yaw = float(self.yaw_fn(env))
        self.goal = b[:2] + float(self.distance_fn(env)) * np.array([np.cos(yaw), np.sin(yaw)])
        self._arm = list(self.arm_stages)
        self._start_arm(env, ex)
        return True

    def _start_arm(self, env, ex) -> None:
        if self._arm:
            self._arm[0].steps = 0
            self._arm[0].start(env, ex)  # a fixed-joints target always starts

    def step(self, env, ex):
        b = env.unwrapped.base_pose()
        err = wrap_angle(float(self.yaw_fn(env)) - b[2])
        rem = float((self.goal - b[:2]) @ np.array([np.cos(b[2]), np.sin(b[2])]))
        base_done = abs(err) < self.yaw_tol and abs(rem) < self.dist_tol
        out = dict(v=0.0, omega=0.0, base_moving=not base_done)
        if not base_done:
            out["v"] = float(np.clip(2.0 * rem, -self.max_speed * ex.speed, self.max_speed * ex.speed))
            out["omega"] = float(np.clip(3.0 * err, -1.2 * ex.speed, 1.2 * ex.speed))
        if self._arm:
            arm_stage = self._arm[0]
            arm_stage.steps += 1
            arm_out, finished = arm_stage.step(env, ex)
            out.update(arm=arm_out["arm"], arm_moving=arm_out["arm_moving"])  # ArmTo always returns both
            if finished:
                self._arm.pop(0)
                self._start_arm(env, ex)
        return out, base_done and not self._arm


@dataclass
class BackOut(Stage):
    """Drive backwards at ``speed`` until ``until_fn(env)`` holds (pulling the drawer)."""

    until_fn: Callable = None
    speed: float = 0.12
    gripper: float = GRIPPER_CLOSE

    def step(self, env, ex):
        if self.until_fn(env):
            return dict(v=0.0, gripper=self.gripper), True
        return dict(v=-self.speed, gripper=self.gripper), False


@dataclass
class Gripper(Stage):
    """Hold the arm still and command the gripper for ``hold`` steps."""

    command: float = GRIPPER_CLOSE
    hold: int = 6

    def start(self, env, ex):
        ex.gripper = self.command
        return True

    def step(self, env, ex):
        return dict(), self.steps >= self.hold


@dataclass
class ArmTo(Stage):
    """Move the arm to the IK solution for the gripper pose from ``target_fn(env, ex)`` ->
    (position, [rotation candidates]); or to fixed joints ``joints``."""

    target_fn: Callable = None
    joints: np.ndarray | None = None
    tol: float = 0.015
    max_speed: float = 0.6
    settle: int = 0
    cartesian: bool = False  # follow a straight gripper line (IK every CART_STEP) instead of a joint line
    _goal: np.ndarray = field(default=None, repr=False)
    _integral: np.ndarray = field(default=None, repr=False)
    _waypoints: list = field(default_factory=list, repr=False)

    def start(self, env, ex):
        if self.joints is not None:
            self._goal = np.asarray(self.joints, float)
            return True
        position, rotations = self.target_fn(env, ex)
        self._waypoints = []
        if self.cartesian:
            q = _full_qpos(env)
            if ex.last_solution is not None:
                q[ex.ik.arm_index] = ex.last_solution
            start = ex.ik.ee_pose(q)[:3, 3]
            n = max(1, int(np.ceil(np.linalg.norm(position - start) / CART_STEP)))
            points = [start + (position - start) * k / n for k in range(1, n + 1)]
        else:
            points = [position]
        first_seed = ex.last_solution
        for i, p in enumerate(points):
            best = None
            for rot in rotations:
                # the previous waypoint's solution first (smooth); the line's start solution
                # next: the planner checked the end from there, and a chain of waypoint
                # solutions can drift onto an IK branch that cannot reach it (low handles)
                for seed in (ex.last_solution, first_seed):
                    best = solve_ik(ex, env, p, rot, seed)
                    if best is not None:
                        break
                if best is not None:
                    break
            if best is None:
                if i < len(points) - 1:
                    continue  # an intermediate waypoint may be skipped, the end may not
                return False
            ex.last_solution = best.arm_qpos.copy()
            self._waypoints.append(best.arm_qpos)
        self._goal = self._waypoints.pop(0)
        return True

    def step(self, env, ex):
        q = env.unwrapped.arm_qpos()
        e = wrapped_error(self._goal, q)
        err = np.max(np.abs(e))
        # integral term: the arm's PD drives sag under gravity, so a pure P-command stalls short
        if self._integral is None or self.steps <= 1:
            self._integral = np.zeros(7)
        self._integral = np.clip(self._integral + 0.3 * e * (np.abs(e) < 0.15), -0.08, 0.08)
        arm = ex.arm_step(q, self._goal + self._integral, self.max_speed)
        if self._waypoints and err < 0.04:
            self._goal = self._waypoints.pop(0)
            return dict(arm=arm, arm_moving=True), False
        if err < self.tol:
            self.settle -= 1
            return dict(arm=arm, arm_moving=False), self.settle < 0
        return dict(arm=arm, arm_moving=True), False


@dataclass
class HoldBase(Stage):
    """Run ``inner`` (an arm stage) while the base keeps closing its own errors: the yaw to
    ``yaw_fn(env)`` and, with ``distance_fn``, the distance still to drive along the heading,
    each the P-control of :class:`Approach`; finished once ``inner`` has and the base is within
    ``yaw_tol`` / ``dist_tol``. ``perturbed``: the held base channels get the DART bursts (scaled
    by ``NoiseConfig.hold_turn_scale``) while the arm moves, so the demos hold states with the
    base off during the arm's move and the labels that bring it back.

    Why: after the approach the base stood still (labels exactly 0) and the arm ran a joint path
    planned from a base on its mark. The learned approach ends off it, and the learned arm runs
    the demos' path relative to the base: open_drawer's hand stops 5-11 cm beside the handle at
    0.03-0.14 rad of yaw off the drawer axis; place releases the object where the demos' base
    would have put it, offset by -0.6 m x the yaw off the target's heading across and by 0.56 m
    minus the distance to the target along (50 held-out starts, results/skills, eighth run)."""

    inner: Stage = None
    yaw_fn: Callable = None
    distance_fn: Callable = None
    yaw_tol: float = 0.006
    dist_tol: float = 0.004
    max_speed: float = 0.3
    perturbed: bool = False

    def __post_init__(self):
        self.max_steps = self.inner.max_steps + 60

    def start(self, env, ex):
        self.inner.steps = 0
        self._inner_done = False
        return self.inner.start(env, ex)

    def step(self, env, ex):
        err = wrap_angle(float(self.yaw_fn(env)) - env.unwrapped.base_pose()[2])
        rem = 0.0 if self.distance_fn is None else float(self.distance_fn(env))
        out = dict(arm=np.zeros(7), arm_moving=False)
        if not self._inner_done:
            self.inner.steps += 1
            out, self._inner_done = self.inner.step(env, ex)
            out = dict(out)
        turning, driving = abs(err) >= self.yaw_tol, abs(rem) >= self.dist_tol
        out["omega"] = float(np.clip(3.0 * err, -1.2 * ex.speed, 1.2 * ex.speed)) if turning else 0.0
        out["v"] = float(np.clip(2.0 * rem, -self.max_speed * ex.speed, self.max_speed * ex.speed)) if driving else 0.0
        if self.perturbed and not self._inner_done:
            out["hold_channels"] = (1,) if self.distance_fn is None else (0, 1)
        return out, self._inner_done and not (turning or driving)


class ManipulationExpert(ExpertBase):
    """Runs its stage list; ``done`` after the last stage, ``failed`` if a stage cannot start
    (no IK solution) or runs past its step budget."""

    def __init__(self, **kw):
        super().__init__(**kw)
        self.ik: ArmIK | None = None
        self._ik_robot = None

    def build_stages(self, env) -> list[Stage]:
        raise NotImplementedError

    def reset(self, env, seed: int | None = None) -> None:
        super().reset(env, seed)
        robot = env.unwrapped.agent.robot
        if self.ik is None or self._ik_robot is not robot:  # a reconfigured scene makes a new robot
            self.ik = ArmIK(robot)
            self._ik_robot = robot
        self.gripper = GRIPPER_CLOSE if env.unwrapped.is_holding() or env.unwrapped.holding_handle() else GRIPPER_OPEN
        self.last_solution = None
        self.stages = self.build_stages(env)
        self.index = -1
        self.stage_log: list[str] = []
        self._advance(env)

    def _advance(self, env) -> None:
        self.index += 1
        while self.index < len(self.stages):
            st = self.stages[self.index]
            st.steps = 0
            if not st.start(env, self):
                self._failed = True
                self.stage_log.append(f"{st.name}: cannot start")
                return
            return
        self._done = True

    def act(self, env) -> np.ndarray:
        self.steps += 1
        q = env.unwrapped.arm_qpos()
        hold = np.zeros(7)
        if self._done or self._failed or self.index >= len(self.stages):
            return compose_action(0.0, 0.0, hold, self.gripper)
        st = self.stages[self.index]
        st.steps += 1
        out, finished = st.step(env, self)
        if "gripper" in out:
            self.gripper = out["gripper"]
        arm = out.get("arm", hold)
        action = compose_action(out.get("v", 0.0), out.get("omega", 0.0), arm, self.gripper)
        action = self.noisy(action, base_moving=out.get("base_moving", False), arm_moving=out.get("arm_moving", False),
                            hold_channels=out.get("hold_channels", ()))
        if finished:
            self._advance(env)
        elif st.steps >= st.max_steps:
            self._failed = True
            self.stage_log.append(f"{st.name}: over {st.max_steps} steps")
        return action


# ---------------------------------------------------------------------------------- shared stage builders
def _face(point_fn):
    def yaw(env):
        b = env.unwrapped.base_pose()
        p = point_fn(env)
        return np.arctan2(p[1] - b[1], p[0] - b[0])
    return yaw


def _approach_distance(point_fn, reach: float, max_move: float):
    def dist(env):
        b = env.unwrapped.base_pose()
        d = float(np.linalg.norm(point_fn(env)[:2] - b[:2]))
        return float(np.clip(d - reach, -max_move, max_move))
    return dist


def _grasp_rotations(env, point: np.ndarray, closing_yaws=None) -> list[np.ndarray]:
    """Approach rotations toward ``point`` from the base: top-down (fingers along each closing
    yaw candidate) first, then pitched approaches along the base-to-point heading."""
    b = env.unwrapped.base_pose()
    heading = float(np.arctan2(point[1] - b[1], point[0] - b[0]))
    rots = []
    for pitch in PITCHES:
        rots.append(forward_rotation(heading, pitch))
        if closing_yaws is not None and pitch == PITCHES[0]:
            rots = [_top_down(y) for y in closing_yaws] + rots
    return rots


def _top_down(closing_yaw: float) -> np.ndarray:
    from workbench.scenes.experts.ik import top_down_rotation

    return top_down_rotation(closing_yaw)


def _box_closing_yaws(env) -> list[float]:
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


def _along_approach(offset: float):
    """Target fn: the grasp point moved ``offset`` along the chosen approach axis (negative = back)."""
    def fn(env, ex):
        rot = ex.grasp_rotation
        return ex.grasp_point + rot[:, 0] * offset, [rot]
    return fn


def _offset_pre(target_fn, axis_fn=None):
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


def _above_pregrasp(height: float):
    """Target fn: ``height`` above the pregrasp point, in the grasp orientation if reachable."""
    def fn(env, ex):
        rot = ex.grasp_rotation
        return ex.grasp_point - rot[:, 0] * PREGRASP + np.array([0, 0, height]), [rot, None]
    return fn


def _lift(height: float):
    def fn(env, ex):
        return ex.grasp_point + np.array([0, 0, height]), [ex.grasp_rotation]
    return fn


def _with_wrist_roll(q: np.ndarray, roll: float) -> np.ndarray:
    out = np.array(q, float)
    out[6] = roll
    return out


def _tuck(wrist_roll: float = 0.0) -> list[Stage]:
    """From a raised arm into ARM_TUCKED along the collision-free waypoints (see TUCK_VIA).
    The swing to PRE_TUCK is kept even after the drawer handle, where the wrist is flexed the
    other way (~3.3 rad of wrist travel, hence the larger step budget): going from the handle
    straight to TUCK_VIA jammed the hand on the open drawer (0/6 starts). ``wrist_roll``: the
    wrist roll the two waypoints are passed with (see OPEN_DRAWER_TUCK_ROLL); the last leg rolls
    it back to the tuck's."""
    return [
        ArmTo("swing aside", joints=_with_wrist_roll(PRE_TUCK, wrist_roll), max_speed=1.0, tol=0.1, max_steps=170),
        ArmTo("fold", joints=_with_wrist_roll(TUCK_VIA, wrist_roll), max_speed=1.0, tol=0.1),
        ArmTo("tuck", joints=ARM_TUCKED, max_speed=1.0, tol=0.03),
    ]


def _untuck() -> list[Stage]:
    """Out of ARM_TUCKED to the raised pre-pose PRE_TUCK: the tuck path reversed."""
    return [
        ArmTo("unfold", joints=TUCK_VIA, max_speed=1.0, tol=0.1),
        ArmTo("pre-pose", joints=PRE_TUCK, max_speed=1.0, tol=0.1),
    ]


def _retreat_and_tuck(lift: float = LIFT_HEIGHT) -> list[Stage]:
    return [ArmTo("lift", target_fn=_lift(lift), max_speed=0.5, tol=0.03, cartesian=True), *_tuck()]


def _reachable(ex, env, pre, grasp, rot, q_full=None, strict: float | None = None) -> bool:
    """IK reaches ``pre`` and then ``grasp`` (from the pre solution); ``strict``: the grasp's
    position error must also be below this (m), a margin for the later waypoint solves."""
    a = solve_ik(ex, env, pre, rot, q_full=q_full)
    if a is None:
        return False
    b = solve_ik(ex, env, grasp, rot, a.arm_qpos, q_full=q_full)
    return b is not None and (strict is None or b.position_error < strict)


class _GraspPlanner(Stage):
    """Choose the grasp: the approach rotation IK can reach and the grasp point."""

    def __init__(self, name, point_fn, backoff=GRASP_BACKOFF, closing=True):
        super().__init__(name, max_steps=2)
        self.point_fn, self.backoff, self.closing = point_fn, backoff, closing

    def start(self, env, ex):
        obj = self.point_fn(env)
        yaws = _box_closing_yaws(env) if self.closing else None
        for rot in _grasp_rotations(env, obj, yaws):
            grasp = obj - rot[:, 0] * self.backoff
            pre = grasp - rot[:, 0] * PREGRASP
            if _reachable(ex, env, pre, grasp, rot):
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

    def build_stages(self, env):
        obj = self.object_point
        return [
            Approach("approach", yaw_fn=_face(obj), distance_fn=_approach_distance(obj, self.reach, 0.12),
                     arm_stages=_untuck()),
            _GraspPlanner("plan grasp", obj),
            ArmTo("pregrasp", target_fn=_offset_pre(_along_approach(-PREGRASP)), max_speed=1.0, tol=0.02),
            ArmTo("descend", target_fn=_along_approach(0.0), max_speed=0.4, tol=0.01, settle=2, cartesian=True),
            Gripper("close", command=GRIPPER_CLOSE, hold=6),
            *_retreat_and_tuck(),
        ]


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
    this mode's approach with the drawer still shut (measured on the ninth run's open-drawer misses,
    7 traced: at the first close the hand is laterally nearer the object behind the drawer front
    than the handle in all 7, the base faces the object in 3 of them; results/skills, tenth run)."""

    mode = "pick_from_drawer"

    def build_stages(self, env):
        obj = self.object_point
        axis_yaw = drawer_axis_yaw(env)
        return [
            Approach("approach", yaw_fn=lambda env: axis_yaw, distance_fn=_approach_distance(obj, self.reach, 0.45),
                     arm_stages=_untuck()),
            _GraspPlanner("plan grasp", obj),
            # the joint line from PRE_TUCK straight to the pregrasp sweeps the fingers through the
            # drawer's walls and pushes it shut (contacts drawer/r_gripper_finger_link, 0.28 ->
            # 0.13 m); arrive high above the pregrasp first, then go down on a straight line
            ArmTo("above drawer", target_fn=_above_pregrasp(ABOVE_DRAWER), max_speed=1.0, tol=0.03),
            ArmTo("pregrasp", target_fn=_offset_pre(_along_approach(-PREGRASP)), max_speed=0.6, tol=0.02, cartesian=True),
            ArmTo("descend", target_fn=_along_approach(0.0), max_speed=0.4, tol=0.01, settle=2, cartesian=True),
            Gripper("close", command=GRIPPER_CLOSE, hold=6),
            *_retreat_and_tuck(lift=0.22),
        ]


HANDLE_REACH = 0.65  # handle this far ahead of the base centre when grasping it (handles >= 0.5 m);
#: 0.70 left the arm fully stretched and 1.5 cm short of some handles (2 of 11 starts failed)


def handle_reach(height: float) -> float:
    """How far ahead of the base centre to grasp a handle at ``height`` (world z): lower handles
    need the base closer (a 0.41 m handle 0.70 m ahead is 1.6 cm out of the arm's reach)."""
    return float(np.clip(HANDLE_REACH - 0.8 * (0.5 - height), 0.6, HANDLE_REACH))

# pull until the drawer is this far open (OPEN_MIN = 0.28, travel 0.35): the learned policy lets go
# 3-10 cm before the demos do (misses released at 0.21-0.28 m against the demos' 0.31), so the demos
# pull to 1 cm short of the stop. Measured (results/skills, eighth run, 50 held-out starts): early
# releases 4 with the pull to 0.31, 2 and 0 in the two trainings on demos pulled to 0.34
PULL_OPENING = 0.34
#: The wrist roll the open-drawer tuck passes its waypoints with. Without it the tuck that ends
#: open_drawer and the unfold that starts pick_from_drawer run the same joint path in front of
#: the same open drawer in opposite directions, and a policy reading positions cannot tell them
#: apart: 4 of 15 learned open-drawer misses (50 starts) released the handle at 0.29-0.30 m,
#: then drove in and reached into the drawer like pick_from_drawer, pushing it back shut.
#: Rolled by a quarter turn the two paths differ in one joint until the arm is within the tuck
#: tolerance, where open_drawer has succeeded.
OPEN_DRAWER_TUCK_ROLL = np.pi / 2


class OpenDrawerExpert(ManipulationExpert):
    """Open the drawer: square up to the cabinet axis (so backing up pulls straight), set the
    distance, grasp the vertical bar handle with a horizontal (or pitched) gripper, back the
    base out until the drawer is open, release, back the hand off, tuck."""

    mode = "open_drawer"

    def build_stages(self, env):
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
                q = _full_qpos(env)  # the base where the approach leaves it: squared up, moved along the axis
                q[u._base_idx.numpy()] = [*(b[:2] + axis * float(np.clip(ahead - reach, -0.2, 0.2))), axis_yaw]
                for pitch in (0.0, 0.35, 0.7, 0.9):
                    rot = forward_rotation(axis_yaw, pitch)
                    grasp = h - rot[:, 0] * 0.01
                    if _reachable(ex, env, grasp - rot[:, 0] * PREGRASP, grasp, rot, q_full=q, strict=0.004):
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
                    if _reachable(ex, env, pre, grasp, rot, strict=strict):
                        ex.grasp_rotation, ex.grasp_point = rot, grasp
                        return True
            return False

        chooser = Stage("choose stand-off", max_steps=2)
        chooser.start = lambda env, ex: choose_reach(env, ex)
        chooser.step = lambda env, ex: (dict(), True)

        planner = Stage("plan handle grasp", max_steps=2)
        planner.start = lambda env, ex: plan(env, ex)
        planner.step = lambda env, ex: (dict(), True)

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
            Approach("square up, set distance", yaw_fn=lambda env: axis_yaw, distance_fn=dist, arm_stages=_untuck(),
                     yaw_tol=0.006),
            planner,
            # the handle grasp flexes the wrist the other way (~3.3 rad of wrist travel, ~110 steps)
            HoldBase("pregrasp", inner=ArmTo("pregrasp", target_fn=_offset_pre(_along_approach(-PREGRASP)), max_speed=1.0,
                                             tol=0.02, max_steps=170),
                    yaw_fn=lambda env: axis_yaw, perturbed=True),
            ArmTo("reach handle", target_fn=_along_approach(0.0), max_speed=0.4, tol=0.01, settle=2, cartesian=True),
            Gripper("close", command=GRIPPER_CLOSE, hold=6),
            BackOut("pull", until_fn=lambda env: env.unwrapped.drawer_opening() >= PULL_OPENING, max_steps=200),
            Gripper("release", command=GRIPPER_OPEN, hold=5),
            ArmTo("back off", target_fn=released_point, max_speed=0.4, tol=0.03, cartesian=True),
            # after a low handle the lifted pose can lie on another IK branch (wrist flex ~1.9 rad
            # away, measured): room for that swing, not the 120 steps of a short lift
            ArmTo("raise", target_fn=raise_point, max_speed=0.8, tol=0.05, cartesian=True, max_steps=240),
            *_tuck(wrist_roll=OPEN_DRAWER_TUCK_ROLL),
        ]


class PlaceExpert(ManipulationExpert):
    """Place the held object at the target: face it, set the distance, carry the object above
    the target, lower it, release, lift the hand, tuck."""

    mode = "place"
    reach = REACH
    drop = 0.012  # release with the object this far above its resting height

    def build_stages(self, env):
        tgt = lambda env: env.unwrapped.target_world()  # noqa: E731

        def plan(env, ex):
            u = env.unwrapped
            t = _full_qpos(env)
            g = ex.ik.ee_pose(t)
            # the held object's offset in the gripper frame (rigid for magic grasps)
            offset = g[:3, :3].T @ (u.object_world() - g[:3, 3])
            target = u.target_world() + np.array([0, 0, self.drop])
            side = u.base_pose()[2] + np.pi / 2
            b = u.base_pose()
            heading = float(np.arctan2(target[1] - b[1], target[0] - b[0]))
            cands = [_top_down(side), _top_down(side + np.pi)] + [forward_rotation(heading, p) for p in PITCHES[1:]]
            for rot in cands:
                place = target - rot @ offset
                pre = place + np.array([0, 0, 0.10])
                if _reachable(ex, env, pre, place, rot):
                    ex.grasp_rotation, ex.grasp_point = rot, place
                    return True
            return False

        planner = Stage("plan place", max_steps=2)
        planner.start = lambda env, ex: plan(env, ex)
        planner.step = lambda env, ex: (dict(), True)

        return [
            Approach("approach", yaw_fn=_face(tgt), distance_fn=_approach_distance(tgt, self.reach, 0.12),
                     arm_stages=_untuck()),
            planner,
            # lowered straight down: the offset lies in the horizontal plane
            HoldBase("above target", inner=ArmTo("above target", max_speed=0.6, tol=0.02,
                                                 target_fn=_offset_pre(_lift(0.10), lambda ex: np.array([0.0, 0.0, 1.0]))),
                     yaw_fn=_face(tgt), distance_fn=_approach_distance(tgt, self.reach, 0.12), perturbed=True),
            ArmTo("lower", target_fn=_lift(0.0), max_speed=0.4, tol=0.01, settle=2, cartesian=True),
            Gripper("release", command=GRIPPER_OPEN, hold=8),
            *_retreat_and_tuck(lift=0.12),
        ]
