"""Configuration of the flow-matching policy (the architecture and its sampling defaults).

Choices the paper leaves to its (missing) appendix, made here and documented:

* context ``C = 2`` observations, chunk ``H = 8`` actions, training samples at every step
  (``stride = 1``); the sample construction itself is :mod:`workbench.data.samples`.
* depth images at the dataset's resolution (64x64 by default), clipped at ``depth_max_m``.
* ``d_model = 128``, 4 heads; one self-attention layer over the condition tokens (run once
  per decision) and 2 denoiser blocks over the H action tokens, each a joint attention over
  [cached condition keys/values ; the chunk's own tokens] + MLP, modulated by the flow time
  (adaLN-zero). See :mod:`workbench.models.policy.model`. Two blocks, not more, because the
  denoiser runs ``steps`` times per decision over all K chunks: measured with
  benchmarks/policy_latency.py on 2 shared CPU cores, a K=16, 10-step decision takes about
  18-26 ms at this size (the issue's target is 15 ms; ``denoiser_layers=1`` measured
  15-18 ms, 5 Euler steps 13 ms).
* 10 Euler steps at inference (``integrator = "midpoint"`` doubles the network calls).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Literal

from workbench.data.episodes import DEPTH_KEYS


@dataclass
class FlowPolicyConfig:
    context: int = 2
    """C: observations in a context (the current one and C-1 before it)."""
    horizon: int = 8
    """H: actions in a chunk."""
    stride: int = 1
    """Steps between the decision times of consecutive training samples of an episode."""
    depth_shape: tuple[int, int] = (64, 64)
    """(height, width) of the depth images the model takes (must match the dataset)."""
    depth_keys: tuple[str, ...] = DEPTH_KEYS
    """Depth cameras, one CNN each."""
    cnn_channels: tuple[int, ...] = (16, 32, 64, 64)
    """Channels of the stride-2 conv layers of each depth CNN."""
    d_model: int = 128
    """Token width of encoder and denoiser."""
    num_heads: int = 4
    """Attention heads."""
    condition_layers: int = 1
    """Self-attention layers over the condition tokens (computed once per decision)."""
    denoiser_layers: int = 2
    """Decoder blocks over the action tokens (run at every integration step)."""
    ffn_mult: int = 4
    """MLP width as a multiple of d_model."""
    dropout: float = 0.0
    """Dropout in encoder and transformer (the policy does not need it; kept for experiments)."""
    integration_steps: int = 10
    """ODE steps per decision (default of ``sample``)."""
    integrator: Literal["euler", "midpoint"] = "euler"
    """ODE integrator."""
    noise_samples_per_context: int = 1
    """Training: noise/time draws per context and step (the context is encoded once for all)."""
    state_norm: Literal["mean_std", "min_max"] = "mean_std"
    """Normalisation of the low-dim state."""
    action_norm: Literal["mean_std", "min_max"] = "min_max"
    """Normalisation of actions (min_max maps the data range onto [-1, 1])."""
    depth_max_m: float = 10.0
    """Depth beyond this (metres) is clipped before normalisation."""

    def __post_init__(self) -> None:
        self.depth_shape = tuple(self.depth_shape)
        self.depth_keys = tuple(self.depth_keys)
        self.cnn_channels = tuple(self.cnn_channels)
        for name in ("context", "horizon", "stride", "d_model", "num_heads", "denoiser_layers",
                     "integration_steps", "noise_samples_per_context", "ffn_mult"):
            if getattr(self, name) < 1:
                raise ValueError(f"FlowPolicyConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.d_model % self.num_heads:
            raise ValueError(f"FlowPolicyConfig.d_model={self.d_model} is not divisible by num_heads={self.num_heads}")
        if self.integrator not in ("euler", "midpoint"):
            raise ValueError(f"FlowPolicyConfig.integrator must be 'euler' or 'midpoint', got {self.integrator!r}")
        if len(self.depth_shape) != 2:
            raise ValueError(f"FlowPolicyConfig.depth_shape must be (height, width), got {self.depth_shape}")

    def to_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> "FlowPolicyConfig":
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"FlowPolicyConfig: unknown key(s) {sorted(unknown)}")
        return cls(**d)
