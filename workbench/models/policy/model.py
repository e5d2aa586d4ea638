"""Multi-modal flow-matching policy: ``f_theta(x_t, t, s) -> velocity`` over action chunks.

Architecture (the paper defers it to an appendix we do not have; this is our choice):

1. **Condition encoder** (once per decision): raw observations are normalised
   (:class:`~workbench.models.normalization.Normalizer`), turned into ``C * (cameras + 1)``
   condition tokens by :class:`~workbench.models.encoders.ObservationEncoder` (a CNN token per
   camera and frame, a state token per frame, source and frame embeddings), passed through
   ``condition_layers`` self-attention layers and a LayerNorm: the *memory*. Each denoiser
   block then projects the memory to its cross-attention keys/values, also once.
2. **Denoiser** (every integration step): H action tokens (linear embedding of the noisy
   normalised actions + a learned position embedding) through ``denoiser_layers`` blocks of
   self-attention over the chunk, cross-attention to the cached memory and an MLP. The flow
   time enters through adaLN-zero modulation (shift, scale and gate of every sub-layer
   from a sinusoidal time embedding; gates start at zero so each block starts as identity).
   A final modulated LayerNorm and linear layer give the velocity of each action.

Why this beats the reference in FEASIBILITY.md: the CNNs and condition attention run once
per decision instead of once per step and per sample, and the K candidate chunks of a
context share one copy of the memory: their queries are stacked into one cross-attention
call over ``K * H`` query tokens against the context's ``M`` keys (attention rows are
independent, so this is exact), so nothing of the condition is repeated K times.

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

from workbench.data.episodes import ACTION_DIM, STATE_DIMS, STATE_KEYS
from workbench.models import flow_matching
from workbench.models.checkpoint import load_checkpoint, save_checkpoint
from workbench.models.encoders import ObservationEncoder
from workbench.models.normalization import NormalizationStats, Normalizer
from workbench.models.policy.config import FlowPolicyConfig

CHECKPOINT_KIND = "flow_policy"
#: Subfolder of a run folder holding the policy checkpoints.
RUN_SUBDIR = "policy"


def obs_to_torch(obs: dict[str, np.ndarray], device: torch.device | str) -> dict[str, torch.Tensor]:
    """A batch from :func:`workbench.data.samples.gather` (``batch["obs"]``: numpy (B, C, ...))
    as float32 tensors on ``device``."""
    return {k: torch.as_tensor(np.asarray(v), dtype=torch.float32).to(device, non_blocking=True) for k, v in obs.items()}


def sinusoidal_embedding(t: torch.Tensor, dim: int, max_period: float = 10000.0) -> torch.Tensor:
    """Sinusoidal features of ``t`` in [0, 1] (scaled by 1000 so the fastest frequencies
    resolve small time differences), shape ``t.shape + (dim,)``."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, device=t.device, dtype=torch.float32) / half)
    args = (t.to(torch.float32) * 1000.0).unsqueeze(-1) * freqs
    emb = torch.cat([torch.cos(args), torch.sin(args)], dim=-1)
    return F.pad(emb, (0, dim % 2))


def _modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    # x (B, K, H, d); shift/scale (B, K or 1, d): one modulation per chunk, shared by its tokens.
    return x * (1.0 + scale.unsqueeze(2)) + shift.unsqueeze(2)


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
        self.mlp = nn.Sequential(nn.Linear(d_model, ffn_mult * d_model), nn.GELU(),
                                 nn.Dropout(dropout), nn.Linear(ffn_mult * d_model, d_model))
        self.ada = nn.Sequential(nn.SiLU(), nn.Linear(d_model, 6 * d_model))
        nn.init.zeros_(self.ada[1].weight)
        nn.init.zeros_(self.ada[1].bias)

    def memory_kv(self, memory: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Keys and values of the memory (B, M, d): each (B, heads, M, d/heads)."""
        b, m, d = memory.shape
        kv = self.memory_proj(memory).reshape(b, m, 2, self.num_heads, d // self.num_heads)
        return kv[:, :, 0].transpose(1, 2), kv[:, :, 1].transpose(1, 2)

    def forward(self, x: torch.Tensor, temb: torch.Tensor, kv: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
        """``x`` (B, K, H, d) action tokens; ``temb`` (B, K or 1, d); ``kv`` from :meth:`memory_kv`."""
        b, k, h, d = x.shape
        nh, dh = self.num_heads, d // self.num_heads
        m = kv[0].shape[2]
        sh_a, sc_a, g_a, sh_m, sc_m, g_m = self.ada(temb).chunk(6, dim=-1)

        y = _modulate(self.norm_attn(x), sh_a, sc_a)
        q, k_self, v_self = self.qkv(y).reshape(b, k, h, 3, nh, dh).permute(3, 0, 1, 4, 2, 5).unbind(0)
        # Keys/values: the context's memory (shared by its K chunks, broadcast) then the chunk's own.
        keys = torch.cat([kv[0].unsqueeze(1).expand(b, k, nh, m, dh), k_self], dim=3)
        values = torch.cat([kv[1].unsqueeze(1).expand(b, k, nh, m, dh), v_self], dim=3)
        y = F.scaled_dot_product_attention(q, keys, values, dropout_p=self.dropout if self.training else 0.0)
        x = x + g_a.unsqueeze(2) * self.attn_out(y.transpose(2, 3).reshape(b, k, h, d))

        y = _modulate(self.norm_mlp(x), sh_m, sc_m)
        return x + g_m.unsqueeze(2) * self.mlp(y)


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
        self.mlp = nn.Sequential(nn.Linear(d_model, ffn_mult * d_model), nn.GELU(), nn.Dropout(dropout),
                                 nn.Linear(ffn_mult * d_model, d_model))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, m, d = x.shape
        q, k, v = self.qkv(self.norm_attn(x)).reshape(b, m, 3, self.num_heads, d // self.num_heads).permute(2, 0, 3, 1, 4)
        y = F.scaled_dot_product_attention(q, k, v, dropout_p=self.dropout if self.training else 0.0)
        x = x + self.attn_out(y.transpose(1, 2).reshape(b, m, d))
        return x + self.mlp(self.norm_mlp(x))


class ConditionCache:
    """What one decision computes once: the memory and every block's keys/values."""

    def __init__(self, memory: torch.Tensor, kv: list[tuple[torch.Tensor, torch.Tensor]]):
        self.memory = memory
        self.kv = kv


class FlowMatchingPolicy(nn.Module):
    """Conditional flow-matching policy over action chunks (architecture in the module docstring).

    Public API: :meth:`sample`, :meth:`loss`, :meth:`from_checkpoint`, ``config``;
    observations are raw (the model normalises internally) with shape (B, C, ...).
    """

    def __init__(self, config: FlowPolicyConfig | None = None):
        super().__init__()
        self.config = config = config or FlowPolicyConfig()
        d = config.d_model
        self.normalizer = Normalizer(config.depth_keys, depth_max_m=config.depth_max_m)
        self.encoder = ObservationEncoder(d, config.context, config.depth_shape, config.depth_keys,
                                          cnn_channels=config.cnn_channels, dropout=config.dropout)
        self.condition = nn.ModuleList(ConditionBlock(d, config.num_heads, config.ffn_mult, config.dropout)
                                       for _ in range(config.condition_layers))
        self.memory_norm = nn.LayerNorm(d)
        self.action_in = nn.Linear(ACTION_DIM, d)
        self.action_pos = nn.Parameter(torch.randn(config.horizon, d) * 0.02)
        self.time_mlp = nn.Sequential(nn.Linear(d, d), nn.SiLU(), nn.Linear(d, d))
        self.blocks = nn.ModuleList(DenoiserBlock(d, config.num_heads, config.ffn_mult, config.dropout)
                                    for _ in range(config.denoiser_layers))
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

    def check_obs(self, obs: dict[str, torch.Tensor]) -> int:
        """One-line ValueError naming the first missing or mis-shaped key; returns the batch size."""
        c = self.config.context
        expected = {k: (STATE_DIMS[k],) for k in STATE_KEYS} | {k: self.config.depth_shape for k in self.config.depth_keys}
        batch = None
        for key, tail in expected.items():
            if key not in obs:
                raise ValueError(f"observation key '{key}' missing (policy expects {tuple(expected)})")
            shape = tuple(obs[key].shape)
            if len(shape) != 2 + len(tail) or shape[1] != c or shape[2:] != tuple(tail):
                raise ValueError(f"observation key '{key}' has shape {shape}, expected (B, {c}, {', '.join(map(str, tail))})")
            if batch is None:
                batch = shape[0]
            elif shape[0] != batch:
                raise ValueError(f"observation key '{key}' has batch size {shape[0]}, other keys have {batch}")
        return int(batch)

    # ----------------------------------------------------------------- network
    def encode(self, obs: dict[str, torch.Tensor]) -> ConditionCache:
        """Raw observation context (B, C, ...) -> memory and per-block keys/values (once per decision)."""
        self.check_obs(obs)
        tokens = self.encoder(self.normalizer.normalize_obs(obs))
        for layer in self.condition:
            tokens = layer(tokens)
        memory = self.memory_norm(tokens)
        return ConditionCache(memory, [block.memory_kv(memory) for block in self.blocks])

    def velocity(self, x: torch.Tensor, t: torch.Tensor, cache: ConditionCache) -> torch.Tensor:
        """Predicted velocity for noisy normalised chunks ``x`` (B, K, H, 10) at times ``t``
        (B, K), or (B, 1) when all K chunks of a context share the time (sampling)."""
        temb = self.time_mlp(sinusoidal_embedding(t, self.config.d_model))
        h = self.action_in(x) + self.action_pos
        for block, kv in zip(self.blocks, cache.kv):
            h = block(h, temb, kv)
        shift, scale = self.out_ada(temb).chunk(2, dim=-1)
        return self.action_out(_modulate(self.out_norm(h), shift, scale))

    # ----------------------------------------------------------------- training
    def loss(self, batch: dict, generator: torch.Generator | None = None) -> torch.Tensor:
        """Flow-matching loss ``|| f(x_t, t, s) - (a - x0) ||^2`` (mean over elements) on
        ``{"obs": raw (B, C, ...), "actions": raw (B, H, 10)}``; ``noise_samples_per_context``
        noise/time draws per context share one encoding."""
        actions = batch["actions"]
        if actions.ndim != 3 or actions.shape[1:] != (self.config.horizon, ACTION_DIM):
            raise ValueError(f"batch 'actions' has shape {tuple(actions.shape)}, expected (B, {self.config.horizon}, {ACTION_DIM})")
        cache = self.encode(batch["obs"])
        b, n = actions.shape[0], self.config.noise_samples_per_context
        a = self.normalizer.normalize_actions(actions.to(self.device, torch.float32)).unsqueeze(1).expand(b, n, -1, -1)
        x0 = torch.randn(a.shape, device=a.device, generator=generator)
        t = flow_matching.sample_time(b * n, a.device, generator).reshape(b, n)
        x_t = flow_matching.interpolate(x0, a, t)
        return F.mse_loss(self.velocity(x_t, t, cache), flow_matching.target_velocity(x0, a))

    # ----------------------------------------------------------------- sampling
    def sample(self, obs: dict[str, torch.Tensor], num_samples: int, generator: torch.Generator | None = None,
               steps: int | None = None) -> torch.Tensor:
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
            x1 = flow_matching.integrate(lambda x, t: self.velocity(x, t.unsqueeze(1), cache), x0,
                                         steps or self.config.integration_steps, self.config.integrator)
            actions = self.normalizer.unnormalize_actions(x1).clamp(-1.0, 1.0)
        return actions.clone()

    # ----------------------------------------------------------------- checkpoints
    @classmethod
    def from_checkpoint(cls, path_or_dir: Path | str, device: torch.device | str = "cpu") -> "FlowMatchingPolicy":
        """Load a policy for sampling (EMA weights when saved), in eval mode. ``path_or_dir``: a
        checkpoint folder, a checkpoint root (``<run>/policy``) or a run folder."""
        ckpt = load_checkpoint(path_or_dir, device, kind=CHECKPOINT_KIND, subdir=RUN_SUBDIR)
        policy = cls(FlowPolicyConfig.from_dict(ckpt.config))
        policy.load_state_dict(ckpt.tensors.get("ema", ckpt.tensors["model"]))
        policy.checkpoint_step = ckpt.step
        return policy.to(device).eval()


def save_policy_checkpoint(root: Path | str, policy: FlowMatchingPolicy, ema: FlowMatchingPolicy | None = None,
                           optimizer: torch.optim.Optimizer | None = None, step: int = 0, extra: dict | None = None,
                           keep_last: int = 2) -> Path:
    """Atomically write a policy checkpoint under ``root`` (normally ``<run>/policy``):
    training weights, EMA weights, optimizer state, step, config and ``extra`` (JSON)."""
    tensors = {"model": policy.state_dict()}
    if ema is not None:
        tensors["ema"] = ema.state_dict()
    return save_checkpoint(root, kind=CHECKPOINT_KIND, step=step, config=policy.config.to_dict(), tensors=tensors,
                           optimizer=optimizer, extra=extra, keep_last=keep_last)
