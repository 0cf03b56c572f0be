"""Integer reference kernel of the quantized TacMamba step, one stream, as the firmware computes it.

This is the plain reference (in the sense of TFLite Micro's reference kernels): one stream, one channel
at a time, RevIN in Python integers, loops shaped like the generated C, which is tested against it bit
for bit. It follows encoder_export/QUANTIZATION.md (spec_version 1) section 5 line by line, with the
primitives of `integer_ops` (encoder_export's rounding primitives and tables, plus the bitwise isqrt: no
float and no libm in the tick path). Model equations: Eq. (2) of the paper,
h_t = exp(Delta_t A) h_{t-1} + Delta_t B_t x_t, with the selective (Delta, B, C) = Linear(x_t) of
Sec. III-A.2, streaming RevIN in front (Sec. III-A.3).

`encoder_export.integer_kernel.IntegerStep` is the vectorised version of the same step (batched over
streams and channels, for long rollouts over many episodes); the tests pit the two against each other
(bit-exact), and the integer ONNX graph `step_int8.onnx` against both.

Input per tick: the force of each channel as int32 Q12 newtons (`input_q12`, the ADC conversion).
Output: the feature vector int16 (n_channels * d_model,), real value = out * feat_scale.
"""

from __future__ import annotations

import numpy as np

from encoder_export.firmware_image import FirmwareImage

from .errors import FirmwareSimError
from .integer_ops import (
    I64,
    div_round,
    div_round_shl,
    isqrt,
    mulshift,
    rshift_round,
    sat,
    sat16,
    silu,
    softplus_q26,
)
from .integer_ops import exp2neg_q30 as _exp2neg

SUPPORTED_SPEC = 1


def weight_sections(image: FirmwareImage) -> dict[str, np.ndarray]:
    """The integer sections the tick reads (weights, biases, multipliers, LUTs): what goes to flash."""
    return {k: np.asarray(v) for k, v in image.sections.items()
            if np.asarray(v).dtype.kind in "iu" and k != "meta.json"}


def flash_weight_bytes(image: FirmwareImage) -> int:
    return int(sum(v.nbytes for v in weight_sections(image).values()))


def ram_state_bytes(image: FirmwareImage) -> int:
    c = image.config
    state_bytes = 4 if c.get("state_bits") == 32 else 2
    per_ch = 8 * 4 + c["n_layers"] * c["d_inner"] * (2 * (c["d_conv"] - 1) + state_bytes * c["d_state"])
    return int(c["n_channels"] * per_ch)


def input_q12(force_N: float, lsb_num: int = 1, lsb_den: int = 1) -> int:
    """Helper for tests only: newtons to Q12 (round half away from zero), saturated to 21 bits."""
    v = abs(force_N) * 4096 * lsb_num / lsb_den
    q = int(v + 0.5)
    q = -q if force_N < 0 else q
    return max(-(1 << 20), min((1 << 20) - 1, q))


class IntegerKernel:
    """Integer step of one firmware image for one stream of n_channels forces.

    State (the firmware's RAM): revin (C, 4) int64 = (m Q32, q Q30, w Q30, K Q12); conv[l] (C, E, K-1)
    int16; ssm[l] (C, E, N) int16 (int32 for state_bits = 32 images, spec 5.5). `reset()` zeroes it
    (w = 0 marks a fresh RevIN).
    """

    def __init__(self, image: FirmwareImage):
        c = image.config
        if c.get("spec_version") != SUPPORTED_SPEC:
            raise FirmwareSimError(f"firmware image follows quantization spec_version {c.get('spec_version')}; "
                                   f"this kernel implements {SUPPORTED_SPEC}")
        if c["state_bits"] not in (16, 32) or (c["act_bits"], c["weight_bits"]) != (16, 8):
            raise FirmwareSimError(f"firmware image widths state/act/weight = {c['state_bits']}/{c['act_bits']}/"
                                   f"{c['weight_bits']}; the kernel implements 16 or 32 / 16 / 8")
        # state_bits 32 is the spec's 5.5 variant: the SSM state stored 2^16 finer, read at int16 for y.
        self.state_bits = int(c["state_bits"])
        self.state_dtype = np.int16 if self.state_bits == 16 else np.int32
        self.image = image
        self.D, self.E, self.N, self.K = c["d_model"], c["d_inner"], c["d_state"], c["d_conv"]
        self.R, self.C, self.n_layers = c["dt_rank"], c["n_channels"], c["n_layers"]
        self.revin_mode = c["revin_mode"]
        self.w = {k: v.astype(I64) for k, v in weight_sections(image).items()}
        self.n_out = self.C * self.D
        self.reset()

    def reset(self) -> None:
        self.revin = np.zeros((self.C, 4), I64)
        self.conv = [np.zeros((self.C, self.E, self.K - 1), np.int16) for _ in range(self.n_layers)]
        self.ssm = [np.zeros((self.C, self.E, self.N), self.state_dtype) for _ in range(self.n_layers)]

    # --- spec section 4
    def _rmsnorm(self, h: np.ndarray, prefix: str) -> np.ndarray:
        g, eps = self.w[prefix + ".g"], int(self.w[prefix + ".eps"][0])
        ss = int(np.sum(h * h))
        v = ((ss << 16) + (self.D >> 1)) // self.D + eps
        r = isqrt(v)
        return sat16(div_round(h * g, r))

    # --- spec section 5.1
    def _revin(self, ch: int, x: int) -> int:
        if self.revin_mode == 0:
            return x << 4
        alpha, sa, floor, eps = (int(v) for v in self.w["revin.params"][:4])
        m, q, w, k = (int(v) for v in self.revin[ch])
        if w == 0:
            k = x
        d = int(sat(x - k, 21))
        m = m + int(rshift_round(alpha * ((d << 20) - m), sa))
        q = q + int(rshift_round(alpha * ((d * d << 6) - q), sa))
        w = w + int(rshift_round(alpha * ((1 << 30) - w), sa))
        mu = int(div_round_shl(m, 18, w))
        e2 = int(div_round_shl(q, 24, w))
        var = max(e2 - int(rshift_round(mu * mu, 16)), 0) + eps
        sig = max(int(isqrt(var << 16)), floor)
        zr = int(sat(div_round(((d << 8) - mu) << 16, sig), 32))
        self.revin[ch] = (m, q, w, k)
        return zr

    def _layer(self, li: int, ch: int, h: np.ndarray) -> np.ndarray:
        w = self.w
        L = f"L{li}."
        E, N, R = self.E, self.N, self.R
        u = self._rmsnorm(h, L + "norm")                                                  # 1
        xz = sat16(mulshift(w[L + "in_proj.w"] @ u, w[L + "in_proj.m"], w[L + "in_proj.s"]))   # 2
        xi, z = xz[:E], xz[E:]
        win = np.concatenate([self.conv[li][ch].astype(I64), xi[:, None]], axis=1)          # 3
        xc = sat16(mulshift(np.sum(win * w[L + "conv.w"], axis=1) + w[L + "conv.b"], w[L + "conv.m"],
                            w[L + "conv.s"]))
        self.conv[li][ch] = win[:, 1:].astype(np.int16)
        xs = silu(xc, w[L + "silu_x.p"], w[L + "silu_x.o"], w["lut.sigmoid"])              # 4
        dbc = sat16(mulshift(w[L + "x_proj.w"] @ xs, w[L + "x_proj.m"], w[L + "x_proj.s"]))   # 5
        dr, B, Cm = dbc[:R], dbc[R:R + N], dbc[R + N:]
        dtp = sat16(mulshift(w[L + "dt_proj.w"] @ dr + w[L + "dt_proj.b"], w[L + "dt_proj.m"],
                             w[L + "dt_proj.s"]))                                          # 6
        delta = softplus_q26(dtp, w[L + "softplus"], w["lut.exp2"], w["lut.log1px"])
        sA = int(w[L + "A.shift"][0])                                                     # 7: Eq. (2)
        t = rshift_round(delta[:, None] * w[L + "A.q"], 26 + sA - 24)
        dA = _exp2neg(t, w["lut.exp2"])
        dx = sat16(mulshift(delta * xs, w[L + "dx.m"], w[L + "dx.s"]))
        # The input and output requantisations are per row e ([E] sections) or per element (e, n)
        # ([E, N] sections, state scale per element); both layouts are accepted.
        bm, bs = w[L + "ssm.bm"], w[L + "ssm.bs"]
        if bm.ndim == 1:
            bm, bs = bm[:, None], bs[:, None]
        inp = mulshift(dx[:, None] * B[None, :], bm, bs)
        hs = sat(rshift_round(dA * self.ssm[li][ch].astype(I64) + inp, 30), self.state_bits)
        self.ssm[li][ch] = hs.astype(self.state_dtype)
        if self.state_bits == 32:
            hs = sat16(rshift_round(hs, 16))
        ym, ys = w[L + "y.m"], w[L + "y.s"]                                                # 8
        yc = mulshift(hs @ Cm, ym, ys) if ym.ndim == 1 else np.sum(mulshift(hs * Cm[None, :], ym, ys), axis=1)
        y = sat16(yc + mulshift(xs * w[L + "D.w"], w[L + "D.m"], w[L + "D.s"]))
        g = silu(z, w[L + "silu_z.p"], w[L + "silu_z.o"], w["lut.sigmoid"])                # 9
        yg = sat16(mulshift(y * g, int(w[L + "gate"][0]), int(w[L + "gate"][1])))
        o = mulshift(w[L + "out_proj.w"] @ yg, w[L + "out_proj.m"], w[L + "out_proj.s"])    # 10
        return sat16(h + o)

    def step(self, x_q12) -> np.ndarray:
        """x_q12: C ints (Q12 newtons) -> feature int16 (C * D,). Updates the state in place."""
        xs = np.atleast_1d(np.asarray(x_q12))
        if xs.shape != (self.C,) or xs.dtype.kind not in "iu":
            raise FirmwareSimError(f"IntegerKernel.step: expected {self.C} integer Q12 samples, got "
                                   f"{xs.dtype} array of shape {xs.shape}")
        if (np.abs(xs.astype(I64)) >= (1 << 20)).any():
            raise FirmwareSimError(f"IntegerKernel.step: Q12 input {xs.tolist()} outside the 21-bit range")
        out = np.zeros(self.n_out, np.int16)
        for ch in range(self.C):
            zr = self._revin(ch, int(xs[ch]))
            w = self.w
            h = sat16(mulshift(zr * w["embed.w"][ch] + w["embed.b"][ch], w["embed.m"][ch], w["embed.s"][ch]))
            for li in range(self.n_layers):
                h = self._layer(li, ch, h)
            out[ch * self.D:(ch + 1) * self.D] = self._rmsnorm(h, "norm_f")
        return out
