"""Integer primitives of firmware_sim's kernel (encoder_export/QUANTIZATION.md sections 1 and 3).

The rounding shift, requantisation, divisions, saturation and the table evaluators are encoder_export's
(`fixed_point.py`, `lut.py`): one definition of the spec's primitives for the whole data chain (data flows
export -> firmware, so firmware_sim imports them). Independent checks of those definitions are the
generated C kernel (written from the spec, bit-exact against this kernel on the host and on the emulated
Cortex-M4) and the integer ONNX graph `step_int8.onnx` (bit-exact as well), plus the exact Python-int
references in tests/test_firmware_sim_kernel.py.

What stays here is the square root the way the C kernel computes it: the bitwise digit-by-digit method,
no float, because the firmware reference must have no float in its tick path (issue 7), whereas
`fixed_point.isqrt` uses a float estimate plus an exact correction (same results; the tests compare them).
"""

from __future__ import annotations

import math

import numpy as np

from encoder_export.fixed_point import I64, div_round, div_round_shl, mulshift, rshift_round, sat, sat16
from encoder_export.lut import exp2neg_q30, sigmoid_q15, softplus_q26
from encoder_export.lut import silu_int as silu

__all__ = ["I64", "div_round", "div_round_shl", "exp2neg_q30", "isqrt", "isqrt_digits", "mulshift", "rshift_round",
           "sat", "sat16", "sigmoid_q15", "silu", "softplus_q26"]


def isqrt(n):
    """floor(sqrt(n)) for 0 <= n < 2^62. A scalar goes through math.isqrt (exact integer Newton);
    arrays through `isqrt_digits`, the bitwise method the C kernel uses (tests check both agree)."""
    if isinstance(n, (int, np.integer)) or np.ndim(n) == 0:
        v = int(n)
        if not 0 <= v < (1 << 62):
            raise ValueError(f"isqrt argument {v} outside [0, 2^62)")
        return math.isqrt(v)
    return isqrt_digits(n)


def isqrt_digits(n):
    """floor(sqrt(n)) for 0 <= n < 2^62 by the digit-by-digit method (31 steps of compare/subtract)."""
    n = np.array(n, dtype=I64, copy=True)
    if (n < 0).any() or (n >= (1 << 62)).any():
        raise ValueError("isqrt argument outside [0, 2^62)")
    res = np.zeros_like(n)
    bit = I64(1 << 60)
    for _ in range(31):
        t = res + bit
        ge = n >= t
        n = np.where(ge, n - t, n)
        res = np.where(ge, np.right_shift(res, 1) + bit, np.right_shift(res, 1))
        bit = np.right_shift(bit, 2)
    return res
