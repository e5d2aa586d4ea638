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

import json
import os
from pathlib import Path

import torch
from torch import nn
from safetensors.torch import load_file, save_file
from torch.nn import functional as F

from workbench.data.episodes import ACTION_DIM
from workbench.models.critic.config import CriticConfig
from workbench.models.encoders import ObservationEncoder
from workbench.models.normalization import NormalizationStats, Normalizer

WEIGHTS_NAME = "model.safetensors"
CONFIG_NAME = "config.json"


class Critic(nn.Module):
    def __init__(self, config: CriticConfig, stats: NormalizationStats | None = None):
        super().__init__()
        self.config = config
        c = config
        self.normalizer = Normalizer(depth_keys=c.depth_keys, depth_max_m=c.depth_max_m)
        if stats is not None:
            self.normalizer.load_stats(stats)
        self.encoder = ObservationEncoder(c.d_model, c.context, c.depth_shape, depth_keys=c.depth_keys,
                                          cnn_channels=c.cnn_channels, dropout=0.0)
        self.obs_proj = nn.Linear(self.encoder.num_tokens * c.d_model, c.hidden_dim)
        self.action_proj = nn.Linear(c.horizon * ACTION_DIM, c.hidden_dim)
        self.first_norm = nn.LayerNorm(c.hidden_dim)
        self.hidden = nn.ModuleList(nn.Linear(c.hidden_dim, c.hidden_dim) for _ in range(c.head_layers))
        self.out = nn.Linear(c.hidden_dim, 1)
        self.register_buffer("return_mean", torch.zeros(()))
        self.register_buffer("return_std", torch.ones(()))

    # --- pieces ------------------------------------------------------------------------------
    def encode_obs(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """Raw observation context (each (B, C, ...)) -> (B, hidden_dim) features."""
        tokens = self.encoder(self.normalizer.normalize_obs(obs))
        return self.obs_proj(tokens.flatten(1))

    def first_layer(self, obs_features: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """(B, hidden) features and raw chunks (B, K, H, 10) -> (B, K, hidden) activations."""
        b, k = actions.shape[:2]
        if actions.shape[2:] != (self.config.horizon, ACTION_DIM):
            raise ValueError(f"critic expects action chunks (B, K, {self.config.horizon}, {ACTION_DIM}), "
                             f"got {tuple(actions.shape)}")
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

    def mc_dropout(self, obs: dict[str, torch.Tensor], actions: torch.Tensor, passes: int | None = None
                   ) -> torch.Tensor:
        """Q with dropout on, ``passes`` (default ``config.mc_passes``) independent masks:
        (M, B, K) in return units, one batched forward whatever the module's mode."""
        m = passes or self.config.mc_passes
        h = self.first_layer(self.encode_obs(obs), actions)
        hm = h.unsqueeze(0).expand(m, *h.shape)
        return self.to_returns(self.head(hm, dropout=True))

    def scores(self, obs: dict[str, torch.Tensor], actions: torch.Tensor, passes: int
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
    def save(self, directory: Path | str, extra: dict | None = None) -> Path:
        """Write ``model.safetensors`` + ``config.json`` into ``directory`` atomically (temp
        files, then rename: an existing checkpoint is replaced, never written in place)."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        tensors = {k: v.detach().to("cpu").contiguous() for k, v in self.state_dict().items()}
        meta = {"kind": "critic", "config": self.config.to_json(), **(extra or {})}
        tmp_w = directory / (WEIGHTS_NAME + ".tmp")
        tmp_c = directory / (CONFIG_NAME + ".tmp")
        save_file(tensors, str(tmp_w))
        tmp_c.write_text(json.dumps(meta, indent=1))
        os.replace(tmp_w, directory / WEIGHTS_NAME)
        os.replace(tmp_c, directory / CONFIG_NAME)
        return directory

    @classmethod
    def from_checkpoint(cls, path: Path | str, device: torch.device | str = "cpu") -> "Critic":
        """Load a critic from its directory (or its ``model.safetensors``), in eval mode."""
        path = Path(path)
        directory = path.parent if path.suffix == ".safetensors" else path
        weights, cfg_path = directory / WEIGHTS_NAME, directory / CONFIG_NAME
        for f in (weights, cfg_path):
            if not f.exists():
                raise FileNotFoundError(f"{f}: missing (not a critic checkpoint; run `workbench train-critic`)")
        meta = json.loads(cfg_path.read_text())
        if meta.get("kind") != "critic" or "config" not in meta:
            raise ValueError(f"{cfg_path}: not a critic checkpoint (kind={meta.get('kind')!r})")
        critic = cls(CriticConfig.from_json(meta["config"]))
        state = load_file(str(weights))
        missing, unexpected = critic.load_state_dict(state, strict=False)
        if missing or unexpected:
            raise ValueError(f"{weights}: weights do not fit the config (missing {missing[:3]}, unexpected {unexpected[:3]})")
        return critic.to(device).eval()
