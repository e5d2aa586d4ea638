"""Normalisation of observations and actions, fitted on the training episodes.

Every statistic is stored as an affine map ``normalised = (raw - shift) / scale``:

* ``mean_std``: shift = mean, scale = std (standardised, used for the low-dim state);
* ``min_max``: shift = (max + min) / 2, scale = (max - min) / 2 (maps the data range onto
  [-1, 1], used for actions as in diffusion-policy code bases).

Positions (``position_log_m`` > 0): the metre dimensions of
:data:`workbench.obs_spec.POSITION_DIMS` first go through ``signed_log(x) = sign(x) s log(1 + |x|/s)``
with ``s = position_log_m`` (slope 1 at zero, logarithmic beyond ``s``), then the affine map is
fitted on the transformed values: one model of six modes keeps centimetre resolution where a
grasp or a stand pose needs it while the object is metres away in the navigation modes. With
``log_angles`` the goals' yaw sines (:data:`workbench.obs_spec.ANGLE_DIMS`) get the same map.

Base commands (``base_action_log`` > 0): the actions' v and omega
(:data:`workbench.action_spec.BASE_ACTION_DIMS`) go through the same ``signed_log`` with
``s = base_action_log`` (action units) before their min-max map, and back through
:func:`signed_exp` after sampling. The range is set by the navigation modes' full-speed turns,
where the manipulation experts' squaring-up turns are a few percent of it: the learned turn
shrank toward zero there (evidence: docs/findings.md, "Base commands not log-scaled").

Dimensions whose spread is below ``EPS`` (constant in the data, e.g. an unused joint) get
scale 1, so they normalise to ``raw - shift`` instead of exploding.

Depth images (float metres) are first clipped to ``[0, depth_max_m]`` (far/invalid pixels),
then standardised with one scalar mean/std per camera.

The statistics live as buffers of :class:`Normalizer`, so a module that owns one stores them
in its ``state_dict`` and therefore inside its checkpoint.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Literal, Sequence

import numpy as np
import torch
from torch import nn

from workbench.action_spec import BASE_ACTION_DIMS
from workbench.data.episodes import ACTION_DIM, DEPTH_KEYS, STATE_KEYS, Episode
from workbench.obs_spec import log_scaled_mask, state_dim

NormMode = Literal["mean_std", "min_max"]
EPS = 1e-6
#: Width of the default low-dim state (every key of the observation spec).
STATE_DIM = state_dim(STATE_KEYS)


def concat_state(obs: dict, keys: Sequence[str] = STATE_KEYS):
    """The low-dim state: ``STATE_KEYS`` concatenated in order along the last axis
    (numpy arrays or torch tensors)."""
    parts = [obs[k] for k in keys]
    if isinstance(parts[0], torch.Tensor):
        return torch.cat([p.to(torch.float32) for p in parts], dim=-1)
    return np.concatenate([np.asarray(p, np.float32) for p in parts], axis=-1)


def signed_log(x, scale_m: float):
    """``sign(x) * scale_m * log(1 + |x| / scale_m)`` elementwise (numpy or torch)."""
    if isinstance(x, torch.Tensor):
        return torch.sign(x) * scale_m * torch.log1p(x.abs() / scale_m)
    return np.sign(x) * scale_m * np.log1p(np.abs(x) / scale_m)


def signed_exp(y, scale: float):
    """The inverse of :func:`signed_log`: ``sign(y) * scale * (exp(|y| / scale) - 1)``."""
    if isinstance(y, torch.Tensor):
        return torch.sign(y) * scale * torch.expm1(y.abs() / scale)
    return np.sign(y) * scale * np.expm1(np.abs(y) / scale)


def _base_action_mask(action_dim: int) -> np.ndarray:
    mask = np.zeros(action_dim, bool)
    mask[list(BASE_ACTION_DIMS)] = True
    return mask


def log_scale_base_actions(actions: np.ndarray, scale: float) -> np.ndarray:
    """``actions`` (..., ACTION_DIM) with v and omega log-scaled (unchanged when ``scale`` is 0)."""
    if scale <= 0:
        return actions
    mask = _base_action_mask(actions.shape[-1])
    return np.where(mask, signed_log(actions, scale), actions).astype(np.float32)


def log_scale_positions(state, keys: Sequence[str], scale_m: float, angles: bool = False):
    """``state`` (..., width of ``keys``) with its position dimensions (and with ``angles`` its
    yaw sines) log-scaled (unchanged when ``scale_m`` is 0)."""
    if scale_m <= 0:
        return state
    mask = log_scaled_mask(keys, angles)
    if isinstance(state, torch.Tensor):
        m = torch.as_tensor(mask, device=state.device)
        return torch.where(m, signed_log(state, scale_m), state)
    return np.where(np.asarray(mask), signed_log(state, scale_m), state).astype(np.float32)


def affine_stats(x: np.ndarray, mode: NormMode) -> tuple[np.ndarray, np.ndarray]:
    """(shift, scale) over axis 0 of ``x`` (N, D) for the given mode."""
    x = np.asarray(x, np.float64)
    if mode == "mean_std":
        shift, scale = x.mean(0), x.std(0)
    elif mode == "min_max":
        lo, hi = x.min(0), x.max(0)
        shift, scale = (hi + lo) / 2, (hi - lo) / 2
    else:
        raise ValueError(f"normalisation mode must be 'mean_std' or 'min_max', got {mode!r}")
    scale = np.where(scale < EPS, 1.0, scale)
    return shift.astype(np.float32), scale.astype(np.float32)


@dataclass
class NormalizationStats:
    """Affine statistics of one training set (see the module docstring)."""

    state_shift: np.ndarray  # (STATE_DIM,)
    state_scale: np.ndarray
    action_shift: np.ndarray  # (ACTION_DIM,)
    action_scale: np.ndarray
    depth_shift: np.ndarray  # (num cameras,)
    depth_scale: np.ndarray
    depth_max_m: float
    state_mode: str
    action_mode: str
    position_log_m: float = 0.0
    log_angles: bool = False
    base_action_log: float = 0.0

    def to_json(self) -> dict:
        return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in asdict(self).items()}


def fit_normalization(
    episodes: list[Episode],
    state_mode: NormMode = "mean_std",
    action_mode: NormMode = "min_max",
    depth_max_m: float = 10.0,
    depth_keys: Sequence[str] = DEPTH_KEYS,
    max_depth_frames: int = 2000,
    seed: int = 0,
    state_keys: Sequence[str] = STATE_KEYS,
    position_log_m: float = 0.0,
    log_angles: bool = False,
    base_action_log: float = 0.0,
) -> NormalizationStats:
    """Fit the statistics on ``episodes`` (the training split only). Depth statistics use at
    most ``max_depth_frames`` randomly chosen frames per camera (they are scalars)."""
    if not episodes:
        raise ValueError("cannot fit normalisation statistics on zero episodes")
    states = np.concatenate([concat_state(ep.obs, state_keys) for ep in episodes])
    states = log_scale_positions(states, state_keys, position_log_m, log_angles)
    actions = log_scale_base_actions(np.concatenate([ep.actions for ep in episodes]), base_action_log)
    s_shift, s_scale = affine_stats(states, state_mode)
    a_shift, a_scale = affine_stats(actions, action_mode)
    rng = np.random.default_rng(seed)
    d_shift, d_scale = [], []
    for key in depth_keys:
        frames = np.concatenate([ep.obs[key] for ep in episodes]) if key in episodes[0].obs else None
        if frames is None:
            raise ValueError(f"observation key '{key}' missing: cannot fit depth statistics")
        if len(frames) > max_depth_frames:
            frames = frames[rng.choice(len(frames), max_depth_frames, replace=False)]
        clipped = np.clip(frames, 0.0, depth_max_m).reshape(-1, 1)
        m, s = affine_stats(clipped, "mean_std")
        d_shift.append(m[0])
        d_scale.append(s[0])
    return NormalizationStats(
        s_shift,
        s_scale,
        a_shift,
        a_scale,
        np.asarray(d_shift, np.float32),
        np.asarray(d_scale, np.float32),
        float(depth_max_m),
        state_mode,
        action_mode,
        float(position_log_m),
        bool(log_angles),
        float(base_action_log),
    )


def config_options(config) -> dict:
    """The normalisation a model config fixes (the policy's and the critic's name these fields
    alike): keyword arguments of both :class:`Normalizer` and :func:`fit_normalization`."""
    return dict(
        depth_keys=tuple(config.depth_keys),
        state_keys=tuple(config.state_keys),
        depth_max_m=config.depth_max_m,
        position_log_m=config.position_log_m,
        log_angles=config.log_angles,
        base_action_log=config.base_action_log,
    )


class Normalizer(nn.Module):
    """Applies :class:`NormalizationStats` to torch tensors. Starts as the identity map
    (depth clipped to ``depth_max_m``); :meth:`load_stats` sets the fitted values. The
    statistics are buffers: they follow ``.to(device)`` and are saved in ``state_dict``."""

    def __init__(
        self,
        depth_keys: Sequence[str] = DEPTH_KEYS,
        state_keys: Sequence[str] = STATE_KEYS,
        action_dim: int = ACTION_DIM,
        depth_max_m: float = 10.0,
        position_log_m: float = 0.0,
        log_angles: bool = False,
        base_action_log: float = 0.0,
        state_fourier: Sequence[float] = (),
        fourier_window_m: float = 1.5,
    ):
        super().__init__()
        self.depth_keys = tuple(depth_keys)
        self.state_keys = tuple(state_keys)
        state_width = state_dim(self.state_keys)
        self.depth_max_m = float(depth_max_m)
        self.position_log_m = float(position_log_m)
        self.log_angles = bool(log_angles)
        self.base_action_log = float(base_action_log)
        # log-space image of +-1 action unit: sampled base commands are clamped to it before the exponential
        self._base_action_bound = (
            float(signed_log(np.float64(1.0), self.base_action_log)) if self.base_action_log > 0 else 0.0
        )
        self.register_buffer("base_action_mask", torch.as_tensor(_base_action_mask(action_dim)), persistent=False)
        # derived from the keys, so not saved: checkpoints from before the log scaling load unchanged
        self.register_buffer(
            "position_mask", torch.as_tensor(log_scaled_mask(self.state_keys, self.log_angles)), persistent=False
        )
        self.state_fourier = tuple(float(w) for w in state_fourier)
        self.fourier_window_m = float(fourier_window_m)
        fourier_mask = torch.as_tensor(log_scaled_mask(self.state_keys, angles=True))
        self.register_buffer("fourier_dims", torch.nonzero(fourier_mask).flatten(), persistent=False)
        self.register_buffer(
            "fourier_freqs", 2 * math.pi / torch.as_tensor(self.state_fourier or (1.0,)), persistent=False
        )
        self.state_width = state_width + 2 * len(self.state_fourier) * int(fourier_mask.sum())
        self.register_buffer("state_shift", torch.zeros(state_width))
        self.register_buffer("state_scale", torch.ones(state_width))
        self.register_buffer("action_shift", torch.zeros(action_dim))
        self.register_buffer("action_scale", torch.ones(action_dim))
        self.register_buffer("depth_shift", torch.zeros(len(self.depth_keys)))
        self.register_buffer("depth_scale", torch.ones(len(self.depth_keys)))

    @torch.no_grad()
    def load_stats(self, stats: NormalizationStats) -> None:
        if abs(stats.depth_max_m - self.depth_max_m) > 1e-9:
            raise ValueError(
                f"normalisation stats were fitted with depth_max_m={stats.depth_max_m}, "
                f"the model uses {self.depth_max_m}"
            )
        if abs(stats.position_log_m - self.position_log_m) > 1e-9:
            raise ValueError(
                f"normalisation stats were fitted with position_log_m={stats.position_log_m}, "
                f"the model uses {self.position_log_m}"
            )
        if abs(stats.base_action_log - self.base_action_log) > 1e-12:
            raise ValueError(
                f"normalisation stats were fitted with base_action_log={stats.base_action_log}, "
                f"the model uses {self.base_action_log}"
            )
        if bool(stats.log_angles) != self.log_angles:
            raise ValueError(
                f"normalisation stats were fitted with log_angles={stats.log_angles}, the model uses {self.log_angles}"
            )
        for name in ("state_shift", "state_scale", "action_shift", "action_scale", "depth_shift", "depth_scale"):
            buf = getattr(self, name)
            value = torch.as_tensor(getattr(stats, name), dtype=buf.dtype)
            if value.shape != buf.shape:
                raise ValueError(
                    f"normalisation stat '{name}' has shape {tuple(value.shape)}, expected {tuple(buf.shape)}"
                )
            buf.copy_(value)

    def normalize_obs(self, obs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Raw obs (each (B, C, ...)) -> ``{"state": (B, C, STATE_DIM), depth key: (B, C, H, W)}``
        normalised."""
        state = raw = concat_state(obs, self.state_keys)
        if self.position_log_m > 0:
            state = torch.where(self.position_mask, signed_log(state, self.position_log_m), state)
        normalized = (state - self.state_shift) / self.state_scale
        if self.state_fourier:
            normalized = torch.cat([normalized, self.fourier_features(raw)], dim=-1)
        out = {"state": normalized}
        for i, key in enumerate(self.depth_keys):
            depth = obs[key].to(torch.float32).clamp(0.0, self.depth_max_m)
            out[key] = (depth - self.depth_shift[i]) / self.depth_scale[i]
        return out

    def fourier_features(self, state: torch.Tensor) -> torch.Tensor:
        """Raw state (..., S) -> ``sin`` and ``cos`` of ``2 pi x / wavelength`` of every position
        and yaw-sine dimension ``x`` (``obs_spec.log_scaled_mask``) at every wavelength of
        ``state_fourier``, each times ``exp(-(x / fourier_window_m)^2)``. Why: the six modes share
        one standardisation, set by navigation, which squeezes what one mode varies in, so a few
        centimetres or milliradians reach the network as a few hundredths of a unit. A sinusoid
        of a fixed wavelength resolves them wherever they sit, with no labels; the window fades the
        fine waves out where a thing is metres away and only its direction matters. It did worse
        than without, so off in every preset (``FlowPolicyConfig.state_fourier``; evidence:
        docs/findings.md, "No Fourier features of the state")."""
        x = state[..., self.fourier_dims]
        window = torch.exp(-((x / self.fourier_window_m) ** 2)).unsqueeze(-1)
        phase = x.unsqueeze(-1) * self.fourier_freqs
        return torch.cat([torch.sin(phase) * window, torch.cos(phase) * window], dim=-1).flatten(-2)

    def normalize_actions(self, actions: torch.Tensor) -> torch.Tensor:
        if self.base_action_log > 0:
            actions = torch.where(self.base_action_mask, signed_log(actions, self.base_action_log), actions)
        return (actions - self.action_shift) / self.action_scale

    def unnormalize_actions(self, actions: torch.Tensor) -> torch.Tensor:
        raw = actions * self.action_scale + self.action_shift
        if self.base_action_log > 0:
            # clamped first: an overshooting sample must not blow up through the exponential
            bound = self._base_action_bound
            raw = torch.where(self.base_action_mask, signed_exp(raw.clamp(-bound, bound), self.base_action_log), raw)
        return raw
