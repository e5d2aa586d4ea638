"""`workbench pipeline`: collect -> train-policy -> train-critic (uncertainty), skipping finished stages.

Each stage is the other verbs' own ``run()`` called in-process with this verb's ``--scale``
(and ``--device``); a stage whose output is complete is skipped, an interrupted one is resumed
(the verbs resume from what the run folder holds). The UI's smoke button calls this.
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Sequence

from workbench.vocabulary import Aggregation, Scale

STAGES = ("collect", "train-policy", "train-critic")


@dataclass
class PipelineArgs:
    """Run the method's whole training pipeline in one run folder, skipping what is done."""

    run_dir: Path
    """Run folder (created if missing): demos/, policy/, critic-uncertainty/."""
    scale: Scale = "smoke"
    """Preset passed to every stage (smoke: minutes on CPU, cpu: hours, paper: GPU)."""
    device: Literal["cpu", "cuda"] = "cpu"
    """Torch device of the training stages."""
    aggregation: Aggregation = "uncertainty"
    """Critic aggregation of the train-critic stage (the method: uncertainty)."""
    progress: bool = True
    """Show the stages' progress bars."""


def _args(cls, **values):
    """An instance of a verb's dataclass with those of ``values`` it has (verbs differ in flags)."""
    names = {f.name for f in dataclasses.fields(cls)}
    return cls(**{k: v for k, v in values.items() if k in names})


def demos_done(run_dir: Path) -> bool:
    from workbench.data.demos import find_trajectory

    try:
        path = find_trajectory(run_dir)
    except FileNotFoundError:
        return False
    return path.with_suffix(".json").exists()


def policy_done(run_dir: Path) -> bool:
    """The newest policy checkpoint reached the step count it was trained for."""
    from workbench.models.checkpoint import latest_checkpoint

    root = Path(run_dir) / "policy"
    ckpt = latest_checkpoint(root) if root.is_dir() else None
    if ckpt is None:
        return False
    meta = json.loads((ckpt / "config.json").read_text())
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


def run_collect(run_dir: Path, scale: str, progress: bool = True, **extra) -> None:
    from workbench.commands import collect

    collect.run(_args(collect.CollectArgs, run_dir=Path(run_dir), scale=scale, progress=progress, resume=True, **extra))


def run_train_policy(run_dir: Path, scale: str, device: str = "cpu", progress: bool = True) -> None:
    from workbench.commands import train_policy

    train_policy.run(_args(train_policy.TrainPolicyArgs, run_dir=Path(run_dir), scale=scale, device=device,
                           resume=True, progress=progress))


def run_train_critic(run_dir: Path, scale: str, aggregation: str = "uncertainty", device: str = "cpu",
                     progress: bool = True) -> None:
    from workbench.commands import train_critic

    train_critic.run(_args(train_critic.TrainCriticArgs, run_dir=Path(run_dir), scale=scale, aggregation=aggregation,
                           device=device, resume=(Path(run_dir) / f"critic-{aggregation}").exists(),
                           progress=progress))


def run_stages(run_dir: Path, scale: str, device: str = "cpu", aggregation: str = "uncertainty",
               stages: Sequence[str] = STAGES, progress: bool = True, collect_extra: dict | None = None) -> list[str]:
    """Run the ``stages`` that are not finished; returns the names of those that ran."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    ran = []
    for stage in stages:
        if stage == "collect":
            if demos_done(run_dir):
                print(f"pipeline: collect done ({run_dir / 'demos'}), skipped")
                continue
            run_collect(run_dir, scale, progress, **(collect_extra or {}))
        elif stage == "train-policy":
            if policy_done(run_dir):
                print(f"pipeline: train-policy done ({run_dir / 'policy'}), skipped")
                continue
            run_train_policy(run_dir, scale, device, progress)
        elif stage == "train-critic":
            if critic_done(run_dir, aggregation):
                print(f"pipeline: train-critic done ({run_dir / ('critic-' + aggregation)}), skipped")
                continue
            run_train_critic(run_dir, scale, aggregation, device, progress)
        else:
            raise ValueError(f"unknown pipeline stage {stage!r}; expected one of {STAGES}")
        ran.append(stage)
    return ran


def run(args: PipelineArgs) -> None:
    ran = run_stages(args.run_dir, args.scale, args.device, args.aggregation, progress=args.progress)
    print(f"pipeline: {args.run_dir} complete ({', '.join(ran) if ran else 'nothing left to run'})")
