"""Actors of every evaluated method, built from what a run folder holds.

==================  ===============================================================  ==========================
method              actor                                                            reads
==================  ===============================================================  ==========================
ours                ChunkAgent, K candidates, uncertainty-trained critic picks max Q  <run>/policy, critic-uncertainty
single              ChunkAgent, 1 candidate, no critic                               <run>/policy
random              ChunkAgent, K candidates, uniform pick                           <run>/policy
softmax             ChunkAgent, K candidates, softmax-trained critic picks max Q     <run>/policy, critic-softmax
oracle-expert       oracle task plan executing the scripted experts                  nothing (privileged)
oracle-bc           oracle task plan executing one BC policy per behaviour mode      <run>/baselines/oracle-bc/<mode>
skill-transformer   Skill-Transformer baseline trained for this task                 <run>/baselines/skill-transformer/<task>
==================  ===============================================================  ==========================
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch

from workbench.runners.agent import DEFAULT_PESSIMISM, ChunkAgent
from workbench.runners.rollout import AgentActor
from workbench.vocabulary import RunPaths

#: Candidates per decision of the multi-candidate methods (the paper's K).
DEFAULT_NUM_CANDIDATES = 16
AGENT_METHODS = {  # method -> (selector, critic aggregation or None, K or None for the default)
    "ours": ("uncertainty", "uncertainty", None),
    "single": ("single", None, 1),
    "random": ("random", None, None),
    "softmax": ("softmax", "softmax", None),
}


@dataclass
class ActorOptions:
    num_candidates: int = DEFAULT_NUM_CANDIDATES
    execute_horizon: int | None = None
    integration_steps: int | None = None
    device: str = "cpu"
    pessimism: float = DEFAULT_PESSIMISM
    critic_step: int | None = None
    """The critic's checkpoint step (None: its newest)."""


def load_policy(run_dir: Path, device: str):
    from workbench.models.policy import FlowMatchingPolicy

    return FlowMatchingPolicy.from_checkpoint(Path(run_dir), device)


def load_critic(run_dir: Path, aggregation: str, device: str, step: int | None = None):
    """The run's ``aggregation`` critic: its newest checkpoint, or the one of ``step``."""
    from workbench.models.checkpoint import step_folders
    from workbench.models.critic import Critic
    from workbench.models.critic.model import CHECKPOINT_SUBDIR

    path = RunPaths(run_dir).critic(aggregation)
    if not path.exists():
        raise FileNotFoundError(
            f"{path}: no critic (run `workbench train-critic --run-dir {run_dir} --aggregation {aggregation}` first)"
        )
    if step is not None:
        steps = {int(p.name.split("-")[-1]): p for p in step_folders(path / CHECKPOINT_SUBDIR)}
        if step not in steps:
            raise ValueError(f"--critic-step {step}: {path / CHECKPOINT_SUBDIR} has steps {sorted(steps)}")
        path = steps[step]
    return Critic.from_checkpoint(path, device)


def agent_actor(method: str, policy, critic, opts: ActorOptions) -> AgentActor:
    selector, _, k = AGENT_METHODS[method]
    agent = ChunkAgent(
        policy,
        critic,
        selector=selector,
        num_candidates=k or opts.num_candidates,
        execute_horizon=opts.execute_horizon,
        device=opts.device,
        integration_steps=opts.integration_steps,
        pessimism=opts.pessimism,
    )
    return AgentActor(agent, name=method)


def build_actor(method: str, run_dir: Path, task: str, opts: ActorOptions | None = None):
    """The actor of ``method`` for ``task`` from the checkpoints in ``run_dir`` (table above)."""
    opts = opts or ActorOptions()
    run_dir = Path(run_dir)
    if method in AGENT_METHODS:
        _, aggregation, _ = AGENT_METHODS[method]
        policy = load_policy(run_dir, opts.device)
        critic = load_critic(run_dir, aggregation, opts.device, opts.critic_step) if aggregation else None
        return agent_actor(method, policy, critic, opts)
    if method == "oracle-expert":
        from workbench.runners.oracle import OracleExpertActor

        return OracleExpertActor(task)
    if method == "oracle-bc":
        from workbench.runners.oracle import load_oracle_bc_actor

        return load_oracle_bc_actor(run_dir, task, opts.device, opts.execute_horizon)
    if method == "skill-transformer":
        from workbench.models.baselines.skill_transformer import load_skill_transformer_actor

        return load_skill_transformer_actor(run_dir, task, opts.device)
    raise ValueError(f"unknown method {method!r}")


def actor_depth_resolution(actor) -> int | None:
    """Depth resolution the actor's models were trained at (None: it reads no depth)."""
    return getattr(actor, "depth_resolution", None) or (
        int(actor.agent.policy.config.depth_shape[0]) if hasattr(actor, "agent") else None
    )


def set_torch_threads(device: str) -> None:
    """torch threads for episodes: the numeric mode's fixed count (workbench/numeric.py: one
    thread, whatever ``--workers`` is, so a record does not depend on how it was run), or in
    native mode the thread policy's share (workbench/threads.py)."""
    from workbench.system import numeric, threads

    if str(device).startswith("cpu"):
        numeric.configure_torch("episode", threads.torch_threads(max(1, min(2, torch.get_num_threads()))))
    else:
        numeric.configure_torch("episode", torch.get_num_threads())
