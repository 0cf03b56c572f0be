"""The front end every baseline shares with TacMamba: streaming RevIN, channel independence, a 1 -> d embedding.

Sharing it means the accuracy and latency tables compare the temporal backbones and nothing else.
"""

from __future__ import annotations

import torch
from torch import nn

from ..config import EncoderConfig
from ..revin import RevIN


class ChannelFrontEnd(nn.Module):
    """(batch, L, C) force [N] -> (batch * C, L, d_model); per tick (batch, C) -> (batch * C, d_model)."""

    def __init__(self, n_channels: int, d_model: int, revin_config: EncoderConfig | None = None):
        super().__init__()
        cfg = revin_config or EncoderConfig(n_channels=n_channels)
        self.n_channels = n_channels
        self.revin = RevIN(n_channels, cfg.revin, cfg.revin_beta, cfg.revin_sigma_floor_N)
        self.embed = nn.Linear(1, d_model)

    def init_state(self, batch: int) -> torch.Tensor:
        """Zeroed streaming-RevIN statistics (B, C, 4) float64."""
        return self.revin.init_state(batch, self.n_channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalise and embed each channel: x (B, L, C) [N] -> (B * C, L, d_model)."""
        if x.ndim != 3 or x.shape[-1] != self.n_channels:
            raise ValueError(f"expected x of shape (batch, length, {self.n_channels}), got {tuple(x.shape)}")
        b, length, c = x.shape
        xn, _, _ = self.revin.normalize(x)
        return self.embed(xn.permute(0, 2, 1).reshape(b * c, length, 1))

    def step(self, x_t: torch.Tensor, revin_state: torch.Tensor):
        """One tick: x_t (B, C) [N] -> ((B * C, d_model), new RevIN state)."""
        if x_t.ndim != 2 or x_t.shape[-1] != self.n_channels:
            raise ValueError(f"expected x_t of shape (batch, {self.n_channels}), got {tuple(x_t.shape)}")
        xn, revin_state = self.revin.step(x_t, revin_state)
        return self.embed(xn.reshape(-1, 1)), revin_state

    def unfold(self, feats: torch.Tensor, batch: int) -> torch.Tensor:
        """(batch * C, L, F) -> (batch, L, C * F), or (batch * C, F) -> (batch, C * F)."""
        c = self.n_channels
        if feats.ndim == 2:
            return feats.reshape(batch, c * feats.shape[-1])
        length, f = feats.shape[1:]
        return feats.reshape(batch, c, length, f).permute(0, 2, 1, 3).reshape(batch, length, c * f)
