"""Augmentations for the paper's "augmented real-world dataset": amplitude scaling, time stretch and warping,
noise, drift and a fingertip low-pass. All take force (L,) or (L, C) [N] and per-tick integer labels and keep
them aligned.

:data:`TRAINING_AUGMENT` is what training applies to every window; its ranges are bounded so that, with the
generator's own (:mod:`tactile_data.button_presses`), the trained press dynamics stay outside the
generalization benchmark's out-of-range splits (see there).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import TactileDataError
from .sensor_model import pink_noise


@dataclass(frozen=True)
class AugmentConfig:
    """Ranges sampled per call. ``scale_range``: amplitude factor; ``stretch_range``: global playback speed (new
    tick k reads old time ~ r k; r < 1 slows every press down); ``warp_strength``: max relative local speed
    change of the time warp on top; noise std in N; ``drift_N``: peak of a slow drift; ``lowpass_hz``: corner of
    the two first-order stages of a fingertip low-pass, applied with probability ``lowpass_prob``."""

    scale_range: tuple[float, float] = (0.7, 1.4)
    warp_strength: float = 0.2
    warp_knots: int = 6
    white_noise_N: float = 0.005
    pink_noise_N: float = 0.003
    drift_N: float = 0.03
    stretch_range: tuple[float, float] = (1.0, 1.0)
    lowpass_prob: float = 0.0
    lowpass_hz: tuple[float, float] = (15.0, 45.0)
    sample_rate_hz: float = 100.0

    def __post_init__(self):
        lo, hi = self.scale_range
        if not 0 < lo <= hi:
            raise TactileDataError(f"AugmentConfig.scale_range={self.scale_range!r} needs 0 < lo <= hi")
        if not 0 <= self.warp_strength < 0.9:
            raise TactileDataError(f"AugmentConfig.warp_strength={self.warp_strength!r} must be in [0, 0.9)")
        if int(self.warp_knots) < 2:
            raise TactileDataError(f"AugmentConfig.warp_knots={self.warp_knots!r} must be >= 2")
        for n in ("white_noise_N", "pink_noise_N", "drift_N"):
            if getattr(self, n) < 0:
                raise TactileDataError(f"AugmentConfig.{n}={getattr(self, n)!r} must be >= 0")
        lo, hi = self.stretch_range
        if not 0.25 <= lo <= hi <= 4.0:
            raise TactileDataError(f"AugmentConfig.stretch_range={self.stretch_range!r} needs 0.25 <= lo <= hi <= 4")
        if not 0.0 <= self.lowpass_prob <= 1.0:
            raise TactileDataError(f"AugmentConfig.lowpass_prob={self.lowpass_prob!r} must be in [0, 1]")
        lo, hi = self.lowpass_hz
        if not 0 < lo <= hi < self.sample_rate_hz / 2:
            raise TactileDataError(f"AugmentConfig.lowpass_hz={self.lowpass_hz!r} needs 0 < lo <= hi < "
                                   f"{self.sample_rate_hz / 2} Hz (Nyquist)")


# Training windows: amplitude 0.77-1.3 (generated peaks 1.3-6 N -> 1-8 N), playback speed 0.8-1.25 with a
# +-10% local warp (press dynamics x 0.72-1.375), white noise 5 mN and pink 2 mN on top of the generator's
# sensor, no extra drift (the generator draws drift per episode), fingertip low-pass at 15-45 Hz per stage on
# 70% of the windows. The benchmark's out-of-range splits lie outside all of these.
TRAINING_AUGMENT = AugmentConfig(scale_range=(0.77, 1.3), warp_strength=0.1, white_noise_N=0.005, pink_noise_N=0.002,
                                 drift_N=0.0, stretch_range=(0.8, 1.25), lowpass_prob=0.7, lowpass_hz=(15.0, 45.0))


def amplitude_scale(force: np.ndarray, factor: float) -> np.ndarray:
    """Force (L,) or (L, C) [N] times `factor` (dimensionless), same shape."""
    return np.asarray(force) * factor


def time_warp(force: np.ndarray, labels: dict[str, np.ndarray], rng: np.random.Generator,
              strength: float, knots: int = 6,
              stretch: float | None = None) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Smooth monotone re-timing of the stream, same length L.

    The local playback speed is 1 + a piecewise-linear random curve in [-strength, strength]; the new
    tick k reads the old time tau(k) (force: linear interpolation; labels: the last old tick at or
    before tau, so counts stay monotone and events stay on single ticks). Without `stretch` the end point is
    kept (tau(L-1) = L-1); with it the mean speed is `stretch`: below 1 a random stretch of the old window is
    played slower, above 1 the old window ends early and its last sample is held.
    """
    f = np.asarray(force, dtype=float)
    L = f.shape[0]
    knot_speed = rng.uniform(-strength, strength, knots)
    speed = 1.0 + np.interp(np.arange(L), np.linspace(0, L - 1, knots), knot_speed)
    tau = np.concatenate([[0.0], np.cumsum(speed[:-1])])
    if stretch is None:
        tau *= (L - 1) / tau[-1]   # keep the episode's end point
    else:
        tau *= stretch * (L - 1) / tau[-1]
        tau = np.minimum(tau + rng.uniform(0.0, max(0.0, L - 1 - tau[-1])), L - 1)
    if f.ndim == 1:
        out = np.interp(tau, np.arange(L), f)
    else:
        out = np.stack([np.interp(tau, np.arange(L), f[:, c]) for c in range(f.shape[1])], axis=1)
    idx = np.floor(tau + 1e-9).astype(int)
    return out, {k: np.asarray(v)[idx] for k, v in labels.items()}


def add_noise(force: np.ndarray, rng: np.random.Generator, white_N: float, pink_N: float) -> np.ndarray:
    """Force (L,) or (L, C) [N] plus white (std `white_N` N) and pink (std `pink_N` N) noise, same shape."""
    f = np.asarray(force, dtype=float)
    L = f.shape[0]
    shape = f.shape
    n = white_N * rng.standard_normal(shape)
    if pink_N > 0:
        p = pink_noise(L, rng) if f.ndim == 1 else np.stack([pink_noise(L, rng) for _ in range(shape[1])], 1)
        n = n + pink_N * p
    return f + n


def add_drift(force: np.ndarray, rng: np.random.Generator, peak_N: float) -> np.ndarray:
    """Slow offset drift: a random smooth curve (cubic through 4 random knots) of peak |value| peak_N."""
    f = np.asarray(force, dtype=float)
    L = f.shape[0]
    knots = rng.uniform(-1, 1, 4)
    x = np.linspace(0, 1, L)
    d = np.polyval(np.polyfit(np.linspace(0, 1, 4), knots, 3), x)
    m = np.max(np.abs(d))
    d = peak_N * d / m if m > 0 else d
    return f + (d if f.ndim == 1 else d[:, None])


def low_pass(force: np.ndarray, corner_hz: float, sample_rate_hz: float = 100.0) -> np.ndarray:
    """Two first-order low-pass stages at `corner_hz` (a fingertip pad's bandwidth) along axis 0, started at the
    first sample (no start-up transient). Force (L,) or (L, C) [N], same shape."""
    from scipy.signal import lfilter, lfilter_zi
    a = 1.0 - np.exp(-2 * np.pi * corner_hz / sample_rate_hz)
    b, den = [a], [1.0, a - 1.0]
    f = np.asarray(force, dtype=float)
    for _ in range(2):
        zi = lfilter_zi(b, den)
        zi = zi * f[:1] if f.ndim == 1 else zi[:, None] * f[:1]
        f, _ = lfilter(b, den, f, axis=0, zi=zi)
    return f


def augment(force: np.ndarray, labels: dict[str, np.ndarray], rng: np.random.Generator,
            cfg: AugmentConfig | None = None) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """All augmentations with parameters drawn from ``cfg``: amplitude, time stretch / warp, low-pass (the
    fingertip, before the sensor's noise), noise, drift; returns (force float32, labels)."""
    cfg = cfg or AugmentConfig()
    f = amplitude_scale(force, rng.uniform(*cfg.scale_range))
    lo, hi = cfg.stretch_range
    # the default (1, 1) keeps the original end-point warp and its random stream
    stretch = None if lo == hi == 1.0 else float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
    f, labels = time_warp(f, labels, rng, cfg.warp_strength, cfg.warp_knots, stretch)
    if cfg.lowpass_prob > 0 and rng.random() < cfg.lowpass_prob:
        f = low_pass(f, rng.uniform(*cfg.lowpass_hz), cfg.sample_rate_hz)
    f = add_noise(f, rng, cfg.white_noise_N, cfg.pink_noise_N)
    f = add_drift(f, rng, cfg.drift_N)
    return f.astype(np.float32), labels
