"""What the page's scene session publishes and holds: the episode settings, the state and
decision views the panels read, the models it loaded, and the oracle driver that moves the robot
while there is no policy. Plain data and loaders, no thread: :mod:`workbench.panels.session`
owns the worker."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from workbench.vocabulary import AGGREGATIONS, RunPaths


@dataclass
class EpisodeSettings:
    """What the Scene panel's reset uses."""

    task: str = "nav-pick-nav-place"
    layout_seed: int = 0
    episode_seed: int = 0
    num_targets: int = 1
    agent_seed: int = 0
    """Seeds the agent's draws at reset, as an eval seed does (``seed`` of an episode record)."""
    max_steps: int | None = None
    """The episode ends unsuccessfully after this many steps (an eval's ``--max-steps``); None:
    the env's own limit."""


@dataclass
class DecisionView:
    """One decision as the panels show it (no env references: safe to use from any thread)."""

    number: int  # decisions since the last reset, from 1
    t: int  # env step at which it was made
    candidates: np.ndarray  # (K, H, 10)
    scores: np.ndarray | None  # (K,) critic scores (what the pick ranks), None without a critic
    chosen: int
    selector: str
    context: dict[str, np.ndarray]  # the (C, ...) observations the policy saw
    base_pose: np.ndarray  # (3,) x, y, yaw at decision time
    arm_qpos: np.ndarray  # (7,)
    base_paths: np.ndarray  # (K, H+1, 3) world xyz
    ee_paths: np.ndarray  # (K, H+1, 3) world xyz
    object_world: np.ndarray  # (3,)
    target_world: np.ndarray  # (3,)
    layout: Any  # HomeLayout (plain geometry, for the top-down figure)
    settings: EpisodeSettings
    decide_ms: float
    result_time: float = 0.0  # time.perf_counter() when the decision came back
    raw: Any = None  # the agent's Decision (for agent.rescore)


@dataclass
class SceneState:
    settings: EpisodeSettings
    t: int = 0
    playing: bool = False
    targets_done: int = 0
    success: bool = False
    finished: bool = False
    return_sum: float = 0.0
    step_ms: float = 0.0
    message: str = ""
    driver: str = ""  # who acts without a policy: "oracle expert (skill pick)", "" with a policy
    obs: dict[str, np.ndarray] = field(default_factory=dict)  # latest obs, batch dim dropped
    base_pose: np.ndarray = field(default_factory=lambda: np.zeros(3))  # x, y, yaw now


# ------------------------------------------------------------------------------------ models
@dataclass
class LoadedModels:
    policy: Any = None
    critics: dict[str, Any] = field(default_factory=dict)  # aggregation -> Critic
    message: str = ""


def load_models(run_dir: Path, device: str = "cpu") -> LoadedModels:
    """Policy from ``<run>/policy`` and every critic ``<run>/critic-<aggregation>`` that exists.
    Missing pieces are reported in ``message``, never raised: the page still opens."""
    out = LoadedModels()
    notes = []
    paths = RunPaths(run_dir)
    policy_dir = paths.policy
    if policy_dir.exists():
        try:
            from workbench.models.policy import FlowMatchingPolicy

            out.policy = FlowMatchingPolicy.from_checkpoint(policy_dir, device)
        except (FileNotFoundError, ValueError, KeyError, RuntimeError) as exc:  # RuntimeError: stale architecture
            notes.append(f"policy not loaded ({str(exc).splitlines()[0]})")
    else:
        notes.append(f"no policy checkpoint in {policy_dir} (run train-policy or the smoke pipeline)")
    for agg in AGGREGATIONS:
        d = paths.critic(agg)
        if d.is_dir() and any(d.iterdir()):
            try:
                from workbench.models.critic import Critic

                out.critics[agg] = Critic.from_checkpoint(d, device)
            except (FileNotFoundError, ValueError, KeyError, RuntimeError) as exc:
                notes.append(f"critic-{agg} not loaded ({str(exc).splitlines()[0]})")
    if not out.critics:
        notes.append(f"no critic checkpoint in {run_dir}/critic-* (run train-critic)")
    out.message = "; ".join(notes)
    return out


def critic_for_selector(models: LoadedModels, selector: str):
    """The critic whose aggregation matches the selector; random/single take any (scores for display)."""
    if selector in ("uncertainty", "softmax"):
        return models.critics.get(selector)
    for agg in AGGREGATIONS:
        if agg in models.critics:
            return models.critics[agg]
    return None


# ------------------------------------------------------------------------------------ oracle driver
class OracleDriver:
    """Without a policy the task plan's scripted experts drive (privileged, like the
    ``oracle-expert`` baseline), so the scene is never a statue before training."""

    def __init__(self, env, settings: EpisodeSettings):
        from workbench.scenes.experts import TASK_PLANS, OracleComposition

        self.oracle = OracleComposition(
            TASK_PLANS[settings.task], noise=None, seed=settings.episode_seed, num_targets=int(settings.num_targets)
        )
        self.oracle.reset(env, seed=settings.episode_seed)

    def act(self, env) -> np.ndarray:
        return np.asarray(self.oracle.act(env), np.float32).reshape(10)

    @property
    def description(self) -> str:
        """Who drives, for the status line."""
        o = self.oracle
        if o.failed:
            return f"oracle expert (skill {o.failed_mode} gave up; standing still)"
        if o.done:
            return "oracle expert (plan finished)"
        return f"oracle expert (skill {o.current_mode}, {o.index + 1}/{len(o.sequence)})"


# ------------------------------------------------------------------------------------ replays
def replay_comparison(state: SceneState, end_state: dict, record: dict) -> dict:
    """A replayed episode (its state now and :func:`~workbench.runners.rollout.episode_end_state`)
    against its eval record: steps, success, targets and the end state (largest base / object
    position difference in metres)."""
    s = state
    out = {
        "steps": (s.t, int(record["steps"])),
        "success": (s.success, bool(record["success"])),
        "targets_done": (s.targets_done, int(record.get("targets_done", 0))),
        "finished": s.finished,
    }
    end = record.get("end_state") or {}
    for key, dims in (("base_pose", 2), ("object", 3)):  # positions only: x, y of the base; the object's x, y, z
        if key in end:
            out[f"{key}_diff_m"] = float(np.abs(np.subtract(end_state[key][:dims], end[key][:dims])).max())
    out["matches"] = (
        s.finished
        and out["steps"][0] == out["steps"][1]
        and out["success"][0] == out["success"][1]
        and all(out.get(f"{k}_diff_m", 0.0) < 1e-3 for k in ("base_pose", "object"))
    )
    return out


__all__ = [
    "DecisionView",
    "EpisodeSettings",
    "LoadedModels",
    "OracleDriver",
    "SceneState",
    "critic_for_selector",
    "load_models",
    "replay_comparison",
]
