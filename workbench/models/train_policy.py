"""Training loop of the flow-matching policy.

Output folder (``<run>/policy``)::

    LATEST, step-XXXXXXXX/    checkpoints (model, EMA, optimizer, step; see checkpoint.py)
    tb/                       TensorBoard: train/loss, train/lr, train/grad_norm, train/samples_per_s, val/loss

Reproducibility and resume: everything random in step ``s`` (batch rows, flow noise and
times, dropout) is drawn from generators seeded with ``(seed, s)``, and the learning rate is
a function of ``s``. A checkpoint therefore holds all the state there is (weights, EMA,
AdamW moments, step): a run killed and resumed with ``resume=True`` continues exactly as the
uninterrupted run would have (bit-identical on CPU).

Train/validation split: a seeded ``val_fraction`` of the episodes (at least one when there
are two or more) is held out for ``val/loss``; normalisation statistics are fitted on the
training episodes only.
"""

from __future__ import annotations

import copy
import math
import signal
import threading
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from workbench.data.episodes import Episode
from workbench.data.samples import SampleIndex, build_sample_index
from workbench.models.checkpoint import latest_checkpoint, load_checkpoint
from workbench.models.policy.config import FlowPolicyConfig
from workbench.models.policy.model import CHECKPOINT_KIND, FlowMatchingPolicy, obs_to_torch, save_policy_checkpoint


@dataclass
class PolicyTrainConfig:
    """Optimisation settings (the architecture is :class:`FlowPolicyConfig`)."""

    steps: int = 20_000
    batch_size: int = 64
    lr: float = 3e-4
    weight_decay: float = 1e-4
    warmup_steps: int = 500
    """Linear learning-rate warm-up, then cosine decay to ``min_lr_ratio * lr`` at ``steps``."""
    min_lr_ratio: float = 0.1
    grad_clip: float = 1.0
    ema_decay: float = 0.999
    """EMA of the weights used for sampling; the effective decay ramps up as (1+s)/(10+s)."""
    checkpoint_every: int = 1000
    log_every: int = 50
    val_fraction: float = 0.05
    val_batches: int = 8
    keep_last: int = 2
    seed: int = 0
    full_chunks: bool = True
    """Train only on chunks whose H actions all happened: an end-padded chunk ("stand still", the
    zero deltas past a demo's end) is a behaviour no demo shows, and at a navigation demo's end,
    where the next mode's demos start, its 7 padded windows a demo outnumbered the one first
    window of each manipulation demo: the learned nav-place drive stopped at the stand pose and
    none of 16 candidates a decision was a place chunk, 900 steps long (False: pad, ManiSkill's
    diffusion-policy convention)."""

    def __post_init__(self) -> None:
        for name in ("steps", "batch_size", "checkpoint_every", "log_every", "keep_last"):
            if getattr(self, name) < 1:
                raise ValueError(f"PolicyTrainConfig.{name} must be >= 1, got {getattr(self, name)}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"PolicyTrainConfig.val_fraction must be in [0, 1), got {self.val_fraction}")
        if not 0.0 <= self.ema_decay < 1.0:
            raise ValueError(f"PolicyTrainConfig.ema_decay must be in [0, 1), got {self.ema_decay}")

    @classmethod
    def from_dict(cls, d: dict) -> "PolicyTrainConfig":
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})


@dataclass
class TrainResult:
    step: int
    checkpoint: Path
    losses: list[tuple[int, float]] = field(default_factory=list)  # (step, mean train loss of the log window)
    val_loss: float | None = None


def split_episodes(episodes: list[Episode], val_fraction: float, seed: int) -> tuple[list[Episode], list[Episode]]:
    """Seeded train/validation split by episode."""
    n_val = 0 if val_fraction <= 0 or len(episodes) < 2 else max(1, int(round(val_fraction * len(episodes))))
    order = np.random.default_rng([seed, 7]).permutation(len(episodes))
    val = set(order[:n_val].tolist())
    return [e for i, e in enumerate(episodes) if i not in val], [e for i, e in enumerate(episodes) if i in val]


def learning_rate(step: int, cfg: PolicyTrainConfig) -> float:
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    progress = min(1.0, (step - cfg.warmup_steps) / max(1, cfg.steps - cfg.warmup_steps))
    return cfg.lr * (cfg.min_lr_ratio + (1 - cfg.min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * progress)))


def _step_seed(seed: int, step: int) -> int:
    return int(np.random.default_rng([seed, step]).integers(2**62))


def make_optimizer(policy: FlowMatchingPolicy, cfg: PolicyTrainConfig) -> torch.optim.AdamW:
    """AdamW (fused kernel where available); no weight decay on biases, norms and embeddings
    (1-D tensors and ``*_embed`` / ``*_pos``)."""
    decay, no_decay = [], []
    for name, p in policy.named_parameters():
        (no_decay if p.ndim < 2 or name.endswith(("embed", "_pos")) else decay).append(p)
    groups = [{"params": decay, "weight_decay": cfg.weight_decay}, {"params": no_decay, "weight_decay": 0.0}]
    try:  # the fused kernel is ~5x faster than the per-parameter loop for this many small tensors
        return torch.optim.AdamW(groups, lr=cfg.lr, fused=True)
    except (RuntimeError, TypeError):  # a device or build without the fused kernel
        return torch.optim.AdamW(groups, lr=cfg.lr, foreach=True)


@torch.no_grad()
def update_ema(ema: FlowMatchingPolicy, policy: FlowMatchingPolicy, decay: float) -> None:
    for pe, p in zip(ema.parameters(), policy.parameters()):
        pe.lerp_(p, 1.0 - decay)
    for be, b in zip(ema.buffers(), policy.buffers()):
        be.copy_(b)


def batch_to_torch(batch: dict, device: torch.device | str) -> dict:
    return {"obs": obs_to_torch(batch["obs"], device), "actions": torch.as_tensor(batch["actions"]).to(device)}


def training_batch(episodes: list[Episode], index: SampleIndex, rows: np.ndarray, keys) -> dict:
    """Samples ``rows`` as :func:`workbench.data.samples.gather` builds them, gathered per episode
    in one indexing call per key and only for the keys the policy reads (the per-row loop was
    most of a state-only training step)."""
    from workbench.models.planning import gather_chunks, gather_contexts

    ep, t = index.episode[rows], index.t[rows]
    return {
        "obs": gather_contexts(episodes, ep, t, index.context, keys),
        "actions": gather_chunks(episodes, ep, t, index.horizon),
    }


@torch.no_grad()
def validation_loss(
    policy: FlowMatchingPolicy,
    episodes: list[Episode],
    index: SampleIndex,
    cfg: PolicyTrainConfig,
    device: torch.device | str,
) -> float | None:
    """Mean loss over ``val_batches`` seeded batches (the same batches and noise every time)."""
    if not len(index):
        return None
    rng = np.random.default_rng([cfg.seed, 1])
    gen = torch.Generator(device).manual_seed(cfg.seed)
    losses = []
    for _ in range(cfg.val_batches):
        rows = rng.integers(0, len(index), min(cfg.batch_size, len(index)))
        batch = training_batch(episodes, index, rows, policy_keys(policy.config))
        losses.append(policy.loss(batch_to_torch(batch, device), generator=gen).item())
    return float(np.mean(losses))


def policy_keys(config: FlowPolicyConfig) -> tuple[str, ...]:
    return tuple(config.state_keys) + tuple(config.depth_keys)


def _config_diff(a: dict, b: dict) -> list[str]:
    return [f"'{k}' was {a.get(k)!r}, now {b.get(k)!r}" for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]


def train_policy(
    episodes: list[Episode],
    out_dir: Path | str,
    policy_config: FlowPolicyConfig,
    train_config: PolicyTrainConfig,
    device: torch.device | str = "cpu",
    resume: bool = False,
    progress: bool = True,
    extra: dict | None = None,
    normalizer_state: dict[str, torch.Tensor] | None = None,
) -> TrainResult:
    """Train (or with ``resume`` continue) a policy on ``episodes``; checkpoints in ``out_dir``.

    ``normalizer_state`` (the ``normalizer.*`` tensors of another policy with the same inputs) is
    installed instead of fitting the statistics on ``episodes``: a BC skill trained on one mode's
    demos reads its inputs on the main policy's scale (see :func:`workbench.models.policy_run.normalizer_state_of`).

    Without ``resume`` an existing checkpoint in ``out_dir`` is an error (nothing is
    overwritten); with it, the checkpoint's architecture must equal ``policy_config`` and
    training continues from its step up to ``train_config.steps``. ``extra`` (JSON) is stored
    in every checkpoint.
    """
    from workbench.system import numeric

    numeric.configure_torch("training")  # a fixed thread count in record mode (workbench/numeric.py)
    out_dir = Path(out_dir)
    existing = latest_checkpoint(out_dir) if out_dir.exists() else None
    if existing is not None and not resume:
        raise FileExistsError(
            f"{out_dir}: already holds a policy checkpoint ({existing.name}); pass --resume to "
            "continue it or choose another run folder"
        )
    cfg = train_config
    train_eps, val_eps = split_episodes(episodes, cfg.val_fraction, cfg.seed)
    c = policy_config
    train_index = build_sample_index(train_eps, c.context, c.horizon, c.stride, full_chunks=cfg.full_chunks)
    val_index = build_sample_index(val_eps, c.context, c.horizon, c.stride, full_chunks=cfg.full_chunks)
    if not len(train_index):
        raise ValueError("no training samples: the dataset has no episode with at least one step")

    torch.manual_seed(cfg.seed)
    policy = FlowMatchingPolicy(policy_config)
    start = 0
    ckpt = None
    if existing is not None:
        ckpt = load_checkpoint(existing, device, kind=CHECKPOINT_KIND)
        diff = _config_diff(ckpt.config, policy_config.to_dict())
        if diff:
            raise ValueError(
                f"{existing}: the checkpoint's policy config differs ({'; '.join(diff)}); "
                "resume with the same architecture"
            )
        saved_train = ckpt.extra.get("train_config", {})
        # steps may grow on resume; how often to log or save does not change the result
        free = {"steps", "checkpoint_every", "log_every", "keep_last", "val_batches"}
        diff = _config_diff(
            {k: v for k, v in saved_train.items() if k not in free},
            {k: v for k, v in asdict(cfg).items() if k not in free},
        )
        if saved_train and diff:
            raise ValueError(
                f"{existing}: the checkpoint was trained with other settings ({'; '.join(diff)}); "
                "resume with the same ones"
            )
        policy.load_state_dict(ckpt.tensors["model"])
        start = ckpt.step
    elif normalizer_state is not None:
        policy.load_state_dict({**policy.state_dict(), **normalizer_state})
    else:
        policy.fit_normalization(train_eps, seed=cfg.seed)
    policy.to(device).train()
    ema = copy.deepcopy(policy).eval().requires_grad_(False)
    if ckpt is not None and "ema" in ckpt.tensors:
        ema.load_state_dict(ckpt.tensors["ema"])
    optimizer = make_optimizer(policy, cfg)
    if ckpt is not None and ckpt.optimizer_state is not None:
        optimizer.load_state_dict(ckpt.optimizer_state)

    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(out_dir / "tb"), purge_step=start if start else None)
    info = dict(
        extra or {},
        train_config=asdict(cfg),
        num_train_samples=len(train_index),
        num_val_samples=len(val_index),
        num_train_episodes=len(train_eps),
        num_val_episodes=len(val_eps),
    )

    def save(step: int, val_loss: float | None) -> Path:
        return save_policy_checkpoint(
            out_dir, policy, ema, optimizer, step=step, keep_last=cfg.keep_last, extra=dict(info, val_loss=val_loss)
        )

    result = TrainResult(step=start, checkpoint=existing or out_dir)
    if start >= cfg.steps:
        writer.close()
        result.val_loss = ckpt.extra.get("val_loss") if ckpt else None
        return result

    bar = tqdm(
        total=cfg.steps, initial=start, desc="train-policy", unit="step", disable=not progress, dynamic_ncols=True
    )
    window_loss, window_n, window_t0 = 0.0, 0, time.perf_counter()
    step = start
    with _DeferredInterrupt() as interrupt:
        while step < cfg.steps:
            step_seed = _step_seed(cfg.seed, step)
            rows = np.random.default_rng(step_seed).integers(0, len(train_index), cfg.batch_size)
            torch.manual_seed(step_seed)  # dropout, when the config enables it
            gen = torch.Generator(device).manual_seed(step_seed)
            batch = batch_to_torch(training_batch(train_eps, train_index, rows, policy_keys(c)), device)
            lr = learning_rate(step, cfg)
            for group in optimizer.param_groups:
                group["lr"] = lr
            loss = policy.loss(batch, generator=gen)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            grad_norm = torch.nn.utils.clip_grad_norm_(policy.parameters(), cfg.grad_clip)
            optimizer.step()
            update_ema(ema, policy, min(cfg.ema_decay, (1 + step) / (10 + step)))
            step += 1
            window_loss += loss.item()
            window_n += 1
            bar.update(1)
            if step % cfg.log_every == 0 or step == cfg.steps:
                dt = time.perf_counter() - window_t0
                mean_loss = window_loss / window_n
                sps = window_n * cfg.batch_size / max(dt, 1e-9)
                writer.add_scalar("train/loss", mean_loss, step)
                writer.add_scalar("train/lr", lr, step)
                writer.add_scalar("train/grad_norm", float(grad_norm), step)
                writer.add_scalar("train/samples_per_s", sps, step)
                result.losses.append((step, mean_loss))
                bar.set_postfix(loss=f"{mean_loss:.4f}", samples_s=f"{sps:.0f}")
                window_loss, window_n, window_t0 = 0.0, 0, time.perf_counter()
            if step % cfg.checkpoint_every == 0 or step == cfg.steps:
                val = validation_loss(ema, val_eps, val_index, cfg, device)
                if val is not None:
                    writer.add_scalar("val/loss", val, step)
                result.checkpoint, result.val_loss = save(step, val), val
                writer.flush()
            elif interrupt.requested:
                result.checkpoint = save(step, None)
            if interrupt.requested:
                bar.close()
                writer.close()
                print(f"interrupted: checkpoint at step {step} in {out_dir} (continue with --resume)")
                raise KeyboardInterrupt
    bar.close()
    writer.close()
    result.step = step
    return result


class _DeferredInterrupt:
    """Ctrl-C during a step is acted on after the step: the loop saves a consistent checkpoint
    (weights, EMA, optimizer and step all of the same step) and then raises. A second Ctrl-C
    interrupts at once. Outside the main thread signals cannot be caught, so it does nothing."""

    def __init__(self) -> None:
        self.requested = False
        self._previous = None

    def _handler(self, signum, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __enter__(self) -> "_DeferredInterrupt":

        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *exc) -> None:

        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
