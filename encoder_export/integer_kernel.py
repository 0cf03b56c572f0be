"""Vectorised numpy integer step: QUANTIZATION.md section 5, line by line, batched.

int64 numpy arithmetic on values that the spec bounds (the only float is `quantize_input`, the host/ADC
conversion of newtons to Q12, and the float estimate inside `fixed_point.isqrt`, corrected exactly).
Batched over independent streams and channels so a rollout over many episodes costs one Python loop over
ticks. `firmware_sim.integer_kernel.IntegerKernel` is the plain one-stream reference of the same step
(no float at all, loops shaped like the generated C); tests/test_firmware_sim_kernel.py checks the two
agree bit for bit, and tests/test_encoder_export_integer_onnx.py checks `step_int8.onnx` against this one.

For `firmware_sim` (issue 7): this module may be imported as the integer reference (data flows
export -> firmware, so firmware_sim may import encoder_export, never the reverse). Use
    from encoder_export.firmware_image import read_image
    from encoder_export.integer_kernel import IntegerStep, quantize_input
    k = IntegerStep(read_image("tacmamba.fwimg"))
    st = k.init_state(batch=1)
    feat_q, st = k.step(quantize_input(force_N[None, :]), st)   # feat_q int16 (1, C*D); real = feat_q * k.feat_scale
`IntegerState` holds int64 RevIN (rows, 4), int16 conv (rows, E, K-1) and int16 (int32 if the image's
state_bits is 32) ssm (rows, E, N) arrays, rows =
batch * n_channels (channel-minor, as the float encoder folds channels into the batch).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ExportError
from .firmware_image import FirmwareImage
from .fixed_point import I64, div_round, div_round_shl, isqrt, mulshift, round_half_away, rshift_round, sat, sat16
from .lut import exp2neg_q30, silu_int, softplus_q26
from .quantize import act_scale


def quantize_input(force_N, frac_bits: int = 12) -> np.ndarray:
    """Force [N] -> int32 Q12 (round half away from zero, saturated to 21 bits = +-256 N)."""
    f = np.asarray(force_N, dtype=np.float64)
    if not np.isfinite(f).all():
        raise ExportError("quantize_input: force samples must be finite (got NaN/inf)")
    return sat(round_half_away(f * (1 << frac_bits)), 21).astype(np.int32)


@dataclass
class IntegerState:
    revin: np.ndarray          # (rows, 4) int64: m Q32, q Q30, w Q30, K Q12
    conv: list                 # n_layers x (rows, E, K-1) int16
    ssm: list                  # n_layers x (rows, E, N) int16

    def copy(self) -> IntegerState:
        return IntegerState(self.revin.copy(), [c.copy() for c in self.conv], [s.copy() for s in self.ssm])


class IntegerStep:
    """The integer step of a firmware image. `step(x_q, state)` follows QUANTIZATION.md section 5."""

    def __init__(self, image: FirmwareImage):
        self.image = image
        c = image.config
        self.D, self.E, self.N, self.K = c["d_model"], c["d_inner"], c["d_state"], c["d_conv"]
        self.R, self.C, self.n_layers = c["dt_rank"], c["n_channels"], c["n_layers"]
        self.revin_mode = c["revin_mode"]
        if c["spec_version"] != 1 or c["state_bits"] not in (16, 32) or c["act_bits"] != 16 or c["weight_bits"] != 8:
            raise ExportError(f"integer kernel implements spec_version 1 int16x8 with int16 or int32 SSM state; "
                              f"image has {c}")
        self.state_bits = c["state_bits"]
        self.state_dtype = np.int16 if self.state_bits == 16 else np.int32
        # int64 copies of every integer section (the spec computes in int64)
        self.s = {k: (np.asarray(v).astype(I64) if np.asarray(v).dtype.kind in "iu" else np.asarray(v))
                  for k, v in image.sections.items()}
        self.feat_scale = act_scale(image, "feat")

    def init_state(self, batch: int = 1) -> IntegerState:
        rows = batch * self.C
        return IntegerState(revin=np.zeros((rows, 4), I64),
                            conv=[np.zeros((rows, self.E, self.K - 1), np.int16) for _ in range(self.n_layers)],
                            ssm=[np.zeros((rows, self.E, self.N), self.state_dtype) for _ in range(self.n_layers)])

    def _rmsnorm(self, h, prefix):
        g, eps = self.s[prefix + ".g"], self.s[prefix + ".eps"][0]
        ss = np.sum(h * h, axis=-1, keepdims=True)
        v = (np.left_shift(ss, 16) + (self.D >> 1)) // self.D + eps
        r = isqrt(v)
        return sat16(div_round(h * g, r))

    def _revin(self, x, rs):
        """x (rows,) Q12 -> zr (rows,) Q16; updates rs (rows, 4) in place."""
        if self.revin_mode == 0:
            return np.left_shift(x, 4)
        alpha, sa, floor, eps = (int(v) for v in self.s["revin.params"][:4])
        m, q, w, k = rs[:, 0], rs[:, 1], rs[:, 2], rs[:, 3]
        k = np.where(w == 0, x, k)
        d = sat(x - k, 21)
        m = m + rshift_round(alpha * (np.left_shift(d, 20) - m), sa)
        q = q + rshift_round(alpha * (np.left_shift(d * d, 6) - q), sa)
        w = w + rshift_round(alpha * ((1 << 30) - w), sa)
        mu = div_round_shl(m, 18, w)
        e2 = div_round_shl(q, 24, w)
        var = np.maximum(e2 - rshift_round(mu * mu, 16), 0) + eps
        sig = np.maximum(isqrt(np.left_shift(var, 16)), floor)
        zr = sat(div_round(np.left_shift(np.left_shift(d, 8) - mu, 16), sig), 32)
        rs[:, 0], rs[:, 1], rs[:, 2], rs[:, 3] = m, q, w, k
        return zr

    def step(self, x_q: np.ndarray, state: IntegerState) -> tuple[np.ndarray, IntegerState]:
        """x_q (batch, C) int32 Q12 force -> (feature int16 (batch, C*D), new state). state is not modified."""
        s = self.s
        x_q = np.asarray(x_q)
        if x_q.ndim != 2 or x_q.shape[1] != self.C:
            raise ExportError(f"IntegerStep.step: x_q must be (batch, n_channels={self.C}), got {x_q.shape}")
        bsz = x_q.shape[0]
        if state.revin.shape[0] != bsz * self.C:
            raise ExportError(f"IntegerStep.step: state has {state.revin.shape[0]} rows, x_q needs {bsz * self.C}")
        st = state.copy()
        x = x_q.astype(I64).reshape(-1)
        zr = self._revin(x, st.revin)
        ch = np.tile(np.arange(self.C), bsz)
        # 5.2 embedding (per channel)
        h = sat16(mulshift(zr[:, None] * s["embed.w"][ch] + s["embed.b"][ch], s["embed.m"][ch], s["embed.s"][ch]))
        R, N, E = self.R, self.N, self.E
        for li in range(self.n_layers):
            L = f"L{li}."
            u = self._rmsnorm(h, L + "norm")
            acc = u @ s[L + "in_proj.w"].T
            xz = sat16(mulshift(acc, s[L + "in_proj.m"], s[L + "in_proj.s"]))
            xi, z = xz[:, :E], xz[:, E:]
            win = np.concatenate([st.conv[li].astype(I64), xi[:, :, None]], axis=2)
            acc = np.sum(win * s[L + "conv.w"], axis=2) + s[L + "conv.b"]
            xc = sat16(mulshift(acc, s[L + "conv.m"], s[L + "conv.s"]))
            st.conv[li] = win[:, :, 1:].astype(np.int16)
            xs = silu_int(xc, s[L + "silu_x.p"], s[L + "silu_x.o"], s["lut.sigmoid"])
            acc = xs @ s[L + "x_proj.w"].T
            dbc = sat16(mulshift(acc, s[L + "x_proj.m"], s[L + "x_proj.s"]))
            dr, B, Cm = dbc[:, :R], dbc[:, R:R + N], dbc[:, R + N:]
            acc = dr @ s[L + "dt_proj.w"].T + s[L + "dt_proj.b"]
            dtp = sat16(mulshift(acc, s[L + "dt_proj.m"], s[L + "dt_proj.s"]))
            delta = softplus_q26(dtp, s[L + "softplus"], s["lut.exp2"], s["lut.log1px"])
            sA = int(s[L + "A.shift"][0])
            t = rshift_round(delta[:, :, None] * s[L + "A.q"][None], 26 + sA - 24)
            dA = exp2neg_q30(t, s["lut.exp2"])
            dx = sat16(mulshift(delta * xs, s[L + "dx.m"], s[L + "dx.s"]))
            inp = mulshift(dx[:, :, None] * B[:, None, :], s[L + "ssm.bm"], s[L + "ssm.bs"])
            hs = sat(rshift_round(dA * st.ssm[li].astype(I64) + inp, 30), self.state_bits)
            st.ssm[li] = hs.astype(self.state_dtype)
            if self.state_bits == 32:                  # 5.5: y reads the state at its int16 scale
                hs = sat16(rshift_round(hs, 16))
            yc = np.sum(mulshift(hs * Cm[:, None, :], s[L + "y.m"], s[L + "y.s"]), axis=2)
            y = sat16(yc + mulshift(xs * s[L + "D.w"], s[L + "D.m"], s[L + "D.s"]))
            g = silu_int(z, s[L + "silu_z.p"], s[L + "silu_z.o"], s["lut.sigmoid"])
            yg = sat16(mulshift(y * g, int(s[L + "gate"][0]), int(s[L + "gate"][1])))
            o = mulshift(yg @ s[L + "out_proj.w"].T, s[L + "out_proj.m"], s[L + "out_proj.s"])
            h = sat16(h + o)
        feat = self._rmsnorm(h, "norm_f")
        return feat.reshape(bsz, self.C * self.D).astype(np.int16), st

    def dequantize_state(self, state: IntegerState) -> dict:
        """Real-valued conv and SSM states (for comparisons with the float step): {name: float64 array}."""
        out = {}
        for li in range(self.n_layers):
            out[f"conv_state_{li}"] = state.conv[li] * act_scale(self.image, f"L{li}.x")
            fine = 2.0 ** -16 if self.state_bits == 32 else 1.0
            out[f"ssm_state_{li}"] = state.ssm[li] * (np.asarray(self.image[f"L{li}.ssm.scale"], np.float64)[None]
                                                      * fine)
        return out

    def rollout(self, force_N: np.ndarray, state: IntegerState | None = None, record_states: bool = False):
        """force_N (batch, L, C) -> (features float (batch, L, C*D), final state[, dequantized ssm per tick])."""
        force_N = np.asarray(force_N)
        xq = quantize_input(force_N)
        st = self.init_state(force_N.shape[0]) if state is None else state
        feats = np.zeros((force_N.shape[0], force_N.shape[1], self.C * self.D), np.float64)
        rec = []
        for t in range(force_N.shape[1]):
            f, st = self.step(xq[:, t], st)
            feats[:, t] = f * self.feat_scale
            if record_states:
                rec.append(self.dequantize_state(st))
        return (feats, st, rec) if record_states else (feats, st)
