"""Observation encoders shared by the policy and the critic.

:class:`ObservationEncoder` turns a normalised observation context (see
:meth:`workbench.models.normalization.Normalizer.normalize_obs`) into condition tokens:

* one token per camera per frame: a small strided CNN per depth camera (its own weights
  per camera, the same weights for every frame of the context), flattened spatial features
  projected to ``d_model``;
* one token per frame for the low-dim state (``STATE_KEYS`` concatenated in order) by a
  linear projection;
* plus a learned embedding of the token's source (camera or state) and of its frame index
  in the context.

Token order: all frames of camera 0, all frames of camera 1, ..., then all state frames,
each block oldest frame first: ``(B, C * (num_cameras + 1), d_model)``.

``dropout`` (applied to every token) is off for the policy; the critic turns it on for
Monte-Carlo dropout.
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import nn

from workbench.data.episodes import DEPTH_KEYS
from workbench.models.normalization import STATE_DIM


def _groups(channels: int) -> int:
    for g in (8, 4, 2):
        if channels % g == 0:
            return g
    return 1


class DepthCNN(nn.Module):
    """One depth image (N, H, W) -> feature vector (N, d_model): 3x3 stride-2 convolutions
    with GroupNorm (independent of the batch, so EMA and MC-dropout behave) and SiLU, then
    the flattened feature map (keeps where things are in the image) through a linear layer."""

    def __init__(self, depth_shape: tuple[int, int], d_model: int, channels: Sequence[int] = (16, 32, 64, 64)):
        super().__init__()
        layers: list[nn.Module] = []
        c_in = 1
        for c in channels:
            layers += [nn.Conv2d(c_in, c, 3, stride=2, padding=1), nn.GroupNorm(_groups(c), c), nn.SiLU()]
            c_in = c
        self.conv = nn.Sequential(*layers)
        with torch.no_grad():
            flat = self.conv(torch.zeros(1, 1, *depth_shape)).numel()
        self.proj = nn.Linear(flat, d_model)

    def forward(self, depth: torch.Tensor) -> torch.Tensor:
        return self.proj(self.conv(depth.unsqueeze(1)).flatten(1))


class ObservationEncoder(nn.Module):
    """Normalised context ``{"state": (B, C, S), depth key: (B, C, H, W)}`` -> condition tokens
    ``(B, C * (len(depth_keys) + 1), d_model)`` (order in the module docstring)."""

    def __init__(
        self,
        d_model: int,
        context: int,
        depth_shape: tuple[int, int],
        depth_keys: Sequence[str] = DEPTH_KEYS,
        state_dim: int = STATE_DIM,
        cnn_channels: Sequence[int] = (16, 32, 64, 64),
        dropout: float = 0.0,
    ):
        super().__init__()
        self.depth_keys = tuple(depth_keys)
        self.context = context
        self.depth_shape = tuple(depth_shape)
        self.cnns = nn.ModuleDict({k: DepthCNN(self.depth_shape, d_model, cnn_channels) for k in self.depth_keys})
        self.state_proj = nn.Linear(state_dim, d_model)
        # Row i < num_cameras: camera i; last row: the state token.
        self.source_embed = nn.Parameter(torch.randn(len(self.depth_keys) + 1, d_model) * 0.02)
        self.frame_embed = nn.Parameter(torch.randn(context, d_model) * 0.02)
        self.dropout = nn.Dropout(dropout)

    @property
    def num_tokens(self) -> int:
        return self.context * (len(self.depth_keys) + 1)

    def forward(self, nobs: dict[str, torch.Tensor]) -> torch.Tensor:
        state = nobs["state"]
        b, c = state.shape[:2]
        if c != self.context:
            raise ValueError(f"observation context has {c} frames, the encoder expects {self.context}")
        blocks = []
        for i, key in enumerate(self.depth_keys):
            depth = nobs[key]
            feats = self.cnns[key](depth.reshape(b * c, *depth.shape[2:])).reshape(b, c, -1)
            blocks.append(feats + self.source_embed[i])
        blocks.append(self.state_proj(state) + self.source_embed[-1])
        tokens = torch.stack(blocks, dim=1) + self.frame_embed  # (B, sources, C, d)
        return self.dropout(tokens.reshape(b, -1, tokens.shape[-1]))
