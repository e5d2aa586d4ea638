"""The expert protocol shared by the six scripted behaviour experts, and their action helpers.

An expert is privileged: it reads the simulator state through the accessors of
:class:`~workbench.scenes.home_env.HomeEnv` (``env.unwrapped``) and the free-space map of the
layout. It emits exactly the env's 10-number action ``[v, omega, 7 arm deltas, gripper]``
every step. ``reset(env)`` is called after the env's reset (or, in an oracle composition, when
the previous mode has finished); ``done`` turns true once the expert has finished its behaviour
(the sub-task env's success check should then hold) or ``failed`` once it gave up.

Diversity: :class:`NoiseConfig` adds bounded Gaussian noise to the base and arm channels and
draws a per-episode speed factor; the gripper channel is never noised (a flipped sign would
drop the object). Noise is seeded (``reset(env, seed)``), so a collection is reproducible.

Perturbation (DART, Laskey et al. 2017): imitation learned from clean demonstrations never sees
the states its own small errors lead to, so it cannot correct them: on pick, the learned arm folded
back into the tuck with its wrist roll drifting off (docs/findings.md, "DART bursts on the demonstrations").
With ``perturb_std`` > 0 the *executed* action gets short bursts of a constant random offset on
the channels the expert is driving (a burst starts with probability ``perturb_rate`` a step and
lasts ``perturb_steps``), which push the robot off the expert's path, while
:attr:`ExpertBase.label` keeps the expert's clean command for that state: the closed-loop expert
then demonstrates the correction. Bursts rather than a continuous offset, since the experts'
fine phases (a 1.5 cm descent tolerance) must still converge between them, which a continuous
offset of the same size kept the pick's descent from doing. The dataset records both
(``actions`` as executed, so a replay reproduces the run; ``expert_actions`` as labels).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from workbench.action_spec import ACTION_DIM, ARM_SCALE, OMEGA_SCALE, V_SCALE  # noqa: F401  (re-exported to the experts)
from workbench.scenes.home_env import ARM_TUCKED

CONTINUOUS_JOINTS = np.array([False, False, True, False, True, False, True])  # the three roll joints
GRIPPER_OPEN = 1.0
GRIPPER_CLOSE = -1.0


@dataclass
class NoiseConfig:
    """Bounded action noise for diverse demonstrations (units: normalised action)."""

    base_std: float = 0.0
    """Std of the Gaussian added to v and omega while the base moves."""
    arm_std: float = 0.0
    """Std of the Gaussian added to the 7 arm deltas while the arm moves."""
    bound: float = 0.1
    """Each noise sample is clipped to +-bound."""
    speed_range: tuple[float, float] = (1.0, 1.0)
    """Per-episode speed factor drawn uniformly from this range (scales arm and base speeds)."""
    perturb_std: float = 0.0
    """Std of each burst's constant offset added to the executed action (never to the label)."""
    perturb_rate: float = 0.03
    """Probability a step that a burst starts (when none is running)."""
    perturb_steps: int = 6
    """Steps a burst lasts."""
    approach_offset: float = 0.0
    """Radius (m) of a per-episode offset of the manipulation experts' pre-poses (the pregrasp
    and the pose above the place target) across their approach axis: the final straight-line
    approach then starts off-axis and closes the gap, which the learned policy must do where its
    own pre-pose lands off (see :meth:`ExpertBase.pre_pose_offset`)."""

    hold_turn_scale: float = 0.0
    """Fraction of a burst's base offsets applied while the base holds its pose through an arm
    phase (:class:`~workbench.scenes.experts.phases.HoldBase`): the base's own bursts
    (``perturb_std`` 0.3, ~0.28 rad in 6 steps) would swing a reaching hand 20 cm."""

    carry_arm_scale: float = 0.0
    """Fraction of a burst's arm offsets applied while the arm only holds the tuck (the
    navigation experts, ``hold_arm``). Why: the navigation experts hold the tuck exactly, so the
    policy never saw the arm corrected while driving; on Nav-Place its arm sagged under the held
    object and no place chunk was sampled on the stand pose. With the bursts the hold-tucked
    P-controller's labels show the correction. Most of the sag turned out to be the held object's
    creep, fixed in the magic grasp (:class:`~workbench.scenes.home_env.HomeEnv`); the presets
    keep the bursts (evidence: docs/findings.md, "DART bursts on the arm while driving")."""

    @classmethod
    def diverse(cls) -> "NoiseConfig":
        """The collection default: small noise that keeps the experts' success rates."""
        return cls(base_std=0.04, arm_std=0.04, bound=0.1, speed_range=(0.75, 1.0))


@runtime_checkable
class Expert(Protocol):
    mode: str

    def reset(self, env, seed: int | None = None) -> None: ...

    def act(self, env) -> np.ndarray: ...

    @property
    def done(self) -> bool: ...

    @property
    def failed(self) -> bool: ...


def wrapped_error(goal: np.ndarray, q: np.ndarray) -> np.ndarray:
    """goal - q per arm joint, wrapped for the continuous roll joints only (the limited joints
    span more than pi, so wrapping them would flip the direction)."""
    d = np.asarray(goal, np.float64) - np.asarray(q, np.float64)
    return np.where(CONTINUOUS_JOINTS, (d + np.pi) % (2 * np.pi) - np.pi, d)


def compose_action(
    v: float = 0.0, omega: float = 0.0, arm: np.ndarray | None = None, gripper: float = GRIPPER_OPEN
) -> np.ndarray:
    """The 10-number action from physical units: v (m/s), omega (rad/s), arm deltas (rad)."""
    a = np.zeros(ACTION_DIM, np.float32)
    a[0] = v / V_SCALE
    a[1] = omega / OMEGA_SCALE
    if arm is not None:
        a[2:9] = np.asarray(arm) / ARM_SCALE
    a[9] = gripper
    return np.clip(a, -1.0, 1.0)


class ExpertBase:
    """Noise, seeding and bookkeeping shared by the experts."""

    mode = ""

    def __init__(self, noise: NoiseConfig | None = None, seed: int = 0):
        self.noise = noise or NoiseConfig()
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        self.speed = 1.0
        self._done = False
        self._failed = False
        self.steps = 0

    @property
    def done(self) -> bool:
        return self._done

    @property
    def failed(self) -> bool:
        return self._failed

    def reset(self, env, seed: int | None = None) -> None:
        self.rng = np.random.default_rng(self.seed if seed is None else [self.seed, int(seed)])
        # the perturbation has its own stream: turning it on leaves the speed and noise draws alone
        self._perturb_rng = np.random.default_rng([7, self.seed, int(seed or 0)])
        self._offset = np.zeros(ACTION_DIM)
        self._burst_left = 0
        # the pre-pose offset has a stream of its own too: radius uniform, direction isotropic
        offset_rng = np.random.default_rng([11, self.seed, int(seed or 0)])
        self._pre_radius = float(offset_rng.uniform(0.0, self.noise.approach_offset))
        self._pre_direction = offset_rng.normal(size=3)
        self.label = None
        lo, hi = self.noise.speed_range
        self.speed = float(self.rng.uniform(lo, hi))
        self._done = False
        self._failed = False
        self.steps = 0

    def act(self, env) -> np.ndarray:
        raise NotImplementedError

    # ------------------------------------------------------------------ helpers
    def pre_pose_offset(self, axis: np.ndarray) -> np.ndarray:
        """This episode's pre-pose offset (m, world frame) across the approach ``axis``.

        Why: the six-mode policy's pre-poses land centimetres across the approach axis of the
        expert's, and the final approach it learned from on-axis demos runs along the axis
        instead of to the grasp point. Demos whose pre-pose starts off-axis show the approach
        closing the gap (a DART-like widening of the states, with correct labels: the expert
        really goes there). It brought no gain, so the presets keep it off (evidence:
        docs/findings.md, "Approach offsets off by default")."""
        a = np.asarray(axis, float) / max(float(np.linalg.norm(axis)), 1e-9)
        d = self._pre_direction - (self._pre_direction @ a) * a
        n = float(np.linalg.norm(d))
        return np.zeros(3) if n < 1e-9 or self._pre_radius == 0.0 else d / n * self._pre_radius

    def noisy(
        self,
        action: np.ndarray,
        base_moving: bool,
        arm_moving: bool,
        turning: bool = False,
        hold_channels: tuple[int, ...] = (),
        hold_arm: bool = False,
    ) -> np.ndarray:
        """The action to execute: ``action`` plus the diversity noise and the perturbation on the
        channels that move (``turning``: the base turns in place, so only its turn rate is
        perturbed; ``hold_channels``: base channels that hold the base's pose under a moving arm,
        which get ``hold_turn_scale`` of the burst; ``hold_arm``: the arm holds the tuck, and its
        channels get ``carry_arm_scale`` of the burst). ``self.label`` becomes the clean ``action`` (the
        imitation target)."""
        self.label = np.clip(action, -1.0, 1.0).astype(np.float32)
        a = action.copy()
        n = self.noise
        if base_moving and n.base_std > 0:
            a[0:2] += np.clip(self.rng.normal(0, n.base_std, 2), -n.bound, n.bound)
        if arm_moving and n.arm_std > 0:
            a[2:9] += np.clip(self.rng.normal(0, n.arm_std, 7), -n.bound, n.bound)
        if n.perturb_std > 0:
            if self._burst_left == 0 and self._perturb_rng.random() < n.perturb_rate:
                self._burst_left = n.perturb_steps
                self._offset = self._perturb_rng.normal(0.0, n.perturb_std, ACTION_DIM)
            if self._burst_left > 0:
                self._burst_left -= 1
                active = np.zeros(ACTION_DIM, bool)
                active[0:2], active[2:9] = base_moving, arm_moving  # the gripper channel: never
                active[1] |= turning
                a = a + np.where(active, self._offset, 0.0)
                for ch in hold_channels:
                    if not active[ch]:
                        a[ch] += n.hold_turn_scale * self._offset[ch]
                if hold_arm and not arm_moving:
                    a[2:9] += n.carry_arm_scale * self._offset[2:9]
        return np.clip(a, -1.0, 1.0).astype(np.float32)

    def arm_step(self, q: np.ndarray, goal: np.ndarray, max_speed: float = 1.0) -> np.ndarray:
        """Arm deltas (rad) of a P-controller towards ``goal``, saturating each joint at
        ``max_speed`` x speed factor x 0.1 rad per step."""
        lim = ARM_SCALE * max_speed * self.speed
        err = wrapped_error(goal, q)
        peak = float(np.max(np.abs(err)))
        # scale the whole step (not joint by joint) so the arm moves on a straight joint-space line
        return err * (min(1.0, lim / peak) if peak > 0 else 1.0)


def act_labelled(policy, env) -> tuple[np.ndarray, np.ndarray]:
    """One step of an expert or oracle composition: (action to execute, imitation label). The
    label is the clean command where the policy perturbed its action, else the action itself."""
    policy.label = None
    action = policy.act(env)
    label = getattr(policy, "label", None)
    return action, (action if label is None else label)


def arm_error(env, goal: np.ndarray) -> float:
    return float(np.max(np.abs(wrapped_error(goal, env.unwrapped.arm_qpos()))))


def hold_tucked(q: np.ndarray) -> np.ndarray:
    """Arm deltas that keep the arm in (or bring it back to) the tucked pose."""
    return np.clip(wrapped_error(ARM_TUCKED, q), -ARM_SCALE, ARM_SCALE)
