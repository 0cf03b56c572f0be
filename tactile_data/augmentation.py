"""Augmentations for the paper's "augmented real-world dataset": amplitude scaling, time warping,
noise and drift. All take force (L,) or (L, C) [N] and per-tick integer labels and keep them aligned.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import TactileDataError
from .sensor_model import pink_noise


@dataclass(frozen=True)
class AugmentConfig:
    """Ranges sampled per call. ``scale_range``: amplitude factor; ``warp_strength``: max relative
    local speed change of the time warp; noise std in N; ``drift_N``: peak of a slow drift."""

    scale_range: tuple[float, float] = (0.7, 1.4)
    warp_strength: float = 0.2
    warp_knots: int = 6
    white_noise_N: float = 0.005
    pink_noise_N: float = 0.003
    drift_N: float = 0.03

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


def amplitude_scale(force: np.ndarray, factor: float) -> np.ndarray:
    """Force (L,) or (L, C) [N] times `factor` (dimensionless), same shape."""
    return np.asarray(force) * factor


def time_warp(force: np.ndarray, labels: dict[str, np.ndarray], rng: np.random.Generator,
              strength: float, knots: int = 6) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Smooth monotone re-timing of the stream, same length L.

    The local playback speed is 1 + a piecewise-linear random curve in [-strength, strength]; the new
    tick k reads the old time tau(k) (force: linear interpolation; labels: the last old tick at or
    before tau, so counts stay monotone and events stay on single ticks).
    """
    f = np.asarray(force, dtype=float)
    L = f.shape[0]
    knot_speed = rng.uniform(-strength, strength, knots)
    speed = 1.0 + np.interp(np.arange(L), np.linspace(0, L - 1, knots), knot_speed)
    tau = np.concatenate([[0.0], np.cumsum(speed[:-1])])
    tau *= (L - 1) / tau[-1]   # keep the episode's end point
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


def augment(force: np.ndarray, labels: dict[str, np.ndarray], rng: np.random.Generator,
            cfg: AugmentConfig | None = None) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """All four augmentations with parameters drawn from ``cfg``; returns (force float32, labels)."""
    cfg = cfg or AugmentConfig()
    f = amplitude_scale(force, rng.uniform(*cfg.scale_range))
    f, labels = time_warp(f, labels, rng, cfg.warp_strength, cfg.warp_knots)
    f = add_noise(f, rng, cfg.white_noise_N, cfg.pink_noise_N)
    f = add_drift(f, rng, cfg.drift_N)
    return f.astype(np.float32), labels
