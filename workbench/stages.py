"""The training stages of a run folder, each skipped when its output is complete.

collect -> train-policy -> train-critic, at a scale's presets: the library layer that
``workbench pipeline``, ``workbench experiment`` (:mod:`workbench.experiments`) and the page's
jobs share. A stage whose output is complete is skipped; an interrupted one resumes from what
the run folder holds (collection shards, policy checkpoints, finished planning iterations).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

STAGES = ("collect", "train-policy", "train-critic")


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


def collect_demos(run_dir: Path, scale: str, progress: bool = True, **overrides) -> Path:
    """Collect (or resume) the run's demos at ``scale`` (CollectConfig ``overrides``)."""
    from workbench.data.collect import collect, preset_config

    return collect(preset_config(run_dir, scale, resume=True, **overrides), progress=progress)


def train_policy(run_dir: Path, scale: str, device: str = "cpu", progress: bool = True,
                 normalization_from: Path | None = None, **overrides) -> None:
    """Train (or resume) the run's policy at ``scale`` (``overrides``: fields of
    :class:`~workbench.models.policy_run.PolicyOverrides`; ``normalization_from``: a run whose
    policy's normalisation statistics it takes instead of fitting its own)."""
    from workbench.models.policy_run import PolicyOverrides, train_run_policy

    train_run_policy(Path(run_dir), scale, device, resume=True, progress=progress,
                     overrides=PolicyOverrides(**overrides), normalization_from=normalization_from)


def train_critic(run_dir: Path, scale: str, aggregation: str = "uncertainty", device: str = "cpu",
                 progress: bool = True, **overrides) -> None:
    """Train (or resume) the run's ``aggregation`` critic at ``scale`` (``overrides``: fields of
    :class:`~workbench.models.critic_run.CriticOverrides`)."""
    from workbench.models.critic_run import CriticOverrides, train_run_critic
    from workbench.vocabulary import RunPaths

    train_run_critic(Path(run_dir), scale, aggregation, device, resume=RunPaths(run_dir).critic(aggregation).exists(),
                     progress=progress, overrides=CriticOverrides(**overrides))


def run_stages(run_dir: Path, scale: str, device: str = "cpu", aggregation: str = "uncertainty",
               stages: Sequence[str] = STAGES, progress: bool = True, collect_extra: dict | None = None) -> list[str]:
    """Run the ``stages`` that are not finished; returns the names of those that ran."""
    from workbench.vocabulary import RunPaths

    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    ran = []
    for stage in stages:
        if stage == "collect":
            if demos_done(run_dir):
                print(f"pipeline: collect done ({run_dir / 'demos'}), skipped")
                continue
            collect_demos(run_dir, scale, progress, **(collect_extra or {}))
        elif stage == "train-policy":
            if policy_done(run_dir):
                print(f"pipeline: train-policy done ({run_dir / 'policy'}), skipped")
                continue
            train_policy(run_dir, scale, device, progress)
        elif stage == "train-critic":
            if critic_done(run_dir, aggregation):
                print(f"pipeline: train-critic done ({RunPaths(run_dir).critic(aggregation)}), skipped")
                continue
            train_critic(run_dir, scale, aggregation, device, progress)
        else:
            raise ValueError(f"unknown pipeline stage {stage!r}; expected one of {STAGES}")
        ran.append(stage)
    return ran


__all__ = ["STAGES", "collect_demos", "critic_done", "demos_done", "policy_done", "run_stages", "train_critic",
           "train_policy"]
