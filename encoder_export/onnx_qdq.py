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
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from .firmware_image import FirmwareImage
from .onnx_fp32 import _atomic_save, input_names, output_names, step_graph_model
from .quantize import image_encoder_config, image_meta

OPSET = 21


class _Graph:
    def __init__(self, float_tensors=()):
        self.nodes, self.inits, self._n = [], [], 0
        self.float_tensors = set(float_tensors)

    def name(self, base: str) -> str:
        self._n += 1
        return f"{base}_{self._n}"

    def const(self, arr, base="c") -> str:
        n = self.name(base)
        self.inits.append(numpy_helper.from_array(np.asarray(arr), n))
        return n

    def op(self, op_type: str, inputs, base=None, n_out=1, **attrs):
        outs = [self.name(base or op_type.lower()) for _ in range(n_out)]
        self.nodes.append(helper.make_node(op_type, list(inputs), outs, name=self.name("n_" + op_type), **attrs))
        return outs[0] if n_out == 1 else outs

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


def build_qdq_model(image: FirmwareImage, float_tensors=()) -> onnx.ModelProto:
    """The QDQ graph of `image`. float_tensors: activation names (e.g. "ssm", "dx", "h0") left in float, for
    error-budget studies only; the exported model quantizes all of them."""
    cfg = image_encoder_config(image)
    meta = image_meta(image)
    sc = meta["act_scales"]
    S = {k: np.asarray(v) for k, v in image.sections.items()}
    D, E, N, K, C = cfg.d_model, cfg.d_inner, cfg.d_state, cfg.d_conv, cfg.n_channels
    R, nl = cfg.dt_rank_resolved, cfg.n_layers
    g = _Graph(float_tensors)
    f32 = lambda v: np.asarray(v, np.float32)    # noqa: E731
    f64 = lambda v: np.asarray(v, np.float64)    # noqa: E731
    ins = input_names(nl)
    outs = output_names(nl)
    new_states = {}

    # ---- RevIN (float64, as tacmamba.revin.RevIN.step), output on the Q16 grid
    if cfg.revin == "streaming":
        beta = cfg.revin_beta
        x64 = g.op("Cast", ["x"], "x64", to=TensorProto.DOUBLE)
        m, q, w, k = g.op("Split", ["revin_state", g.const(np.array([1, 1, 1, 1], np.int64))], "rv", n_out=4, axis=2)
        ax2 = g.const(np.array([2], np.int64))
        m, q, w, k = (g.op("Squeeze", [t, ax2], "rvs") for t in (m, q, w, k))
        fresh = g.op("Greater", [w, g.const(f64(0.0))])
        k = g.op("Where", [fresh, k, x64])
        d = g.op("Sub", [x64, k])
        b_ = g.const(f64(beta))
        a_ = g.const(f64(1.0 - beta))

        def ema(s, u):
            return g.op("Add", [g.op("Mul", [b_, s]), g.op("Mul", [a_, u])])

        m = ema(m, d)
        q = ema(q, g.op("Mul", [d, d]))
        w = ema(w, g.const(f64(1.0)))
        mean = g.op("Div", [m, w])
        var = g.op("Sub", [g.op("Div", [q, w]), g.op("Mul", [mean, mean])])
        var = g.op("Max", [var, g.const(f64(0.0))])
        eps = float(S["revin.params"][3]) * 2.0 ** -24          # RevIN's eps as the firmware holds it
        sig = g.op("Sqrt", [g.op("Add", [var, g.const(f64(eps))])])
        sig = g.op("Max", [sig, g.const(f64(cfg.revin_sigma_floor_N))])
        zr = g.op("Div", [g.op("Sub", [d, mean]), sig])
        parts = [g.op("Unsqueeze", [t, ax2]) for t in (m, q, w, k)]
        new_states["revin_state"] = g.op("Concat", parts, "revin_new", axis=2)
        zr = g.op("Div", [g.op("Round", [g.op("Mul", [zr, g.const(f64(65536.0))])]), g.const(f64(65536.0))])
        zr = g.op("Cast", [zr], "zr", to=TensorProto.FLOAT)
    else:
        new_states["revin_state"] = g.op("Identity", ["revin_state"])
        zr = g.op("Identity", ["x"])
    # rows = channels (batch 1): (1, C) -> (C, 1)
    zr = g.op("Reshape", [zr, g.const(np.array([C, 1], np.int64))])

    # ---- embedding (RevIN affine folded), per-(c, d) int8 weights
    we = g.dq_weight(S["embed.w"].reshape(-1), S["embed.wscale"].reshape(-1), 0, "embed")
    we = g.op("Reshape", [we, g.const(np.array([C, D], np.int64))])
    be = f32(S["embed.b"].astype(np.float64) * 2.0 ** -16 * S["embed.wscale"].astype(np.float64))
    h = g.op("Add", [g.op("Mul", [zr, we]), g.const(be, "embed_b")])
    h = g.qdq(h, sc["resid"], "h0")

    def rmsnorm(h, prefix, s_in, s_out, base):
        gdq = f32(S[prefix + ".g"].astype(np.float64) * s_out / 256.0)
        eps = float(S[prefix + ".eps"][0]) * s_in ** 2 / 65536.0      # the integer eps, in real units
        ms = g.op("ReduceMean", [g.op("Mul", [h, h]), g.const(np.array([-1], np.int64))], keepdims=1)
        r = g.op("Sqrt", [g.op("Add", [ms, g.const(f32(eps))])])
        u = g.op("Mul", [g.op("Div", [h, r]), g.const(gdq, prefix + "_g")])
        return g.qdq(u, s_out, base)

    for li in range(nl):
        L = f"L{li}."
        s = {n: float(sc[f"L{li}.{n}"]) for n in ("u", "x", "z", "xc", "xs", "dr", "B", "C", "dtp", "y", "g", "yg")}
        u = rmsnorm(h, L + "norm", sc["resid"], s["u"], f"L{li}_u")
        w_in = g.dq_weight(S[L + "in_proj.w"].T.copy(), S[L + "in_proj.wscale"], 1, f"L{li}_in_proj")
        xz = g.op("MatMul", [u, w_in])
        xi, z = g.op("Split", [xz, g.const(np.array([E, E], np.int64))], f"L{li}_xz", n_out=2, axis=1)
        xi = g.qdq(xi, s["x"], f"L{li}_x")
        z = g.qdq(z, s["z"], f"L{li}_z")
        win = g.op("Concat", [f"conv_state_{li}", g.op("Unsqueeze", [xi, g.const(np.array([2], np.int64))])],
                   axis=2)
        new_states[f"conv_state_{li}"] = g.op("Slice", [win, g.const(np.array([1], np.int64)),
                                                        g.const(np.array([K], np.int64)),
                                                        g.const(np.array([2], np.int64))], f"L{li}_conv_new")
        wc = g.dq_weight(S[L + "conv.w"], S[L + "conv.wscale"], 0, f"L{li}_conv")
        bc = f32(S[L + "conv.b"].astype(np.float64) * s["x"] * S[L + "conv.wscale"].astype(np.float64))
        xc = g.op("ReduceSum", [g.op("Mul", [win, wc]), g.const(np.array([2], np.int64))], keepdims=0)
        xc = g.qdq(g.op("Add", [xc, g.const(bc)]), s["xc"], f"L{li}_xc")
        xs = g.qdq(g.op("Mul", [xc, g.op("Sigmoid", [xc])]), s["xs"], f"L{li}_xs")
        w_xp = g.dq_weight(S[L + "x_proj.w"].T.copy(), S[L + "x_proj.wscale"], 1, f"L{li}_x_proj")
        dr, B, Cm = g.op("Split", [g.op("MatMul", [xs, w_xp]), g.const(np.array([R, N, N], np.int64))],
                         f"L{li}_dbc", n_out=3, axis=1)
        dr = g.qdq(dr, s["dr"], f"L{li}_dr")
        B = g.qdq(B, s["B"], f"L{li}_B")
        Cm = g.qdq(Cm, s["C"], f"L{li}_C")
        w_dt = g.dq_weight(S[L + "dt_proj.w"].T.copy(), S[L + "dt_proj.wscale"], 1, f"L{li}_dt_proj")
        bdt = f32(S[L + "dt_proj.b"].astype(np.float64) * s["dr"] * S[L + "dt_proj.wscale"].astype(np.float64))
        # The bias enters as DequantizeLinear(int32) with a scale chosen so it fits: given a float bias,
        # onnxruntime 1.32's optimizer quantizes it itself to int32 at scale_in * scale_w, which saturates
        # here (|b| ~ 9 at 3e-9 per LSB) and made Delta wrong (found by diffing the optimized graph).
        dtp = g.qdq(g.op("Gemm", [dr, w_dt, g.dq_bias(bdt, f"L{li}_dt_proj_b")]), s["dtp"], f"L{li}_dtp")
        delta = g.op("Softplus", [dtp], f"L{li}_delta")
        a_neg = f32(-(S[L + "A.q"].astype(np.float64) * 2.0 ** -float(S[L + "A.shift"][0])) * math.log(2.0))
        ax2 = g.const(np.array([2], np.int64))
        ax1 = g.const(np.array([1], np.int64))
        dA = g.op("Exp", [g.op("Mul", [g.op("Unsqueeze", [delta, ax2]), g.const(a_neg, f"L{li}_A")])])
        dx = g.qdq(g.op("Mul", [delta, xs]), S[L + "dx.scale"], f"L{li}_dx", axis=1)
        hs = g.op("Add", [g.op("Mul", [dA, f"ssm_state_{li}"]),
                          g.op("Mul", [g.op("Unsqueeze", [dx, ax2]), g.op("Unsqueeze", [B, ax1])])])
        # one scale per state element: flatten (E, N) so a per-axis QuantizeLinear can carry it
        flat = g.op("Reshape", [hs, g.const(np.array([C, E * N], np.int64))])
        q16 = g.op("Reshape", [g.qdq(flat, S[L + "ssm.scale"].reshape(-1), f"L{li}_ssm", axis=1),
                               g.const(np.array([C, E, N], np.int64))])
        if image.config["state_bits"] == 32:
            # 5.5: the int32 state is 2^16 finer than int16, finer than QuantizeLinear can express; it stays
            # float32 here (24-bit mantissa), and y reads it at the int16 grid as the firmware does
            new_states[f"ssm_state_{li}"] = hs
            hs = q16
        else:
            hs = new_states[f"ssm_state_{li}"] = q16
        ddq = f32(S[L + "D.w"].astype(np.float64) * S[L + "D.wscale"].astype(np.float64).reshape(-1))
        y = g.op("ReduceSum", [g.op("Mul", [hs, g.op("Unsqueeze", [Cm, ax1])]), ax2], keepdims=0)
        y = g.qdq(g.op("Add", [y, g.op("Mul", [xs, g.const(ddq, f"L{li}_D")])]), s["y"], f"L{li}_y")
        gz = g.qdq(g.op("Mul", [z, g.op("Sigmoid", [z])]), s["g"], f"L{li}_g")
        yg = g.qdq(g.op("Mul", [y, gz]), s["yg"], f"L{li}_yg")
        w_out = g.dq_weight(S[L + "out_proj.w"].T.copy(), S[L + "out_proj.wscale"], 1, f"L{li}_out_proj")
        h = g.qdq(g.op("Add", [h, g.op("MatMul", [yg, w_out])]), sc["resid"], f"L{li}_h")

    feat = rmsnorm(h, "norm_f", sc["resid"], sc["feat"], "feat")
    g.nodes.append(helper.make_node("Reshape", [feat, g.const(np.array([1, C * D], np.int64))], ["feature"],
                                    name="feature_reshape"))
    for name, out in zip(ins[1:], outs[1:]):
        g.nodes.append(helper.make_node("Identity", [new_states[name]], [out], name=out + "_identity"))

    return step_graph_model(g.nodes, g.inits, {"C": C, "D": D, "E": E, "N": N, "K": K, "n_layers": nl},
                            {"revin": TensorProto.DOUBLE, "conv": TensorProto.FLOAT, "ssm": TensorProto.FLOAT},
                            "tacmamba_step_int16x8_qdq", "TacMamba step, int8 weights / int16 activations QDQ "
                            "(QUANTIZATION.md spec_version 1), float-QDQ variant", OPSET, "QDQ model")


def export_qdq(image: FirmwareImage, path) -> onnx.ModelProto:
    model = build_qdq_model(image)
    _atomic_save(model, Path(path))
    return model
