"""Per-tick cost of the encoder step: multiply-accumulates, state bytes, weight counts.

Counted from the config alone, so the firmware budget sweep and `info` agree without building a model.
A MAC is one multiply feeding one add; element-wise products (gates, decays) count as one MAC each.
Non-linearities (exp, softplus, SiLU, rsqrt) are counted separately as `transcendentals`.
"""

from __future__ import annotations

from dataclasses import dataclass

from .config import EncoderConfig


@dataclass(frozen=True)
class StepCost:
    """Per-tick cost of one encoder step: MACs, transcendental calls, state elements, parameters."""
    macs: int
    transcendentals: int
    state_elements: int
    parameters: int

    @property
    def state_bytes_fp32(self) -> int:
        """Bytes of the recurrent state in float32."""
        return 4 * self.state_elements

    @property
    def state_bytes_int16(self) -> int:
        """Bytes of the recurrent state in int16 (the firmware's layout)."""
        return 2 * self.state_elements


def step_cost(cfg: EncoderConfig) -> StepCost:
    """The :class:`StepCost` of one tick of the encoder `cfg` describes (counted from the config alone)."""
    D, E, N, K, R = cfg.d_model, cfg.d_inner, cfg.d_state, cfg.d_conv, cfg.dt_rank_resolved
    per_layer_macs = (
        D                       # pre-norm scale
        + D * 2 * E             # in_proj
        + E * K                 # depthwise conv
        + E * (R + 2 * N)       # x_proj
        + R * E                 # dt_proj
        + 3 * E * N             # exp(dA) h, dB x, C . h
        + 2 * E                 # D skip, SiLU gate product
        + E * D                 # out_proj
    )
    per_layer_transc = E * N + 3 * E + 1      # exp(Delta A), softplus, 2 SiLU, rsqrt
    per_channel_macs = cfg.n_layers * per_layer_macs + D + D       # + embed + final norm
    per_channel_transc = cfg.n_layers * per_layer_transc + 1 + 2   # + final rsqrt + RevIN div/sqrt
    state = cfg.n_channels * (3 + cfg.n_layers * (E * (K - 1) + E * N))
    per_layer_params = (D * 2 * E + E * K + E + E * (R + 2 * N) + R * E + E + E * N + E + E * D + D)
    params = cfg.n_channels * 2 + 2 * D + D + cfg.n_layers * per_layer_params
    return StepCost(macs=cfg.n_channels * per_channel_macs, transcendentals=cfg.n_channels * per_channel_transc,
                    state_elements=state, parameters=params)
