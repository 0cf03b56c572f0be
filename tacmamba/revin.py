"""Reversible instance normalisation (RevIN, Kim et al. 2022) in a window form and a causal streaming form.

RevIN removes each channel's level and scale so one backbone serves sensors with different gains
and offsets, then learns an affine map back (gamma, beta per channel). The original computes the
statistics over the whole input window, which a 100 Hz streaming encoder never sees. We therefore
train and deploy with the same *causal* form: exponentially weighted running moments

    m_t = beta m_{t-1} + (1 - beta) x_t,    q_t = beta q_{t-1} + (1 - beta) x_t^2,
    w_t = beta w_{t-1} + (1 - beta)          (bias correction: w_t = 1 - beta^(t+1)),
    mu_t = m_t / w_t,   sigma_t = max(sqrt(q_t / w_t - mu_t^2), sigma_floor),

with beta = exp(-1 / (tau * fs)). The moments are taken of x - K with K the first sample (the
"shifted data" variance algorithm): a force signal sits on an offset much larger than its
fluctuations, and q/w - mu^2 of the raw signal cancels catastrophically in float32 (it made a
5000-tick step rollout and the parallel form disagree by 1e-4). Even shifted, float32 moments with
beta = 0.99967 lose ~4 bits per update (the increment is 3e-4 of the sum), so the two forms still
drifted apart by 1.5e-5; the moments are therefore kept and updated in float64 (four numbers per
channel: negligible cost), and only the normalised signal returns to the model's dtype. Measured:
step vs parallel form agree to ~1e-7 relative over 5000 ticks (tests/test_encoder_core.py).

EMA rather than Welford because Welford's all-history mean never forgets a sensor's offset
drift; the bias correction makes the first ticks exact (mu_0 = x_0). The floor keeps a
noise-only idle signal from being amplified to unit variance. In training the moments are
computed with the same parallel linear scan as the SSM, so the training graph has no Python loop
over time and equals the deployed recurrence.

The statistics state per channel is (m, q, w, K), a plain tensor so the step exports; w = 0 marks a fresh state.
"""

from __future__ import annotations

import torch
from torch import nn

from .selective_scan import linear_scan


class RevIN(nn.Module):
    """Per-channel normalisation with learnable affine.

    mode: "streaming" (causal EMA), "window" (per-window mean/std over the length) or "none".
    Tensors are (batch, length, channels) in newtons; the streaming state is (batch, channels, 4).
    """

    def __init__(self, n_channels: int, mode: str, beta: float, sigma_floor: float, eps: float = 1e-5):
        super().__init__()
        self.mode = mode
        self.beta = float(beta)
        self.sigma_floor = float(sigma_floor)
        self.eps = eps
        self.affine_weight = nn.Parameter(torch.ones(n_channels))
        self.affine_bias = nn.Parameter(torch.zeros(n_channels))

    def init_state(self, batch: int, n_channels: int, device=None, dtype=torch.float64) -> torch.Tensor:
        """Zeroed streaming statistics (batch, n_channels, 4) float64: (m, q, w, K) per channel, w = 0 = fresh."""
        return torch.zeros(batch, n_channels, 4, device=device, dtype=dtype)

    def _sigma(self, var: torch.Tensor) -> torch.Tensor:
        return torch.sqrt(var.clamp_min(0.0) + self.eps).clamp_min(self.sigma_floor)

    def statistics(self, x: torch.Tensor, state: torch.Tensor | None = None):
        """Per-tick (mu, sigma), each (batch, length, channels), and the last streaming state."""
        if self.mode == "none":
            return torch.zeros_like(x), torch.ones_like(x), state
        if self.mode == "window":
            mu = x.mean(dim=1, keepdim=True).expand_as(x)
            sigma = self._sigma(x.var(dim=1, unbiased=False, keepdim=True)).expand_as(x)
            return mu, sigma, state
        if state is None:
            state = self.init_state(x.shape[0], x.shape[2], x.device)
        x64 = x.to(torch.float64)
        shift = torch.where(state[..., 2] > 0, state[..., 3], x64[:, 0])        # K, (b, C)
        d = x64 - shift.unsqueeze(1)
        one_minus = 1.0 - self.beta
        inputs = torch.stack([one_minus * d, one_minus * d * d, torch.full_like(d, one_minus)], dim=-1)
        moments = linear_scan(torch.full_like(inputs, self.beta), inputs, state[..., :3], chunk=64)
        m, q, w = moments.unbind(-1)                                              # (b, L, C) each
        mean_d = m / w
        sigma = self._sigma(q / w - mean_d * mean_d)
        last = torch.cat([moments[:, -1], shift.unsqueeze(-1)], dim=-1)
        return (mean_d + shift.unsqueeze(1)).to(x.dtype), sigma.to(x.dtype), last

    def normalize(self, x: torch.Tensor, state: torch.Tensor | None = None):
        """x: (batch, length, channels) -> normalised x, (mu, sigma) per tick, last streaming state."""
        mu, sigma, last = self.statistics(x, state)
        xn = (x - mu) / sigma * self.affine_weight + self.affine_bias
        return xn, (mu, sigma), last

    def denormalize(self, xn: torch.Tensor, stats) -> torch.Tensor:
        """Inverse of `normalize` given its (mu, sigma): RevIN's 'reversible' half."""
        mu, sigma = stats
        return (xn - self.affine_bias) / self.affine_weight * sigma + mu

    def step(self, x_t: torch.Tensor, state: torch.Tensor):
        """One tick: x_t (batch, channels), state (batch, channels, 4) float64 -> (normalised x_t, new state)."""
        if self.mode == "none":
            return x_t * self.affine_weight + self.affine_bias, state
        if self.mode == "window":
            raise ValueError("RevIN mode 'window' needs the whole window and has no per-tick step; "
                             "use revin='streaming' (or 'none') for a streaming encoder")
        x64 = x_t.to(torch.float64)
        shift = torch.where(state[..., 2] > 0, state[..., 3], x64)
        d = x64 - shift
        update = torch.stack([d, d * d, torch.ones_like(d)], dim=-1)
        moments = self.beta * state[..., :3] + (1.0 - self.beta) * update
        m, q, w = moments.unbind(-1)
        mean_d = m / w
        sigma = self._sigma(q / w - mean_d * mean_d)
        xn = ((d - mean_d) / sigma).to(x_t.dtype) * self.affine_weight + self.affine_bias
        return xn, torch.cat([moments, shift.unsqueeze(-1)], dim=-1)
