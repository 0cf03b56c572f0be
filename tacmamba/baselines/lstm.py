"""LSTM baselines: a streaming single LSTM that carries its state, and a Bi-LSTM that must re-read the history.

A Bi-LSTM's backward direction starts at the newest sample, so every new tick changes all of it:
its per-tick feature costs a full pass over the history (O(L) per tick), which is what the
paper's latency column measures for it.
"""

from __future__ import annotations

import torch
from torch import nn

from .front_end import ChannelFrontEnd


class LSTMBaseline(nn.Module):
    """A unidirectional LSTM over the embedded force: (B, L, C) [N] -> (B, L, C * hidden); O(1) per tick."""

    name = "lstm"

    def __init__(self, n_channels: int = 1, d_model: int = 16, hidden: int = 32, n_layers: int = 1):
        super().__init__()
        self.front = ChannelFrontEnd(n_channels, d_model)
        self.lstm = nn.LSTM(d_model, hidden, num_layers=n_layers, batch_first=True)
        self.hidden, self.n_layers = hidden, n_layers
        self.feature_dim = n_channels * hidden

    def forward(self, x):
        """Causal features (B, L, C * hidden) of force x (B, L, C) [N]."""
        out, _ = self.lstm(self.front(x))
        return self.front.unfold(out, x.shape[0])

    def history_feature(self, x):
        """Feature (B, C * hidden) at the last tick of x (B, L, C) [N]."""
        return self.forward(x)[:, -1]

    def init_state(self, batch: int):
        """(RevIN state, (h, c) each (n_layers, B * C, hidden) zeros)."""
        bc = batch * self.front.n_channels
        z = torch.zeros(self.n_layers, bc, self.hidden)
        return (self.front.init_state(batch), (z, z.clone()))

    def step(self, x_t, state):
        """One tick: x_t (B, C) [N] -> feature (B, C * hidden) and the new state."""
        revin_state, hc = state
        h, revin_state = self.front.step(x_t, revin_state)
        out, hc = self.lstm(h.unsqueeze(1), hc)
        return self.front.unfold(out[:, 0], x_t.shape[0]), (revin_state, hc)


class BiLSTMBaseline(nn.Module):
    """A bidirectional LSTM: non-causal offline, so deployed it re-reads the whole history every tick."""

    name = "bilstm"

    def __init__(self, n_channels: int = 1, d_model: int = 16, hidden: int = 20, n_layers: int = 1):
        super().__init__()
        self.front = ChannelFrontEnd(n_channels, d_model)
        self.lstm = nn.LSTM(d_model, hidden, num_layers=n_layers, batch_first=True, bidirectional=True)
        self.feature_dim = n_channels * 2 * hidden

    def forward(self, x):
        """Offline form (batch, L, F): the backward half at tick t has seen ticks t..L-1, i.e. the future.

        Fine for a whole-window classifier, not for a per-tick causal query: use `history_feature`.
        """
        out, _ = self.lstm(self.front(x))
        return self.front.unfold(out, x.shape[0])

    def history_feature(self, x):
        """What a deployed Bi-LSTM outputs at the last tick of x: forward output there, backward summary of all x."""
        out, (h_n, _) = self.lstm(self.front(x))
        feat = torch.cat([out[:, -1, : self.lstm.hidden_size], h_n[-1]], dim=-1)
        return self.front.unfold(feat, x.shape[0])

    def init_state(self, batch: int):
        """(RevIN state, empty history (B * C, 0, d_model) of embedded ticks): the step keeps every tick seen."""
        bc = batch * self.front.n_channels
        return (self.front.init_state(batch), torch.zeros(bc, 0, self.lstm.input_size))

    def step(self, x_t, state):
        """Append the tick to the history and re-run both directions over all of it (O(history))."""
        revin_state, history = state
        h, revin_state = self.front.step(x_t, revin_state)
        history = torch.cat([history, h.unsqueeze(1)], dim=1)
        out, (h_n, _) = self.lstm(history)
        # Forward direction at the newest tick, backward direction's summary of the whole history (h_n[-1]).
        feat = torch.cat([out[:, -1, : self.lstm.hidden_size], h_n[-1]], dim=-1)
        return self.front.unfold(feat, x_t.shape[0]), (revin_state, history)
