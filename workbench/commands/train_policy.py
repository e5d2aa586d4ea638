"""`workbench train-policy`: train the multi-modal flow-matching policy on a run's demos.

Reads ``<run>/demos`` (observations and actions only: the behaviour labels are never read)
and writes ``<run>/policy/`` (checkpoints with model, EMA weights, optimizer and step;
TensorBoard logs in ``tb/``). ``--resume`` continues the last checkpoint exactly; without it
an existing checkpoint is an error. Architecture and optimisation defaults come from
``--scale``; every flag given explicitly overrides its preset. See
:mod:`workbench.models.train_policy` and :mod:`workbench.models.policy.model`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal, Optional

import tyro

from workbench.models.policy_run import PolicyOverrides
from workbench.vocabulary import Scale


@dataclass
class TrainPolicyArgs:
    """Train the flow-matching policy on the unlabeled demos of a run."""

    run_dir: Path
    """Run folder: reads <run>/demos (from `workbench collect`), writes <run>/policy."""
    scale: Scale = "cpu"
    """Preset of architecture and steps (smoke: a minute or two on CPU, cpu: hours on 2 cores, paper: GPU)."""
    device: Literal["cpu", "cuda"] = "cpu"
    """Torch device."""
    resume: bool = False
    """Continue from the last checkpoint in <run>/policy (same optimizer state and step)."""
    seed: int = 0
    """Seed of initialisation, batches, noise and the train/validation split."""
    inputs: Optional[
        Literal[
            "state", "state+scan-nopath", "state+scan", "state+scan+vel", "state+depth", "state+scan+depth", "paper"
        ]
    ] = None
    """Observation keys the policy reads (workbench.obs_spec.INPUT_SETS; default: the preset's).
    state: every low-dim key but the range scan; +scan: the base range scan; -nopath: without the
    map-derived goal and waypoint keys; +depth: both depth cameras; paper: the paper's four state
    keys and depth."""
    overrides: Annotated[PolicyOverrides, tyro.conf.OmitArgPrefixes] = field(default_factory=PolicyOverrides)
    """Architecture and optimisation values over the preset (``--steps``, ``--d-model``, ...: the
    fields of workbench.models.policy_run.PolicyOverrides, flags without a prefix)."""
    max_episodes: Optional[int] = None
    """Train on the first N episodes of the dataset only."""
    normalization_from: Optional[Path] = None
    """Run folder whose policy's normalisation statistics a new policy takes instead of fitting them on
    these demos (the oracle-BC skills read their inputs on the main policy's scale); same inputs required."""
    threads: Optional[int] = None
    """torch CPU threads (default: the numeric mode's fixed count, workbench/numeric.py; in native
    mode the thread policy's share). On a 2-core machine shared with other jobs, 1 is much faster,
    as OpenMP threads wait for each other (docs/benchmarks.md, "Timings behind the presets and defaults")."""
    progress: bool = True
    """Show the tqdm progress bar."""


def run(args: TrainPolicyArgs) -> None:
    from workbench.commands.flags import FlagErrors
    from workbench.models.policy_run import train_run_policy
    from workbench.system.checks import check_positive, check_run_dir

    check_run_dir(args.run_dir)
    check_positive("--max-episodes", args.max_episodes)
    if args.threads is not None:
        check_positive("--threads", args.threads)

        os.environ["WORKBENCH_TORCH_THREADS"] = str(args.threads)  # over the numeric mode's count
    with FlagErrors(TrainPolicyArgs, PolicyOverrides, "FlowPolicyConfig", "PolicyTrainConfig"):
        train_run_policy(
            Path(args.run_dir),
            args.scale,
            args.device,
            resume=args.resume,
            seed=args.seed,
            inputs=args.inputs,
            max_episodes=args.max_episodes,
            progress=args.progress,
            overrides=args.overrides,
            normalization_from=args.normalization_from,
        )
