"""Downstream readout on the encoder state: task state at every query tick (paper Sec. IV-B, Table I).

A small MLP maps the per-tick feature h_t to (a) the number of events completed so far (clicks, fries
in the box, successful pinches; classes 0..n_count-1, the last class meaning ">= n_count-1") and
(b) the current phase (free / loading / hold / unloading). Training weights ticks with the paper's
Phase-Uniform Sampling (Eq. 4), p(t in P_k) ~ 1 / (K |P_k|), so the short contact phases where the
count changes weigh as much as the long idle stretches.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

N_PHASES = 4


class Readout(nn.Module):
    """(..., F) features -> count logits (..., n_count) and phase logits (..., 4)."""

    def __init__(self, feature_dim: int, n_count: int = 8, hidden: int = 32):
        super().__init__()
        self.n_count = n_count
        self.trunk = nn.Sequential(nn.Linear(feature_dim, hidden), nn.GELU())
        self.count = nn.Linear(hidden, n_count)
        self.phase = nn.Linear(hidden, N_PHASES)

    def forward(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Features h (..., F) -> (count logits (..., n_count), phase logits (..., 4))."""
        z = self.trunk(h)
        return self.count(z), self.phase(z)


class ClickEventHead(nn.Module):
    """Training-only auxiliary head: features (..., F) -> the logit (...,) that a count event (a click) completed
    within the last few ticks. It gives the encoder a direct, local target for the click (the snap-through force
    drop) besides the count the readout reads; it is not part of the deployed readout."""

    def __init__(self, feature_dim: int):
        super().__init__()
        self.logit = nn.Linear(feature_dim, 1)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return self.logit(h)[..., 0]


def click_event_targets(count: np.ndarray, window_ticks: int) -> np.ndarray:
    """(B, L) counts -> (B, L) float32 targets: 1 on the `window_ticks` ticks from each tick where the count rises
    (a causal observer can only know a click after it completed), else 0."""
    c = np.asarray(count)
    rise = np.zeros(c.shape, dtype=bool)
    rise[:, 1:] = c[:, 1:] > c[:, :-1]
    out = np.zeros(c.shape, dtype=np.float32)
    for k in range(max(1, int(window_ticks))):
        out[:, k:] = np.maximum(out[:, k:], rise[:, : c.shape[1] - k])
    return out


def phase_uniform_weights(segments: np.ndarray) -> np.ndarray:
    """Per-tick weights w_t = 1 / (K |P_k|) for t in P_k (Eq. 4); each row sums to 1. (B, L) -> (B, L)."""
    seg = np.atleast_2d(np.asarray(segments))
    w = np.empty(seg.shape, dtype=np.float64)
    for b in range(seg.shape[0]):
        _, inv, counts = np.unique(seg[b], return_inverse=True, return_counts=True)
        w[b] = 1.0 / (counts.size * counts[inv])
    return w


def readout_tick_weights(segments: np.ndarray, uniform_frac: float) -> np.ndarray:
    """(1 - u) * Phase-Uniform weights (Eq. 4) + u * uniform weights 1 / L; each row sums to 1. (B, L) -> (B, L).

    Eq. 4 gives a 20-tick click phase the weight of a 2000-tick idle stretch, which is right for
    learning where the count changes; Table I scores ticks uniformly, and most of those are idle ticks
    long after an event, where the count must simply be held. u mixes the two.
    """
    if not 0.0 <= uniform_frac <= 1.0:
        raise ValueError(f"readout_tick_weights: uniform_frac={uniform_frac!r} must be in [0, 1]")
    w = phase_uniform_weights(segments)
    return (1.0 - uniform_frac) * w + uniform_frac / w.shape[1]


def clip_count(count: np.ndarray, n_count: int) -> np.ndarray:
    """Counts (any shape) clipped to the readout's classes 0 .. n_count - 1 (the last means '>= n_count - 1')."""
    return np.minimum(np.asarray(count), n_count - 1)
