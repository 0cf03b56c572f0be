"""Float encoder + calibration ranges -> the integer step's constants, as a FirmwareImage (QUANTIZATION.md).

`quantize_encoder` is the single place where scales, int8 weights, int64 biases, multipliers/shifts and
tables are made; the firmware image, the C header, the numpy integer kernel and the ONNX models (integer
and float-QDQ) are all built from its output, so they cannot disagree about a constant.
"""

from __future__ import annotations

import json
import math

import numpy as np

from tacmamba.config import EncoderConfig
from tacmamba.encoder import TacMambaEncoder

from .errors import QuantizationError
from .firmware_image import FirmwareImage
from .firmware_profile import FirmwareProfile, check_config
from .fixed_point import quantize_multiplier, quantize_multipliers
from .lut import LN2, exp2_table, log1px_table, sigmoid_table

SPEC_VERSION = 1
ACT_MAX = 32767.0
INPUT_FRAC_BITS = 12
Z_FRAC_BITS = 16
DELTA_FRAC_BITS = 26


def _act_scale(max_abs, headroom: float):
    """Symmetric int16 scale: max |value| * headroom maps to 32767. Zero ranges get a tiny positive scale."""
    m = np.asarray(max_abs, dtype=np.float64) * headroom
    return np.where(m > 0, m / ACT_MAX, 1e-9)


def _weight_q(w: np.ndarray):
    """Per-output-channel (axis 0) symmetric int8: (int8 weights, float scales)."""
    w = np.asarray(w, dtype=np.float64)
    flat = w.reshape(w.shape[0], -1)
    amax = np.abs(flat).max(axis=1)
    scale = np.where(amax > 0, amax / 127.0, 1.0)
    q = np.clip(np.round(flat / scale[:, None]), -127, 127).astype(np.int8).reshape(w.shape)
    return q, scale


def _bias_q(b: np.ndarray, acc_scale: np.ndarray, what: str, limit_bits: int = 47):
    q = np.round(np.asarray(b, np.float64) / acc_scale)
    if np.abs(q).max(initial=0) >= 2.0 ** limit_bits:
        raise QuantizationError(f"{what}: bias {np.abs(q).max():.3g} LSB exceeds 2^{limit_bits}")
    return q.astype(np.int64)


def _ms(ratio, bits, what):
    m, s = quantize_multipliers(ratio, bits, what)
    return m, s


def _pair(ratio, bits, what):
    m, s = quantize_multiplier(float(ratio), bits, what)
    return np.array([m, s], np.int32)


def quantize_encoder(encoder: TacMambaEncoder, ranges: dict, headroom: float = 1.25, state_headroom: float = 1.5,
                     profile: FirmwareProfile | None = None, calibration_info: dict | None = None,
                     ssm_state_bits: int = 16) -> FirmwareImage:
    """Build the firmware image for `encoder` from calibration `ranges` (calibration.calibration_ranges).

    headroom: int16 activation scales map max |calibrated value| * headroom to 32767.
    state_headroom: the same for the SSM state and dx. Larger, because the slow modes (time constants up
        to 1e4 ticks) keep growing with the history length and a saturated state is a lasting error; the
        calibration streams should be at least as long as the deployed history.
    ssm_state_bits: 16 (the scheme of the issue) or 32 (QUANTIZATION.md 5.5: the same scale refined by
        2^16, which removes the int16 dead band of the slowest modes at twice the state RAM).
    """
    if ssm_state_bits not in (16, 32):
        raise QuantizationError(f"ssm_state_bits = {ssm_state_bits!r}: supported are 16 and 32")
    fine = 2.0 ** 16 if ssm_state_bits == 32 else 1.0
    cfg: EncoderConfig = encoder.config
    check_config(cfg, profile)
    D, E, N, K, R, C = cfg.d_model, cfg.d_inner, cfg.d_state, cfg.d_conv, cfg.dt_rank_resolved, cfg.n_channels
    sec: dict = {}
    scales: dict = {}
    sd = {k: v.detach().double().numpy() for k, v in encoder.state_dict().items()}
    s_z = 2.0 ** -Z_FRAC_BITS
    s_h = float(_act_scale(ranges["resid"], headroom))
    scales["resid"] = s_h

    # --- RevIN (5.1): alpha = round((1 - beta) 2^sa) with alpha in [2^15, 2^16)
    if cfg.revin == "streaming":
        one_minus = 1.0 - cfg.revin_beta
        sa = 16 - math.frexp(one_minus)[1]
        alpha = round(one_minus * 2.0 ** sa)
        if alpha == 1 << 16:
            sa -= 1
            alpha = round(one_minus * 2.0 ** sa)
        if not (1 << 15) <= alpha < (1 << 16) or not 1 <= sa <= 62:
            raise QuantizationError(f"RevIN 1 - beta = {one_minus:.3g} cannot be held as a 16-bit multiplier")
        sigma_floor = round(cfg.revin_sigma_floor_N * 2.0 ** 20)
        eps = round(encoder.revin.eps * 2.0 ** 24)
        sec["revin.params"] = np.array([alpha, sa, sigma_floor, eps, 0], np.int64)
    else:
        sec["revin.params"] = np.zeros(5, np.int64)

    # --- embedding with the RevIN affine folded in (5.2), M15
    gamma, beta_aff = sd["revin.affine_weight"], sd["revin.affine_bias"]
    We, be = sd["embed.weight"][:, 0], sd["embed.bias"]
    w_fold = gamma[:, None] * We[None, :]                       # (C, D)
    b_fold = beta_aff[:, None] * We[None, :] + be[None, :]
    wq, wsc = _weight_q(w_fold.reshape(-1, 1))
    wq, wsc = wq.reshape(C, D), wsc.reshape(C, D)
    sec["embed.w"] = wq
    sec["embed.b"] = _bias_q(b_fold, s_z * wsc, "embed.b")
    sec["embed.m"], sec["embed.s"] = _ms(s_z * wsc / s_h, 15, "embed")
    sec["embed.wscale"] = wsc.astype(np.float32)

    def norm_sections(prefix, weight, s_in, s_out):
        g = np.round(256.0 * weight / s_out)
        if np.abs(g).max() >= 2.0 ** 31:
            raise QuantizationError(f"{prefix}.g: |256 w / scale| = {np.abs(g).max():.3g} does not fit int32")
        sec[f"{prefix}.g"] = g.astype(np.int32)
        sec[f"{prefix}.eps"] = np.array([max(1, round(cfg.rms_norm_eps * 2.0 ** 16 / s_in ** 2))], np.int64)

    for li in range(cfg.n_layers):
        p = f"layers.{li}."
        mx = p + "mixer."
        L = f"L{li}."
        sc = {n: float(_act_scale(ranges[f"L{li}.{n}"], headroom))
              for n in ("u", "x", "z", "xc", "xs", "dr", "B", "C", "dtp", "y", "g", "yg")}
        s_dx = _act_scale(ranges[f"L{li}.dx"], state_headroom)
        s_ssm = _act_scale(ranges[f"L{li}.ssm"], state_headroom)
        # A stored-state LSB finer than one LSB of the input product dx * B buys nothing and would need a
        # left shift in the update (elements that calibration never excited have a ~0 range).
        s_ssm = np.maximum(s_ssm, 2.0 * s_dx[:, None] * float(_act_scale(ranges[f"L{li}.B"], headroom)) * fine)
        for n, v in sc.items():
            scales[f"L{li}.{n}"] = v
        # 1. pre-norm
        norm_sections(L + "norm", sd[p + "norm.weight"], s_h, sc["u"])
        # 2. in_proj
        wq, wsc = _weight_q(sd[mx + "in_proj.weight"])
        out_s = np.concatenate([np.full(E, sc["x"]), np.full(E, sc["z"])])
        sec[L + "in_proj.w"] = wq
        sec[L + "in_proj.m"], sec[L + "in_proj.s"] = _ms(sc["u"] * wsc / out_s, 31, L + "in_proj")
        sec[L + "in_proj.wscale"] = wsc.astype(np.float32)
        # 3. conv (M15 with bias)
        wq, wsc = _weight_q(sd[mx + "conv1d.weight"][:, 0, :])
        sec[L + "conv.w"] = wq
        sec[L + "conv.b"] = _bias_q(sd[mx + "conv1d.bias"], sc["x"] * wsc, L + "conv.b")
        sec[L + "conv.m"], sec[L + "conv.s"] = _ms(sc["x"] * wsc / sc["xc"], 15, L + "conv")
        sec[L + "conv.wscale"] = wsc.astype(np.float32)
        # 4. SiLU of xc
        sec[L + "silu_x.p"] = _pair(sc["xc"] * 16 * 65536, 31, L + "silu_x.p")
        sec[L + "silu_x.o"] = _pair(sc["xc"] / (32768.0 * sc["xs"]), 31, L + "silu_x.o")
        # 5. x_proj
        wq, wsc = _weight_q(sd[mx + "x_proj.weight"])
        out_s = np.concatenate([np.full(R, sc["dr"]), np.full(N, sc["B"]), np.full(N, sc["C"])])
        sec[L + "x_proj.w"] = wq
        sec[L + "x_proj.m"], sec[L + "x_proj.s"] = _ms(sc["xs"] * wsc / out_s, 31, L + "x_proj")
        sec[L + "x_proj.wscale"] = wsc.astype(np.float32)
        # 6. dt_proj + softplus
        wq, wsc = _weight_q(sd[mx + "dt_proj.weight"])
        sec[L + "dt_proj.w"] = wq
        sec[L + "dt_proj.b"] = _bias_q(sd[mx + "dt_proj.bias"], sc["dr"] * wsc, L + "dt_proj.b")
        sec[L + "dt_proj.m"], sec[L + "dt_proj.s"] = _ms(sc["dr"] * wsc / sc["dtp"], 15, L + "dt_proj")
        sec[L + "dt_proj.wscale"] = wsc.astype(np.float32)
        if ranges[f"L{li}.dtp"] * headroom >= 31.0:
            raise QuantizationError(f"L{li}.dtp: pre-softplus range {ranges[f'L{li}.dtp']:.3g} gives Delta >= 32, "
                                    "which Q26 int32 cannot hold")
        mt, st = quantize_multiplier(sc["dtp"] * 2.0 ** 24 / LN2, 31, L + "softplus.t")
        mv, sv = quantize_multiplier(sc["dtp"] * 2.0 ** DELTA_FRAC_BITS, 31, L + "softplus.v")
        sec[L + "softplus"] = np.array([mt, st, mv, sv], np.int32)
        # 7. SSM
        a_abs = np.exp(sd[mx + "A_log"]) / LN2                   # |A| / ln 2, (E, N)
        sA = 31 - math.frexp(float(a_abs.max()))[1]
        if sA < 2:
            raise QuantizationError(f"L{li}.A: max |A| = {a_abs.max() * LN2:.3g} too large for Q(sA >= 2)")
        aq = np.round(a_abs * 2.0 ** sA)
        sec[L + "A.q"] = np.minimum(aq, 2**31 - 1).astype(np.int32)
        sec[L + "A.shift"] = np.array([sA], np.int32)
        sec[L + "dx.m"], sec[L + "dx.s"] = _ms(2.0 ** -DELTA_FRAC_BITS * sc["xs"] / s_dx, 15, L + "dx")
        sec[L + "ssm.bm"], sec[L + "ssm.bs"] = _ms(s_dx[:, None] * sc["B"] * 2.0 ** 30 * fine / s_ssm, 31,
                                                   L + "ssm.b")
        # 8. y = C h + D x, one requantisation per state element (each has its own scale)
        sec[L + "y.m"], sec[L + "y.s"] = _ms(s_ssm * sc["C"] / sc["y"], 31, L + "y")
        dq, dsc = _weight_q(sd[mx + "D"].reshape(-1, 1))
        sec[L + "D.w"] = dq.reshape(E)
        sec[L + "D.m"], sec[L + "D.s"] = _ms(sc["xs"] * dsc / sc["y"], 31, L + "D")
        sec[L + "D.wscale"] = dsc.astype(np.float32)
        # 9. gate
        sec[L + "silu_z.p"] = _pair(sc["z"] * 16 * 65536, 31, L + "silu_z.p")
        sec[L + "silu_z.o"] = _pair(sc["z"] / (32768.0 * sc["g"]), 31, L + "silu_z.o")
        sec[L + "gate"] = _pair(sc["y"] * sc["g"] / sc["yg"], 31, L + "gate")
        # 10. out_proj into the residual scale
        wq, wsc = _weight_q(sd[mx + "out_proj.weight"])
        sec[L + "out_proj.w"] = wq
        sec[L + "out_proj.m"], sec[L + "out_proj.s"] = _ms(sc["yg"] * wsc / s_h, 31, L + "out_proj")
        sec[L + "out_proj.wscale"] = wsc.astype(np.float32)
        sec[L + "dx.scale"] = s_dx.astype(np.float32)
        sec[L + "ssm.scale"] = s_ssm.astype(np.float32)

    s_feat = float(_act_scale(ranges["feat"], headroom))
    scales["feat"] = s_feat
    norm_sections("norm_f", sd["norm_f.weight"], s_h, s_feat)
    sec["lut.sigmoid"] = sigmoid_table()
    sec["lut.exp2"] = exp2_table()
    sec["lut.log1px"] = log1px_table()
    sec["act.scales"] = np.array([scales[k] for k in sorted(scales)], np.float32)
    meta = {"encoder_config": cfg.to_dict(), "spec_version": SPEC_VERSION, "headroom": headroom,
            "state_headroom": state_headroom, "ssm_state_bits": ssm_state_bits,
            "act_scale_names": sorted(scales), "act_scales": {k: scales[k] for k in sorted(scales)},
            "calibration": calibration_info or {}}
    sec["meta.json"] = np.frombuffer(json.dumps(meta, sort_keys=True).encode("utf-8"), np.uint8).copy()
    config = {"d_model": D, "n_layers": cfg.n_layers, "d_state": N, "d_conv": K, "d_inner": E, "dt_rank": R,
              "n_channels": C, "revin_mode": 1 if cfg.revin == "streaming" else 0, "state_bits": ssm_state_bits,
              "act_bits": 16, "weight_bits": 8, "input_frac_bits": INPUT_FRAC_BITS, "z_frac_bits": Z_FRAC_BITS,
              "delta_frac_bits": DELTA_FRAC_BITS, "spec_version": SPEC_VERSION}
    return FirmwareImage(config=config, sections=sec)


def image_meta(image: FirmwareImage) -> dict:
    return json.loads(bytes(np.asarray(image["meta.json"]).tobytes()).decode("utf-8"))


def image_encoder_config(image: FirmwareImage) -> EncoderConfig:
    return EncoderConfig.from_dict(image_meta(image)["encoder_config"])


def act_scale(image: FirmwareImage, name: str) -> float:
    return float(image_meta(image)["act_scales"][name])
