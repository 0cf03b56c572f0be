"""The reference integer step: one row (one stream, one channel) at a time, as the firmware computes it.

The plain reference in the sense of TFLite Micro's reference kernels: loops shaped like the generated C
(`firmware_sim/c_runtime/tacmamba_step.c`), RevIN in Python integers, and no float at all in the tick path
(the square roots are `math.isqrt` and the C kernel's digit-by-digit method). It follows QUANTIZATION.md
section 5 line by line; the comments carry the numbers of tick_steps.TickStep. Model equations: Eq. (2) of the
paper, h_t = exp(Delta_t A) h_{t-1} + Delta_t B_t x_t, with the selective (Delta, B, C) = Linear(x_t) of
Sec. III-A.2 and streaming RevIN in front (Sec. III-A.3). `batched.IntegerStep` is the vectorised version;
the tests require bit-exact agreement.
"""

from __future__ import annotations

import math

import numpy as np

from .fixed_point import I64, div_round, div_round_shl, isqrt_digits, mulshift, rshift_round, sat, sat16
from .kernel import IntegerState, StepKernel
from .lut import exp2neg_q30, silu_int, softplus_q26


class ReferenceStep(StepKernel):
    """The one-row integer step of a firmware image (API: kernel.StepKernel)."""

    name = "numpy integer reference"

    def _rmsnorm(self, h: np.ndarray, prefix: str) -> np.ndarray:
        """TickStep.NORM (spec 4): h (D,) int16 values -> (D,) int16 values."""
        g, eps = self.s[prefix + ".g"], int(self.s[prefix + ".eps"][0])
        ss = int(np.sum(h * h))
        r = math.isqrt(((ss << 16) + (self.D >> 1)) // self.D + eps)
        return sat16(div_round(h * g, r))

    def _revin(self, rs: np.ndarray, x: int) -> int:
        """TickStep.REVIN (spec 5.1): x Q12 -> zr Q16 for one row; rs (4,) int64 updated in place."""
        if self.revin_mode == 0:
            return x << 4
        alpha, sa, floor, eps = (int(v) for v in self.s["revin.params"][:4])
        m, q, w, k = (int(v) for v in rs)
        if w == 0:
            k = x
        d = int(sat(x - k, 21))
        m = m + int(rshift_round(alpha * ((d << 20) - m), sa))
        q = q + int(rshift_round(alpha * ((d * d << 6) - q), sa))
        w = w + int(rshift_round(alpha * ((1 << 30) - w), sa))
        mu = int(div_round_shl(m, 18, w))
        e2 = int(div_round_shl(q, 24, w))
        var = max(e2 - int(rshift_round(mu * mu, 16)), 0) + eps
        sig = max(int(isqrt_digits(var << 16)), floor)
        rs[:] = (m, q, w, k)
        return int(sat(div_round(((d << 8) - mu) << 16, sig), 32))

    def _layer(self, li: int, h: np.ndarray, conv: np.ndarray, ssm: np.ndarray) -> np.ndarray:
        """One Mamba block (spec 5.3) on h (D,); conv (E, K-1) and ssm (E, N) of this row updated in place."""
        w, L = self.s, f"L{li}."
        E, N, R = self.E, self.N, self.R
        u = self._rmsnorm(h, L + "norm")                                                   # TickStep.NORM
        xz = sat16(mulshift(w[L + "in_proj.w"] @ u, w[L + "in_proj.m"], w[L + "in_proj.s"]))   # IN_PROJ
        xi, z = xz[:E], xz[E:]
        win = np.concatenate([conv.astype(I64), xi[:, None]], axis=1)                      # CONV
        xc = sat16(mulshift(np.sum(win * w[L + "conv.w"], axis=1) + w[L + "conv.b"], w[L + "conv.m"],
                            w[L + "conv.s"]))
        conv[:] = win[:, 1:]
        xs = silu_int(xc, w[L + "silu_x.p"], w[L + "silu_x.o"], w["lut.sigmoid"])
        dbc = sat16(mulshift(w[L + "x_proj.w"] @ xs, w[L + "x_proj.m"], w[L + "x_proj.s"]))   # X_PROJ_DELTA
        dr, B, Cm = dbc[:R], dbc[R:R + N], dbc[R + N:]
        dtp = sat16(mulshift(w[L + "dt_proj.w"] @ dr + w[L + "dt_proj.b"], w[L + "dt_proj.m"],
                             w[L + "dt_proj.s"]))
        delta = softplus_q26(dtp, w[L + "softplus"], w["lut.exp2"], w["lut.log1px"])
        sA = int(w[L + "A.shift"][0])                                                      # SCAN, Eq. (2)
        dA = exp2neg_q30(rshift_round(delta[:, None] * w[L + "A.q"], 26 + sA - 24), w["lut.exp2"])
        Bc = sat(mulshift(B, w[L + "bc.m"], w[L + "bc.s"]), 32)                         # B / nu, Q(30 - q)
        dxr = sat(mulshift(delta * xs, w[L + "dxr.m"], w[L + "dxr.s"]), 32)               # Delta x / rho, Q(q)
        ssm[:] = sat(rshift_round(dA * ssm.astype(I64) + dxr[:, None] * Bc[None, :], 30), self.state_bits)
        hs = ssm.astype(I64)
        if self.state_bits == 32:                # spec 5.5: y reads the state on the int16 grid
            hs = sat16(rshift_round(hs, 16))
        Cy = sat16(mulshift(Cm, w[L + "cy.m"], w[L + "cy.s"]))                             # C nu / max(nu)
        yc = mulshift(hs @ Cy, w[L + "y.m"], w[L + "y.s"])
        y = sat16(yc + mulshift(xs * w[L + "D.w"], w[L + "D.m"], w[L + "D.s"]))
        g = silu_int(z, w[L + "silu_z.p"], w[L + "silu_z.o"], w["lut.sigmoid"])            # GATE
        yg = sat16(mulshift(y * g, int(w[L + "gate"][0]), int(w[L + "gate"][1])))
        o = mulshift(w[L + "out_proj.w"] @ yg, w[L + "out_proj.m"], w[L + "out_proj.s"])    # OUT_PROJ
        return sat16(h + o)

    def step(self, x_q: np.ndarray, state: IntegerState) -> tuple[np.ndarray, IntegerState]:
        """x_q (batch, C) int32 Q12 force -> (feature int16 (batch, C*D), new state). state is not modified."""
        x = self._check_input(x_q, state)
        st = state.copy()
        out = np.zeros((x.shape[0], self.n_out), np.int16)
        w = self.s
        for b in range(x.shape[0]):
            for c in range(self.C):
                row = b * self.C + c
                zr = self._revin(st.revin[row], int(x[b, c]))                              # TickStep.REVIN
                h = sat16(mulshift(zr * w["embed.w"][c] + w["embed.b"][c], w["embed.m"][c], w["embed.s"][c]))
                for li in range(self.n_layers):
                    h = self._layer(li, h, st.conv[li][row], st.ssm[li][row])
                out[b, c * self.D:(c + 1) * self.D] = self._rmsnorm(h, "norm_f")           # TickStep.NORM
        return out, st
