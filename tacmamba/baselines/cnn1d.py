"""1D-CNN baseline: a causal dilated convolution stack with a fixed receptive field (paper Table I, row 1).

It sees only the last `receptive_field` ticks, so it cannot count events further back: the point
of the baseline. The step keeps each layer's last (k - 1) * dilation inputs, O(receptive field).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .front_end import ChannelFrontEnd


class CNN1DBaseline(nn.Module):
    """Causal dilated 1-D convolutions over the embedded force: (B, L, C) [N] -> (B, L, C * d_model)."""

    name = "cnn1d"

    def __init__(self, n_channels: int = 1, d_model: int = 18, kernel_size: int = 5, dilations=(1, 2, 4, 8)):
        super().__init__()
        self.front = ChannelFrontEnd(n_channels, d_model)
        self.kernel_size = kernel_size
        self.dilations = tuple(dilations)
        self.convs = nn.ModuleList([nn.Conv1d(d_model, d_model, kernel_size, dilation=d) for d in self.dilations])
        self.d_model = d_model
        self.feature_dim = n_channels * d_model

    @property
    def receptive_field(self) -> int:
        """Ticks one output sees: 1 + sum((kernel - 1) * dilation)."""
        return 1 + sum((self.kernel_size - 1) * d for d in self.dilations)

    def _pads(self):
        return [(self.kernel_size - 1) * d for d in self.dilations]

    def forward(self, x):
        """Causal features (B, L, C * d_model) of force x (B, L, C) [N]."""
        h = self.front(x).transpose(1, 2)                      # (b*C, d, L)
        for conv, pad in zip(self.convs, self._pads()):
            h = h + F.gelu(conv(F.pad(h, (pad, 0))))
        return self.front.unfold(h.transpose(1, 2), x.shape[0])

    def history_feature(self, x):
        """Feature (B, C * d_model) at the last tick of x (B, L, C) [N]."""
        return self.forward(x)[:, -1]

    def init_state(self, batch: int):
        """(RevIN state, one zeroed (B * C, d_model, pad) buffer of past inputs per conv layer)."""
        bc = batch * self.front.n_channels
        return (self.front.init_state(batch), tuple(torch.zeros(bc, self.d_model, p) for p in self._pads()))

    def step(self, x_t, state):
        """One tick: x_t (B, C) [N] -> feature (B, C * d_model) and the new state (O(receptive field))."""
        revin_state, buffers = state
        h, revin_state = self.front.step(x_t, revin_state)     # (b*C, d)
        new_buffers = []
        for conv, buf in zip(self.convs, buffers):
            window = torch.cat([buf, h.unsqueeze(-1)], dim=2)
            new_buffers.append(window[:, :, 1:])
            h = h + F.gelu(conv(window)[:, :, -1])
        return self.front.unfold(h, x_t.shape[0]), (revin_state, tuple(new_buffers))
