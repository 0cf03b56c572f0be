"""Float encoder + calibration ranges -> the integer step's constants, as a FirmwareImage (QUANTIZATION.md).

`quantize_encoder` is the single place where scales, int8 weights, int64 biases, multipliers/shifts and
tables are made; the firmware image, the C header, the integer kernels and the ONNX models (integer and
float-QDQ) are all built from its output, so they cannot disagree about a constant. It runs as named steps
in the order of the tick (integer_step.tick_steps.TickStep), one function per step.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linprog

from integer_step.errors import QuantizationError
from integer_step.fixed_point import quantize_multiplier, quantize_multipliers
from integer_step.image_format import FirmwareImage
from integer_step.image_layout import LAYER_SCALES, SPEC_VERSION, image_meta
from integer_step.lut import LN2, exp2_table, log1px_table, sigmoid_table
from tacmamba.config import EncoderConfig
from tacmamba.encoder import TacMambaEncoder

from .firmware_profile import FirmwareProfile, check_config

__all__ = ["factored_state_scale", "image_encoder_config", "quantize_encoder", "state_scales"]

ACT_MAX = 32767.0
INPUT_FRAC_BITS = 12
Z_FRAC_BITS = 16
DELTA_FRAC_BITS = 26
# Delta = softplus(dtp) is int32 Q26, below 32. The int16 dtp saturates at its calibrated range x headroom; where
# that point would pass DTP_SATURATION (1.0 below the Q26 limit, for the softplus rounding) it saturates there
# instead: the headroom is cut, and a calibrated range up to DTP_MAX_CLIP x DTP_SATURATION is clipped. A Delta of
# 31 already decays the state by exp(-31 |A|) < 1e-13 (|A| >= 1), so the clip changes only the input term
# Delta B x, by at most 1 - 1 / DTP_MAX_CLIP on the rare ticks beyond 31 (the export's parity report measures it).
DTP_SATURATION = 31.0
DTP_MAX_CLIP = 1.1
STATE_BITS = (16, 32)


def _act_scale(max_abs, headroom: float):
    """Symmetric int16 scale: max |value| * headroom maps to 32767. Zero ranges get a tiny positive scale."""
    m = np.asarray(max_abs, dtype=np.float64) * headroom
    return np.where(m > 0, m / ACT_MAX, 1e-9)


def _weight_q(w: np.ndarray):
    """Per-output-channel (axis 0) symmetric int8: (int8 weights of w's shape, float scales (w.shape[0],))."""
    w = np.asarray(w, dtype=np.float64)
    flat = w.reshape(w.shape[0], -1)
    amax = np.abs(flat).max(axis=1)
    scale = np.where(amax > 0, amax / 127.0, 1.0)
    q = np.clip(np.round(flat / scale[:, None]), -127, 127).astype(np.int8).reshape(w.shape)
    return q, scale


def _bias_q(b: np.ndarray, acc_scale: np.ndarray, what: str, limit_bits: int = 47):
    """Float bias -> int64 at the accumulator's scale; |b| >= 2^limit_bits LSB is a QuantizationError."""
    q = np.round(np.asarray(b, np.float64) / acc_scale)
    if np.abs(q).max(initial=0) >= 2.0 ** limit_bits:
        raise QuantizationError(f"{what}: bias {np.abs(q).max():.3g} LSB exceeds 2^{limit_bits}")
    return q.astype(np.int64)


def _pair(ratio, bits, what):
    """One real ratio -> the int32 [M, s] pair section."""
    m, s = quantize_multiplier(float(ratio), bits, what)
    return np.array([m, s], np.int32)


@dataclass
class _Build:
    """What the steps share: the float weights, the calibrated ranges, and the sections and scales made so far."""

    cfg: EncoderConfig
    sd: dict                     # state_dict as float64 numpy
    ranges: dict
    headroom: float
    state_headroom: float
    fine: float                  # 2^16 for the int32 state variant (spec 5.5), else 1
    sec: dict = field(default_factory=dict)
    scales: dict = field(default_factory=dict)
    scan_split: dict = field(default_factory=dict)   # per layer: q and the bits of the factored state scale

    def weight(self, prefix: str, w: np.ndarray, in_scale, out_scale, bits: int, bias=None) -> None:
        """Per-output-channel int8 weight `prefix.w`, its requantisation `prefix.m`/`.s` from in_scale x weight
        scale to out_scale (M31 or M15), optional int64 bias `prefix.b`, and the float `prefix.wscale`."""
        wq, wsc = _weight_q(w)
        self.sec[prefix + ".w"] = wq
        if bias is not None:
            self.sec[prefix + ".b"] = _bias_q(bias, in_scale * wsc, prefix + ".b")
        self.sec[prefix + ".m"], self.sec[prefix + ".s"] = quantize_multipliers(in_scale * wsc / out_scale, bits,
                                                                                prefix)
        self.sec[prefix + ".wscale"] = wsc.astype(np.float32)

    def norm(self, prefix: str, weight: np.ndarray, s_in: float, s_out: float) -> None:
        """TickStep.NORM (spec 4): gains g = round(256 w / s_out) and the integer eps."""
        g = np.round(256.0 * weight / s_out)
        if np.abs(g).max() >= 2.0 ** 31:
            raise QuantizationError(f"{prefix}.g: |256 w / scale| = {np.abs(g).max():.3g} does not fit int32")
        self.sec[f"{prefix}.g"] = g.astype(np.int32)
        self.sec[f"{prefix}.eps"] = np.array([max(1, round(self.cfg.rms_norm_eps * 2.0 ** 16 / s_in ** 2))],
                                             np.int64)


def _quantize_revin(b: _Build, revin_eps: float) -> None:
    """TickStep.REVIN (spec 5.1): alpha = round((1 - beta) 2^sa) with alpha in [2^15, 2^16), floor, eps."""
    cfg = b.cfg
    if cfg.revin != "streaming":
        b.sec["revin.params"] = np.zeros(5, np.int64)
        return
    one_minus = 1.0 - cfg.revin_beta
    sa = 16 - math.frexp(one_minus)[1]
    alpha = round(one_minus * 2.0 ** sa)
    if alpha == 1 << 16:
        sa -= 1
        alpha = round(one_minus * 2.0 ** sa)
    if not (1 << 15) <= alpha < (1 << 16) or not 1 <= sa <= 62:
        raise QuantizationError(f"RevIN 1 - beta = {one_minus:.3g} cannot be held as a 16-bit multiplier")
    sigma_floor = round(cfg.revin_sigma_floor_N * 2.0 ** 20)
    b.sec["revin.params"] = np.array([alpha, sa, sigma_floor, round(revin_eps * 2.0 ** 24), 0], np.int64)


def _quantize_embedding(b: _Build) -> None:
    """TickStep.REVIN (spec 5.2): the embedding with the RevIN affine folded in, per (channel, d), M15."""
    C, D = b.cfg.n_channels, b.cfg.d_model
    gamma, beta_aff = b.sd["revin.affine_weight"], b.sd["revin.affine_bias"]
    We, be = b.sd["embed.weight"][:, 0], b.sd["embed.bias"]
    w_fold = gamma[:, None] * We[None, :]                       # (C, D)
    b_fold = beta_aff[:, None] * We[None, :] + be[None, :]
    s_z, s_h = 2.0 ** -Z_FRAC_BITS, b.scales["resid"]
    wq, wsc = _weight_q(w_fold.reshape(-1, 1))
    wq, wsc = wq.reshape(C, D), wsc.reshape(C, D)
    b.sec["embed.w"] = wq
    b.sec["embed.b"] = _bias_q(b_fold, s_z * wsc, "embed.b")
    b.sec["embed.m"], b.sec["embed.s"] = quantize_multipliers(s_z * wsc / s_h, 15, "embed")
    b.sec["embed.wscale"] = wsc.astype(np.float32)


def factored_state_scale(s_en: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rank-1 state scale (QUANTIZATION.md 7): s_en (E, N) > 0 -> (rho (E,), nu (N,)) float64 with
    rho_e nu_n >= s_en for every element, minimising the bits lost sum_en log2(rho_e nu_n / s_en), max(nu) = 1.

    Why a linear program: in log2 domain (a = log2 rho, b = log2 nu) the objective sum_e N a_e + sum_n E b_n
    and the constraints a_e + b_n >= log2 s_en are linear, so the optimum is found exactly (HiGHS), where an
    alternating max-fit (rho_e = max_n s_en / nu_n, then nu) only reaches a coordinate-wise optimum."""
    ls = np.log2(np.asarray(s_en, np.float64))
    E, N = ls.shape
    rows = np.arange(E * N)
    A = np.zeros((E * N, E + N))
    A[rows, np.repeat(np.arange(E), N)] = -1.0
    A[rows, E + np.tile(np.arange(N), E)] = -1.0
    cost = np.concatenate([np.full(E, float(N)), np.full(N, float(E))])
    # the gauge (a + c, b - c) leaves the objective unchanged: pin it with b <= 0 (then max b = 0 at the optimum)
    bounds = [(None, None)] * E + [(None, 0.0)] * N
    res = linprog(cost, A_ub=A, b_ub=-ls.reshape(-1), bounds=bounds, method="highs")
    if not res.success:
        raise QuantizationError(f"factored state scale: the linear program failed ({res.message})")
    a, b = res.x[:E], res.x[E:]
    b = b - b.max()
    # the solver meets the constraints to ~1e-9 in log2: lift each row onto its tightest element exactly
    a = np.max(ls - b[None, :], axis=1)
    return 2.0 ** a, 2.0 ** b


def state_scales(ranges: dict, li: int, headroom: float, state_headroom: float, fine: float = 1.0):
    """Layer li's dx scale (E,), per-element least state scale s_en (E, N) and its factored cover (rho, nu):
    (s_dx, s_en, rho, nu). `fine` is 2^16 for the int32 state variant (spec 5.5), else 1."""
    s_b = float(_act_scale(ranges[f"L{li}.B"], headroom))
    s_dx = _act_scale(ranges[f"L{li}.dx"], state_headroom)
    s_ssm = _act_scale(ranges[f"L{li}.ssm"], state_headroom)
    # A stored-state LSB finer than one LSB of the input product dx * B buys nothing (elements that calibration
    # never excited have a ~0 range).
    s_ssm = np.maximum(s_ssm, 2.0 * s_dx[:, None] * s_b * fine)
    rho, nu = factored_state_scale(s_ssm)
    return s_dx, s_ssm, rho, nu


def _layer_scales(b: _Build, li: int) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray]:
    """Per-tensor int16 scales of layer li, the per-channel dx scale (E,) and the factored state scale
    rho (E,), nu (N,)."""
    sc = {n: float(_act_scale(b.ranges[f"L{li}.{n}"], b.headroom)) for n in LAYER_SCALES}
    dtp_cut = float(b.ranges[f"L{li}.dtp"]) * b.headroom > DTP_SATURATION
    if dtp_cut:
        sc["dtp"] = float(_act_scale(DTP_SATURATION, 1.0))
    s_dx, s_en, rho, nu = state_scales(b.ranges, li, b.headroom, b.state_headroom, b.fine)
    for n, v in sc.items():
        b.scales[f"L{li}.{n}"] = v
    lost = np.log2(np.outer(rho, nu) / s_en)
    b.scan_split[f"L{li}"] = {"bits_lost_mean": float(lost.mean()), "bits_lost_max": float(lost.max()),
                              **({"dtp_saturated_at": DTP_SATURATION} if dtp_cut else {})}
    return sc, s_dx, rho, nu


def _scan_split(b: _Build, li: int, sc: dict, s_dx: np.ndarray, rho: np.ndarray, nu: np.ndarray) -> int:
    """The per-layer split q of the input product dxr (Q(q)) x Bc (Q(30 - q)) (spec 5.3 step 7): balance the two
    factors' significant bits at their calibrated maxima, within the int32 range of both."""
    a = float(np.max(ACT_MAX * s_dx / rho))                   # Delta x / rho at the int16 dx saturation point
    bb = float(np.max(32768.0 * sc["B"] * b.fine / nu))        # |B| <= 2^15
    hi = math.floor(31.0 - math.log2(a) - 1e-9)                # a 2^q < 2^31
    lo = math.ceil(math.log2(bb) - 1.0)                        # bb 2^(30 - q) <= 2^31
    if lo > hi:
        raise QuantizationError(f"L{li}: the SSM input product needs {math.log2(a) + math.log2(bb):.1f} bits, more "
                                "than two int32 factors hold")
    q = min(max(round((30.0 + math.log2(bb) - math.log2(a)) / 2.0), lo), hi)
    b.scan_split[f"L{li}"].update({"q": int(q), "dxr_bits": math.log2(a) + q, "bc_bits": math.log2(bb) + 30 - q})
    return int(q)


def _quantize_in_proj(b: _Build, L: str, mx: str, sc: dict) -> None:
    """TickStep.IN_PROJ (5.3.2): u -> (x, z), M31."""
    E = b.cfg.d_inner
    out_s = np.concatenate([np.full(E, sc["x"]), np.full(E, sc["z"])])
    b.weight(L + "in_proj", b.sd[mx + "in_proj.weight"], sc["u"], out_s, 31)


def _quantize_conv(b: _Build, L: str, mx: str, sc: dict) -> None:
    """TickStep.CONV (5.3.3-4): depthwise conv with bias (M15), then SiLU of xc."""
    b.weight(L + "conv", b.sd[mx + "conv1d.weight"][:, 0, :], sc["x"], sc["xc"], 15, bias=b.sd[mx + "conv1d.bias"])
    b.sec[L + "silu_x.p"] = _pair(sc["xc"] * 16 * 65536, 31, L + "silu_x.p")
    b.sec[L + "silu_x.o"] = _pair(sc["xc"] / (32768.0 * sc["xs"]), 31, L + "silu_x.o")


def _quantize_x_proj_delta(b: _Build, L: str, mx: str, sc: dict, li: int) -> None:
    """TickStep.X_PROJ_DELTA (5.3.5-6): x_proj -> (dr, B, C) M31; dt_proj M15; softplus -> Delta Q26."""
    R, N = b.cfg.dt_rank_resolved, b.cfg.d_state
    out_s = np.concatenate([np.full(R, sc["dr"]), np.full(N, sc["B"]), np.full(N, sc["C"])])
    b.weight(L + "x_proj", b.sd[mx + "x_proj.weight"], sc["xs"], out_s, 31)
    b.weight(L + "dt_proj", b.sd[mx + "dt_proj.weight"], sc["dr"], sc["dtp"], 15, bias=b.sd[mx + "dt_proj.bias"])
    if b.ranges[f"L{li}.dtp"] > DTP_MAX_CLIP * DTP_SATURATION:
        raise QuantizationError(f"L{li}.dtp: calibrated pre-softplus range {b.ranges[f'L{li}.dtp']:.3g} gives Delta "
                                f"> {DTP_MAX_CLIP * DTP_SATURATION:.3g}; Q26 int32 holds Delta < 32 (saturating at "
                                f"{DTP_SATURATION:g} would clip more than {100 * (1 - 1 / DTP_MAX_CLIP):.0f} %)")
    mt, st = quantize_multiplier(sc["dtp"] * 2.0 ** 24 / LN2, 31, L + "softplus.t")
    mv, sv = quantize_multiplier(sc["dtp"] * 2.0 ** DELTA_FRAC_BITS, 31, L + "softplus.v")
    b.sec[L + "softplus"] = np.array([mt, st, mv, sv], np.int32)


def _quantize_scan(b: _Build, L: str, mx: str, sc: dict, s_dx: np.ndarray, rho: np.ndarray, nu: np.ndarray,
                   li: int) -> None:
    """TickStep.SCAN (5.3.7-8): |A| / ln 2 in Q(sA), the factored input dxr x Bc and y = C h + D x."""
    a_abs = np.exp(b.sd[mx + "A_log"]) / LN2                   # |A| / ln 2, (E, N)
    sA = 31 - math.frexp(float(a_abs.max()))[1]
    if sA < 2:
        raise QuantizationError(f"L{li}.A: max |A| = {a_abs.max() * LN2:.3g} too large for Q(sA >= 2)")
    b.sec[L + "A.q"] = np.minimum(np.round(a_abs * 2.0 ** sA), 2**31 - 1).astype(np.int32)
    b.sec[L + "A.shift"] = np.array([sA], np.int32)
    q = _scan_split(b, li, sc, s_dx, rho, nu)
    b.sec[L + "bc.m"], b.sec[L + "bc.s"] = quantize_multipliers(sc["B"] * b.fine * 2.0 ** (30 - q) / nu, 31,
                                                                L + "bc")
    b.sec[L + "dxr.m"], b.sec[L + "dxr.s"] = quantize_multipliers(2.0 ** -DELTA_FRAC_BITS * sc["xs"] * 2.0 ** q / rho,
                                                                  15, L + "dxr")
    nu_max = float(nu.max())
    b.sec[L + "cy.m"], b.sec[L + "cy.s"] = quantize_multipliers(nu / nu_max, 31, L + "cy")
    b.sec[L + "y.m"], b.sec[L + "y.s"] = quantize_multipliers(rho * nu_max * sc["C"] / sc["y"], 15, L + "y")
    E = b.cfg.d_inner
    dq, dsc = _weight_q(b.sd[mx + "D"].reshape(-1, 1))
    b.sec[L + "D.w"] = dq.reshape(E)
    b.sec[L + "D.m"], b.sec[L + "D.s"] = quantize_multipliers(sc["xs"] * dsc / sc["y"], 31, L + "D")
    b.sec[L + "D.wscale"] = dsc.astype(np.float32)


def _quantize_gate(b: _Build, L: str, sc: dict) -> None:
    """TickStep.GATE (5.3.9): SiLU(z) and the y * g requantisation."""
    b.sec[L + "silu_z.p"] = _pair(sc["z"] * 16 * 65536, 31, L + "silu_z.p")
    b.sec[L + "silu_z.o"] = _pair(sc["z"] / (32768.0 * sc["g"]), 31, L + "silu_z.o")
    b.sec[L + "gate"] = _pair(sc["y"] * sc["g"] / sc["yg"], 31, L + "gate")


def _quantize_out_proj(b: _Build, L: str, mx: str, sc: dict) -> None:
    """TickStep.OUT_PROJ (5.3.10): into the residual scale, M31."""
    b.weight(L + "out_proj", b.sd[mx + "out_proj.weight"], sc["yg"], b.scales["resid"], 31)


def _quantize_layer(b: _Build, li: int) -> None:
    """One Mamba block's sections, step by step (spec 5.3), in the image's section order."""
    p, L = f"layers.{li}.", f"L{li}."
    mx = p + "mixer."
    sc, s_dx, rho, nu = _layer_scales(b, li)
    b.norm(L + "norm", b.sd[p + "norm.weight"], b.scales["resid"], sc["u"])
    _quantize_in_proj(b, L, mx, sc)
    _quantize_conv(b, L, mx, sc)
    _quantize_x_proj_delta(b, L, mx, sc, li)
    _quantize_scan(b, L, mx, sc, s_dx, rho, nu, li)
    _quantize_gate(b, L, sc)
    _quantize_out_proj(b, L, mx, sc)
    b.sec[L + "dx.scale"] = s_dx.astype(np.float32)
    b.sec[L + "ssm.scale"] = np.outer(rho, nu).astype(np.float32)
    b.sec[L + "ssm.rho"] = rho.astype(np.float32)
    b.sec[L + "ssm.nu"] = nu.astype(np.float32)


def _header_config(cfg: EncoderConfig, ssm_state_bits: int) -> dict:
    """The image header's config words (integer_step.image_format.CONFIG_FIELDS)."""
    return {"d_model": cfg.d_model, "n_layers": cfg.n_layers, "d_state": cfg.d_state, "d_conv": cfg.d_conv,
            "d_inner": cfg.d_inner, "dt_rank": cfg.dt_rank_resolved, "n_channels": cfg.n_channels,
            "revin_mode": 1 if cfg.revin == "streaming" else 0, "state_bits": ssm_state_bits, "act_bits": 16,
            "weight_bits": 8, "input_frac_bits": INPUT_FRAC_BITS, "z_frac_bits": Z_FRAC_BITS,
            "delta_frac_bits": DELTA_FRAC_BITS, "spec_version": SPEC_VERSION}


def _meta_section(b: _Build, ssm_state_bits: int, calibration_info: dict | None) -> np.ndarray:
    meta = {"encoder_config": b.cfg.to_dict(), "spec_version": SPEC_VERSION, "headroom": b.headroom,
            "state_headroom": b.state_headroom, "ssm_state_bits": ssm_state_bits,
            "act_scale_names": sorted(b.scales), "act_scales": {k: b.scales[k] for k in sorted(b.scales)},
            "scan_split": b.scan_split,
            "calibration": calibration_info or {}}
    return np.frombuffer(json.dumps(meta, sort_keys=True).encode("utf-8"), np.uint8).copy()


def quantize_encoder(encoder: TacMambaEncoder, ranges: dict, headroom: float = 1.25, state_headroom: float = 1.5,
                     profile: FirmwareProfile | None = None, calibration_info: dict | None = None,
                     ssm_state_bits: int = 16) -> FirmwareImage:
    """Build the firmware image for `encoder` from calibration `ranges` (calibration.calibration_ranges).

    headroom: int16 activation scales map max |calibrated value| * headroom to 32767.
    state_headroom: the same for the SSM state and dx. Larger, because the slow modes (time constants up
        to 1e4 ticks) keep growing with the history length and a saturated state is a lasting error; the
        calibration streams should be at least as long as the deployed history.
    ssm_state_bits: 16 (default) or 32 (QUANTIZATION.md 5.5: the same scale refined by 2^16, which removes
        the int16 dead band of the slowest modes at twice the state RAM).
    The config is checked against the firmware profile (sizes, memory) before anything is quantized.
    """
    if ssm_state_bits not in STATE_BITS:
        raise QuantizationError(f"ssm_state_bits = {ssm_state_bits!r}: supported are 16 and 32")
    cfg: EncoderConfig = encoder.config
    check_config(cfg, profile)
    b = _Build(cfg=cfg, sd={k: v.detach().double().numpy() for k, v in encoder.state_dict().items()},
               ranges=ranges, headroom=headroom, state_headroom=state_headroom,
               fine=2.0 ** 16 if ssm_state_bits == 32 else 1.0)
    b.scales["resid"] = float(_act_scale(ranges["resid"], headroom))
    _quantize_revin(b, encoder.revin.eps)
    _quantize_embedding(b)
    for li in range(cfg.n_layers):
        _quantize_layer(b, li)
    b.scales["feat"] = float(_act_scale(ranges["feat"], headroom))
    b.norm("norm_f", b.sd["norm_f.weight"], b.scales["resid"], b.scales["feat"])
    b.sec["lut.sigmoid"] = sigmoid_table()
    b.sec["lut.exp2"] = exp2_table()
    b.sec["lut.log1px"] = log1px_table()
    b.sec["act.scales"] = np.array([b.scales[k] for k in sorted(b.scales)], np.float32)
    b.sec["meta.json"] = _meta_section(b, ssm_state_bits, calibration_info)
    return FirmwareImage(config=_header_config(cfg, ssm_state_bits), sections=b.sec)


def image_encoder_config(image: FirmwareImage) -> EncoderConfig:
    """The float encoder's config stored in the image's meta.json."""
    return EncoderConfig.from_dict(image_meta(image)["encoder_config"])
