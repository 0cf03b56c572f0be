"""TacMamba encoder: RevIN -> channel independence -> stacked Mamba blocks -> final norm (paper Sec. III-A.3).

Data flow for an input X of shape (batch, L, C) force in newtons:

    RevIN (causal streaming statistics per channel)  ->  (batch, L, C)
    channel independence: fold channels into batch   ->  (batch * C, L, 1)
    embed Linear(1 -> d_model)                       ->  (batch * C, L, d_model)
    n_layers x [h + Mamba(RMSNorm(h))], RMSNorm      ->  (batch * C, L, d_model)
    unfold and concatenate channels                  ->  (batch, L, C * d_model)   = the feature h_t

`forward` is the training form (parallel scan over L); `step` is the deployed O(1) recurrence of
Eq. (2). Both start from `init_state`, so `forward(x)[:, t] == step` rolled out to tick t.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from .config import EncoderConfig
from .mamba_block import ResidualBlock
from .revin import RevIN
from .rms_norm import RMSNorm


@dataclass
class EncoderState:
    """Everything the step carries between ticks; plain tensors, no hidden module buffers.

    revin: (batch, C, 4) float64 EMA moments (m, q, w) of x - K and the shift K, per channel.
    conv[i]: (batch * C, d_inner, d_conv - 1) last inputs of layer i's causal conv.
    ssm[i]: (batch * C, d_inner, d_state) layer i's SSM state h of Eq. (2).
    """

    revin: torch.Tensor
    conv: tuple[torch.Tensor, ...]
    ssm: tuple[torch.Tensor, ...]

    def tensors(self) -> list[torch.Tensor]:
        """Flat order used by export: revin, conv_0, ssm_0, conv_1, ssm_1, ..."""
        out = [self.revin]
        for c, s in zip(self.conv, self.ssm):
            out += [c, s]
        return out

    @staticmethod
    def names(n_layers: int) -> list[str]:
        """Names of :meth:`tensors` in export order for `n_layers` layers."""
        out = ["revin_state"]
        for i in range(n_layers):
            out += [f"conv_state_{i}", f"ssm_state_{i}"]
        return out

    @classmethod
    def from_tensors(cls, tensors) -> EncoderState:
        """Inverse of :meth:`tensors` (revin, conv_0, ssm_0, conv_1, ssm_1, ...)."""
        tensors = list(tensors)
        return cls(revin=tensors[0], conv=tuple(tensors[1::2]), ssm=tuple(tensors[2::2]))

    def layer(self, i: int):
        """(conv state (B * C, d_inner, d_conv - 1), SSM state (B * C, d_inner, d_state)) of layer i."""
        return self.conv[i], self.ssm[i]


class TacMambaEncoder(nn.Module):
    """Force (B, L, C) [N] -> per-tick features (B, L, C * d_model): RevIN, a shared 1 -> d_model embedding
    per channel, n_layers Mamba blocks, RMSNorm; ``step`` does one tick in O(1) with an :class:`EncoderState`."""

    def __init__(self, config: EncoderConfig):
        super().__init__()
        if not isinstance(config, EncoderConfig):
            raise TypeError(f"TacMambaEncoder needs an EncoderConfig, got {type(config).__name__}")
        self.config = config
        self.revin = RevIN(config.n_channels, config.revin, config.revin_beta, config.revin_sigma_floor_N)
        self.embed = nn.Linear(1, config.d_model)
        self.layers = nn.ModuleList([ResidualBlock(config) for _ in range(config.n_layers)])
        self.norm_f = RMSNorm(config.d_model, config.rms_norm_eps)

    @property
    def feature_dim(self) -> int:
        """Length of the per-tick feature: n_channels * d_model."""
        return self.config.feature_dim

    def init_state(self, batch: int = 1, device=None) -> EncoderState:
        """The zero state for `batch` streams (RevIN statistics, conv buffers, SSM states)."""
        c = self.config
        per_layer = [layer.mixer.init_state(batch * c.n_channels, device) for layer in self.layers]
        return EncoderState(revin=self.revin.init_state(batch, c.n_channels, device),
                            conv=tuple(p[0] for p in per_layer), ssm=tuple(p[1] for p in per_layer))

    def _check_input(self, x: torch.Tensor, ndim: int, what: str) -> None:
        c = self.config.n_channels
        if x.ndim != ndim or x.shape[-1] != c:
            shape = "(batch, length, n_channels)" if ndim == 3 else "(batch, n_channels)"
            raise ValueError(f"TacMambaEncoder.{what}: expected x of shape {shape} with n_channels={c}, "
                             f"got {tuple(x.shape)}")

    def forward(self, x: torch.Tensor, state: EncoderState | None = None, return_state: bool = False):
        """x: (batch, L, C) force [N] -> features (batch, L, C * d_model); optionally the state after tick L-1."""
        self._check_input(x, 3, "forward")
        bsz, length, ch = x.shape
        xn, _, revin_state = self.revin.normalize(x, None if state is None else state.revin)
        h = self.embed(xn.permute(0, 2, 1).reshape(bsz * ch, length, 1))
        convs, ssms = [], []
        for i, layer in enumerate(self.layers):
            h, (conv_s, ssm_s) = layer(h, None if state is None else state.layer(i))
            convs.append(conv_s)
            ssms.append(ssm_s)
        h = self.norm_f(h)
        feats = h.reshape(bsz, ch, length, -1).permute(0, 2, 1, 3).reshape(bsz, length, -1)
        if not return_state:
            return feats
        if revin_state is None:
            revin_state = self.revin.init_state(bsz, ch, x.device)
        return feats, EncoderState(revin=revin_state, conv=tuple(convs), ssm=tuple(ssms))

    def history_feature(self, x: torch.Tensor) -> torch.Tensor:
        """The feature at the last tick of x: (batch, L, C) -> (batch, C * d_model). Same interface as baselines."""
        return self.forward(x)[:, -1]

    def step(self, x_t: torch.Tensor, state: EncoderState):
        """x_t: (batch, C) force [N] at one tick -> (feature (batch, C * d_model), new state). O(1)."""
        self._check_input(x_t, 2, "step")
        bsz, ch = x_t.shape
        xn, revin_state = self.revin.step(x_t, state.revin)
        h = self.embed(xn.reshape(bsz * ch, 1))
        convs, ssms = [], []
        for i, layer in enumerate(self.layers):
            h, (conv_s, ssm_s) = layer.step(h, state.layer(i))
            convs.append(conv_s)
            ssms.append(ssm_s)
        feat = self.norm_f(h).reshape(bsz, ch * self.config.d_model)
        return feat, EncoderState(revin=revin_state, conv=tuple(convs), ssm=tuple(ssms))

    def slowest_time_constant_ticks(self) -> float:
        """Time constant (ticks) of the slowest-decaying SSM mode at the zero-input Delta."""
        return max(layer.mixer.slowest_time_constant_ticks() for layer in self.layers)
