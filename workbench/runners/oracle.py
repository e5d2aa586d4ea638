"""Actors of the oracle-planner baselines: the privileged task plan executing scripted experts or BC skills.

* ``oracle-expert`` (:class:`OracleExpertActor`): :class:`~workbench.scenes.experts.plans.OracleComposition`
  runs the scripted experts of the task plan one after another, switching when an expert
  reports ``done``. It is the upper bound that stands in for the paper's "Oracle Planner + RL
  Skills". Without action noise it is deterministic, and it reads no images (it runs on a
  state-only env: no rendering).
* ``oracle-bc`` (:class:`OracleBCActor`): the same plan, but each behaviour mode is executed
  by a **BC skill**: one flow-matching policy per mode (the method's own
  :class:`~workbench.models.policy.FlowMatchingPolicy` class and training, on that mode's
  demonstrations only; the behaviour labels are read here and only here, to split the demos).
  Each skill runs like the method's agent with one candidate and no critic (K=1): sample one
  chunk, execute it. The oracle switches skills on the privileged sub-task success checks of
  :func:`workbench.scenes.subtasks.mode_success` (the check the sub-task envs end on), evaluated at every decision point (each
  ``execute_horizon`` steps), and fails an episode when a skill exceeds the plan's per-mode step
  limit (600): it "follows a fixed predefined plan and can fail when any individual skill
  execution fails".

Checkpoints: ``<run>/baselines/oracle-bc/<mode>/policy/``, trained from the demos that
:func:`workbench.models.baselines.bc.split_demos_by_mode` writes (a run folder per mode, so
``train-policy`` trains each skill unchanged).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from workbench.runners.agent import ChunkAgent
from workbench.scenes.subtasks import mode_start, mode_success


# ------------------------------------------------------------------------------------ oracle expert
class OracleExpertActor:
    """The oracle plan executing the scripted experts (privileged, state only)."""

    name = "oracle-expert"
    stochastic = False
    needs_depth = False
    depth_resolution = None

    def __init__(self, task: str, num_targets: int = 1):
        self.task = task
        self.num_targets = num_targets

    def reset(self, env, obs, seed):
        from workbench.scenes.experts import OracleComposition, plan_for

        self.oracle = OracleComposition(
            plan_for(self.task), noise=None, seed=0, num_targets=int(env.unwrapped.num_targets)
        )
        self.oracle.reset(env, seed=0)

    def act(self, env, obs):
        return self.oracle.act(env)

    def needs_observation(self) -> bool:
        return False

    def gave_up(self) -> bool:
        return self.oracle.failed

    def failure_reason(self, env) -> str | None:
        if self.oracle.failed_mode:
            return f"skill {self.oracle.failed_mode} failed"
        mode = self.oracle.current_mode
        return f"in skill {mode}" if mode else None

    def summary(self) -> dict:
        return {"skills_run": self.oracle.index + (0 if self.oracle.done else 1)}


# ------------------------------------------------------------------------------------ oracle BC
class OracleBCActor:
    """The oracle plan executing one BC skill policy per behaviour mode (see module docstring)."""

    name = "oracle-bc"
    stochastic = True
    needs_depth = True

    def __init__(
        self,
        task: str,
        policies: dict,
        device: str = "cpu",
        execute_horizon: int | None = None,
        mode_step_limit: int | None = None,
    ):
        from workbench.scenes.experts import plan_for

        self.task = task
        self.plan = plan_for(task)
        missing = [m for m in set(self.plan.sequence(2)) if m not in policies]
        if missing:
            raise ValueError(f"oracle-bc for {task}: no BC skill for mode(s) {sorted(missing)}")
        self.agents = {
            m: ChunkAgent(p, None, selector="single", num_candidates=1, execute_horizon=execute_horizon, device=device)
            for m, p in policies.items()
        }
        first = next(iter(policies.values()))
        self.depth_resolution = int(first.config.depth_shape[0])
        self.needs_depth = any(bool(p.config.depth_keys) for p in policies.values())
        self.mode_step_limit = mode_step_limit or self.plan.mode_step_limit

    def reset(self, env, obs, seed):
        self.sequence = self.plan.sequence(int(env.unwrapped.num_targets))
        self.env = env.unwrapped
        self.index, self.failed_mode, self.seed = 0, None, int(seed)
        self._start(obs)

    def _start(self, obs) -> None:
        mode = self.sequence[self.index]
        self.agent = self.agents[mode]
        self.agent.reset(obs, seed=self.seed * 1000 + self.index)
        self.mode_start = mode_start(self.env, mode)
        self.mode_steps = 0

    def act(self, env, obs):
        agent = self.agent
        at_decision = agent.actions_left == 0
        if at_decision and self.failed_mode is None and self.index < len(self.sequence):
            if mode_success(self.env, self.mode_start):  # the oracle hands over at a decision point
                self.index += 1
                if self.index < len(self.sequence):
                    self._start(obs)
                    return self.agent.act(obs)
            elif self.mode_steps >= self.mode_step_limit:
                self.failed_mode = self.sequence[self.index]
        if self.failed_mode is not None or self.index >= len(self.sequence):
            a = np.zeros(10, np.float32)
            a[9] = -1.0 if env.unwrapped.is_holding() else 1.0
            return a
        self.mode_steps += 1
        return agent.act(obs)

    def needs_observation(self) -> bool:
        return self.agent.needs_observation()

    def gave_up(self) -> bool:
        return self.failed_mode is not None

    def failure_reason(self, env) -> str | None:
        if self.failed_mode is not None:
            return f"skill {self.failed_mode} exceeded {self.mode_step_limit} steps"
        if self.index < len(self.sequence):
            return f"in skill {self.sequence[self.index]}"
        return None

    def summary(self) -> dict:
        return {"skills_run": min(self.index + 1, len(self.sequence)), "failed_mode": self.failed_mode}


def load_oracle_bc_actor(
    run_dir: Path | str, task: str, device: str = "cpu", execute_horizon: int | None = None
) -> OracleBCActor:
    from workbench.models.baselines.bc import bc_skill_dir
    from workbench.models.policy import FlowMatchingPolicy
    from workbench.scenes.experts import plan_for

    policies = {}
    for mode in sorted(set(plan_for(task).sequence(2))):
        d = bc_skill_dir(run_dir, mode)
        if not (d / "policy").exists():
            raise FileNotFoundError(
                f"{d}/policy: no BC skill for mode {mode!r} (run `workbench experiment table1` "
                f"or `workbench experiment skills` first)"
            )
        policies[mode] = FlowMatchingPolicy.from_checkpoint(d, device)
    return OracleBCActor(task, policies, device, execute_horizon)


__all__ = ["OracleBCActor", "OracleExpertActor", "load_oracle_bc_actor"]
