"""The batched integer step: QUANTIZATION.md section 5 vectorised over rows (streams x channels).

int64 numpy arithmetic on values the spec bounds; the only float is the estimate inside `fixed_point.isqrt`,
corrected exactly. One Python loop over ticks covers a rollout over many episodes (the export's parity and
accuracy checks). `reference.ReferenceStep` is the plain one-row version; the tests require bit-exact
agreement, and `step_int8.onnx` and the generated C are checked against both. Step numbers: tick_steps.TickStep.
"""

from __future__ import annotations

import numpy as np

from .fixed_point import I64, div_round, div_round_shl, isqrt, mulshift, rshift_round, sat, sat16
from .kernel import IntegerState, StepKernel
from .lut import exp2neg_q30, silu_int, softplus_q26


class IntegerStep(StepKernel):
    """The batched integer step of a firmware image (API: kernel.StepKernel)."""

    name = "batched numpy integer step"

    def _rmsnorm(self, h, prefix):
        """TickStep.NORM (spec 4): h (rows, D) int16 values -> (rows, D) int16 values."""
        g, eps = self.s[prefix + ".g"], self.s[prefix + ".eps"][0]
        ss = np.sum(h * h, axis=-1, keepdims=True)
        v = (np.left_shift(ss, 16) + (self.D >> 1)) // self.D + eps
        return sat16(div_round(h * g, isqrt(v)))

    def _revin(self, x, rs):
        """TickStep.REVIN (spec 5.1): x (rows,) Q12 -> zr (rows,) Q16; updates rs (rows, 4) in place."""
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

    def _layer(self, li: int, h: np.ndarray, st: IntegerState) -> np.ndarray:
        """One Mamba block (spec 5.3) on h (rows, D); updates st.conv[li], st.ssm[li] in place."""
        s, L = self.s, f"L{li}."
        R, N, E = self.R, self.N, self.E
        u = self._rmsnorm(h, L + "norm")                                                   # TickStep.NORM
        xz = sat16(mulshift(u @ s[L + "in_proj.w"].T, s[L + "in_proj.m"], s[L + "in_proj.s"]))   # IN_PROJ
        xi, z = xz[:, :E], xz[:, E:]
        win = np.concatenate([st.conv[li].astype(I64), xi[:, :, None]], axis=2)            # CONV
        xc = sat16(mulshift(np.sum(win * s[L + "conv.w"], axis=2) + s[L + "conv.b"], s[L + "conv.m"],
                            s[L + "conv.s"]))
        st.conv[li] = win[:, :, 1:].astype(np.int16)
        xs = silu_int(xc, s[L + "silu_x.p"], s[L + "silu_x.o"], s["lut.sigmoid"])
        dbc = sat16(mulshift(xs @ s[L + "x_proj.w"].T, s[L + "x_proj.m"], s[L + "x_proj.s"]))   # X_PROJ_DELTA
        dr, B, Cm = dbc[:, :R], dbc[:, R:R + N], dbc[:, R + N:]
        dtp = sat16(mulshift(dr @ s[L + "dt_proj.w"].T + s[L + "dt_proj.b"], s[L + "dt_proj.m"],
                             s[L + "dt_proj.s"]))
        delta = softplus_q26(dtp, s[L + "softplus"], s["lut.exp2"], s["lut.log1px"])
        sA = int(s[L + "A.shift"][0])                                                      # SCAN, Eq. (2)
        dA = exp2neg_q30(rshift_round(delta[:, :, None] * s[L + "A.q"][None], 26 + sA - 24), s["lut.exp2"])
        Bc = sat(mulshift(B, s[L + "bc.m"], s[L + "bc.s"]), 32)                         # B / nu, Q(30 - q)
        dxr = sat(mulshift(delta * xs, s[L + "dxr.m"], s[L + "dxr.s"]), 32)               # Delta x / rho, Q(q)
        hs = sat(rshift_round(dA * st.ssm[li].astype(I64) + dxr[:, :, None] * Bc[:, None, :], 30), self.state_bits)
        st.ssm[li] = hs.astype(self.state_dtype)
        if self.state_bits == 32:                  # spec 5.5: y reads the state at its int16 scale
            hs = sat16(rshift_round(hs, 16))
        Cy = sat16(mulshift(Cm, s[L + "cy.m"], s[L + "cy.s"]))                             # C nu / max(nu)
        yc = mulshift(np.einsum("ren,rn->re", hs, Cy), s[L + "y.m"], s[L + "y.s"])
        y = sat16(yc + mulshift(xs * s[L + "D.w"], s[L + "D.m"], s[L + "D.s"]))
        g = silu_int(z, s[L + "silu_z.p"], s[L + "silu_z.o"], s["lut.sigmoid"])            # GATE
        yg = sat16(mulshift(y * g, int(s[L + "gate"][0]), int(s[L + "gate"][1])))
        o = mulshift(yg @ s[L + "out_proj.w"].T, s[L + "out_proj.m"], s[L + "out_proj.s"])   # OUT_PROJ
        return sat16(h + o)

    def step(self, x_q: np.ndarray, state: IntegerState) -> tuple[np.ndarray, IntegerState]:
        """x_q (batch, C) int32 Q12 force -> (feature int16 (batch, C*D), new state). state is not modified."""
        x = self._check_input(x_q, state)
        bsz = x.shape[0]
        st = state.copy()
        zr = self._revin(x.reshape(-1), st.revin)                                          # TickStep.REVIN
        ch = np.tile(np.arange(self.C), bsz)
        s = self.s
        h = sat16(mulshift(zr[:, None] * s["embed.w"][ch] + s["embed.b"][ch], s["embed.m"][ch], s["embed.s"][ch]))
        for li in range(self.n_layers):
            h = self._layer(li, h, st)
        feat = self._rmsnorm(h, "norm_f")                                                  # TickStep.NORM
        return feat.reshape(bsz, self.n_out).astype(np.int16), st

