"""The phases the manipulation experts are made of, and the arm poses and reach they share.

("Stage" in this project means a pipeline stage of a run folder, :mod:`workbench.stages`.)

A phase is one controller run until it finishes (:class:`Phase`): :class:`Approach` (turn and
drive at once to bring a point into reach while the arm unfolds), :class:`BackOut`,
:class:`Gripper` (hold the arm, set the gripper), :class:`ArmTo` (IK once at its start, then a
joint-space P-controller to the solution) and :class:`HoldBase` (keep the base on its mark while
the arm moves). The experts (:mod:`.manipulation`, :mod:`.drawer`) chain them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable

import numpy as np

from workbench.action_spec import wrap_angle
from workbench.scenes.experts.base import GRIPPER_CLOSE, wrapped_error

if TYPE_CHECKING:  # manipulation.py imports this module
    from workbench.scenes.experts.manipulation import ManipulationExpert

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
    q_full = full_qpos(env) if q_full is None else q_full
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
        cost = float(np.sum(motion**2) + 2.0 * np.sum(res.arm_qpos[ROLL] ** 2))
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


def full_qpos(env) -> np.ndarray:
    return env.unwrapped.agent.robot.get_qpos()[0].cpu().numpy().astype(np.float64)


def base_to_world(env, p_base: np.ndarray) -> np.ndarray:
    """A point given in the base's heading frame (x ahead, y left) with a world height."""
    x, y, yaw = env.unwrapped.base_pose()
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([x + c * p_base[0] - s * p_base[1], y + s * p_base[0] + c * p_base[1], p_base[2]])


@dataclass
class Phase:
    """One phase of a manipulation script. ``start`` runs when the phase begins; ``step``
    returns (action in physical units, finished)."""

    name: str
    max_steps: int = 120
    steps: int = 0

    def start(self, env, ex: "ManipulationExpert") -> bool:
        return True  # False: the expert fails (e.g. IK found no solution)

    def step(self, env, ex: "ManipulationExpert"):
        raise NotImplementedError


def planning_phase(name: str, plan: Callable) -> Phase:
    """A phase that only decides (``plan(env, ex) -> bool``, False fails the expert) and finishes
    at once: where the grasp or stand-off is chosen from the state the previous phase left."""
    phase = Phase(name, max_steps=2)
    phase.start = lambda env, ex: plan(env, ex)
    phase.step = lambda env, ex: (dict(), True)
    return phase


@dataclass
class Approach(Phase):
    """Turn to ``yaw_fn(env)`` and drive ``distance_fn(env)`` metres along that heading at the
    same time, while the arm runs ``arm_phases`` (the untuck, whose joint targets do not depend
    on where the base stands).

    Why one phase and not turn, drive, turn again: every base label is then a P-control of an
    error the policy observes (the yaw still to turn, the distance still to drive), and the arm's
    labels do not wait for the base. With the phases in sequence the label switched from a turn
    to a drive when the yaw error crossed the turn's tolerance (6-10 mrad): the learned policy
    drove where the demo turned and carried the yaw error into the handle grasp. One phase lifted
    both drawer modes and the six modes' total
    (evidence: docs/findings.md, "One approach phase: turn and drive at once").
    ``yaw_fn`` is re-read every step (facing a point changes as the base moves toward it)."""

    yaw_fn: Callable = None
    distance_fn: Callable = None
    arm_phases: list = field(default_factory=list)
    yaw_tol: float = 0.01
    dist_tol: float = 0.004
    max_speed: float = 0.3
    max_steps: int = 300

    def start(self, env, ex):
        if any(getattr(st, "joints", None) is None for st in self.arm_phases):
            raise ValueError(f"{self.name}: arm phases must move to fixed joints (an IK target moves with the base)")
        b = env.unwrapped.base_pose()
        yaw = float(self.yaw_fn(env))
        self.goal = b[:2] + float(self.distance_fn(env)) * np.array([np.cos(yaw), np.sin(yaw)])
        self._arm = list(self.arm_phases)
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
            arm_phase = self._arm[0]
            arm_phase.steps += 1
            arm_out, finished = arm_phase.step(env, ex)
            out.update(arm=arm_out["arm"], arm_moving=arm_out["arm_moving"])  # ArmTo always returns both
            if finished:
                self._arm.pop(0)
                self._start_arm(env, ex)
        return out, base_done and not self._arm


@dataclass
class BackOut(Phase):
    """Drive backwards at ``speed`` until ``until_fn(env)`` holds (pulling the drawer)."""

    until_fn: Callable = None
    speed: float = 0.12
    gripper: float = GRIPPER_CLOSE

    def step(self, env, ex):
        if self.until_fn(env):
            return dict(v=0.0, gripper=self.gripper), True
        return dict(v=-self.speed, gripper=self.gripper), False


@dataclass
class Gripper(Phase):
    """Hold the arm still and command the gripper for ``hold`` steps."""

    command: float = GRIPPER_CLOSE
    hold: int = 6

    def start(self, env, ex):
        ex.gripper = self.command
        return True

    def step(self, env, ex):
        return dict(), self.steps >= self.hold


@dataclass
class ArmTo(Phase):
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
            q = full_qpos(env)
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
class HoldBase(Phase):
    """Run ``inner`` (an arm phase) while the base keeps closing its own errors: the yaw to
    ``yaw_fn(env)`` and, with ``distance_fn``, the distance still to drive along the heading,
    each the P-control of :class:`Approach`; finished once ``inner`` has and the base is within
    ``yaw_tol`` / ``dist_tol``. ``perturbed``: the held base channels get the DART bursts (scaled
    by ``NoiseConfig.hold_turn_scale``) while the arm moves, so the demos hold states with the
    base off during the arm's move and the labels that bring it back.

    Why: after the approach the base stood still (labels exactly 0) and the arm ran a joint path
    planned from a base on its mark. The learned approach ends off it, and the learned arm runs
    the demos' path relative to the base: open_drawer's hand stops beside the handle, and place
    releases the object where the demos' base would have put it, offset by the base's own error
    (evidence: docs/findings.md, "The base holds its mark under the arm")."""

    inner: Phase = None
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
