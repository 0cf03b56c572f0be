"""The float-QDQ variant `step_qdq_float.onnx`: the quantized step as a classic QDQ graph (Quantize/Dequantize
pairs around float ops) built from the firmware image, so it shares every constant with the firmware (int8
weights, per-channel weight scales, int16 activation scales, per-element state scales).

It is NOT the firmware's arithmetic: `step_int8.onnx` (onnx_integer.py) is, bit for bit. This variant is
kept for converters and runtimes that recognise QDQ patterns (DequantizeLinear -> MatMul ...) and would not
accelerate an int64 integer graph; its float states make it a drop-in for step_fp32.onnx. Measured against
the integer kernel it differs by median 2 / max 44 feature LSB per tick, teacher-forced
(reports/firmware_kernel_parity.json, "float_qdq_variant"), for the reasons listed under "Differences" below.

Built by hand with onnx.helper rather than onnxruntime.quantization.quantize_static, because that tool
cannot express this scheme: it quantizes activations to 8 bits per tensor with its own calibrated
scales, has no notion of a recurrent state whose output and input must share one (per-row) scale, and
would quantize the SSM decay/softplus/sigmoid inputs as ordinary activations. Here:

* weights: int8 initializers + DequantizeLinear per output channel (axis), feeding MatMul / Mul;
* activations: QuantizeLinear -> DequantizeLinear pairs in int16 at the image's scales (per tensor; per
  inner channel for dx and the SSM state), i.e. the same grid as the integer kernel;
* non-linearities (Sigmoid, Softplus, Exp, RMSNorm's Sqrt) run in float on dequantized values; the
  firmware uses tables (QUANTIZATION.md section 3), whose error is below 1 int16 LSB of their outputs;
* Delta and exp(Delta A) stay float32 (QuantizeLinear cannot produce int32, and float32 near 1 keeps
  ~2^-24, comparable to the firmware's Q26 / Q30); biases are float (dequantized int64 values);
* RevIN runs in float64 exactly as the torch step (the state is the same float64 (m, q, w, K)); its
  output is rounded to the firmware's Q16 grid.

Differences to the integer kernel: QuantizeLinear rounds half to even (the kernel rounds half up /
away from zero) and requantisation uses exact float scales instead of M/2^s: 1 LSB at ties.
Signature identical to step_fp32.onnx (see onnx_fp32.py), so both files are drop-in replacements.
"""

from __future__ import annotations

import math

import numpy as np
import onnx
from onnx import TensorProto

from integer_step.image_format import FirmwareImage
from integer_step.image_layout import LAYER_SCALES, image_meta, validate_image
from integer_step.tick_steps import TickStep

from .graph_builder import GraphBuilder, save_model, step_graph_model
from .onnx_fp32 import input_names, output_names
from .quantize import image_encoder_config

OPSET = 21


class QDQGraph(GraphBuilder):
    """Fake-quantization helpers on float tensors. float_tensors: activation names left in float (studies only)."""

    def __init__(self, float_tensors=()):
        super().__init__()
        self.float_tensors = set(float_tensors)

    def qdq(self, t: str, scale, base: str, axis: int | None = None) -> str:
        """int16 symmetric fake quantization of float32 t at `scale` (scalar or per-axis)."""
        kind = base.split("_", 1)[-1] if base.startswith("L") else base
        if kind in self.float_tensors or base in self.float_tensors:
            return t
        scale = np.asarray(scale, np.float32)
        s = self.const(scale, base + "_scale")
        zp = self.const(np.zeros(scale.shape, np.int16), base + "_zp")
        kw = {} if axis is None else {"axis": axis}
        q = self.op("QuantizeLinear", [t, s, zp], base + "_q", **kw)
        return self.op("DequantizeLinear", [q, s, zp], base + "_dq", **kw)

    def dq_bias(self, b: np.ndarray, base: str) -> str:
        """float bias -> int32 initializer + DequantizeLinear at one scale with |b| / scale <= 2^30."""
        b = np.asarray(b, np.float64)
        scale = max(float(np.abs(b).max()), 1e-30) / 2.0 ** 30
        q = self.const(np.round(b / scale).astype(np.int32), base + "_int32")
        s = self.const(np.float32(scale), base + "_scale")
        return self.op("DequantizeLinear", [q, s], base + "_dq")

    def dq_weight(self, wq: np.ndarray, scale: np.ndarray, axis: int, base: str) -> str:
        """int8 initializer + per-axis DequantizeLinear -> float32 weight."""
        w = self.const(np.asarray(wq, np.int8), base + "_int8")
        s = self.const(np.asarray(scale, np.float32), base + "_wscale")
        zp = self.const(np.zeros(np.asarray(scale).shape, np.int8), base + "_wzp")
        return self.op("DequantizeLinear", [w, s, zp], base + "_w", axis=axis)


def _f32(v):
    return np.asarray(v, np.float32)


def _f64(v):
    return np.asarray(v, np.float64)


def _revin(g: QDQGraph, cfg, S: dict, new_states: dict) -> str:
    """TickStep.REVIN (5.1): float64 RevIN as tacmamba.revin.RevIN.step, output on the Q16 grid -> (C, 1)."""
    C = cfg.n_channels
    if cfg.revin == "streaming":
        beta = cfg.revin_beta
        x64 = g.op("Cast", ["x"], "x64", to=TensorProto.DOUBLE)
        m, q, w, k = g.op("Split", ["revin_state", g.const(np.array([1, 1, 1, 1], np.int64))], "rv", n_out=4, axis=2)
        ax2 = g.const(np.array([2], np.int64))
        m, q, w, k = (g.op("Squeeze", [t, ax2], "rvs") for t in (m, q, w, k))
        fresh = g.op("Greater", [w, g.const(_f64(0.0))])
        k = g.op("Where", [fresh, k, x64])
        d = g.op("Sub", [x64, k])
        b_ = g.const(_f64(beta))
        a_ = g.const(_f64(1.0 - beta))

        def ema(s, u):
            return g.op("Add", [g.op("Mul", [b_, s]), g.op("Mul", [a_, u])])

        m = ema(m, d)
        q = ema(q, g.op("Mul", [d, d]))
        w = ema(w, g.const(_f64(1.0)))
        mean = g.op("Div", [m, w])
        var = g.op("Sub", [g.op("Div", [q, w]), g.op("Mul", [mean, mean])])
        var = g.op("Max", [var, g.const(_f64(0.0))])
        eps = float(S["revin.params"][3]) * 2.0 ** -24          # RevIN's eps as the firmware holds it
        sig = g.op("Sqrt", [g.op("Add", [var, g.const(_f64(eps))])])
        sig = g.op("Max", [sig, g.const(_f64(cfg.revin_sigma_floor_N))])
        zr = g.op("Div", [g.op("Sub", [d, mean]), sig])
        parts = [g.op("Unsqueeze", [t, ax2]) for t in (m, q, w, k)]
        new_states["revin_state"] = g.op("Concat", parts, "revin_new", axis=2)
        zr = g.op("Div", [g.op("Round", [g.op("Mul", [zr, g.const(_f64(65536.0))])]), g.const(_f64(65536.0))])
        zr = g.op("Cast", [zr], "zr", to=TensorProto.FLOAT)
    else:
        new_states["revin_state"] = g.op("Identity", ["revin_state"])
        zr = g.op("Identity", ["x"])
    # rows = channels (batch 1): (1, C) -> (C, 1)
    return g.op("Reshape", [zr, g.const(np.array([C, 1], np.int64))])


def _embedding(g: QDQGraph, cfg, S: dict, sc: dict, zr: str) -> str:
    """TickStep.REVIN (5.2): embedding with the RevIN affine folded, per-(c, d) int8 weights -> h (C, D)."""
    C, D = cfg.n_channels, cfg.d_model
    we = g.dq_weight(S["embed.w"].reshape(-1), S["embed.wscale"].reshape(-1), 0, "embed")
    we = g.op("Reshape", [we, g.const(np.array([C, D], np.int64))])
    be = _f32(S["embed.b"].astype(np.float64) * 2.0 ** -16 * S["embed.wscale"].astype(np.float64))
    h = g.op("Add", [g.op("Mul", [zr, we]), g.const(be, "embed_b")])
    return g.qdq(h, sc["resid"], "h0")


def _rmsnorm(g: QDQGraph, S: dict, h: str, prefix: str, s_in: float, s_out: float, base: str) -> str:
    """TickStep.NORM (4): float RMSNorm with the integer eps and gains, output fake-quantized at s_out."""
    with g.tick_step(TickStep.NORM):
        gdq = _f32(S[prefix + ".g"].astype(np.float64) * s_out / 256.0)
        eps = float(S[prefix + ".eps"][0]) * s_in ** 2 / 65536.0      # the integer eps, in real units
        ms = g.op("ReduceMean", [g.op("Mul", [h, h]), g.const(np.array([-1], np.int64))], keepdims=1)
        r = g.op("Sqrt", [g.op("Add", [ms, g.const(_f32(eps))])])
        u = g.op("Mul", [g.op("Div", [h, r]), g.const(gdq, prefix + "_g")])
        return g.qdq(u, s_out, base)


def _in_proj(g: QDQGraph, S: dict, L: str, tag: str, s: dict, u: str, E: int) -> tuple[str, str]:
    """TickStep.IN_PROJ (5.3.2): u -> x, z fake-quantized int16."""
    w_in = g.dq_weight(S[L + "in_proj.w"].T.copy(), S[L + "in_proj.wscale"], 1, f"{tag}_in_proj")
    xi, z = g.op("Split", [g.op("MatMul", [u, w_in]), g.const(np.array([E, E], np.int64))], f"{tag}_xz", n_out=2,
                 axis=1)
    return g.qdq(xi, s["x"], f"{tag}_x"), g.qdq(z, s["z"], f"{tag}_z")


def _conv(g: QDQGraph, S: dict, L: str, tag: str, li: int, s: dict, xi: str, K: int, new_states: dict) -> str:
    """TickStep.CONV (5.3.3-4): causal depthwise conv over [conv state, x] and SiLU -> xs."""
    win = g.op("Concat", [f"conv_state_{li}", g.op("Unsqueeze", [xi, g.const(np.array([2], np.int64))])], axis=2)
    new_states[f"conv_state_{li}"] = g.op("Slice", [win, g.const(np.array([1], np.int64)),
                                                    g.const(np.array([K], np.int64)),
                                                    g.const(np.array([2], np.int64))], f"{tag}_conv_new")
    wc = g.dq_weight(S[L + "conv.w"], S[L + "conv.wscale"], 0, f"{tag}_conv")
    bc = _f32(S[L + "conv.b"].astype(np.float64) * s["x"] * S[L + "conv.wscale"].astype(np.float64))
    xc = g.op("ReduceSum", [g.op("Mul", [win, wc]), g.const(np.array([2], np.int64))], keepdims=0)
    xc = g.qdq(g.op("Add", [xc, g.const(bc)]), s["xc"], f"{tag}_xc")
    return g.qdq(g.op("Mul", [xc, g.op("Sigmoid", [xc])]), s["xs"], f"{tag}_xs")


def _x_proj_delta(g: QDQGraph, S: dict, L: str, tag: str, s: dict, xs: str, R: int, N: int) -> tuple[str, str, str]:
    """TickStep.X_PROJ_DELTA (5.3.5-6): xs -> B, C and Delta (float32 softplus)."""
    w_xp = g.dq_weight(S[L + "x_proj.w"].T.copy(), S[L + "x_proj.wscale"], 1, f"{tag}_x_proj")
    dr, B, Cm = g.op("Split", [g.op("MatMul", [xs, w_xp]), g.const(np.array([R, N, N], np.int64))],
                     f"{tag}_dbc", n_out=3, axis=1)
    dr = g.qdq(dr, s["dr"], f"{tag}_dr")
    B = g.qdq(B, s["B"], f"{tag}_B")
    Cm = g.qdq(Cm, s["C"], f"{tag}_C")
    w_dt = g.dq_weight(S[L + "dt_proj.w"].T.copy(), S[L + "dt_proj.wscale"], 1, f"{tag}_dt_proj")
    bdt = _f32(S[L + "dt_proj.b"].astype(np.float64) * s["dr"] * S[L + "dt_proj.wscale"].astype(np.float64))
    # The bias enters as DequantizeLinear(int32) with a scale chosen so it fits: given a float bias,
    # onnxruntime 1.32's optimizer quantizes it itself to int32 at scale_in * scale_w, which saturates
    # here (|b| ~ 9 at 3e-9 per LSB) and made Delta wrong (found by diffing the optimized graph).
    dtp = g.qdq(g.op("Gemm", [dr, w_dt, g.dq_bias(bdt, f"{tag}_dt_proj_b")]), s["dtp"], f"{tag}_dtp")
    return B, Cm, g.op("Softplus", [dtp], f"{tag}_delta")


def _scan(g: QDQGraph, S: dict, L: str, tag: str, li: int, s: dict, xs: str, B: str, Cm: str, delta: str,
          dims: tuple, state_bits: int, new_states: dict) -> str:
    """TickStep.SCAN (5.3.7-8, Eq. 2): float decay, state fake-quantized per element, y = C h + D x."""
    C, E, N = dims
    a_neg = _f32(-(S[L + "A.q"].astype(np.float64) * 2.0 ** -float(S[L + "A.shift"][0])) * math.log(2.0))
    ax2 = g.const(np.array([2], np.int64))
    ax1 = g.const(np.array([1], np.int64))
    dA = g.op("Exp", [g.op("Mul", [g.op("Unsqueeze", [delta, ax2]), g.const(a_neg, f"{tag}_A")])])
    dx = g.qdq(g.op("Mul", [delta, xs]), S[L + "dx.scale"], f"{tag}_dx", axis=1)
    hs = g.op("Add", [g.op("Mul", [dA, f"ssm_state_{li}"]),
                      g.op("Mul", [g.op("Unsqueeze", [dx, ax2]), g.op("Unsqueeze", [B, ax1])])])
    # one scale per state element: flatten (E, N) so a per-axis QuantizeLinear can carry it
    flat = g.op("Reshape", [hs, g.const(np.array([C, E * N], np.int64))])
    q16 = g.op("Reshape", [g.qdq(flat, S[L + "ssm.scale"].reshape(-1), f"{tag}_ssm", axis=1),
                           g.const(np.array([C, E, N], np.int64))])
    if state_bits == 32:
        # 5.5: the int32 state is 2^16 finer than int16, finer than QuantizeLinear can express; it stays
        # float32 here (24-bit mantissa), and y reads it at the int16 grid as the firmware does
        new_states[f"ssm_state_{li}"] = hs
        hs = q16
    else:
        hs = new_states[f"ssm_state_{li}"] = q16
    ddq = _f32(S[L + "D.w"].astype(np.float64) * S[L + "D.wscale"].astype(np.float64).reshape(-1))
    y = g.op("ReduceSum", [g.op("Mul", [hs, g.op("Unsqueeze", [Cm, ax1])]), ax2], keepdims=0)
    return g.qdq(g.op("Add", [y, g.op("Mul", [xs, g.const(ddq, f"{tag}_D")])]), s["y"], f"{tag}_y")


def _gate(g: QDQGraph, tag: str, s: dict, y: str, z: str) -> str:
    """TickStep.GATE (5.3.9): yg = y * SiLU(z), fake-quantized."""
    gz = g.qdq(g.op("Mul", [z, g.op("Sigmoid", [z])]), s["g"], f"{tag}_g")
    return g.qdq(g.op("Mul", [y, gz]), s["yg"], f"{tag}_yg")


def _out_proj(g: QDQGraph, S: dict, L: str, tag: str, s_resid: float, yg: str, h: str) -> str:
    """TickStep.OUT_PROJ (5.3.10): out_proj and the residual add, fake-quantized at the residual scale."""
    w_out = g.dq_weight(S[L + "out_proj.w"].T.copy(), S[L + "out_proj.wscale"], 1, f"{tag}_out_proj")
    return g.qdq(g.op("Add", [h, g.op("MatMul", [yg, w_out])]), s_resid, f"{tag}_h")


def build_qdq_model(image: FirmwareImage, float_tensors=()) -> onnx.ModelProto:
    """The QDQ graph of `image`. float_tensors: activation names (e.g. "ssm", "dx", "h0") left in float, for
    error-budget studies only; the exported model quantizes all of them. Node names carry their tick step's
    number (`n5_Exp_40` is in TickStep.SCAN)."""
    validate_image(image, "firmware image")
    cfg = image_encoder_config(image)
    sc = image_meta(image)["act_scales"]
    S = {k: np.asarray(v) for k, v in image.sections.items()}
    D, E, N, K, C = cfg.d_model, cfg.d_inner, cfg.d_state, cfg.d_conv, cfg.n_channels
    R, nl = cfg.dt_rank_resolved, cfg.n_layers
    g = QDQGraph(float_tensors)
    new_states: dict = {}
    with g.tick_step(TickStep.REVIN):
        h = _embedding(g, cfg, S, sc, _revin(g, cfg, S, new_states))
    for li in range(nl):
        L, tag = f"L{li}.", f"L{li}"
        s = {n: float(sc[f"L{li}.{n}"]) for n in LAYER_SCALES}
        u = _rmsnorm(g, S, h, L + "norm", sc["resid"], s["u"], f"{tag}_u")
        with g.tick_step(TickStep.IN_PROJ):
            xi, z = _in_proj(g, S, L, tag, s, u, E)
        with g.tick_step(TickStep.CONV):
            xs = _conv(g, S, L, tag, li, s, xi, K, new_states)
        with g.tick_step(TickStep.X_PROJ_DELTA):
            B, Cm, delta = _x_proj_delta(g, S, L, tag, s, xs, R, N)
        with g.tick_step(TickStep.SCAN):
            y = _scan(g, S, L, tag, li, s, xs, B, Cm, delta, (C, E, N), image.config["state_bits"], new_states)
        with g.tick_step(TickStep.GATE):
            yg = _gate(g, tag, s, y, z)
        with g.tick_step(TickStep.OUT_PROJ):
            h = _out_proj(g, S, L, tag, sc["resid"], yg, h)
    feat = _rmsnorm(g, S, h, "norm_f", sc["resid"], sc["feat"], "feat")
    g.output("Reshape", [feat, g.const(np.array([1, C * D], np.int64))], "feature")
    g.state_outputs(new_states, input_names(nl)[1:], output_names(nl)[1:])
    return step_graph_model(g.nodes, g.inits, {"C": C, "D": D, "E": E, "N": N, "K": K, "n_layers": nl},
                            {"revin": TensorProto.DOUBLE, "conv": TensorProto.FLOAT, "ssm": TensorProto.FLOAT},
                            "tacmamba_step_int16x8_qdq", "TacMamba step, int8 weights / int16 activations QDQ "
                            "(QUANTIZATION.md spec_version 2), float-QDQ variant", OPSET, "QDQ model")


def export_qdq(image: FirmwareImage, path) -> onnx.ModelProto:
    """Build the float-QDQ graph of `image` and write it to `path` atomically."""
    model = build_qdq_model(image)
    save_model(model, path)
    return model
