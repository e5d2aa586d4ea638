"""A run folder's policy training: the presets of each scale, resuming, and the demos it reads.

``workbench train-policy`` (flags) and :mod:`workbench.stages` (presets) both call
:func:`train_run_policy`; the training loop itself is :func:`workbench.models.train_policy.train_policy`.
Reads ``<run>/demos`` (observations and actions only: the behaviour labels are never read) and
writes ``<run>/policy/``. Errors name the fields of the configs (``FlowPolicyConfig.horizon``,
``max_episodes``); the command maps them to its flags.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Literal, Optional

from workbench.obs_spec import VELOCITY_KEYS
from workbench.presets import POLICY_INPUT_PRESETS, POLICY_PRESETS, check_scale


@dataclass
class PolicyOverrides:
    """FlowPolicyConfig and PolicyTrainConfig values over a scale's preset; None keeps the preset's
    (or, resuming, the checkpoint's). ``train-policy`` takes each as a flag of the same name."""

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
    full_chunks: Optional[bool] = None
    """Train only on chunks whose H actions all happened (default; --no-full-chunks end-pads them with
    zero deltas, ManiSkill's diffusion-policy convention)."""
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
    (default 0: off; docs/findings.md, "Base commands not log-scaled")."""
    state_fourier: Optional[tuple[float, ...]] = None
    """Wavelengths of the windowed sinusoids of the state's position and yaw dimensions (default:
    the preset's; see FlowPolicyConfig.state_fourier)."""

    def split(self) -> tuple[dict, dict]:
        """(FlowPolicyConfig values, PolicyTrainConfig values) that are set."""
        from workbench.models.policy import FlowPolicyConfig

        policy_names = {f.name for f in fields(FlowPolicyConfig)}
        given = {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None}
        return (
            {k: v for k, v in given.items() if k in policy_names},
            {k: v for k, v in given.items() if k not in policy_names},
        )


def input_keys(scale: str, inputs: str | None = None) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(state keys, depth keys) of the input set ``inputs``, or of the scale's preset."""
    from workbench.obs_spec import INPUT_SETS

    check_scale(scale)
    name = inputs or POLICY_INPUT_PRESETS[scale]
    if name not in INPUT_SETS:
        raise ValueError(f"inputs must be one of {tuple(INPUT_SETS)}, got {name!r}")
    return INPUT_SETS[name]


def build_configs(
    scale: str,
    depth_shape: tuple[int, int],
    depth_keys: tuple[str, ...],
    state_keys: tuple[str, ...] | None = None,
    seed: int = 0,
    overrides: PolicyOverrides | None = None,
):
    """(FlowPolicyConfig, PolicyTrainConfig) of a fresh run: the preset, then ``overrides``."""
    from workbench.data.episodes import STATE_KEYS
    from workbench.models.policy import FlowPolicyConfig
    from workbench.models.train_policy import PolicyTrainConfig

    check_scale(scale)
    policy_values, train_values = (dict(v) for v in POLICY_PRESETS[scale])
    policy_over, train_over = (overrides or PolicyOverrides()).split()
    policy_values["state_keys"] = tuple(state_keys or STATE_KEYS)
    policy_values.update(policy_over)
    train_values.update(train_over)
    return (
        FlowPolicyConfig(depth_shape=depth_shape, depth_keys=depth_keys, **policy_values),
        PolicyTrainConfig(seed=seed, **train_values),
    )


def resumed_configs(checkpoint: Path, seed: int = 0, overrides: PolicyOverrides | None = None):
    """The configs stored in ``checkpoint`` with ``overrides`` on top (an architecture value that
    disagrees is then reported by the training loop)."""
    from workbench.models.policy import FlowPolicyConfig
    from workbench.models.train_policy import PolicyTrainConfig

    meta = json.loads((checkpoint / "config.json").read_text())
    policy_over, train_over = (overrides or PolicyOverrides()).split()
    policy_values = {**meta["config"], **policy_over}
    # a run from before full_chunks existed trained on end-padded chunks: it resumes that way
    train_values = {"full_chunks": False, **meta.get("extra", {}).get("train_config", {}), **train_over, "seed": seed}
    return FlowPolicyConfig.from_dict(policy_values), PolicyTrainConfig.from_dict(train_values)


def load_demos(
    run_dir: Path,
    depth_keys: tuple[str, ...],
    depth_shape: tuple[int, int] | None,
    max_episodes: int | None,
    state_keys: tuple[str, ...] | None = None,
):
    """The run's episodes (never labels) with every observation key checked; the depth shape is
    the dataset's unless given. Returns (trajectory path, episodes, depth shape)."""
    from workbench.data.demos import find_trajectory, load_episodes
    from workbench.data.episodes import DEPTH_KEYS, STATE_KEYS, validate_obs_keys

    state_keys = state_keys or STATE_KEYS
    path = find_trajectory(run_dir)
    episodes = load_episodes(path, state_keys=state_keys)
    if max_episodes is not None:
        if max_episodes < 1:
            raise ValueError(f"max_episodes must be >= 1, got {max_episodes}")
        episodes = episodes[:max_episodes]
    if not episodes:
        raise ValueError(f"{path}: holds no episodes")
    if depth_shape is None:
        first = episodes[0]
        for key in depth_keys:
            if key not in first.obs:
                raise ValueError(f"{path}:traj_{first.episode_id}: observation key '{key}' missing")
        # a depth-free policy still records the dataset's resolution (the eval renders at it for videos)
        shape_key = depth_keys[0] if depth_keys else next((k for k in DEPTH_KEYS if k in first.obs), None)
        depth_shape = tuple(int(s) for s in first.obs[shape_key].shape[1:]) if shape_key else (64, 64)
    for ep in episodes:
        validate_obs_keys(
            ep.obs,
            depth_shape if depth_keys else None,
            f"{path}:traj_{ep.episode_id}",
            state_keys=state_keys,
            depth_keys=depth_keys,
        )
    return path, episodes, tuple(depth_shape)


def policy_checkpoint_meta(run_dir: Path) -> dict | None:
    """The ``config.json`` of the run's newest policy checkpoint, or None without one."""
    from workbench.models.checkpoint import latest_checkpoint
    from workbench.models.policy.model import RUN_SUBDIR

    root = Path(run_dir) / RUN_SUBDIR
    ckpt = latest_checkpoint(root) if root.is_dir() else None
    return None if ckpt is None else json.loads((ckpt / "config.json").read_text())


def policy_epochs(run_dir: Path) -> float:
    """Epochs the run's finished policy made of its training samples (steps x batch / samples)."""
    meta = policy_checkpoint_meta(run_dir)
    if meta is None:
        raise FileNotFoundError(f"{Path(run_dir) / 'policy'}: no policy checkpoint to take the epochs from")
    extra = meta.get("extra", {})
    train = extra.get("train_config", {})
    return float(train["steps"]) * float(train["batch_size"]) / float(extra["num_train_samples"])


def bc_steps_for_epochs(run_dir: Path, epochs: float, scale: str) -> int:
    """Steps at ``scale``'s batch size that make ``epochs`` passes over the training part of the
    run's demos (every decision time of an episode with a whole chunk after it is a sample; the
    preset's validation share held out)."""
    from workbench.data.demos import find_trajectory
    from workbench.models.train_policy import PolicyTrainConfig

    check_scale(scale)
    meta = json.loads(find_trajectory(run_dir).with_suffix(".json").read_text())
    from workbench.models.policy import FlowPolicyConfig

    horizon = int(POLICY_PRESETS[scale][0].get("horizon", FlowPolicyConfig().horizon))
    full = POLICY_PRESETS[scale][1].get("full_chunks", PolicyTrainConfig().full_chunks)
    samples = sum(
        max(int(e["elapsed_steps"]) - horizon + 1, 1) if full else int(e["elapsed_steps"]) for e in meta["episodes"]
    )
    train = {
        **{"batch_size": PolicyTrainConfig().batch_size, "val_fraction": PolicyTrainConfig().val_fraction},
        **POLICY_PRESETS[scale][1],
    }
    return max(1, math.ceil(epochs * samples * (1 - train["val_fraction"]) / train["batch_size"]))


def normalizer_state_of(source_run: Path, policy_config) -> dict:
    """The normalisation statistics (``normalizer.*`` tensors) of ``source_run``'s newest policy,
    for a policy of ``policy_config`` that is to read its inputs on the same scale.

    Why the BC skills take the main policy's: fitted on one mode's demos alone, a key that mode
    holds nearly constant gets a tiny scale, and a hand-over that moves it a little blows the
    input up: the nav_to_place skill's demos all start from the sub-task's exact snap of the object
    to the hand, so after a real grasp the held object's offset read thousands of its stds, every
    chunk drove the same way, and the oracle-BC plan lost nav_to_place after every pick while
    passing the nav-place episodes, which start from the snap (evidence: docs/findings.md,
    "The BC skills read the main policy's scale"). The statistics use no labels (the main
    policy's are fitted on every demo)."""
    from workbench.models.checkpoint import latest_checkpoint, load_checkpoint
    from workbench.models.normalization import config_options
    from workbench.models.policy.config import FlowPolicyConfig
    from workbench.models.policy.model import CHECKPOINT_KIND, RUN_SUBDIR

    root = Path(source_run) / RUN_SUBDIR
    ckpt_dir = latest_checkpoint(root) if root.is_dir() else None
    if ckpt_dir is None:
        raise FileNotFoundError(f"{root}: no policy checkpoint to take the normalisation statistics from")
    ckpt = load_checkpoint(ckpt_dir, "cpu", kind=CHECKPOINT_KIND)
    source = FlowPolicyConfig.from_dict(ckpt.config)

    def inputs(c) -> dict:  # what the policy's Normalizer is built from
        return {**config_options(c), "state_fourier": tuple(c.state_fourier), "fourier_window_m": c.fourier_window_m}

    mine, theirs = inputs(policy_config), inputs(source)
    diff = [k for k in mine if mine[k] != theirs[k]]
    if diff:
        raise ValueError(
            f"{ckpt_dir}: its policy reads its inputs differently ({', '.join(diff)}); "
            "normalisation statistics can only be shared between policies with the same inputs"
        )
    return {k: v for k, v in ckpt.tensors["model"].items() if k.startswith("normalizer.")}


def train_run_policy(
    run_dir: Path,
    scale: str = "cpu",
    device: str = "cpu",
    resume: bool = False,
    seed: int = 0,
    inputs: str | None = None,
    max_episodes: int | None = None,
    progress: bool = True,
    overrides: PolicyOverrides | None = None,
    normalization_from: Path | None = None,
):
    """Train (or, with ``resume``, continue) the policy of ``run_dir`` at the ``scale`` preset with
    ``overrides``; returns the training loop's result. A checkpoint without ``resume`` is an error.
    ``normalization_from``: a run folder whose policy's normalisation statistics a new policy takes
    instead of fitting its own (:func:`normalizer_state_of`)."""
    import torch

    from workbench.models.checkpoint import latest_checkpoint
    from workbench.models.policy.model import RUN_SUBDIR
    from workbench.models.train_policy import train_policy

    run_dir = Path(run_dir)
    if device == "cuda" and not torch.cuda.is_available():
        raise ValueError("device cuda: no CUDA device is available here")
    out = run_dir / RUN_SUBDIR
    existing = latest_checkpoint(out) if out.is_dir() else None
    if existing is not None and not resume:
        raise FileExistsError(
            f"{out}: already holds a policy checkpoint ({existing.name}); pass --resume to "
            "continue it or choose another --run-dir"
        )
    if existing is not None:
        print(f"--resume: continuing from {existing} (step {int(existing.name.split('-')[-1])})")
        policy_config, train_config = resumed_configs(existing, seed, overrides)
        path, episodes, _ = load_demos(
            run_dir, policy_config.depth_keys, policy_config.depth_shape, max_episodes, policy_config.state_keys
        )
    else:
        if resume:
            print(f"--resume: {out} has no checkpoint yet; starting a new policy")
        state_keys, depth_keys = input_keys(scale, inputs)
        path, episodes, depth_shape = load_demos(run_dir, depth_keys, None, max_episodes, state_keys)
        policy_config, train_config = build_configs(scale, depth_shape, depth_keys, state_keys, seed, overrides)
    used = "+".join(
        ["state"]
        + (["scan"] if "base_scan" in policy_config.state_keys else [])
        + (["vel"] if set(VELOCITY_KEYS) & set(policy_config.state_keys) else [])
        + (["depth"] if policy_config.depth_keys else [])
    )
    print(
        f"train-policy: {len(episodes)} episodes from {path}; inputs {used}; "
        f"C={policy_config.context} H={policy_config.horizon} stride={policy_config.stride}; "
        f"{train_config.steps} steps of {train_config.batch_size} on {device}"
    )
    extra = {"scale": scale, "trajectory": str(path)}
    norm = None
    if normalization_from is not None and existing is None:
        norm = normalizer_state_of(normalization_from, policy_config)
        print(f"train-policy: normalisation statistics of {Path(normalization_from) / RUN_SUBDIR}")
    if normalization_from is not None:
        extra["normalization_from"] = str(normalization_from)
    result = train_policy(
        episodes,
        out,
        policy_config,
        train_config,
        device=device,
        resume=resume,
        progress=progress,
        extra=extra,
        normalizer_state=norm,
    )
    last = f"train loss {result.losses[-1][1]:.4f}" if result.losses else "nothing left to train"
    val = f", val loss {result.val_loss:.4f}" if result.val_loss is not None else ""
    print(f"policy at step {result.step}: {last}{val} -> {result.checkpoint}")
    return result


__all__ = [
    "PolicyOverrides",
    "bc_steps_for_epochs",
    "build_configs",
    "input_keys",
    "load_demos",
    "normalizer_state_of",
    "policy_checkpoint_meta",
    "policy_epochs",
    "resumed_configs",
    "train_run_policy",
]
