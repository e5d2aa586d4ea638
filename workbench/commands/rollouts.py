"""`workbench rollouts`: run the current agent in the training layouts and record its decisions.

Reads ``<run>/policy`` and ``<run>/critic-uncertainty``; writes ``<run>/rollouts/`` (or ``--out``):
for every decision its K candidates, the critic's scores, the chunk executed and the episode's
outcome, for ``workbench train-critic --refit`` to fit the critic on real outcomes. Never
evaluation seeds (workbench/runners/explore.py says which). Resumable: finished episodes are kept.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from workbench.vocabulary import Scale


@dataclass
class RolloutsArgs:
    """Record the agent's own rollouts (policy frozen; exploring among its K candidates)."""

    run_dir: Path
    """Run folder with policy/ and critic-uncertainty/."""
    scale: Scale = "smoke"
    """Preset of envs and episodes per env (smoke: 2 short episodes; cpu: 24 per env in all nine)."""
    episodes: int | None = None
    """Episodes per env (default: the preset's)."""
    envs: tuple[str, ...] | None = None
    """Envs to run in: behaviour modes (sub-task envs) and tasks (default: the preset's)."""
    explore: float = 0.5
    """Probability a decision executes the critic's argmax instead of the policy's own sample."""
    max_steps: int | None = None
    """Step limit of every episode (default: the preset's; none: each env's own)."""
    episode_seed_start: int | None = None
    """First episode seed (default 300,000,000: the rollout block, disjoint from demos, evaluation and the
    200,000,000 development block; give 200,000,000 for held-out rollouts of a critic report)."""
    branch_decisions: int = 0
    """Release decisions an episode of a task or place branched from: every candidate run from the saved
    state, then the policy's own samples (workbench/runners/branches.py; 0: none)."""
    branch_steps: int = 200
    """Steps a branch runs at most."""
    branch_repeats: int = 1
    """Continuations a branched candidate, each with its own noise seed."""
    out: Path | None = None
    """Output folder (default <run>/rollouts)."""
    workers: int = 1
    """Episode processes (the numeric mode keeps one torch thread in each)."""
    device: Literal["cpu", "cuda"] = "cpu"
    resume: bool = False
    """Continue an interrupted collection (the same settings and models)."""
    progress: bool = True


def run(args: RolloutsArgs) -> None:
    from workbench.runners.explore import collect_rollouts, preset_config
    from workbench.system.checks import check_positive, check_run_dir

    check_run_dir(args.run_dir)
    check_positive("--episodes", args.episodes)
    check_positive("--workers", args.workers)
    check_positive("--max-steps", args.max_steps)
    config = preset_config(
        args.run_dir,
        args.scale,
        envs=args.envs or None,
        episodes=args.episodes,
        explore=args.explore,
        max_steps=args.max_steps,
        episode_seed_start=args.episode_seed_start,
        branch_decisions=args.branch_decisions,
        branch_steps=args.branch_steps,
        branch_repeats=args.branch_repeats,
    )
    summary = collect_rollouts(
        args.run_dir,
        config,
        out_dir=args.out,
        device=args.device,
        workers=args.workers,
        resume=args.resume,
        progress=args.progress,
    )
    print(
        f"rollouts: {summary['episodes']} episodes, {summary['decisions']} decisions, "
        f"{summary['episodes_wall_s']:.0f} s of episodes ({summary['wall_s_this_call']:.0f} s this call)"
    )
    for env, s in summary["per_env"].items():
        print(
            f"  {env}: {s['successes']}/{s['episodes']} succeeded, {s['overrides']} of {s['decisions']} decisions "
            f"executed the critic's pick over the policy's sample"
            + (f", {s['branched']} release decisions branched" if s.get("branched") else "")
        )
