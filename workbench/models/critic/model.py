"""The critic Q(s_n, a_n): expected discounted return of executing chunk a_n at context s_n.

Architecture (kept small: it scores K candidates x M dropout passes for every sample):

* the observation context goes through the shared :class:`ObservationEncoder` (depth CNN per
  camera, linear state projection) into tokens, flattened and projected to ``hidden_dim``;
* the normalised action chunk (H x 10, flattened) is projected to ``hidden_dim``;
* their sum goes through LayerNorm + SiLU and then ``head_layers`` x (dropout, linear, SiLU)
  and a final (dropout, linear) to one number, the *normalised* return.

Dropout sits only after the first head layer. That is where the observation and the action
meet, so the MC-dropout variance depends on the candidate; and it lets one forward pass
compute the observation features once per context and the first layer once per candidate,
with only the cheap rest of the head repeated for the M passes. The encoder is built with
dropout 0 (its dropout would act on the tokens, before that first layer).

Targets are normalised: the network predicts ``(R - return_mean) / return_std``; ``forward``
and :meth:`mc_dropout` return Q in return units. When the targets' statistics change between
planning iterations, :meth:`set_return_stats` rescales the output layer so that the critic's
predictions in return units stay the same (Pop-Art's "preserving outputs").
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn
from torch.nn import functional as F

from workbench.data.episodes import ACTION_DIM
from workbench.models.checkpoint import load_checkpoint, save_checkpoint
from workbench.models.critic.config import CriticConfig
from workbench.models.encoders import ObservationEncoder
from workbench.models.normalization import NormalizationStats, Normalizer, config_options, fit_normalization
from workbench.obs_spec import state_dim

CHECKPOINT_KIND = "critic"
#: Inside a critic folder, the checkpoint root (one ``step-<iteration>`` per planning iteration).
CHECKPOINT_SUBDIR = "checkpoints"


class Critic(nn.Module):
    """Q(s, a) on raw observation contexts ``{key: (B, C, ...)}`` and raw chunks (B, K, H, 10)."""

    def __init__(self, config: CriticConfig, stats: NormalizationStats | None = None):
        super().__init__()
        self.config = config
        c = config
        self.normalizer = Normalizer(**config_options(c))
        if stats is not None:
            self.normalizer.load_stats(stats)
        self.encoder = ObservationEncoder(
            c.d_model,
            c.context,
            c.depth_shape,
            depth_keys=c.depth_keys,
            state_dim=state_dim(c.state_keys),
            cnn_channels=c.cnn_channels,
            dropout=0.0,
        )
        self.obs_proj = nn.Linear(self.encoder.num_tokens * c.d_model, c.hidden_dim)
        self.action_proj = nn.Linear(c.horizon * ACTION_DIM, c.hidden_dim)
        self.first_norm = nn.LayerNorm(c.hidden_dim)
        self.hidden = nn.ModuleList(nn.Linear(c.hidden_dim, c.hidden_dim) for _ in range(c.head_layers))
        self.out = nn.Linear(c.hidden_dim, 1)
        self.register_buffer("return_mean", torch.zeros(()))
        self.register_buffer("return_std", torch.ones(()))

    def fit_normalization(self, episodes, seed: int = 0) -> NormalizationStats:
        """Fit the statistics on ``episodes`` the way this config reads them (depth clip, log-scaled
        positions), install and return them."""
        stats = fit_normalization(episodes, seed=seed, **config_options(self.config))
        self.normalizer.load_stats(stats)
        return stats

    # --- pieces ------------------------------------------------------------------------------
    def encode_obs(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """Raw observation context (each (B, C, ...)) -> (B, hidden_dim) features."""
        expected = self.config.state_keys + self.config.depth_keys
        for key in expected:
            if key not in obs:
                raise ValueError(f"critic: observation key '{key}' missing (expects {expected})")
            if obs[key].shape[1] != self.config.context:
                raise ValueError(
                    f"critic: observation key '{key}' has {obs[key].shape[1]} frames, the critic's "
                    f"context is {self.config.context}"
                )
        tokens = self.encoder(self.normalizer.normalize_obs(obs))
        return self.obs_proj(tokens.flatten(1))

    def first_layer(self, obs_features: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """(B, hidden) features and raw chunks (B, K, H, 10) -> (B, K, hidden) activations."""
        b, k = actions.shape[:2]
        if actions.shape[2:] != (self.config.horizon, ACTION_DIM):
            raise ValueError(
                f"critic expects action chunks (B, K, {self.config.horizon}, {ACTION_DIM}), got {tuple(actions.shape)}"
            )
        a = self.normalizer.normalize_actions(actions.to(obs_features.dtype)).reshape(b, k, -1)
        return F.silu(self.first_norm(obs_features[:, None, :] + self.action_proj(a)))

    def head(self, h: torch.Tensor, dropout: bool) -> torch.Tensor:
        """First-layer activations (..., hidden) -> normalised Q (...)."""
        p = self.config.dropout
        for layer in self.hidden:
            h = F.silu(layer(F.dropout(h, p, training=dropout)))
        return self.out(F.dropout(h, p, training=dropout)).squeeze(-1)

    def to_returns(self, q_normalised: torch.Tensor) -> torch.Tensor:
        return q_normalised * self.return_std + self.return_mean

    # --- public ------------------------------------------------------------------------------
    def forward_normalised(self, obs: dict[str, torch.Tensor], actions: torch.Tensor) -> torch.Tensor:
        """(B, K) Q in normalised units; dropout follows ``self.training`` (used by the MSE loss)."""
        return self.head(self.first_layer(self.encode_obs(obs), actions), dropout=self.training)

    def forward(self, obs: dict[str, torch.Tensor], actions: torch.Tensor) -> torch.Tensor:
        """Q(s, a) in return units: obs (B, C, ...) and chunks (B, K, H, 10) -> (B, K).
        Deterministic in eval mode (what candidate selection uses)."""
        return self.to_returns(self.forward_normalised(obs, actions))

    def mc_dropout(
        self, obs: dict[str, torch.Tensor], actions: torch.Tensor, passes: int | None = None
    ) -> torch.Tensor:
        """Q with dropout on, ``passes`` (default ``config.mc_passes``) independent masks:
        (M, B, K) in return units, one batched forward whatever the module's mode."""
        m = passes or self.config.mc_passes
        h = self.first_layer(self.encode_obs(obs), actions)
        hm = h.unsqueeze(0).expand(m, *h.shape)
        return self.to_returns(self.head(hm, dropout=True))

    def scores(
        self, obs: dict[str, torch.Tensor], actions: torch.Tensor, passes: int
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Deterministic Q (B, K) and, when ``passes`` > 0, MC-dropout Q (M, B, K) from one
        encoding of the observation (planning needs both)."""
        h = self.first_layer(self.encode_obs(obs), actions)
        q = self.to_returns(self.head(h, dropout=False))
        if passes <= 0:
            return q, q.new_zeros((0,) + tuple(q.shape))
        hm = h.unsqueeze(0).expand(passes, *h.shape)
        return q, self.to_returns(self.head(hm, dropout=True))

    @torch.no_grad()
    def set_return_stats(self, mean: float, std: float, preserve_outputs: bool = True) -> None:
        """New target statistics; with ``preserve_outputs`` the output layer is rescaled so
        Q in return units is unchanged by the switch."""
        if not std > 0:
            raise ValueError(f"return std must be > 0, got {std}")
        old_mean, old_std = float(self.return_mean), float(self.return_std)
        if preserve_outputs:
            self.out.weight.mul_(old_std / std)
            self.out.bias.mul_(old_std).add_(old_mean - mean).div_(std)
        self.return_mean.fill_(mean)
        self.return_std.fill_(std)

    # --- checkpoints ---------------------------------------------------------------------------
    def save(self, root: Path | str, step: int, extra: dict | None = None, keep_last: int = 0) -> Path:
        """Atomic checkpoint ``<root>/step-<step>`` (:mod:`workbench.models.checkpoint`: weights,
        normalisation and return statistics in ``model.safetensors``, the config in JSON);
        ``keep_last=0`` keeps every earlier one (the critic of every planning iteration)."""
        return save_checkpoint(
            root,
            kind=CHECKPOINT_KIND,
            step=step,
            config=self.config.to_json(),
            tensors={"model": self.state_dict()},
            extra=extra,
            keep_last=keep_last,
        )

    @classmethod
    def from_checkpoint(cls, path: Path | str, device: torch.device | str = "cpu") -> "Critic":
        """Load a critic in eval mode. ``path``: a critic folder (``<run>/critic-<aggregation>``,
        its newest iteration), its ``checkpoints`` root, or one ``step-*`` folder."""
        ckpt = load_checkpoint(path, device, kind=CHECKPOINT_KIND, subdir=CHECKPOINT_SUBDIR)
        critic = cls(CriticConfig.from_json(ckpt.config))
        try:
            critic.load_state_dict(ckpt.tensors["model"])
        except RuntimeError as exc:
            raise ValueError(f"{ckpt.path}: weights do not fit its config ({str(exc).splitlines()[0]})") from None
        critic.checkpoint_step = ckpt.step
        return critic.to(device).eval()
