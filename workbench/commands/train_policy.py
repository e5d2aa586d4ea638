"""`workbench train-policy`: train the multi-modal flow-matching policy on a run's demos.

Reads ``<run>/demos`` (observations and actions only: the behaviour labels are never read)
and writes ``<run>/policy/`` (checkpoints with model, EMA weights, optimizer and step;
TensorBoard logs in ``tb/``). ``--resume`` continues the last checkpoint exactly; without it
an existing checkpoint is an error. Architecture and optimisation defaults come from
``--scale``; every flag given explicitly overrides its preset. See
:mod:`workbench.models.train_policy` and :mod:`workbench.models.policy.model`.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Optional

from workbench.models.policy_run import POLICY_FIELDS, SCALE_INPUTS, SCALES, TRAIN_FIELDS  # noqa: F401  (presets)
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
    inputs: Optional[Literal["state", "state+scan-nopath", "state+scan", "state+scan+vel", "state+depth",
                             "state+scan+depth", "paper"]] = None
    """Observation keys the policy reads (workbench.obs_spec.INPUT_SETS; default: the preset's).
    state: every low-dim key but the range scan; +scan: the base range scan; -nopath: without the
    map-derived goal and waypoint keys; +depth: both depth cameras; paper: the paper's four state
    keys and depth."""
    steps: Optional[int] = None
    """Total optimisation steps (default: the preset's; on --resume it may be raised to train longer)."""
    batch_size: Optional[int] = None
    """Samples per step (default: the preset's)."""
    lr: Optional[float] = None
    """Peak AdamW learning rate (default 3e-4)."""
    ema_decay: Optional[float] = None
    """Decay of the EMA weights used for sampling (default: the preset's)."""
    checkpoint_every: Optional[int] = None
    """Steps between checkpoints (default: the preset's)."""
    log_every: Optional[int] = None
    """Steps between TensorBoard points (default: the preset's)."""
    val_fraction: Optional[float] = None
    """Fraction of episodes held out for the validation loss (default 0.05)."""
    context: Optional[int] = None
    """C: observations per context (default 2)."""
    horizon: Optional[int] = None
    """H: actions per chunk (default 8)."""
    stride: Optional[int] = None
    """Steps between training samples of an episode (default 1)."""
    d_model: Optional[int] = None
    """Transformer width (default: the preset's)."""
    num_heads: Optional[int] = None
    """Attention heads (default: the preset's)."""
    condition_layers: Optional[int] = None
    """Self-attention layers over the condition tokens (default: the preset's)."""
    denoiser_layers: Optional[int] = None
    """Denoiser blocks over the action tokens (default: the preset's)."""
    ffn_mult: Optional[int] = None
    """MLP width of every block as a multiple of d_model (default: the preset's)."""
    integration_steps: Optional[int] = None
    """Default ODE steps per decision stored with the policy (default 10)."""
    integrator: Optional[Literal["euler", "midpoint"]] = None
    """Default ODE integrator stored with the policy (default euler)."""
    depth_max_m: Optional[float] = None
    """Depth clip in metres before normalisation (default 10)."""
    position_log_m: Optional[float] = None
    """Positions in the state are log-scaled beyond this many metres before normalisation (default 0.1; 0: off)."""
    log_angles: Optional[bool] = None
    """The goals' yaw sines get the same log map (default on)."""
    base_action_log: Optional[float] = None
    """The base commands (v, omega) are log-scaled beyond this many action units before normalisation
    (default 0: off; 0.02 measured neutral)."""
    state_fourier: Optional[tuple[float, ...]] = None
    """Wavelengths of the windowed sinusoids of the state's position and yaw dimensions (default:
    the preset's; see FlowPolicyConfig.state_fourier)."""
    max_episodes: Optional[int] = None
    """Train on the first N episodes of the dataset only."""
    threads: Optional[int] = None
    """torch CPU threads (default: torch's choice, one per core). On a 2-core machine shared with
    other jobs, 1 is much faster: measured 6x on a busy machine, as OpenMP threads wait for each other."""
    progress: bool = True
    """Show the tqdm progress bar."""


def run(args: TrainPolicyArgs) -> None:
    from workbench.atomic import check_positive, check_run_dir
    from workbench.commands.flags import FlagErrors
    from workbench.models.policy_run import train_run_policy

    check_run_dir(args.run_dir)
    check_positive("--max-episodes", args.max_episodes)
    if args.threads is not None:
        check_positive("--threads", args.threads)
        import torch

        torch.set_num_threads(args.threads)
    overrides = {k: getattr(args, k) for k in POLICY_FIELDS + TRAIN_FIELDS}
    with FlagErrors(TrainPolicyArgs, "FlowPolicyConfig", "PolicyTrainConfig"):
        train_run_policy(Path(args.run_dir), args.scale, args.device, resume=args.resume, seed=args.seed,
                         inputs=args.inputs, max_episodes=args.max_episodes, progress=args.progress, **overrides)
