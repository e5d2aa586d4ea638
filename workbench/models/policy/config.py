"""Configuration of the flow-matching policy (the architecture and its sampling defaults).

Choices the paper leaves to its (missing) appendix, made here and documented:

* context ``C = 2`` observations, chunk ``H = 8`` actions, training samples at every step
  (``stride = 1``); the sample construction itself is :mod:`workbench.data.samples`.
* depth images at the dataset's resolution (64x64 by default), clipped at ``depth_max_m``.
* ``d_model = 128``, 4 heads, MLP width 2 x d_model; one self-attention layer over the
  condition tokens (run once per decision) and 1 denoiser block over the H action tokens, a
  joint attention over [cached condition keys/values ; the chunk's own tokens] + MLP,
  modulated by the flow time (adaLN-zero). See :mod:`workbench.models.policy.model`. One
  narrow block because the denoiser runs ``steps`` times per decision over all K chunks and
  the issue's target is a K=16, 10-step decision in <= 15 ms on 2 CPU cores, which a wider MLP
  or a second block missed (docs/benchmarks.md, "Timings behind the presets and defaults"). The
  presets override these defaults (:mod:`workbench.presets`); the ``paper`` preset of
  train-policy (GPU) uses 6 blocks of width 256.
* 10 Euler steps at inference (``integrator = "midpoint"`` doubles the network calls).
* the position dimensions of the state are log-scaled beyond ``position_log_m = 0.1`` m before the
  standardisation (:func:`workbench.models.normalization.signed_log`). One standardisation over six
  modes is dominated by the navigation modes, where the object and the drawer handle are metres
  away: it left the last centimetres of a grasp or of a stand pose a small fraction of the
  resolution a one-mode model sees. The log map lifted the navigation modes most (evidence:
  docs/findings.md, "Positions and yaw sines on a log scale").
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal

from workbench.data.episodes import DEPTH_KEYS, STATE_KEYS
from workbench.obs_spec import state_dim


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
    """Depth cameras, one CNN each (empty: no depth input)."""
    state_keys: tuple[str, ...] = STATE_KEYS
    """Low-dim observation keys concatenated into the state token (see workbench.obs_spec)."""
    cnn_channels: tuple[int, ...] = (16, 32, 64, 64)
    """Channels of the stride-2 conv layers of each depth CNN."""
    d_model: int = 128
    """Token width of encoder and denoiser."""
    num_heads: int = 4
    """Attention heads."""
    condition_layers: int = 1
    """Self-attention layers over the condition tokens (computed once per decision)."""
    denoiser_layers: int = 1
    """Decoder blocks over the action tokens (run at every integration step)."""
    ffn_mult: int = 2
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
    position_log_m: float = 0.1
    """Metres: the position dimensions of the state are log-scaled beyond this before the
    standardisation (``workbench.models.normalization.signed_log``; 0: plain mean/std)."""
    log_angles: bool = True
    """The goals' yaw sines go through the same log map as the positions (``obs_spec.ANGLE_DIMS``):
    the base squaring up to the drawer (0.006 rad for the expert) against yaws that span the
    circle in navigation."""
    base_action_log: float = 0.0
    """Action units: the base commands (v, omega) are log-scaled beyond this before their min-max
    normalisation (``normalization.signed_log``; 0: plain min-max). The navigation modes' full-speed
    turns set omega's range, where the manipulation experts' squaring-up turns are a few percent of
    it and the learned turn came out short on the open-drawer demos' own states. The log map made
    that turn's error smaller but did not move the held-out success, so the presets keep it off
    (evidence: docs/findings.md, "Base commands not log-scaled")."""
    state_fourier: tuple[float, ...] = ()
    """Wavelengths (metres; radians for the yaw sines): the position and yaw dimensions of the
    state also enter as windowed sinusoids of these wavelengths
    (``normalization.Normalizer.fourier_features``), so the centimetres one mode varies in are not
    lost in a standardisation set by the navigation modes' metres. Empty: off, in every preset:
    the fine waves fit the demos closer and generalise worse (evidence: docs/findings.md,
    "No Fourier features of the state")."""
    fourier_window_m: float = 1.5
    """The sinusoids of a dimension fade as ``exp(-(x / this)^2)``."""
    base_deadband: float = 0.004
    """Sampled base commands (v, omega, action units) smaller than this become 0. Through every arm
    stage of the manipulation demos the base labels are exactly 0, which a sampled chunk meets only
    up to a few thousandths; at 3.14 rad/s an action unit that bias turned the base through an
    open-drawer pregrasp, and the hand reached the handle beside it. The experts' smallest
    commands of any weight are above it (the squaring-up P-controls stop at 0.0057 for omega and
    0.008 for v; the labels below 0.004 are their last few steps). The deadband removed the drift
    but did not move the successes: what the turn leaves before the arm moves is the larger error
    (evidence: docs/findings.md, "Base deadband and one gripper switch a chunk"). 0: off."""
    gripper_per_chunk: bool = True
    """Sampled chunks switch the gripper at most once, at the step the sampled signs place it
    (``model.one_gripper_command``): a lone sampled flip would open the hand mid-carry and drop the
    object."""

    def __post_init__(self) -> None:
        self.depth_shape = tuple(self.depth_shape)
        self.depth_keys = tuple(self.depth_keys)
        self.state_keys = tuple(self.state_keys)
        state_dim(self.state_keys)  # one-line error for a key the observation spec does not have
        self.cnn_channels = tuple(self.cnn_channels)
        self.state_fourier = tuple(float(w) for w in self.state_fourier)
        if any(w <= 0 for w in self.state_fourier) or self.fourier_window_m <= 0:
            raise ValueError(
                f"FlowPolicyConfig.state_fourier wavelengths and fourier_window_m must be > 0, "
                f"got {self.state_fourier} and {self.fourier_window_m}"
            )
        for name in (
            "context",
            "horizon",
            "stride",
            "d_model",
            "num_heads",
            "denoiser_layers",
            "integration_steps",
            "noise_samples_per_context",
            "ffn_mult",
        ):
            if getattr(self, name) < 1:
                raise ValueError(f"FlowPolicyConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.d_model % self.num_heads:
            raise ValueError(f"FlowPolicyConfig.d_model={self.d_model} is not divisible by num_heads={self.num_heads}")
        if self.position_log_m < 0:
            raise ValueError(f"FlowPolicyConfig.position_log_m must be >= 0, got {self.position_log_m}")
        if not 0 <= self.base_deadband < 1:
            raise ValueError(f"FlowPolicyConfig.base_deadband must be in [0, 1), got {self.base_deadband}")
        if self.base_action_log < 0:
            raise ValueError(f"FlowPolicyConfig.base_action_log must be >= 0, got {self.base_action_log}")
        if self.integrator not in ("euler", "midpoint"):
            raise ValueError(f"FlowPolicyConfig.integrator must be 'euler' or 'midpoint', got {self.integrator!r}")
        if len(self.depth_shape) != 2:
            raise ValueError(f"FlowPolicyConfig.depth_shape must be (height, width), got {self.depth_shape}")

    def to_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> "FlowPolicyConfig":
        from workbench.obs_spec import saved_config

        return saved_config(cls, d, "policy", "train it again on newly collected demos")
