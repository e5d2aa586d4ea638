"""Branches from the agent's release decisions: every one of the K candidates run from one saved state.

Why: the rollouts' executed chunks tell the critic where success lies along a task, not which of
one decision's K samples is better, and its ranking within a decision stayed at chance. Branching
gives that contrast directly: at a release decision the state is saved, and each candidate is
executed from it, followed by the policy's own samples, until the task's reward or ``steps``
steps; its outcome is the label of that (context, chunk). What it measured (at the place the
candidate barely decides the outcome): results/cpu/critic/README.md, "Branching from saved release
decisions".

A **release decision** is read from what the agent sees, no label and no privileged state: the
object is held (the ``is_grasped`` observation of the decision's newest frame) and at least one of
the K candidates opens the gripper within the chunk the agent would execute. The last
``decisions`` of them before the episode's first release (the first decision after one that sees
the object no longer held), or before its end, are branched after the episode has finished.

Not bit-exact: PhysX keeps contact caches outside the state a snapshot restores, and the closed
loop amplifies a 1e-5 m difference, so a candidate's outcome is a rate over ``repeats``
continuations with different noise seeds (the same seeds for every candidate of a decision:
common random numbers).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from workbench.action_spec import GRIPPER_INDEX
from workbench.runners.agent import ChunkAgent, Decision


@dataclass
class BranchConfig:
    decisions: int = 0
    """Release decisions branched an episode (0: none)."""
    steps: int = 200
    """Steps a branch runs at most (the candidate's chunk and the policy's samples after it)."""
    repeats: int = 1
    """Continuations a candidate, each with its own noise seed."""

    def __post_init__(self) -> None:
        if self.decisions < 0:
            raise ValueError(f"--branch-decisions must be >= 0, got {self.decisions}")
        if self.steps < 1 or self.repeats < 1:
            raise ValueError(f"--branch-steps and --branch-repeats must be >= 1, got {self.steps}, {self.repeats}")


def opens_gripper(candidates: np.ndarray, horizon: int) -> np.ndarray:
    """(K,) whether each candidate (K, H, 10) opens the gripper (a command >= 0, the action spec)
    within its first ``horizon`` actions."""
    return (np.asarray(candidates)[:, :horizon, GRIPPER_INDEX] >= 0).any(axis=1)


class ReleaseWindow:
    """The snapshots of the last ``size`` release decisions of an episode, up to its first release."""

    def __init__(self, size: int):
        self.snaps: deque = deque(maxlen=max(size, 1))
        self.size = int(size)
        self.closed = False
        self._held_before = False

    def offer(self, env, agent: ChunkAgent, decision: Decision) -> None:
        """Called at every decision before its chunk runs."""
        if self.closed or self.size == 0:
            return
        held = bool(np.asarray(decision.context["is_grasped"])[-1].reshape(-1)[0] > 0.5)
        if self._held_before and not held:
            self.closed = True  # the object was let go: later decisions are another attempt
            return
        self._held_before = held
        if held and opens_gripper(decision.candidates, agent.execute_horizon).any():
            self.snaps.append((env.unwrapped.snapshot(), agent.context_frames(), decision, int(agent.step)))


def run_branches(env, policy, window: ReleaseWindow, config: BranchConfig, keys, seed: int) -> dict[str, np.ndarray]:
    """Every candidate of every decision in ``window``, ``config.repeats`` times (module docstring);
    arrays for the rollout episode file (``branch__*``), empty when the window is."""
    if not window.snaps:
        return {}
    t, ctx, cands, success, steps, release = [], {k: [] for k in keys}, [], [], [], []
    for b, (snap, frames, decision, step) in enumerate(window.snaps):
        k = len(decision.candidates)
        ok = np.zeros((k, config.repeats), bool)
        n = np.zeros((k, config.repeats), np.int32)
        xy = np.zeros((k, config.repeats), np.float32)
        for c in range(k):
            for r in range(config.repeats):
                ok[c, r], n[c, r], xy[c, r] = follow(
                    env, policy, snap, frames, decision.candidates[c], config.steps, seed=seed * 1_000 + b * 10 + r
                )
        t.append(step)
        for key in keys:
            ctx[key].append(decision.context[key])
        cands.append(decision.candidates)
        success.append(ok)
        steps.append(n)
        release.append(xy)
    out = {
        "branch__t": np.array(t, np.int32),
        "branch__candidates": np.stack(cands).astype(np.float16),
        "branch__success": np.stack(success),
        "branch__steps": np.stack(steps),
        "branch__release_xy": np.stack(release),
    }
    for key, v in ctx.items():
        v = np.stack(v)
        out[f"branch__ctx__{key}"] = v.astype(np.float16 if v.ndim >= 4 else np.float32)
    return out


def follow(
    env, policy, snap: dict, frames: list, chunk: np.ndarray, steps: int, seed: int, num_candidates: int = 1
) -> tuple[bool, int, float]:
    """Restore ``snap``, execute ``chunk`` and then the policy's own samples (candidate 0 of
    ``num_candidates`` a decision, ``seed``-ed) until the env reports success or ``steps`` steps
    ran: (success, steps run, the object's xy distance to the target where it was first let go,
    NaN if never). The distance is privileged state, kept for the critic report; no learner reads it."""
    u = env.unwrapped
    u.restore(snap)
    agent = ChunkAgent(policy, None, selector="single", num_candidates=num_candidates, seed=seed)
    agent.start_from(frames, chunk)
    released = float("nan")
    for n in range(1, steps + 1):
        obs, _, _, _, info = env.step(agent.pop_action())
        agent.observe(obs)
        if np.isnan(released) and not u.is_holding():
            released = u.object_to_target_xy()
        if bool(np.asarray(info["success"]).reshape(-1)[0]):
            return True, n, released
    return False, steps, released


def branch_returns(success: np.ndarray, steps: np.ndarray, step_gamma: float) -> np.ndarray:
    """(B, K) Monte-Carlo return of each branched candidate: the mean over its continuations of
    ``step_gamma^(n-1)`` for one rewarded at its n-th step, 0 for one that was not (as
    :func:`workbench.models.critic.refit.mc_returns` counts an episode's decisions)."""
    return np.where(success, step_gamma ** (steps.astype(np.float64) - 1), 0.0).mean(axis=-1).astype(np.float32)


__all__ = ["BranchConfig", "ReleaseWindow", "branch_returns", "follow", "opens_gripper", "run_branches"]
