"""The training stages of a run folder, each skipped when its output is complete.

collect -> train-policy -> train-critic -> rollouts -> refit-critic, at a scale's presets: the
library layer that ``workbench pipeline``, ``workbench experiment`` (:mod:`workbench.experiments.run`)
and the page's jobs share. A stage whose output is complete is skipped; an interrupted one resumes from what
the run folder holds (collection shards, policy checkpoints, finished planning iterations).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

#: ``rollouts`` records the agent's own decisions in the training layouts and ``refit-critic`` fits
#: the critic on them (workbench/runners/explore.py, workbench/models/critic/refit.py): the refit
#: critic with the gate of DEFAULT_PESSIMISM was the best critic on the development block
#: (results/cpu/critic/README.md).
STAGES = ("collect", "train-policy", "train-critic", "rollouts", "refit-critic")


def demos_done(run_dir: Path) -> bool:
    """The run's merged trajectory file and its JSON exist."""
    from workbench.data.demos import find_trajectory

    try:
        path = find_trajectory(run_dir)
    except FileNotFoundError:
        return False
    return path.with_suffix(".json").exists()


def policy_done(run_dir: Path) -> bool:
    """The newest policy checkpoint reached the step count it was trained for."""
    from workbench.models.policy_run import policy_checkpoint_meta

    meta = policy_checkpoint_meta(run_dir)
    if meta is None:
        return False
    target = meta.get("extra", {}).get("train_config", {}).get("steps")
    return target is not None and int(meta.get("step", -1)) >= int(target)


def critic_done(run_dir: Path, aggregation: str) -> bool:
    """All planning iterations of the critic are finished (``state.json`` of train_critic)."""
    from workbench.models.train_critic import finished_iterations, output_dir

    out = output_dir(run_dir, aggregation)
    state = out / "state.json"
    if not state.exists():
        return False
    cfg = json.loads(state.read_text()).get("config", {})
    # every aggregation (``none`` included) trains the same number of iterations
    iterations = int(cfg.get("iterations", 0))
    done = finished_iterations(out)
    return bool(done) and max(done) >= iterations


def rollouts_done(run_dir: Path) -> bool:
    """Every episode the run's rollouts were started for is recorded (``summary.json`` is written
    after the last)."""
    from workbench.runners.explore import read_rollouts, rollouts_dir

    out = rollouts_dir(run_dir)
    try:
        config = json.loads((out / "manifest.json").read_text())["config"]
        json.loads((out / "summary.json").read_text())
    except (OSError, ValueError, KeyError):
        return False
    return len(read_rollouts(out, keys=())) >= len(config["envs"]) * int(config["episodes"])


def refit_done(run_dir: Path, aggregation: str = "uncertainty") -> bool:
    """The newest checkpoint of the run's critic is a refit on rollouts."""
    from workbench.models.checkpoint import latest_checkpoint
    from workbench.models.critic.model import CHECKPOINT_SUBDIR
    from workbench.vocabulary import RunPaths

    latest = latest_checkpoint(RunPaths(run_dir).critic(aggregation) / CHECKPOINT_SUBDIR)
    if latest is None:
        return False
    return bool(json.loads((latest / "config.json").read_text()).get("config", {}).get("extra", {}).get("refit"))


def record_rollouts(run_dir: Path, scale: str, device: str = "cpu", progress: bool = True) -> None:
    """Record (or resume) the agent's rollouts at ``scale``'s preset, on the cores left free."""
    from workbench.runners.explore import collect_rollouts, preset_config, rollouts_dir

    collect_rollouts(
        run_dir,
        preset_config(run_dir, scale),
        device=device,
        workers=2,
        resume=rollouts_dir(run_dir).exists(),
        progress=progress,
    )


def collect_demos(run_dir: Path, scale: str, progress: bool = True, **overrides) -> Path:
    """Collect (or resume) the run's demos at ``scale`` (CollectConfig ``overrides``)."""
    from workbench.data.collect import collect, preset_config

    return collect(preset_config(run_dir, scale, resume=True, **overrides), progress=progress)


def train_policy(
    run_dir: Path,
    scale: str,
    device: str = "cpu",
    progress: bool = True,
    normalization_from: Path | None = None,
    **overrides,
) -> None:
    """Train (or resume) the run's policy at ``scale`` (``overrides``: fields of
    :class:`~workbench.models.policy_run.PolicyOverrides`; ``normalization_from``: a run whose
    policy's normalisation statistics it takes instead of fitting its own)."""
    from workbench.models.policy_run import PolicyOverrides, train_run_policy

    train_run_policy(
        Path(run_dir),
        scale,
        device,
        resume=True,
        progress=progress,
        overrides=PolicyOverrides(**overrides),
        normalization_from=normalization_from,
    )


def train_critic(
    run_dir: Path, scale: str, aggregation: str = "uncertainty", device: str = "cpu", progress: bool = True, **overrides
) -> None:
    """Train (or resume) the run's ``aggregation`` critic at ``scale`` (``overrides``: fields of
    :class:`~workbench.models.critic_run.CriticOverrides`)."""
    from workbench.models.critic_run import CriticOverrides, train_run_critic
    from workbench.vocabulary import RunPaths

    train_run_critic(
        Path(run_dir),
        scale,
        aggregation,
        device,
        resume=RunPaths(run_dir).critic(aggregation).exists(),
        progress=progress,
        overrides=CriticOverrides(**overrides),
    )


def refit_critic(run_dir: Path, aggregation: str = "uncertainty", device: str = "cpu", progress: bool = True) -> None:
    """Refit the run's critic on its rollouts (workbench/models/critic/refit.py, default settings)."""
    from workbench.models.critic.refit import refit_critic as refit
    from workbench.runners.explore import rollouts_dir

    refit(run_dir, rollouts_dir(run_dir), aggregation, device=device, progress=progress)


def run_stages(
    run_dir: Path,
    scale: str,
    device: str = "cpu",
    aggregation: str = "uncertainty",
    stages: Sequence[str] = STAGES,
    progress: bool = True,
    collect_extra: dict | None = None,
) -> list[str]:
    """Run the ``stages`` that are not finished; returns the names of those that ran."""
    from workbench.vocabulary import RunPaths

    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    critic_dir = RunPaths(run_dir).critic(aggregation)
    # stage -> (is it done, the folder it writes, how to run it)
    table = {
        "collect": (
            lambda: demos_done(run_dir),
            run_dir / "demos",
            lambda: collect_demos(run_dir, scale, progress, **(collect_extra or {})),
        ),
        "train-policy": (
            lambda: policy_done(run_dir),
            run_dir / "policy",
            lambda: train_policy(run_dir, scale, device, progress),
        ),
        "train-critic": (
            lambda: critic_done(run_dir, aggregation),
            critic_dir,
            lambda: train_critic(run_dir, scale, aggregation, device, progress),
        ),
        "rollouts": (
            lambda: rollouts_done(run_dir) or refit_done(run_dir, aggregation),
            run_dir / "rollouts",
            lambda: record_rollouts(run_dir, scale, device, progress),
        ),
        "refit-critic": (
            lambda: refit_done(run_dir, aggregation),
            critic_dir,
            lambda: refit_critic(run_dir, aggregation, device, progress),
        ),
    }
    ran = []
    for stage in stages:
        if stage not in table:
            raise ValueError(f"unknown pipeline stage {stage!r}; expected one of {STAGES}")
        if stage in ("rollouts", "refit-critic") and aggregation != "uncertainty":
            print(f"pipeline: {stage} is the method's (uncertainty) critic's, skipped for {aggregation}")
            continue
        done, where, run = table[stage]
        if done():
            print(f"pipeline: {stage} done ({where}), skipped")
            continue
        run()
        ran.append(stage)
    return ran


__all__ = [
    "STAGES",
    "collect_demos",
    "critic_done",
    "demos_done",
    "policy_done",
    "record_rollouts",
    "refit_done",
    "refit_critic",
    "rollouts_done",
    "run_stages",
    "train_critic",
    "train_policy",
]
