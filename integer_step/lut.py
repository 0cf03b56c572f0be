"""Lookup tables with linear interpolation (QUANTIZATION.md section 3): sigmoid, 2^-f, log1p(y)/y.

Evaluators take and return int64 arrays of any shape (elementwise); fixed-point formats are named in each
docstring (Q15 = value * 2^15).

The tables are built here once with float64 libm and stored in the firmware image, so the firmware
never evaluates a transcendental function. The evaluators are the integer reference semantics.
"""

from __future__ import annotations

import math

import numpy as np

from .fixed_point import I64, mulshift, rshift_round, sat16

SIGMOID_STEPS_PER_UNIT = 16
SIGMOID_HALF = 256          # table covers v in [-16, 16]


def sigmoid_table() -> np.ndarray:
    """uint16 (513,): S[i] = round(sigmoid((i - 256) / 16) 2^15)."""
    v = (np.arange(2 * SIGMOID_HALF + 1) - SIGMOID_HALF) / SIGMOID_STEPS_PER_UNIT
    return np.round(1.0 / (1.0 + np.exp(-v)) * 32768.0).astype(np.uint16)


def exp2_table() -> np.ndarray:
    """int32 (257,): X[j] = round(2^(-j/256) 2^30)."""
    return np.round(2.0 ** (-np.arange(257) / 256.0) * 2.0 ** 30).astype(np.int32)


def log1px_table() -> np.ndarray:
    """int32 (257,): L[j] = round(log1p(y)/y 2^30), y = j / 256, L[0] = 2^30."""
    y = np.arange(257) / 256.0
    out = np.ones(257)
    out[1:] = np.log1p(y[1:]) / y[1:]
    return np.round(out * 2.0 ** 30).astype(np.int32)


def _interp(table: np.ndarray, j, w):
    """table[j] + rshift_round((table[j+1] - table[j]) * w, 16) with j in range, w in [0, 2^16)."""
    t = table.astype(I64)
    a = t[j]
    b = t[np.minimum(j + 1, t.size - 1)]
    return a + rshift_round((b - a) * w, 16)


def sigmoid_q15(v, mp, sp, table: np.ndarray):
    """v int16 array -> sigmoid(v * scale) in Q15 (section 3)."""
    p = mulshift(v, mp, sp)
    i = np.right_shift(p, 16) + SIGMOID_HALF
    w = np.bitwise_and(p, 0xFFFF)
    inside = (i >= 0) & (i < 2 * SIGMOID_HALF)
    ic = np.clip(i, 0, 2 * SIGMOID_HALF - 1)
    val = _interp(table, ic, w)
    return np.where(inside, val, np.where(i < 0, 0, 32768)).astype(I64)


def silu_int(v, p, o, table: np.ndarray):
    """silu of int16 v with index mapping p = (Mp, sp) and output requant o = (Mo, so) -> int16 values."""
    sig = sigmoid_q15(v, int(p[0]), int(p[1]), table)
    return sat16(mulshift(np.asarray(v, I64) * sig, int(o[0]), int(o[1])))


def exp2neg_q30(t, table: np.ndarray):
    """t >= 0 in Q24 -> 2^-t in Q30 (section 3)."""
    t = np.asarray(t, dtype=I64)
    k = np.right_shift(t, 24)
    f = np.bitwise_and(t, (1 << 24) - 1)
    j = np.right_shift(f, 16)
    w = np.bitwise_and(f, 0xFFFF)
    m = _interp(table, j, w)
    kc = np.minimum(k, 31)
    return np.where(k >= 31, 0, rshift_round(m, kc)).astype(I64)


def softplus_q26(v, params, exp2_tab: np.ndarray, log1px_tab: np.ndarray):
    """v int16 (dtp) -> softplus(v * scale) in Q26; params = [Mt, st, Mv, sv] (section 3)."""
    v = np.asarray(v, dtype=I64)
    mt, st, mv, sv = (int(x) for x in params)
    t = mulshift(np.abs(v), mt, st)
    e = exp2neg_q30(t, exp2_tab)
    j = np.right_shift(e, 22)
    w = np.bitwise_and(np.right_shift(e, 6), 0xFFFF)
    lv = np.where(j >= 256, log1px_tab[256], _interp(log1px_tab, np.minimum(j, 255), w))
    lp = rshift_round(e * lv, 34)
    pos = np.where(v > 0, mulshift(v, mv, sv), 0)
    return lp + pos


LN2 = math.log(2.0)
