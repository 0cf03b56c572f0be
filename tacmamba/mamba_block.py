"""The Mamba mixer (Gu & Dao 2023) with the reference `mamba_simple.Mamba` parameter layout, and its residual block.

Parameter names and shapes equal the reference's (and mambapy's), so their state_dicts load as is:

    in_proj  : Linear(d_model -> 2 d_inner, no bias)        x and the gate z
    conv1d   : depthwise Conv1d(d_inner, kernel d_conv, bias), causal
    x_proj   : Linear(d_inner -> dt_rank + 2 N, no bias)     input-dependent (Delta, B, C)  (Sec. III-A.2)
    dt_proj  : Linear(dt_rank -> d_inner, bias)              Delta = softplus(dt_proj(.))
    A_log    : (d_inner, N), A = -exp(A_log)                  continuous-time A of Eq. (1)
    D        : (d_inner,) skip
    out_proj : Linear(d_inner -> d_model, no bias)

`forward` runs the parallel scan over a whole sequence (training); `step` is the recurrent form of
Eq. (2), O(1) per tick, with the state passed in and out explicitly so the step exports to ONNX.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from .config import EncoderConfig
from .rms_norm import RMSNorm
from .selective_scan import selective_scan, selective_step


class MambaMixer(nn.Module):
    """The selective SSM mixer of Gu & Dao 2023 (mamba-minimal naming): (b, L, d_model) -> (b, L, d_model)."""
    def __init__(self, cfg: EncoderConfig):
        super().__init__()
        self.d_model = cfg.d_model
        self.d_inner = cfg.d_inner
        self.d_state = cfg.d_state
        self.d_conv = cfg.d_conv
        self.dt_rank = cfg.dt_rank_resolved
        self.scan_chunk = cfg.scan_chunk

        self.in_proj = nn.Linear(cfg.d_model, 2 * self.d_inner, bias=False)
        # padding is not used by our forward (we prepend the conv state instead) but keeps the
        # module identical to the reference's for state_dict and repr.
        self.conv1d = nn.Conv1d(self.d_inner, self.d_inner, kernel_size=cfg.d_conv, groups=self.d_inner,
                                padding=cfg.d_conv - 1, bias=True)
        self.x_proj = nn.Linear(self.d_inner, self.dt_rank + 2 * self.d_state, bias=False)
        self.dt_proj = nn.Linear(self.dt_rank, self.d_inner, bias=True)
        self.A_log = nn.Parameter(torch.empty(self.d_inner, self.d_state))
        self.D = nn.Parameter(torch.ones(self.d_inner))
        self.out_proj = nn.Linear(self.d_inner, cfg.d_model, bias=False)
        self.reset_ssm_parameters(cfg)

    @torch.no_grad()
    def reset_ssm_parameters(self, cfg: EncoderConfig) -> None:
        """Reference initialisation, with our dt range (see EncoderConfig.dt_min for the memory horizon)."""
        std = self.dt_rank ** -0.5
        nn.init.uniform_(self.dt_proj.weight, -std, std)
        # Log-uniform Delta in [dt_min, dt_max], stratified (one draw per 1/d_inner quantile, shuffled)
        # rather than i.i.d. as in the reference, so the slowest channel is guaranteed to sit within
        # a factor (dt_max/dt_min)^(1/d_inner) of dt_min: the memory horizon does not depend on the
        # seed. The bias is the inverse softplus, log(exp(dt) - 1).
        u = (torch.randperm(self.d_inner) + torch.rand(self.d_inner)) / self.d_inner
        dt = torch.exp(u * (math.log(cfg.dt_max) - math.log(cfg.dt_min))
                       + math.log(cfg.dt_min)).clamp(min=cfg.dt_init_floor)
        self.dt_proj.bias.copy_(dt + torch.log(-torch.expm1(-dt)))
        # S4D-real: A_n = -(n + 1), identical for every inner channel.
        self.A_log.copy_(torch.log(torch.arange(1, self.d_state + 1, dtype=torch.float32)).repeat(self.d_inner, 1))
        self.D.fill_(1.0)

    def init_state(self, batch: int, device=None, dtype=torch.float32):
        """(conv state (batch, d_inner, d_conv - 1), ssm state (batch, d_inner, d_state)), both zero."""
        return (torch.zeros(batch, self.d_inner, self.d_conv - 1, device=device, dtype=dtype),
                torch.zeros(batch, self.d_inner, self.d_state, device=device, dtype=dtype))

    def _ssm_params(self, x: torch.Tensor):
        dbc = self.x_proj(x)
        delta_r, B, C = torch.split(dbc, [self.dt_rank, self.d_state, self.d_state], dim=-1)
        delta = F.softplus(self.dt_proj(delta_r))
        return delta, B, C

    def forward(self, u: torch.Tensor, state=None):
        """u: (batch, L, d_model) -> (y (batch, L, d_model), last state). state as from `init_state` or None."""
        bsz, length, _ = u.shape
        conv_state, ssm_state = state if state is not None else (None, None)
        x, z = self.in_proj(u).chunk(2, dim=-1)                          # (b, L, d_inner) each
        x_t = x.transpose(1, 2)                                          # (b, d_inner, L)
        if conv_state is None:
            conv_state = x_t.new_zeros(bsz, self.d_inner, self.d_conv - 1)
        x_pad = torch.cat([conv_state, x_t], dim=2)
        new_conv_state = x_pad[:, :, x_pad.shape[2] - (self.d_conv - 1):]
        x = F.conv1d(x_pad, self.conv1d.weight, self.conv1d.bias, groups=self.d_inner).transpose(1, 2)
        x = F.silu(x)
        delta, B, C = self._ssm_params(x)
        A = -torch.exp(self.A_log)
        y, new_ssm_state = selective_scan(x, delta, A, B, C, self.D, ssm_state, self.scan_chunk)
        y = y * F.silu(z)
        return self.out_proj(y), (new_conv_state, new_ssm_state)

    def step(self, u_t: torch.Tensor, state):
        """u_t: (batch, d_model), state (conv, ssm) -> (y_t (batch, d_model), new state)."""
        conv_state, ssm_state = state
        x, z = self.in_proj(u_t).chunk(2, dim=-1)                        # (b, d_inner)
        window = torch.cat([conv_state, x.unsqueeze(-1)], dim=2)         # (b, d_inner, d_conv)
        x = (window * self.conv1d.weight[:, 0, :]).sum(-1) + self.conv1d.bias
        x = F.silu(x)
        delta, B, C = self._ssm_params(x)
        A = -torch.exp(self.A_log)
        y, ssm_state = selective_step(x, delta, A, B, C, self.D, ssm_state)
        y = y * F.silu(z)
        return self.out_proj(y), (window[:, :, 1:], ssm_state)

    @torch.no_grad()
    def slowest_time_constant_ticks(self) -> float:
        """Longest decay time of Eq. (2) at the zero-input operating point: 1 / min(Delta_0 |A|), in ticks."""
        delta0 = F.softplus(self.dt_proj.bias)                           # (d_inner,)
        rate = delta0.unsqueeze(-1) * torch.exp(self.A_log)              # (d_inner, N), per tick
        return float(1.0 / rate.min())


class ResidualBlock(nn.Module):
    """Pre-norm residual block: h + mixer(RMSNorm(h)), as the reference's Block with fused add-norm."""

    def __init__(self, cfg: EncoderConfig):
        super().__init__()
        self.mixer = MambaMixer(cfg)
        self.norm = RMSNorm(cfg.d_model, cfg.rms_norm_eps)

    def forward(self, h, state=None):
        """h (b, L, d_model) -> (h + mixer(RMSNorm(h)) (b, L, d_model), new state)."""
        y, state = self.mixer(self.norm(h), state)
        return h + y, state

    def step(self, h_t, state):
        """One tick: h_t (b, d_model) -> (h_t + mixer.step(RMSNorm(h_t)) (b, d_model), new state)."""
        y, state = self.mixer.step(self.norm(h_t), state)
        return h_t + y, state
