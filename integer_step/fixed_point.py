"""Integer primitives of QUANTIZATION.md section 1, vectorised over numpy int64 arrays (any shape in, same
shape out; scalars work too).

These are the reference semantics: the C kernel implements the same definitions. int64 numpy
arithmetic wraps silently on overflow, so callers stay inside the bounds the spec states; the
quantizer checks the data-dependent ones. `isqrt` takes a float estimate and corrects it exactly;
`isqrt_digits` is the bitwise method of the C kernel (no float), used by the one-stream reference.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import QuantizationError

I64 = np.int64


def rshift_round(v, s):
    """(v + 2^(s-1)) >> s with a flooring shift (round half up); s may be an array; s == 0 -> v."""
    v = np.asarray(v, dtype=I64)
    if isinstance(s, (int, np.integer)):            # constant shift: the common case, no per-element masks
        s = int(s)
        return v if s == 0 else np.right_shift(v + I64(1 << (s - 1)), s)
    s = np.asarray(s, dtype=I64)
    half = np.where(s > 0, np.left_shift(I64(1), np.maximum(s - 1, 0)), 0)
    return np.right_shift(v + half, s)


def mulshift(a, m, s):
    """rshift_round(a * M, s): requantisation by integer multiplier and shift (CMSIS-NN single rounding)."""
    return rshift_round(np.asarray(a, dtype=I64) * np.asarray(m, dtype=I64), s)


def div_round(a, b):
    """Round-half-away-from-zero a / b for b > 0 (elementwise)."""
    a = np.asarray(a, dtype=I64)
    b = np.asarray(b, dtype=I64)
    n = np.abs(a)
    q = (n + b // 2) // b
    return np.where(a < 0, -q, q)


def div_round_shl(a, k: int, b):
    """div_round(a * 2^k, b) without forming a * 2^k (b <= 2^30, k <= 32)."""
    a = np.asarray(a, dtype=I64)
    b = np.asarray(b, dtype=I64)
    n = np.abs(a)
    q = n // b
    r = n % b
    res = np.left_shift(q, k) + (np.left_shift(r, k) + b // 2) // b
    return np.where(a < 0, -res, res)


def isqrt(n):
    """floor(sqrt(n)) for 0 <= n < 2^62, exact (float estimate, then integer correction)."""
    n = np.asarray(n, dtype=I64)
    r = np.floor(np.sqrt(n.astype(np.float64))).astype(I64)
    for _ in range(2):
        r = np.where(r * r > n, r - 1, r)
        r = np.where((r + 1) * (r + 1) <= n, r + 1, r)
    return r


def isqrt_digits(n):
    """floor(sqrt(n)) for 0 <= n < 2^62 by the digit-by-digit method of the C kernel (31 compare/subtract
    steps, no float). Raises ValueError outside the range: a caller bug, the spec bounds every argument."""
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


def sat(v, bits: int):
    """Clamp to [-2^(bits-1), 2^(bits-1) - 1] (int64 out)."""
    lo, hi = -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    return np.clip(np.asarray(v, dtype=I64), lo, hi)


def sat16(v):
    """sat(v, 16)."""
    return sat(v, 16)


def round_half_away(x):
    """Round half away from zero of a float array -> int64 (host-side conversions)."""
    x = np.asarray(x, dtype=np.float64)
    return (np.sign(x) * np.floor(np.abs(x) + 0.5)).astype(I64)


def quantize_multiplier(ratio: float, bits: int = 31, what: str = "ratio") -> tuple[int, int]:
    """Real ratio r >= 0 -> (M, s) with r ~= M / 2^s, M in [2^(bits-1), 2^bits) (section 1)."""
    r = float(ratio)
    if not math.isfinite(r) or r < 0:
        raise QuantizationError(f"{what}: multiplier ratio {r!r} must be finite and >= 0")
    if r == 0.0:
        return 0, 1
    f, e = math.frexp(r)
    m = round(f * (1 << bits))
    if m == 1 << bits:
        m //= 2
        e += 1
    s = bits - e
    if s > 62:
        return round(r * 2.0 ** 62), 62
    if s < 1:
        raise QuantizationError(f"{what}: ratio {r:.6g} is too large for a right-shift requantisation "
                                f"(needs shift {s} < 1)")
    return int(m), int(s)


def quantize_multipliers(ratios, bits: int = 31, what: str = "ratio") -> tuple[np.ndarray, np.ndarray]:
    """Elementwise quantize_multiplier -> (M int32 array, s int32 array) of the ratios' shape."""
    ratios = np.asarray(ratios, dtype=np.float64)
    ms, ss = np.zeros(ratios.shape, np.int64), np.zeros(ratios.shape, np.int64)
    for idx in np.ndindex(ratios.shape):
        ms[idx], ss[idx] = quantize_multiplier(float(ratios[idx]), bits, f"{what}{list(idx)}")
    return ms.astype(np.int32), ss.astype(np.int32)
