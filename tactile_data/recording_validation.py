"""The one validation layer of force recordings: every check a recording passes before any stage uses it.

Both readers (CSV and NPZ, :mod:`tactile_data.recordings`) turn a file into arrays and hand them here; each
failure is a :class:`TactileDataError` naming the file, the line (CSV) or index (NPZ), the field, the value
and what was expected. The limits below are documented, checked before anything is allocated from them, and
raised by editing them here.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .errors import TactileDataError

MAX_FILE_BYTES = 1 << 30            # a recording file: 1 GiB
MAX_SAMPLES = 10_000_000            # samples of one recording (27.8 h at 100 Hz)
MAX_CHANNELS = 64                   # force channels of one recording
MAX_TICKS = 8_640_000               # ticks after resampling: 24 h of the 100 Hz stream (35 MB per channel)
MIN_RATE_HZ, MAX_RATE_HZ = 1.0, 10_000.0
MAX_FORCE_N = 1e6                   # |force|: 100 t-force; far beyond any fingertip, and far inside float32
MAX_LABEL = 1_000_000               # label values are counts / phase / state ids in [0, MAX_LABEL]
RATE_TOLERANCE = 0.02               # measured vs declared sample rate, relative
# Timing: an interval deviating from the sample period by more than TIMING_TOLERANCE periods is jitter;
# one longer than GAP_PERIODS periods is a gap. Either is an error under timing_policy "reject" (the default);
# under "mask" the recording is resampled onto the tick grid and the ticks inside a gap are marked invalid.
TIMING_TOLERANCE = 0.05
GAP_PERIODS = 1.5
NAN_POLICIES = ("reject", "mask")
TIMING_POLICIES = ("reject", "mask")

LineOf = Callable[[int], str]


def fail(path, where: str, msg: str) -> TactileDataError:
    """The error every check raises: ``<file>: <line/index/field>: <what, the value, what was expected>``."""
    return TactileDataError(f"{path}: {where}: {msg}")


def check_policy(name: str, value: str, allowed: tuple[str, ...]) -> None:
    """A policy argument must be one of `allowed` (a TactileDataError names it otherwise)."""
    if value not in allowed:
        raise TactileDataError(f"{name}={value!r}: expected one of {allowed}")


def check_real_dtype(path, field: str, a: np.ndarray) -> None:
    """Timestamps, forces and labels are real numbers: complex, boolean, text or object arrays are refused."""
    if a.dtype.kind not in "iuf":
        raise fail(path, field, f"dtype {a.dtype} is not a real number type (expected float or integer)")


def check_shape(path, t: np.ndarray, f: np.ndarray) -> np.ndarray:
    """t (T,), force (T,) or (T, C) with 1 <= C <= MAX_CHANNELS and T <= MAX_SAMPLES; returns force (T, C)."""
    if t.ndim != 1:
        raise fail(path, "t_s", f"shape {t.shape}: expected 1-D (T,)")
    if t.size > MAX_SAMPLES:
        raise fail(path, "t_s", f"{t.size} samples, more than the limit of {MAX_SAMPLES} (MAX_SAMPLES)")
    f = f[:, None] if f.ndim == 1 else f
    if f.ndim != 2 or f.shape[0] != t.size:
        raise fail(path, "force_N", f"shape {f.shape} does not match t_s ({t.size},): expected (T,) or (T, C)")
    if not 1 <= f.shape[1] <= MAX_CHANNELS:
        raise fail(path, "force_N", f"{f.shape[1]} channels: expected 1 .. {MAX_CHANNELS}")
    return f


def check_times(path, t: np.ndarray, line_of: LineOf) -> None:
    """Timestamps [s]: at least 2, finite and strictly increasing (no time going backwards, no duplicates)."""
    if t.size < 2:
        raise fail(path, "data", f"{t.size} sample(s): expected at least 2")
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        i = int(bad[0])
        raise fail(path, line_of(i), f"timestamp t_s={t[i]!r} is not finite")
    d = np.diff(t)
    bad = np.flatnonzero(d <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        what = "duplicate timestamp" if d[i - 1] == 0 else "time goes backwards"
        raise fail(path, line_of(i), f"{what}: t_s={t[i]!r} after {t[i - 1]!r} (expected strictly increasing)")


def check_rate(path, t: np.ndarray, declared: float | None) -> float:
    """The sample rate [Hz]: the declared one if it agrees with the median interval, else the measured one."""
    measured = 1.0 / float(np.median(np.diff(t)))
    rate = measured if declared is None else declared
    if declared is not None:
        if not np.isfinite(declared) or declared <= 0:
            raise fail(path, "sample_rate_hz", f"declared rate {declared!r}: expected a positive number")
        if abs(measured - declared) > RATE_TOLERANCE * declared:
            raise fail(path, "sample_rate_hz", f"declared {declared:g} Hz but timestamps give {measured:.4g} Hz "
                       f"(tolerance {RATE_TOLERANCE:.0%})")
    if not MIN_RATE_HZ <= rate <= MAX_RATE_HZ:
        raise fail(path, "sample_rate_hz", f"{rate:.4g} Hz (median interval {1 / measured:.4g} s): expected "
                   f"{MIN_RATE_HZ:g} .. {MAX_RATE_HZ:g} Hz")
    return float(rate)


def timing_irregularities(t: np.ndarray, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """(gaps, jitter): indices i of intervals t[i+1] - t[i] longer than GAP_PERIODS periods, and of the other
    intervals deviating from the period by more than TIMING_TOLERANCE periods."""
    period = 1.0 / rate_hz
    d = np.diff(t)
    gaps = np.flatnonzero(d > GAP_PERIODS * period)
    jitter = np.flatnonzero((np.abs(d - period) > TIMING_TOLERANCE * period) & (d <= GAP_PERIODS * period))
    return gaps, jitter


def check_timing(path, t: np.ndarray, rate_hz: float, policy: str, line_of: LineOf) -> int:
    """Uniform timing, or (policy "mask") accepted as is; returns the number of gaps found."""
    gaps, jitter = timing_irregularities(t, rate_hz)
    if policy == "reject":
        if gaps.size:
            i = int(gaps[0]) + 1
            raise fail(path, line_of(i), f"gap of {t[i] - t[i - 1]:.6g} s before t_s={t[i]!r} ({gaps.size} gap(s) "
                       f"in all): expected samples every {1 / rate_hz:.6g} s (--timing-policy mask resamples and "
                       "marks the ticks inside gaps invalid)")
        if jitter.size:
            i = int(jitter[0]) + 1
            raise fail(path, line_of(i), f"interval {t[i] - t[i - 1]:.6g} s before t_s={t[i]!r} deviates from the "
                       f"sample period {1 / rate_hz:.6g} s by more than {TIMING_TOLERANCE:.0%} ({jitter.size} such "
                       "interval(s)): expected uniform timing (--timing-policy mask resamples onto the tick grid)")
    return int(gaps.size)


def check_forces(path, force: np.ndarray, columns: list[str], line_of: LineOf,
                 nan_policy: str) -> tuple[np.ndarray, np.ndarray]:
    """Forces (T, C) [N] within +-MAX_FORCE_N; non-finite ones rejected or (policy "mask") masked.

    Returns (force float32 (T, C) with masked samples holding the channel's last valid value, valid (T,) bool).
    """
    finite = np.isfinite(force)
    big = np.flatnonzero((np.abs(np.where(finite, force, 0.0)) > MAX_FORCE_N).any(axis=1))
    if big.size:
        i = int(big[0])
        c = int(np.flatnonzero(np.abs(np.where(finite[i], force[i], 0.0)) > MAX_FORCE_N)[0])
        raise fail(path, line_of(i), f"force {columns[c]}={force[i, c]!r} N: expected |force| <= {MAX_FORCE_N:g} N "
                   "(MAX_FORCE_N; beyond it the value would also lose its meaning in float32)")
    if finite.all():
        return force.astype(np.float32), np.ones(force.shape[0], dtype=bool)
    if nan_policy == "reject":
        i, c = (int(v[0]) for v in np.nonzero(~finite))
        raise fail(path, line_of(i), f"non-finite force {columns[c]}={force[i, c]!r} (--nan-policy mask masks "
                   "such samples)")
    valid = finite.all(axis=1)
    if not valid.any():
        raise fail(path, "all samples", "no finite force sample at all")
    out = force.copy()
    for c in range(out.shape[1]):
        ok = finite[:, c]
        idx = np.where(ok, np.arange(out.shape[0]), 0)
        np.maximum.accumulate(idx, out=idx)   # index of the last valid sample at or before each tick
        first = int(np.argmax(ok))
        idx[:first] = first
        out[:, c] = out[idx, c]
    return out.astype(np.float32), valid


def check_label(path, name: str, v: np.ndarray, n: int, line_of: LineOf) -> np.ndarray:
    """A per-sample label (T,): integers in [0, MAX_LABEL]; returns it as int64."""
    check_real_dtype(path, name, v)
    if v.shape != (n,):
        raise fail(path, name, f"shape {v.shape}: expected ({n},), one label per sample")
    if v.dtype.kind == "f":
        bad = np.flatnonzero(~np.isfinite(v) | (v != np.round(v)))
        if bad.size:
            i = int(bad[0])
            raise fail(path, f"{name} at {line_of(i)}", f"label value {v[i]!r} is not an integer")
    bad = np.flatnonzero((v < 0) | (v > MAX_LABEL))
    if bad.size:
        i = int(bad[0])
        raise fail(path, f"{name} at {line_of(i)}", f"label value {v[i]!r}: expected an integer in [0, {MAX_LABEL}]")
    return v.astype(np.int64)


def resampled_length(t0: float, t1: float, rate_hz: float, path="recording") -> int:
    """Ticks of the uniform `rate_hz` grid from t0 to t1 [s], checked against MAX_TICKS before allocating."""
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise TactileDataError(f"resample: rate_hz={rate_hz!r}: expected a positive number")
    n = float(np.floor((t1 - t0) * rate_hz + 1e-9)) + 1
    if not n <= MAX_TICKS:
        raise fail(path, "t_s", f"spans {t1 - t0:.6g} s = {n:.0f} ticks at {rate_hz:g} Hz, more than the limit of "
                   f"{MAX_TICKS} ticks (MAX_TICKS, {MAX_TICKS / rate_hz / 3600:.1f} h)")
    return int(n)
