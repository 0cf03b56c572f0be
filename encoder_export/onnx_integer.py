"""The quantized step `step_int8.onnx`: the integer arithmetic of QUANTIZATION.md as an ONNX graph.

onnxruntime runs this graph to the same bits as the integer kernels of `integer_step` (and so as the
generated C of firmware_sim): every tensor between the boundaries is an integer, every constant is the
firmware image's, every rounding is the spec's.

Why hand-built with onnx.helper and not `onnxruntime.quantization`: that tool produces QDQ graphs whose
arithmetic between Q/DQ pairs is float (QuantizeLinear rounds half to even, the requantisation uses the
exact float scale, sigmoid / exp / softplus / sqrt are float libm calls). The spec instead requantises by
an integer multiplier + shift with round half up, evaluates tables with linear interpolation, takes an
integer square root and keeps RevIN's moments as int64 fixed point; none of those is expressible there, and
the firmware's int16 recurrent state with a factored scale per element, fed back from output to input, has no
counterpart in its calibration model. The earlier float-QDQ graph built on those lines differed from the
kernel by median 2 / max 44 feature LSB (teacher-forced), so this graph computes the integers directly.

How the spec's primitives map to ONNX (opset 21, all int64 on the CPU provider):

* `a >> s` (flooring shift): ONNX integer `Div` truncates towards zero, so `floor(a / 2^s)` is computed as
  `Div(a - Mod(a, 2^s), 2^s)` with `Mod(fmod=0)` (sign of the divisor, so the remainder is >= 0 and the
  subtraction leaves an exact multiple). `BitShift` exists only for unsigned types.
* `rshift_round`, `mulshift`: `+ 2^(s-1)` then the flooring shift; `2^s` and `2^(s-1)` are int64 constants
  made from the image's shift arrays (per channel where the image has per-channel shifts). Where the shift
  is data-dependent (`exp2neg_q30`'s `k`) both come from a 32-entry `Gather` table.
* `p & 0xFFFF`: `BitwiseAnd` on int64 (two's complement, as numpy and C).
* `div_round`, `div_round_shl`: on `Abs` of the dividend (non-negative operands, where truncating `Div` is
  floor), sign restored with `Where`, exactly as section 1 states.
* `sat(v, bits)`: `Clip` with int64 bounds.
* tables: `Gather` of the image's `lut.*` sections at `j` and `j + 1`, integer interpolation.
* `isqrt`: float64 `Sqrt` + `Floor` as an estimate, then the same two exact integer corrections as
  `fixed_point.isqrt` (`Where(r*r > n, r - 1, r)`, `Where((r+1)^2 <= n, r + 1, r)`), so the result is
  `floor(sqrt(n))` exactly.
* int64 products and sums wrap like numpy's; the spec's bounds keep every intermediate inside int64.

Boundaries (the step models' contract: inputs `x` then the states; outputs `feature` then the new states in input
order):

    inputs : x [1, C] float32 force [N]; revin_state [1, C, 4] int64 (m Q32, q Q30, w Q30, K Q12; zeros =
             fresh); conv_state_{i} [C, E, K-1] int16 (scale L{i}.x); ssm_state_{i} [C, E, N] int16, or
             int32 for the state_bits = 32 variant (scale L{i}.ssm.scale = outer(ssm.rho, ssm.nu), / 2^16
             for int32)
    outputs: feature [1, C*D] float32 = DequantizeLinear(int16 feat, scale `feat`); then the new states.

`x` is quantized in the graph with the host's rule (`quantize_input`: round half away from zero of
F * 4096 in float64, saturated to 21 bits), not with QuantizeLinear, whose half-to-even would differ at
ties. The int16 feature leaves through a DequantizeLinear, so `round(feature / scale_feat)` is the
kernel's int16 feature exactly. The states are the firmware's RAM, as integers: a caller starts from
zeros of the input dtypes and feeds each output state back. Non-finite force samples are the caller's to
reject (the host's `quantize_input` raises; a graph cannot).
"""

from __future__ import annotations

import numpy as np
import onnx
from onnx import TensorProto

from integer_step.image_format import FirmwareImage
from integer_step.image_layout import act_scale, validate_image
from integer_step.tick_steps import TickStep

from .graph_builder import GraphBuilder, save_model, step_graph_model
from .onnx_fp32 import input_names, output_names

OPSET = 21
I64 = np.int64


def _pow2(s) -> np.ndarray:
    return np.left_shift(I64(1), np.asarray(s, I64))


def _half(s) -> np.ndarray:
    s = np.asarray(s, I64)
    return np.where(s > 0, np.left_shift(I64(1), np.maximum(s - 1, 0)), 0).astype(I64)


class IntGraph(GraphBuilder):
    """The spec's integer primitives as subgraphs on int64 tensors (constants default to int64 and are shared)."""

    share_consts = True
    default_dtype = I64

    # ---- elementwise int64 helpers
    def add(self, a, b):
        return self.op("Add", [a, b])

    def sub(self, a, b):
        return self.op("Sub", [a, b])

    def mul(self, a, b):
        return self.op("Mul", [a, b])

    def i64(self, t):
        return self.op("Cast", [t], "i64", to=TensorProto.INT64)

    def weight(self, w, base):
        """int8 (or other integer) image section as an initializer of its own dtype, cast to int64 for use."""
        w = np.asarray(w)
        return self.i64(self.const(w, base, dtype=w.dtype))

    def floor_shift(self, v, d):
        """floor(v / d) for a power-of-two d > 0 (a tensor name): the spec's arithmetic `>>`."""
        return self.op("Div", [self.sub(v, self.op("Mod", [v, d], fmod=0)), d])

    def rshift_round(self, v, s, base="rsr"):
        """QUANTIZATION.md 1: (v + 2^(s-1)) >> s (v if s == 0); s is a constant int or int array."""
        s = np.asarray(s, I64)
        if s.ndim == 0 and int(s) == 0:
            return v
        return self.floor_shift(self.add(v, self.const(_half(s), base + "_half")), self.const(_pow2(s), base + "_d"))

    def rshift_round_var(self, v, s_t):
        """rshift_round with a data-dependent shift tensor s_t in [0, 31] (Gather of 2^s and 2^(s-1))."""
        half = self.op("Gather", [self.const(_half(np.arange(32)), "half_tab"), s_t], axis=0)
        d = self.op("Gather", [self.const(_pow2(np.arange(32)), "pow2_tab"), s_t], axis=0)
        return self.floor_shift(self.add(v, half), d)

    def mulshift(self, a, m, s, base="ms"):
        """rshift_round(a * M, s), M and s constants from the image (scalars or arrays broadcasting to a)."""
        return self.rshift_round(self.mul(a, self.const(np.asarray(m, I64), base + "_m")), s, base)

    def sat(self, v, bits: int):
        return self.op("Clip", [v, self.const(np.array(-(1 << (bits - 1)), I64)),
                                self.const(np.array((1 << (bits - 1)) - 1, I64))])

    def sat16(self, v):
        return self.sat(v, 16)

    def _signed(self, a, mag):
        """sign(a) * mag (mag >= 0): Where(a < 0, -mag, mag)."""
        return self.op("Where", [self.op("Less", [a, self.const(np.array(0, I64))]), self.op("Neg", [mag]), mag])

    def div_round(self, a, b):
        """Round half away from zero a / b for b > 0 (tensor): sign(a) ((|a| + b // 2) // b)."""
        hb = self.op("Div", [b, self.const(np.array(2, I64))])
        return self._signed(a, self.op("Div", [self.add(self.op("Abs", [a]), hb), b]))

    def div_round_shl(self, a, k: int, b):
        """div_round(a 2^k, b) without forming a 2^k: q = n // b, r = n % b, (q << k) + ((r << k) + b//2) // b."""
        n = self.op("Abs", [a])
        q = self.op("Div", [n, b])
        r = self.op("Mod", [n, b], fmod=0)
        p = self.const(np.array(1 << k, I64))
        hb = self.op("Div", [b, self.const(np.array(2, I64))])
        res = self.add(self.mul(q, p), self.op("Div", [self.add(self.mul(r, p), hb), b]))
        return self._signed(a, res)

    def isqrt(self, n):
        """floor(sqrt(n)), 0 <= n < 2^62: float64 estimate + two exact integer corrections (fixed_point.isqrt)."""
        r = self.i64(self.op("Floor", [self.op("Sqrt", [self.op("Cast", [n], to=TensorProto.DOUBLE)])]))
        one = self.const(np.array(1, I64))
        for _ in range(2):
            r = self.op("Where", [self.op("Greater", [self.mul(r, r), n]), self.sub(r, one), r])
            r1 = self.add(r, one)
            r = self.op("Where", [self.op("LessOrEqual", [self.mul(r1, r1), n]), r1, r])
        return r

    # ---- tables (QUANTIZATION.md 3)
    def interp(self, table, j, w):
        """table[j] + rshift_round((table[j+1] - table[j]) * w, 16); j in [0, len-2], w in [0, 2^16)."""
        a = self.op("Gather", [table, j], axis=0)
        b = self.op("Gather", [table, self.add(j, self.const(np.array(1, I64)))], axis=0)
        return self.add(a, self.rshift_round(self.mul(self.sub(b, a), w), 16))

    def band(self, v, mask: int):
        return self.op("BitwiseAnd", [v, self.const(np.array(mask, I64))])

    def sigmoid_q15(self, v, mp, sp, tab):
        """v int16 values -> sigmoid in Q15: index p in Q16 table steps, 513-entry table over [-16, 16]."""
        p = self.mulshift(v, mp, sp, "sig_p")
        i = self.add(self.floor_shift(p, self.const(np.array(1 << 16, I64))), self.const(np.array(256, I64)))
        w = self.band(p, 0xFFFF)
        ic = self.op("Clip", [i, self.const(np.array(0, I64)), self.const(np.array(511, I64))])
        val = self.interp(tab, ic, w)
        below = self.op("Less", [i, self.const(np.array(0, I64))])
        above = self.op("GreaterOrEqual", [i, self.const(np.array(512, I64))])
        val = self.op("Where", [above, self.const(np.array(32768, I64)), val])
        return self.op("Where", [below, self.const(np.array(0, I64)), val])

    def silu(self, v, p, o, tab):
        sig = self.sigmoid_q15(v, int(p[0]), int(p[1]), tab)
        return self.sat16(self.mulshift(self.mul(v, sig), int(o[0]), int(o[1]), "silu_o"))

    def exp2neg_q30(self, t, tab):
        """t >= 0 in Q24 -> 2^-t in Q30: k = t >> 24, table over the fraction, result >> k (0 for k >= 31)."""
        k = self.floor_shift(t, self.const(np.array(1 << 24, I64)))
        f = self.band(t, (1 << 24) - 1)
        j = self.floor_shift(f, self.const(np.array(1 << 16, I64)))
        w = self.band(f, 0xFFFF)
        m = self.interp(tab, j, w)
        kc = self.op("Min", [k, self.const(np.array(31, I64))])
        big = self.op("GreaterOrEqual", [k, self.const(np.array(31, I64))])
        return self.op("Where", [big, self.const(np.array(0, I64)), self.rshift_round_var(m, kc)])

    def softplus_q26(self, v, params, exp_tab, log_tab):
        """v int16 (dtp) -> softplus in Q26 = max(v, 0) + log1p(exp(-|v|)), params [Mt, st, Mv, sv]."""
        mt, st, mv, sv = (int(x) for x in params)
        t = self.mulshift(self.op("Abs", [v]), mt, st, "sp_t")
        e = self.exp2neg_q30(t, exp_tab)
        j = self.floor_shift(e, self.const(np.array(1 << 22, I64)))
        w = self.band(self.floor_shift(e, self.const(np.array(1 << 6, I64))), 0xFFFF)
        jc = self.op("Min", [j, self.const(np.array(255, I64))])
        lv = self.op("Where", [self.op("GreaterOrEqual", [j, self.const(np.array(256, I64))]),
                               self.op("Gather", [log_tab, self.const(np.array(256, I64))], axis=0),
                               self.interp(log_tab, jc, w)])
        lp = self.rshift_round(self.mul(e, lv), 34)
        zero = self.const(np.array(0, I64))
        pos = self.op("Where", [self.op("Greater", [v, zero]), self.mulshift(v, mv, sv, "sp_v"), zero])
        return self.add(lp, pos)


def _force_to_q12(g: IntGraph, C: int) -> str:
    """Force -> Q12 int64 with the host rule (QUANTIZATION.md 2): sat(round_half_away(F * 4096), 21); (C,)."""
    f64 = np.float64
    xd = g.mul(g.op("Cast", ["x"], to=TensorProto.DOUBLE), g.const(np.array(4096.0), dtype=f64))
    xr = g.mul(g.op("Sign", [xd]), g.op("Floor", [g.add(g.op("Abs", [xd]), g.const(np.array(0.5), dtype=f64))]))
    xr = g.op("Clip", [xr, g.const(np.array(-2.0 ** 20), dtype=f64), g.const(np.array(2.0 ** 20 - 1), dtype=f64)])
    return g.op("Reshape", [g.i64(xr), g.const(np.array([C], I64))], "x_q12")           # rows = channels


def _revin(g: IntGraph, S: dict, x: str, C: int, revin_mode: int, new_states: dict) -> str:
    """TickStep.REVIN (spec 5.1): streaming RevIN in int64 fixed point -> zr Q16 (C, 1); sets revin_state."""
    if revin_mode == 1:
        alpha, sa, floor, eps = (int(v) for v in S["revin.params"][:4])
        rs = g.op("Reshape", ["revin_state", g.const(np.array([C, 4], I64))])
        m, q, w, k = (g.op("Gather", [rs, g.const(np.array(i, I64))], f"rv{i}", axis=1) for i in range(4))
        zero = g.const(np.array(0, I64))
        k = g.op("Where", [g.op("Equal", [w, zero]), x, k])
        d = g.sat(g.sub(x, k), 21)
        a_ = g.const(np.array(alpha, I64))
        m = g.add(m, g.rshift_round(g.mul(a_, g.sub(g.mul(d, g.const(np.array(1 << 20, I64))), m)), sa))
        q = g.add(q, g.rshift_round(g.mul(a_, g.sub(g.mul(g.mul(d, d), g.const(np.array(1 << 6, I64))), q)), sa))
        w = g.add(w, g.rshift_round(g.mul(a_, g.sub(g.const(np.array(1 << 30, I64)), w)), sa))
        mu = g.div_round_shl(m, 18, w)
        e2 = g.div_round_shl(q, 24, w)
        var = g.add(g.op("Max", [g.sub(e2, g.rshift_round(g.mul(mu, mu), 16)), zero]), g.const(np.array(eps, I64)))
        sig = g.op("Max", [g.isqrt(g.mul(var, g.const(np.array(1 << 16, I64)))), g.const(np.array(floor, I64))])
        num = g.mul(g.sub(g.mul(d, g.const(np.array(1 << 8, I64))), mu), g.const(np.array(1 << 16, I64)))
        zr = g.sat(g.div_round(num, sig), 32)
        ax1 = g.const(np.array([1], I64))
        packed = g.op("Concat", [g.op("Unsqueeze", [t, ax1]) for t in (m, q, w, k)], axis=1)
        new_states["revin_state"] = g.op("Reshape", [packed, g.const(np.array([1, C, 4], I64))], "revin_new")
    else:
        zr = g.mul(x, g.const(np.array(16, I64)))                                   # x << 4
        new_states["revin_state"] = g.op("Identity", ["revin_state"])
    return g.op("Unsqueeze", [zr, g.const(np.array([1], I64))])                       # (C, 1)


def _embedding(g: IntGraph, S: dict, zr: str) -> str:
    """TickStep.REVIN (spec 5.2): per-channel embedding -> h int16 values (C, D)."""
    h = g.add(g.mul(zr, g.weight(S["embed.w"], "embed_w")), g.const(S["embed.b"], "embed_b"))
    return g.sat16(g.mulshift(h, S["embed.m"], S["embed.s"], "embed"))


def _rmsnorm(g: IntGraph, S: dict, h: str, prefix: str, D: int) -> str:
    """TickStep.NORM (spec 4) on h int16 values (C, D)."""
    with g.tick_step(TickStep.NORM):
        ss = g.op("ReduceSum", [g.mul(h, h), g.const(np.array([-1], I64))], keepdims=1)
        v = g.op("Div", [g.add(g.mul(ss, g.const(np.array(1 << 16, I64))), g.const(np.array(D >> 1, I64))),
                         g.const(np.array(D, I64))])
        r = g.isqrt(g.add(v, g.const(np.array(int(S[prefix + ".eps"][0]), I64))))
        return g.sat16(g.div_round(g.mul(h, g.const(S[prefix + ".g"], prefix + "_g")), r))


def _slice(g: IntGraph, t: str, lo: int, hi: int, base: str) -> str:
    """t[:, lo:hi]."""
    return g.op("Slice", [t, g.const(np.array([lo], I64)), g.const(np.array([hi], I64)),
                          g.const(np.array([1], I64))], base)


def _in_proj(g: IntGraph, S: dict, L: str, tag: str, u: str, E: int) -> tuple[str, str]:
    """TickStep.IN_PROJ (5.3.2): u (C, D) -> x, z (C, E)."""
    acc = g.op("MatMul", [u, g.weight(S[L + "in_proj.w"].T.copy(), f"{tag}_in_proj_wT")])
    xz = g.sat16(g.mulshift(acc, S[L + "in_proj.m"], S[L + "in_proj.s"], f"{tag}_in_proj"))
    return _slice(g, xz, 0, E, f"{tag}_x"), _slice(g, xz, E, 2 * E, f"{tag}_z")


def _conv(g: IntGraph, S: dict, L: str, tag: str, li: int, xi: str, K: int, new_states: dict, tab_sig: str) -> str:
    """TickStep.CONV (5.3.3-4): causal depthwise conv over [conv state, x], then SiLU -> xs (C, E)."""
    ax1, ax2 = g.const(np.array([1], I64)), g.const(np.array([2], I64))
    win = g.op("Concat", [g.i64(f"conv_state_{li}"), g.op("Unsqueeze", [xi, ax2])], axis=2)
    new_states[f"conv_state_{li}"] = g.op(
        "Cast", [g.op("Slice", [win, ax1, g.const(np.array([K], I64)), ax2])], f"{tag}_conv_new", to=TensorProto.INT16)
    acc = g.add(g.op("ReduceSum", [g.mul(win, g.weight(S[L + "conv.w"], f"{tag}_conv_w")), ax2], keepdims=0),
                g.const(S[L + "conv.b"], f"{tag}_conv_b"))
    xc = g.sat16(g.mulshift(acc, S[L + "conv.m"], S[L + "conv.s"], f"{tag}_conv"))
    return g.silu(xc, S[L + "silu_x.p"], S[L + "silu_x.o"], tab_sig)


def _x_proj_delta(g: IntGraph, S: dict, L: str, tag: str, xs: str, R: int, N: int, tab_exp: str,
                  tab_log: str) -> tuple[str, str, str]:
    """TickStep.X_PROJ_DELTA (5.3.5-6): xs -> (B, C) (C, N) and Delta Q26 (C, E)."""
    acc = g.op("MatMul", [xs, g.weight(S[L + "x_proj.w"].T.copy(), f"{tag}_x_proj_wT")])
    dbc = g.sat16(g.mulshift(acc, S[L + "x_proj.m"], S[L + "x_proj.s"], f"{tag}_x_proj"))
    dr = _slice(g, dbc, 0, R, f"{tag}_dr")
    B = _slice(g, dbc, R, R + N, f"{tag}_B")
    Cm = _slice(g, dbc, R + N, R + 2 * N, f"{tag}_C")
    acc = g.add(g.op("MatMul", [dr, g.weight(S[L + "dt_proj.w"].T.copy(), f"{tag}_dt_proj_wT")]),
                g.const(S[L + "dt_proj.b"], f"{tag}_dt_proj_b"))
    dtp = g.sat16(g.mulshift(acc, S[L + "dt_proj.m"], S[L + "dt_proj.s"], f"{tag}_dt_proj"))
    return B, Cm, g.softplus_q26(dtp, S[L + "softplus"], tab_exp, tab_log)


def _scan(g: IntGraph, S: dict, L: str, tag: str, li: int, xs: str, B: str, Cm: str, delta: str, state_bits: int,
          new_states: dict, tab_exp: str) -> str:
    """TickStep.SCAN (5.3.7-8, Eq. 2): decay, state update per element, y = C h + D x -> y (C, E)."""
    ax1, ax2 = g.const(np.array([1], I64)), g.const(np.array([2], I64))
    sA = int(S[L + "A.shift"][0])
    t = g.rshift_round(g.mul(g.op("Unsqueeze", [delta, ax2]), g.const(S[L + "A.q"][None], f"{tag}_Aq")), 26 + sA - 24)
    dA = g.exp2neg_q30(t, tab_exp)
    bc = g.sat(g.mulshift(B, S[L + "bc.m"], S[L + "bc.s"], f"{tag}_bc"), 32)                  # B / nu
    dxr = g.sat(g.mulshift(g.mul(delta, xs), S[L + "dxr.m"], S[L + "dxr.s"], f"{tag}_dxr"), 32)  # Delta x / rho
    inp = g.mul(g.op("Unsqueeze", [dxr, ax2]), g.op("Unsqueeze", [bc, ax1]))
    hs = g.sat(g.rshift_round(g.add(g.mul(dA, g.i64(f"ssm_state_{li}")), inp), 30), state_bits)
    new_states[f"ssm_state_{li}"] = g.op("Cast", [hs], f"{tag}_ssm_new",
                                         to=TensorProto.INT16 if state_bits == 16 else TensorProto.INT32)
    if state_bits == 32:                                   # 5.5: y reads the state on the int16 grid
        hs = g.sat16(g.rshift_round(hs, 16))
    cy = g.sat16(g.mulshift(Cm, S[L + "cy.m"], S[L + "cy.s"], f"{tag}_cy"))                    # C nu / max(nu)
    yc = g.mulshift(g.op("ReduceSum", [g.mul(hs, g.op("Unsqueeze", [cy, ax1])), ax2], keepdims=0),
                    S[L + "y.m"], S[L + "y.s"], f"{tag}_y")
    yd = g.mulshift(g.mul(xs, g.weight(S[L + "D.w"], f"{tag}_D_w")), S[L + "D.m"], S[L + "D.s"], f"{tag}_D")
    return g.sat16(g.add(yc, yd))


def _gate(g: IntGraph, S: dict, L: str, tag: str, y: str, z: str, tab_sig: str) -> str:
    """TickStep.GATE (5.3.9): yg = y * SiLU(z)."""
    gz = g.silu(z, S[L + "silu_z.p"], S[L + "silu_z.o"], tab_sig)
    return g.sat16(g.mulshift(g.mul(y, gz), int(S[L + "gate"][0]), int(S[L + "gate"][1]), f"{tag}_gate"))


def _out_proj(g: IntGraph, S: dict, L: str, tag: str, yg: str, h: str) -> str:
    """TickStep.OUT_PROJ (5.3.10): out_proj and the residual add -> h (C, D)."""
    o = g.mulshift(g.op("MatMul", [yg, g.weight(S[L + "out_proj.w"].T.copy(), f"{tag}_out_proj_wT")]),
                   S[L + "out_proj.m"], S[L + "out_proj.s"], f"{tag}_out_proj")
    return g.sat16(g.add(h, o))


def build_integer_model(image: FirmwareImage) -> onnx.ModelProto:
    """The integer step of `image` (QUANTIZATION.md section 5) as an ONNX model; checked with onnx.checker.
    Node names carry their tick step's number (`n3_Mul_17` is in TickStep.CONV)."""
    validate_image(image, "firmware image")
    c = image.config
    D, E, N, K = c["d_model"], c["d_inner"], c["d_state"], c["d_conv"]
    R, C, nl = c["dt_rank"], c["n_channels"], c["n_layers"]
    state_bits = c["state_bits"]
    S = {k: np.asarray(v) for k, v in image.sections.items()}
    g = IntGraph()
    new_states: dict = {}
    tab_sig = g.weight(S["lut.sigmoid"], "lut_sigmoid")
    tab_exp = g.weight(S["lut.exp2"], "lut_exp2")
    tab_log = g.weight(S["lut.log1px"], "lut_log1px")
    with g.tick_step(TickStep.REVIN):
        zr = _revin(g, S, _force_to_q12(g, C), C, c["revin_mode"], new_states)
        h = _embedding(g, S, zr)
    for li in range(nl):
        L, tag = f"L{li}.", f"L{li}"
        u = _rmsnorm(g, S, h, L + "norm", D)
        with g.tick_step(TickStep.IN_PROJ):
            xi, z = _in_proj(g, S, L, tag, u, E)
        with g.tick_step(TickStep.CONV):
            xs = _conv(g, S, L, tag, li, xi, K, new_states, tab_sig)
        with g.tick_step(TickStep.X_PROJ_DELTA):
            B, Cm, delta = _x_proj_delta(g, S, L, tag, xs, R, N, tab_exp, tab_log)
        with g.tick_step(TickStep.SCAN):
            y = _scan(g, S, L, tag, li, xs, B, Cm, delta, state_bits, new_states, tab_exp)
        with g.tick_step(TickStep.GATE):
            yg = _gate(g, S, L, tag, y, z, tab_sig)
        with g.tick_step(TickStep.OUT_PROJ):
            h = _out_proj(g, S, L, tag, yg, h)
    # spec 5.4: the int16 feature, dequantized at the boundary
    feat = g.op("Cast", [g.op("Reshape", [_rmsnorm(g, S, h, "norm_f", D), g.const(np.array([1, C * D], I64))])],
                "feat_q", to=TensorProto.INT16)
    g.output("DequantizeLinear", [feat, g.const(np.array(act_scale(image, "feat"), np.float32), "feat_scale",
                                                dtype=np.float32), g.const(np.array(0, np.int16), "feat_zp", np.int16)],
             "feature")
    g.state_outputs(new_states, input_names(nl)[1:], output_names(nl)[1:])
    ssm_t = TensorProto.INT16 if state_bits == 16 else TensorProto.INT32
    return step_graph_model(g.nodes, g.inits, {"C": C, "D": D, "E": E, "N": N, "K": K, "n_layers": nl},
                            {"revin": TensorProto.INT64, "conv": TensorProto.INT16, "ssm": ssm_t},
                            "tacmamba_step_int16x8_integer", "TacMamba step, int8 weights / int16 activations / "
                            "int16 SSM state: the integer arithmetic of QUANTIZATION.md spec_version 2, bit-exact "
                            "with the firmware reference kernel", OPSET, "integer ONNX model")


def export_integer(image: FirmwareImage, path) -> onnx.ModelProto:
    """Build the integer graph of `image` and write it to `path` atomically."""
    model = build_integer_model(image)
    save_model(model, path)
    return model
