"""A recorded episode at the sensor's rate onto the encoder's 100 Hz grid: anti-aliased polyphase resampling.

``scipy.signal.resample_poly`` (Kaiser-windowed sinc, beta 5, cutoff at the output Nyquist) runs once per
episode, not in streaming chunks: the whole episode is in memory anyway (bounded by the recorder's episode
limit) and a single pass has no chunk-boundary transients. The ends are padded with the edge values, so a force
at rest does not ramp to zero at the episode's first and last ticks.

Missing input samples (gaps) are filled with the previous valid value only as filter input; every output tick
whose filter main lobe (GUARD_OUTPUT_TICKS output periods either side) touches a missing sample is invalid.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
from scipy.signal import resample_poly

from .errors import RecorderError

RATE_OUT_HZ = 100.0
MAX_FACTOR = 1000           # up / down of the polyphase filter; 100 Hz from any rate with 3 significant digits
GUARD_OUTPUT_TICKS = 2      # the main lobe of the anti-aliasing sinc spans one output period either side
WINDOW = ("kaiser", 5.0)
PADTYPE = "edge"


def polyphase_factors(rate_in_hz: float, rate_out_hz: float = RATE_OUT_HZ) -> tuple[int, int]:
    """(up, down) with rate_in * up / down == rate_out exactly (to 1e-9), or RecorderError naming the rate."""
    f = Fraction(rate_out_hz / rate_in_hz).limit_denominator(MAX_FACTOR)
    if f.numerator > MAX_FACTOR or abs(rate_in_hz * f - rate_out_hz) > 1e-9 * rate_out_hz:
        raise RecorderError(f"--rate-in {rate_in_hz:g}: {rate_out_hz:g} Hz is not a ratio of integers up to "
                            f"{MAX_FACTOR} of it (use the sensor's nominal rate, e.g. 80, 250, 1000)")
    return f.numerator, f.denominator


def resample_episode(values: np.ndarray, valid: np.ndarray, rate_in_hz: float,
                     rate_out_hz: float = RATE_OUT_HZ) -> tuple[np.ndarray, np.ndarray]:
    """values (N, C) at rate_in [Hz], valid (N,) bool -> force (T, C) float32 and valid (T,) bool at rate_out,
    T = ceil(N * up / down); output tick k is at input sample k * down / up."""
    up, down = polyphase_factors(rate_in_hz, rate_out_hz)
    x = np.asarray(values, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    if not valid.any():
        return np.zeros((0, x.shape[1]), np.float32), np.zeros(0, bool)
    if not valid.all():
        idx = np.where(valid, np.arange(valid.size), 0)
        np.maximum.accumulate(idx, out=idx)
        idx[: np.argmax(valid)] = np.argmax(valid)
        x = x[idx]
    if up == down == 1:
        return x.astype(np.float32), valid.copy()
    y = resample_poly(x, up, down, axis=0, window=WINDOW, padtype=PADTYPE)
    n_out = y.shape[0]
    out_valid = np.ones(n_out, bool)
    bad = np.flatnonzero(~valid)
    if bad.size:
        guard = GUARD_OUTPUT_TICKS * down / up            # in input samples
        centre = np.arange(n_out) * down / up
        lo = np.searchsorted(bad, centre - guard, side="left")
        hi = np.searchsorted(bad, centre + guard, side="right")
        out_valid = hi == lo
    return y.astype(np.float32), out_valid
