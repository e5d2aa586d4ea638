"""Multi-modal flow-matching policy: ``f_theta(x_t, t, s) -> velocity`` over action chunks.

Architecture (the paper defers it to an appendix we do not have; this is our choice):

1. **Condition encoder** (once per decision): raw observations are normalised
   (:class:`~workbench.models.normalization.Normalizer`), turned into ``M = C * (cameras + 1)``
   condition tokens by :class:`~workbench.models.encoders.ObservationEncoder` (a CNN token per
   camera and frame, a state token per frame, source and frame embeddings), passed through
   ``condition_layers`` self-attention blocks and a LayerNorm: the *memory*. Each denoiser
   block projects the memory to attention keys/values, also once per decision.
2. **Denoiser** (every integration step): H action tokens (linear embedding of the noisy
   normalised actions + a learned position embedding) through ``denoiser_layers`` blocks.
   In each block the chunk's queries attend jointly to [the M cached condition keys/values ;
   the chunk's own H keys/values] (self- and cross-attention in one call; the condition
   part is never recomputed), then an MLP. The flow time enters through adaLN-zero
   modulation (shift, scale and gate of every sub-layer from a sinusoidal time embedding;
   the gates start at zero, so each block starts as the identity). A final modulated
   LayerNorm and linear layer give the velocity of each action.

Cost per decision, and why it beats a denoiser that re-runs all condition tokens through every
layer at every integration step: the CNNs and the condition attention run
once per decision; the K candidate chunks of a context share one copy of the memory
keys/values (broadcast, not recomputed); all time modulations of the decision's evaluation
times are computed in one batched call before integrating; each integration step is then a
single batched forward over the B*K chunks. Candidates never attend to each other (tested),
so sampling K chunks together gives the same distribution as K separate calls.

Flow time convention: :mod:`workbench.models.flow_matching` (t=0 noise, t=1 data). The flow
lives in the normalised action space; :meth:`FlowMatchingPolicy.sample` returns raw env
actions, clipped to [-1, 1].
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from workbench.action_spec import BASE_ACTION_DIMS
from workbench.data.episodes import ACTION_DIM, GRIPPER_INDEX, STATE_DIMS
from workbench.models import flow_matching
from workbench.models.checkpoint import load_checkpoint, save_checkpoint
from workbench.models.encoders import ObservationEncoder
from workbench.models.normalization import NormalizationStats, Normalizer, config_options, fit_normalization
from workbench.models.policy.config import FlowPolicyConfig

CHECKPOINT_KIND = "flow_policy"
#: Subfolder of a run folder holding the policy checkpoints.
RUN_SUBDIR = "policy"


def obs_to_torch(obs: dict[str, np.ndarray], device: torch.device | str) -> dict[str, torch.Tensor]:
    """A batch from :func:`workbench.data.samples.gather` (``batch["obs"]``: numpy (B, C, ...))
    as float32 tensors on ``device``."""
    return {
        k: torch.as_tensor(np.asarray(v), dtype=torch.float32).to(device, non_blocking=True) for k, v in obs.items()
    }


def sinusoidal_embedding(t: torch.Tensor, dim: int, max_period: float = 10000.0) -> torch.Tensor:
    """Sinusoidal features of ``t`` in [0, 1] (scaled by 1000 so the fastest frequencies
    resolve small time differences), shape ``t.shape + (dim,)``."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, device=t.device, dtype=torch.float32) / half)
    args = (t.to(torch.float32) * 1000.0).unsqueeze(-1) * freqs
    emb = torch.cat([torch.cos(args), torch.sin(args)], dim=-1)
    return F.pad(emb, (0, dim % 2))


GRIPPER_SWITCH_MIN_RUN = 2
"""A switch inside a chunk needs this many of its steps after it; a later one waits for the next
chunk, whose first steps then carry it (a lone flip at the chunk's end would open a carrying hand)."""


def _gripper_patterns(horizon: int, min_run: int, device) -> tuple[torch.Tensor, torch.Tensor]:
    """Every gripper pattern with at most one switch that leaves ``min_run`` steps after it:
    (P, H) of +-1, and each pattern's switch step (H: no switch)."""
    rows, switch_at = [], []
    for first in (1.0, -1.0):
        for k in [*range(1, horizon - min_run + 1), horizon]:
            row = torch.full((horizon,), first, device=device)
            row[k:] = -first
            rows.append(row)
            switch_at.append(k)
    return torch.stack(rows), torch.tensor(switch_at, device=device)


def one_gripper_command(chunks: torch.Tensor, min_run: int = GRIPPER_SWITCH_MIN_RUN) -> torch.Tensor:
    """Chunks (..., H, 10) whose gripper values become the +-1 pattern with at most one switch
    (the env opens at >= 0) that disagrees with the fewest of the sampled values' signs; ties go to
    the later switch (no switch before any), then to the sign of the values' sum. A demo switches
    the gripper at most once in a chunk, at the step where the hand arrives, and this keeps that
    step, where a chunk-wide majority moved it by up to H/2 steps. An isolated sampled flip (a
    rare event in the chunks whose demo never switches) costs one disagreement either way and loses
    the tie, so it does not open a carrying hand and drop the object. Against the majority rule it
    was neutral in success: the timing the majority moved was not what the misses were (evidence:
    docs/findings.md, "Base deadband and one gripper switch a chunk")."""
    g = chunks[..., GRIPPER_INDEX]
    horizon = g.shape[-1]
    patterns, switch_at = _gripper_patterns(horizon, max(1, min(min_run, horizon)), g.device)
    signs = torch.where(g >= 0, 1.0, -1.0)
    errors = (signs.unsqueeze(-2) != patterns).sum(-1)  # (..., P)
    against_sum = (patterns[:, 0] * torch.where(g.sum(-1, keepdim=True) >= 0, 1.0, -1.0)) < 0
    # lexicographic: fewest errors, then the latest switch, then the sign of the sum
    score = errors * 4 * (horizon + 1) + (horizon - switch_at) * 2 + against_sum
    out = chunks.clone()
    out[..., GRIPPER_INDEX] = patterns[score.argmin(-1)]
    return out


def base_deadband(chunks: torch.Tensor, threshold: float) -> torch.Tensor:
    """Chunks (..., H, 10) with the base commands (v, omega) below ``threshold`` in magnitude set to 0:
    the demos hold the base exactly still while the arm works, and a sampled near-zero command
    integrates into a drift (see ``FlowPolicyConfig.base_deadband``)."""
    base = chunks[..., list(BASE_ACTION_DIMS)]
    out = chunks.clone()
    out[..., list(BASE_ACTION_DIMS)] = torch.where(base.abs() < threshold, torch.zeros_like(base), base)
    return out


class TimeConditioning:
    """adaLN modulations of one or more flow times, ready to broadcast over action tokens.

    ``blocks[i]`` has shape ``(*T, 6, 1, d)``: rows shift, 1 + scale, gate of the attention
    sub-layer, then the same for the MLP; ``out`` is ``(*T, 2, 1, d)`` (shift, 1 + scale) of
    the output norm. ``T`` is (B, K) in training, (S,) for the S evaluation times of a
    decision (then :meth:`at` picks one, which broadcasts over every chunk).
    """

    def __init__(self, blocks: list[torch.Tensor], out: torch.Tensor):
        self.blocks = blocks
        self.out = out

    def at(self, i: int) -> "TimeConditioning":
        return TimeConditioning([m[i] for m in self.blocks], self.out[i])


def _with_unit_scale(mods: torch.Tensor, scale_rows: tuple[int, ...]) -> torch.Tensor:
    # adaLN predicts scale - 1 (zero at init: identity); add the 1 once here, not per token.
    offset = torch.zeros(mods.shape[-3], 1, 1, device=mods.device, dtype=mods.dtype)
    offset[list(scale_rows)] = 1.0
    return mods + offset


class DenoiserBlock(nn.Module):
    """One decoder block over a chunk's H action tokens, pre-normalised and modulated by the
    time embedding (adaLN-zero):

    * attention: the chunk's queries attend jointly to the context's M condition tokens (keys
      and values computed once per decision by :meth:`memory_kv`) and to the chunk's own H
      tokens: one attention call does the work of self- plus cross-attention;
    * MLP.
    """

    def __init__(self, d_model: int, num_heads: int, ffn_mult: int, dropout: float):
        super().__init__()
        self.num_heads = num_heads
        self.dropout = dropout
        self.norm_attn = nn.LayerNorm(d_model, elementwise_affine=False)
        self.qkv = nn.Linear(d_model, 3 * d_model)
        self.memory_proj = nn.Linear(d_model, 2 * d_model)
        self.attn_out = nn.Linear(d_model, d_model)
        self.norm_mlp = nn.LayerNorm(d_model, elementwise_affine=False)
        self.mlp = nn.Sequential(
            nn.Linear(d_model, ffn_mult * d_model),
            nn.GELU(),
            nn.Dropout(dropout),
            nn.Linear(ffn_mult * d_model, d_model),
        )
        self.ada = nn.Sequential(nn.SiLU(), nn.Linear(d_model, 6 * d_model))
        nn.init.zeros_(self.ada[1].weight)
        nn.init.zeros_(self.ada[1].bias)

    def modulations(self, temb: torch.Tensor) -> torch.Tensor:
        """Time embedding (*T, d) -> (*T, 6, 1, d), see :class:`TimeConditioning`."""
        mods = self.ada(temb).unflatten(-1, (6, 1, temb.shape[-1]))
        return _with_unit_scale(mods, (1, 4))

    def memory_kv(self, memory: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Keys and values of the memory (B, M, d): each (B, heads, M, d/heads)."""
        b, m, d = memory.shape
        kv = self.memory_proj(memory).reshape(b, m, 2, self.num_heads, d // self.num_heads)
        return kv[:, :, 0].transpose(1, 2), kv[:, :, 1].transpose(1, 2)

    def forward(self, x: torch.Tensor, mods: torch.Tensor, kv: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
        """``x`` (B, K, H, d) action tokens; ``mods`` from :meth:`modulations`; ``kv`` the memory
        keys/values repeated for the K chunks, (B*K, heads, M, d/heads) each (see
        :meth:`ConditionCache.kv_for`)."""
        b, k, h, d = x.shape
        nh, dh = self.num_heads, d // self.num_heads
        shift_a, scale_a, gate_a, shift_m, scale_m, gate_m = mods.unbind(-3)

        y = torch.addcmul(shift_a, self.norm_attn(x), scale_a)
        # (B*K, heads, H, dh): 4-D, which the fused CPU attention kernel takes (5-D falls back to the slow path)
        q, k_self, v_self = self.qkv(y).reshape(b * k, h, 3, nh, dh).permute(2, 0, 3, 1, 4).unbind(0)
        # Keys/values: the context's memory (one copy per chunk, made once per decision) then the chunk's own.
        keys = torch.cat([kv[0], k_self], dim=2)
        values = torch.cat([kv[1], v_self], dim=2)
        y = F.scaled_dot_product_attention(q, keys, values, dropout_p=self.dropout if self.training else 0.0)
        x = torch.addcmul(x, gate_a, self.attn_out(y.transpose(1, 2).reshape(b, k, h, d)))

        y = torch.addcmul(shift_m, self.norm_mlp(x), scale_m)
        return torch.addcmul(x, gate_m, self.mlp(y))


class ConditionBlock(nn.Module):
    """Pre-norm self-attention + MLP over the condition tokens (run once per decision). Written
    out rather than ``nn.TransformerEncoderLayer`` so that train and eval mode compute the same
    numbers (that layer switches to a fused fast path in eval mode)."""

    def __init__(self, d_model: int, num_heads: int, ffn_mult: int, dropout: float):
        super().__init__()
        self.num_heads = num_heads
        self.dropout = dropout
        self.norm_attn = nn.LayerNorm(d_model)
        self.qkv = nn.Linear(d_model, 3 * d_model)
        self.attn_out = nn.Linear(d_model, d_model)
        self.norm_mlp = nn.LayerNorm(d_model)
        self.mlp = nn.Sequential(
            nn.Linear(d_model, ffn_mult * d_model),
            nn.GELU(),
            nn.Dropout(dropout),
            nn.Linear(ffn_mult * d_model, d_model),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, m, d = x.shape
        qkv = self.qkv(self.norm_attn(x)).reshape(b, m, 3, self.num_heads, d // self.num_heads)
        q, k, v = qkv.permute(2, 0, 3, 1, 4)
        y = F.scaled_dot_product_attention(q, k, v, dropout_p=self.dropout if self.training else 0.0)
        x = x + self.attn_out(y.transpose(1, 2).reshape(b, m, d))
        return x + self.mlp(self.norm_mlp(x))


class ConditionCache:
    """What one decision computes once: the memory and every block's keys/values."""

    def __init__(self, memory: torch.Tensor, kv: list[tuple[torch.Tensor, torch.Tensor]]):
        self.memory = memory
        self.kv = kv  # per block: (B, heads, M, dh) keys and values
        self._repeated: dict[int, list[tuple[torch.Tensor, torch.Tensor]]] = {}

    def kv_for(self, k: int) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Every block's keys/values repeated for K chunks per context, (B*K, heads, M, dh):
        the copy is made once per K and reused by every integration step."""
        if k not in self._repeated:
            self._repeated[k] = [
                (a.repeat_interleave(k, 0), b.repeat_interleave(k, 0)) if k > 1 else (a, b) for a, b in self.kv
            ]
        return self._repeated[k]


class FlowMatchingPolicy(nn.Module):
    """Conditional flow-matching policy over action chunks (architecture in the module docstring).

    Public API: :meth:`sample`, :meth:`loss`, :meth:`from_checkpoint`, ``config``;
    observations are raw (the model normalises internally) with shape (B, C, ...).
    """

    def __init__(self, config: FlowPolicyConfig | None = None):
        super().__init__()
        self.config = config = config or FlowPolicyConfig()
        d = config.d_model
        self.normalizer = Normalizer(
            **config_options(config), state_fourier=config.state_fourier, fourier_window_m=config.fourier_window_m
        )
        self.encoder = ObservationEncoder(
            d,
            config.context,
            config.depth_shape,
            config.depth_keys,
            state_dim=self.normalizer.state_width,
            cnn_channels=config.cnn_channels,
            dropout=config.dropout,
        )
        self.condition = nn.ModuleList(
            ConditionBlock(d, config.num_heads, config.ffn_mult, config.dropout) for _ in range(config.condition_layers)
        )
        self.memory_norm = nn.LayerNorm(d)
        self.action_in = nn.Linear(ACTION_DIM, d)
        self.action_pos = nn.Parameter(torch.randn(config.horizon, d) * 0.02)
        self.time_mlp = nn.Sequential(nn.Linear(d, d), nn.SiLU(), nn.Linear(d, d))
        self.blocks = nn.ModuleList(
            DenoiserBlock(d, config.num_heads, config.ffn_mult, config.dropout) for _ in range(config.denoiser_layers)
        )
        self.out_norm = nn.LayerNorm(d, elementwise_affine=False)
        self.out_ada = nn.Sequential(nn.SiLU(), nn.Linear(d, 2 * d))
        self.action_out = nn.Linear(d, ACTION_DIM)
        for layer in (self.out_ada[1], self.action_out):
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)
        self.checkpoint_step: int | None = None  # set by from_checkpoint

    # ----------------------------------------------------------------- inputs
    @property
    def device(self) -> torch.device:
        return self.action_pos.device

    def set_normalization(self, stats: NormalizationStats) -> None:
        """Install statistics fitted on the training set (stored in the checkpoint from then on)."""
        self.normalizer.load_stats(stats)

    def fit_normalization(self, episodes, seed: int = 0) -> NormalizationStats:
        """Fit the statistics on ``episodes`` (the training split) the way this config reads them,
        install and return them."""
        c = self.config
        stats = fit_normalization(episodes, c.state_norm, c.action_norm, seed=seed, **config_options(c))
        self.set_normalization(stats)
        return stats

    def check_obs(self, obs: dict[str, torch.Tensor]) -> int:
        """One-line ValueError naming the first missing or mis-shaped key; returns the batch size."""
        c = self.config.context
        expected = {k: (STATE_DIMS[k],) for k in self.config.state_keys}
        expected.update({k: self.config.depth_shape for k in self.config.depth_keys})
        batch = None
        for key, tail in expected.items():
            if key not in obs:
                raise ValueError(f"observation key '{key}' missing (policy expects {tuple(expected)})")
            shape = tuple(obs[key].shape)
            if len(shape) != 2 + len(tail) or shape[1] != c or shape[2:] != tuple(tail):
                raise ValueError(
                    f"observation key '{key}' has shape {shape}, expected (B, {c}, {', '.join(map(str, tail))})"
                )
            if batch is None:
                batch = shape[0]
            elif shape[0] != batch:
                raise ValueError(f"observation key '{key}' has batch size {shape[0]}, other keys have {batch}")
        return int(batch)

    # ----------------------------------------------------------------- network
    def encode(self, obs: dict[str, torch.Tensor]) -> ConditionCache:
        """Raw observation context (B, C, ...) -> memory and per-block keys/values (once per decision)."""
        self.check_obs(obs)
        obs = {k: v.to(self.device, non_blocking=True) for k, v in obs.items()}
        tokens = self.encoder(self.normalizer.normalize_obs(obs))
        for layer in self.condition:
            tokens = layer(tokens)
        memory = self.memory_norm(tokens)
        return ConditionCache(memory, [block.memory_kv(memory) for block in self.blocks])

    def time_conditioning(self, t: torch.Tensor) -> TimeConditioning:
        """Modulations of every block for flow times ``t`` of any shape (see :class:`TimeConditioning`)."""
        temb = self.time_mlp(sinusoidal_embedding(t, self.config.d_model))
        out = _with_unit_scale(self.out_ada(temb).unflatten(-1, (2, 1, temb.shape[-1])), (1,))
        return TimeConditioning([block.modulations(temb) for block in self.blocks], out)

    def velocity(
        self, x: torch.Tensor, t: torch.Tensor | None, cache: ConditionCache, time_cond: TimeConditioning | None = None
    ) -> torch.Tensor:
        """Predicted velocity for noisy normalised chunks ``x`` (B, K, H, 10) at times ``t`` (B, K),
        or at the time(s) of a precomputed ``time_cond`` (then ``t`` is ignored)."""
        if time_cond is None:
            time_cond = self.time_conditioning(t)
        h = self.action_in(x) + self.action_pos
        for block, mods, kv in zip(self.blocks, time_cond.blocks, cache.kv_for(x.shape[1])):
            h = block(h, mods, kv)
        shift, scale = time_cond.out.unbind(-3)
        return self.action_out(torch.addcmul(shift, self.out_norm(h), scale))

    # ----------------------------------------------------------------- training
    def loss(self, batch: dict, generator: torch.Generator | None = None) -> torch.Tensor:
        """Flow-matching loss ``|| f(x_t, t, s) - (a - x0) ||^2`` (mean over elements) on
        ``{"obs": raw (B, C, ...), "actions": raw (B, H, 10)}``; ``noise_samples_per_context``
        noise/time draws per context share one encoding."""
        actions = batch["actions"]
        if actions.ndim != 3 or actions.shape[1:] != (self.config.horizon, ACTION_DIM):
            raise ValueError(
                f"batch 'actions' has shape {tuple(actions.shape)}, expected (B, {self.config.horizon}, {ACTION_DIM})"
            )
        cache = self.encode(batch["obs"])
        b, n = actions.shape[0], self.config.noise_samples_per_context
        a = self.normalizer.normalize_actions(actions.to(self.device, torch.float32)).unsqueeze(1).expand(b, n, -1, -1)
        x0 = torch.randn(a.shape, device=a.device, generator=generator)
        t = flow_matching.sample_time(b * n, a.device, generator).reshape(b, n)
        x_t = flow_matching.interpolate(x0, a, t)
        return F.mse_loss(self.velocity(x_t, t, cache), flow_matching.target_velocity(x0, a))

    # ----------------------------------------------------------------- sampling
    def sample(
        self,
        obs: dict[str, torch.Tensor],
        num_samples: int,
        generator: torch.Generator | None = None,
        steps: int | None = None,
    ) -> torch.Tensor:
        """K = ``num_samples`` action chunks per context: (B, K, H, 10) raw actions in [-1, 1].

        The context is encoded once; each integration step is one batched forward over all
        B*K chunks. ``generator`` (on the policy's device) makes it reproducible; ``steps``
        overrides ``config.integration_steps``.
        """
        if num_samples < 1:
            raise ValueError(f"num_samples must be >= 1, got {num_samples}")
        # inference_mode skips autograd bookkeeping (about a third of the CPU time of the tiny
        # attention calls); the clone outside it gives callers an ordinary tensor.
        with torch.inference_mode():
            cache = self.encode(obs)
            b = cache.memory.shape[0]
            x0 = torch.randn((b, num_samples, self.config.horizon, ACTION_DIM), device=self.device, generator=generator)
            steps = self.config.integration_steps if steps is None else steps
            times = flow_matching.evaluation_times(steps, self.config.integrator)
            # every time-dependent modulation of the decision in one batched call, used in call order
            time_cond = self.time_conditioning(torch.tensor(times, device=self.device))
            calls = iter(range(len(times)))
            x1 = flow_matching.integrate(
                lambda x, t: self.velocity(x, None, cache, time_cond.at(next(calls))), x0, steps, self.config.integrator
            )
            actions = self.normalizer.unnormalize_actions(x1).clamp(-1.0, 1.0)
            if self.config.gripper_per_chunk:
                actions = one_gripper_command(actions)
            if self.config.base_deadband > 0:
                actions = base_deadband(actions, self.config.base_deadband)
        return actions.clone()

    # ----------------------------------------------------------------- checkpoints
    @classmethod
    def from_checkpoint(cls, path_or_dir: Path | str, device: torch.device | str = "cpu") -> "FlowMatchingPolicy":
        """Load a policy for sampling (EMA weights when saved), in eval mode. ``path_or_dir``: a
        checkpoint folder, a checkpoint root (``<run>/policy``) or a run folder."""
        ckpt = load_checkpoint(path_or_dir, device, kind=CHECKPOINT_KIND, subdir=RUN_SUBDIR)
        policy = cls(FlowPolicyConfig.from_dict(ckpt.config))
        try:
            policy.load_state_dict(ckpt.tensors.get("ema", ckpt.tensors["model"]))
        except RuntimeError as exc:
            raise ValueError(f"{ckpt.path}: weights do not fit its config ({str(exc).splitlines()[0]})") from None
        policy.checkpoint_step = ckpt.step
        return policy.to(device).eval()


def save_policy_checkpoint(
    root: Path | str,
    policy: FlowMatchingPolicy,
    ema: FlowMatchingPolicy | None = None,
    optimizer: torch.optim.Optimizer | None = None,
    step: int = 0,
    extra: dict | None = None,
    keep_last: int = 2,
) -> Path:
    """Atomically write a policy checkpoint under ``root`` (normally ``<run>/policy``):
    training weights, EMA weights, optimizer state, step, config and ``extra`` (JSON)."""
    tensors = {"model": policy.state_dict()}
    if ema is not None:
        tensors["ema"] = ema.state_dict()
    return save_checkpoint(
        root,
        kind=CHECKPOINT_KIND,
        step=step,
        config=policy.config.to_dict(),
        tensors=tensors,
        optimizer=optimizer,
        extra=extra,
        keep_last=keep_last,
    )
