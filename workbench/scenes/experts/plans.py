"""Task plans (the sequence of behaviour modes per task) and the oracle composition that runs the
scripted experts one after another in a full-task env.

In the style of MS-HAB's task plans, but as plain dataclasses: a :class:`TaskPlan` lists the
modes; :class:`OracleComposition` is a policy (``reset(env)``, ``act(env)``) that switches to the
next mode's expert as soon as the current one reports ``done``, and records the per-step skill
label (used by ``collect --full-task`` for the Skill-Transformer baseline and by the
``oracle-expert`` eval method). With ``num_targets > 1`` (chained targets) the pick-and-place
cycle repeats after each placement.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from workbench.scenes import tasks
from workbench.scenes.experts.base import NoiseConfig, act_labelled, compose_action
from workbench.scenes.subtasks import ANY_EPISODE_ENV_ID, SubTaskEnv  # noqa: F401  (re-exported)

SUBTASK_STEP_LIMIT = SubTaskEnv.MAX_STEPS


@dataclass(frozen=True)
class TaskPlan:
    """The behaviour modes a task runs, in order, and what repeats for chained targets."""

    task: str
    modes: tuple[str, ...]
    repeat: tuple[str, ...] = ("nav_to_pick", "pick", "nav_to_place", "place")
    mode_step_limit: int = SUBTASK_STEP_LIMIT

    def sequence(self, num_targets: int = 1) -> list[str]:
        return list(self.modes) + list(self.repeat) * (num_targets - 1)


TASK_PLANS = {task: TaskPlan(task, modes) for task, modes in tasks.TASK_MODES.items()}


def plan_for(name: str) -> TaskPlan:
    """The plan of a task, or the one-mode plan of a behaviour mode (per-mode evaluation)."""
    if name in TASK_PLANS:
        return TASK_PLANS[name]
    if name in tasks.BEHAVIOR_MODES:
        return TaskPlan(name, (name,), repeat=())
    raise ValueError(
        f"unknown task or behaviour mode {name!r}; expected one of {list(TASK_PLANS) + list(tasks.BEHAVIOR_MODES)}"
    )


@dataclass
class OracleComposition:
    """Runs the experts of a plan one after another. ``skills`` records the behaviour mode
    that produced each action (the per-step skill label)."""

    plan: TaskPlan
    noise: NoiseConfig | None = None
    seed: int = 0
    num_targets: int = 1
    skills: list[str] = field(default_factory=list)

    def reset(self, env, seed: int | None = None) -> None:
        from workbench.scenes.experts import make_expert

        self._seed = self.seed if seed is None else int(seed)
        self.sequence = self.plan.sequence(self.num_targets)
        self.experts = {m: make_expert(m, self.noise, self.seed) for m in set(self.sequence)}
        self.index = 0
        self.skills = []
        self.failed_mode: str | None = None
        self._mode_steps = 0
        self._start(env)

    def _start(self, env) -> None:
        ex = self.experts[self.sequence[self.index]]
        ex.reset(env, seed=self._seed * 100 + self.index)
        self._mode_steps = 0

    @property
    def current_mode(self) -> str | None:
        return self.sequence[self.index] if self.index < len(self.sequence) else None

    @property
    def done(self) -> bool:
        return self.index >= len(self.sequence)

    @property
    def failed(self) -> bool:
        return self.failed_mode is not None

    def act(self, env) -> np.ndarray:
        while not self.done and not self.failed:
            mode = self.sequence[self.index]
            ex = self.experts[mode]
            if ex.failed or self._mode_steps >= self.plan.mode_step_limit:
                self.failed_mode = mode
                break
            if ex.done:
                self.index += 1
                if not self.done:
                    self._start(env)
                continue
            self._mode_steps += 1
            self.skills.append(mode)
            action, self.label = act_labelled(ex, env)
            return action
        self.skills.append(self.sequence[min(self.index, len(self.sequence) - 1)])
        holding = env.unwrapped.is_holding()
        self.label = None
        return compose_action(0.0, 0.0, np.zeros(7), -1.0 if holding else 1.0)
