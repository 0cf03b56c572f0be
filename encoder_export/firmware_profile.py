"""What the integer firmware kernel can hold: size limits that keep QUANTIZATION.md's int64 bounds true,
plus RAM/flash budgets of the smallest target. A config outside them is a ProfileError naming the field.
"""

from __future__ import annotations

from dataclasses import dataclass

from integer_step import limits
from tacmamba.config import EncoderConfig
from tacmamba.model_cost import step_cost

from .errors import ProfileError


@dataclass(frozen=True)
class FirmwareProfile:
    """Limits of the firmware kernel (defaults: integer_step.limits, which the image reader enforces too).

    max_d_model, max_d_inner: in_proj / out_proj accumulate <= 1023 int8 x int16 products, so
        |acc| < 2^32 as the M31 requantisation requires (spec section 1).
    max_d_state: size of the per-element state tables (y = C h requantises each h C product, M31).
    max_dt_rank, max_d_conv, max_layers, max_channels: table/array sizes of the C kernel.
    ram_state_bytes_max: RAM for the recurrent state (int16 conv + SSM, int64 RevIN), bytes.
    flash_weight_bytes_max: flash for the image, bytes (512 KiB: the smallest target, an M0+ with 512 KiB).
    """

    name: str = "tacmamba-int16x8"
    max_d_model: int = limits.MAX_D_MODEL
    max_d_inner: int = limits.MAX_D_INNER
    max_d_state: int = limits.MAX_D_STATE
    max_dt_rank: int = limits.MAX_DT_RANK
    max_d_conv: int = limits.MAX_D_CONV
    max_layers: int = limits.MAX_LAYERS
    max_channels: int = limits.MAX_CHANNELS
    ram_state_bytes_max: int = 64 * 1024
    flash_weight_bytes_max: int = 512 * 1024

    def __post_init__(self):
        for k in ("max_d_model", "max_d_inner", "max_d_state", "max_dt_rank", "max_d_conv", "max_layers",
                  "max_channels", "ram_state_bytes_max", "flash_weight_bytes_max"):
            v = getattr(self, k)
            if not isinstance(v, int) or v < 1:
                raise ProfileError(f"FirmwareProfile.{k} = {v!r} must be an integer >= 1")


def state_bytes(cfg: EncoderConfig, ssm_state_bits: int = 16) -> int:
    """Firmware RAM of the state: per channel 4 int64 RevIN words + int16 conv and int16/int32 SSM state."""
    E, K, N = cfg.d_inner, cfg.d_conv, cfg.d_state
    return cfg.n_channels * (4 * 8 + cfg.n_layers * (2 * E * (K - 1) + ssm_state_bits // 8 * E * N))


def weight_bytes_estimate(cfg: EncoderConfig) -> int:
    """int8 weight bytes (linears, conv, D) of the image, excluding multipliers, biases and tables."""
    D, E, N, K, R = cfg.d_model, cfg.d_inner, cfg.d_state, cfg.d_conv, cfg.dt_rank_resolved
    per_layer = 2 * E * D + E * K + (R + 2 * N) * E + E * R + E + D * E
    return cfg.n_layers * per_layer + cfg.n_channels * D


def check_config(cfg: EncoderConfig, profile: FirmwareProfile | None = None) -> None:
    """Raise ProfileError if `cfg` cannot run on the firmware kernel of `profile`."""
    p = profile or FirmwareProfile()
    problems = []
    if cfg.revin == "window":
        problems.append("revin = 'window' needs the whole window (non-causal); the firmware streams tick by tick: "
                        "use revin = 'streaming' or 'none'")
    checks = (("d_model", cfg.d_model, p.max_d_model), ("d_inner (= expand * d_model)", cfg.d_inner, p.max_d_inner),
              ("d_state", cfg.d_state, p.max_d_state), ("dt_rank", cfg.dt_rank_resolved, p.max_dt_rank),
              ("d_conv", cfg.d_conv, p.max_d_conv), ("n_layers", cfg.n_layers, p.max_layers),
              ("n_channels", cfg.n_channels, p.max_channels))
    for name, v, lim in checks:
        if v > lim:
            problems.append(f"{name} = {v} exceeds the firmware profile limit {lim}")
    if cfg.d_conv < 2:
        problems.append(f"d_conv = {cfg.d_conv}: the firmware kernel needs d_conv >= 2 (a conv state)")
    sb = state_bytes(cfg)
    if sb > p.ram_state_bytes_max:
        problems.append(f"state needs {sb} bytes of RAM, the profile allows {p.ram_state_bytes_max}")
    wb = weight_bytes_estimate(cfg)
    if wb > p.flash_weight_bytes_max:
        problems.append(f"int8 weights need {wb} bytes of flash, the profile allows {p.flash_weight_bytes_max}")
    if problems:
        raise ProfileError(f"config does not fit firmware profile {p.name!r}: " + "; ".join(problems))


def macs_per_tick(cfg: EncoderConfig) -> int:
    """Multiply-accumulates of one tick (tacmamba.model_cost)."""
    return step_cost(cfg).macs
