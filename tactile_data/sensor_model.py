"""Fingertip force sensor model: true contact force [N] -> what the 100 Hz ADC reports [N].

Chain (in this order, as in a strain-gauge / piezoresistive front end): gain error, offset, slow
offset drift (random walk plus a linear thermal slope of random sign), white noise, 1/f (pink) noise,
saturation at the full-scale range, ADC quantisation, and occasional dropouts where the driver repeats the last
good reading.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .errors import TactileDataError


@dataclass(frozen=True)
class SensorConfig:
    """Sensor non-idealities. Forces in newtons; rates per tick of the 100 Hz stream."""

    gain_rel_std: float = 0.03            # per-episode gain error, relative std (1 +- 3 %)
    offset_N_max: float = 0.05            # per-episode offset, uniform in [-max, max] N
    drift_N_per_sqrt_s: float = 0.002     # random-walk offset drift [N / sqrt(s)]
    drift_N_per_s: float = 0.0            # linear thermal drift, slope magnitude [N/s] (sign drawn per episode)
    white_noise_N: float = 0.008          # white noise std [N]
    pink_noise_N: float = 0.004           # 1/f noise std [N]
    range_N: float = 20.0                 # full scale: readings saturate at [-range/10, range]
    adc_bits: int = 12                    # quantisation over the full span
    dropout_rate_per_tick: float = 2e-4   # probability that a dropout starts at a tick
    dropout_max_ticks: int = 5            # a dropout repeats the last reading for 1..max ticks
    sample_rate_hz: float = 100.0

    def __post_init__(self):
        nonneg = ("gain_rel_std", "offset_N_max", "drift_N_per_sqrt_s", "drift_N_per_s", "white_noise_N",
                  "pink_noise_N")
        for name in nonneg:
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0:
                raise TactileDataError(f"SensorConfig.{name}={v!r} must be finite and >= 0")
        if not np.isfinite(self.range_N) or self.range_N <= 0:
            raise TactileDataError(f"SensorConfig.range_N={self.range_N!r} must be > 0")
        if not 4 <= int(self.adc_bits) <= 32:
            raise TactileDataError(f"SensorConfig.adc_bits={self.adc_bits!r} must be in [4, 32]")
        if not 0 <= self.dropout_rate_per_tick < 0.1:
            raise TactileDataError(f"SensorConfig.dropout_rate_per_tick={self.dropout_rate_per_tick!r} "
                                   "must be in [0, 0.1)")
        if int(self.dropout_max_ticks) < 1:
            raise TactileDataError(f"SensorConfig.dropout_max_ticks={self.dropout_max_ticks!r} must be >= 1")
        if not np.isfinite(self.sample_rate_hz) or self.sample_rate_hz <= 0:
            raise TactileDataError(f"SensorConfig.sample_rate_hz={self.sample_rate_hz!r} must be > 0")

    @property
    def lsb_N(self) -> float:
        """One ADC count in newtons: 1.1 * range_N / 2^adc_bits."""
        return 1.1 * self.range_N / (2 ** int(self.adc_bits))

    def with_noise_scale(self, scale: float) -> SensorConfig:
        """Same sensor with white, pink and drift noise multiplied by ``scale`` (noise sweeps)."""
        if not np.isfinite(scale) or scale < 0:
            raise TactileDataError(f"noise scale={scale!r} must be finite and >= 0")
        return replace(self, white_noise_N=self.white_noise_N * scale, pink_noise_N=self.pink_noise_N * scale,
                       drift_N_per_sqrt_s=self.drift_N_per_sqrt_s * scale, drift_N_per_s=self.drift_N_per_s * scale)


def pink_noise(n: int, rng: np.random.Generator) -> np.ndarray:
    """Unit-std 1/f noise of length n (power spectrum ~ 1/f by shaping white noise in frequency)."""
    if n < 2:
        return np.zeros(n)
    spec = np.fft.rfft(rng.standard_normal(n))
    f = np.fft.rfftfreq(n)
    f[0] = f[1]
    x = np.fft.irfft(spec / np.sqrt(f), n)
    x -= x.mean()
    s = x.std()
    return x / s if s > 0 else x


def apply_sensor(force_N: np.ndarray, cfg: SensorConfig,
                 rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Measured force (L,) float32 [N] and dropout mask (L,) bool (True where the reading is stale)."""
    f = np.asarray(force_N, dtype=float)
    n = f.size
    gain = 1.0 + cfg.gain_rel_std * rng.standard_normal()
    offset = rng.uniform(-cfg.offset_N_max, cfg.offset_N_max)
    dt = 1.0 / cfg.sample_rate_hz
    drift = np.cumsum(rng.standard_normal(n)) * cfg.drift_N_per_sqrt_s * np.sqrt(dt)
    if cfg.drift_N_per_s > 0:   # drawn only when set, so the default chain's random stream is unchanged
        drift = drift + cfg.drift_N_per_s * rng.choice([-1.0, 1.0]) * np.arange(n) * dt
    y = gain * f + offset + drift
    y = y + cfg.white_noise_N * rng.standard_normal(n) + cfg.pink_noise_N * pink_noise(n, rng)
    y = np.clip(y, -0.1 * cfg.range_N, cfg.range_N)
    y = np.round(y / cfg.lsb_N) * cfg.lsb_N
    stale = np.zeros(n, dtype=bool)
    starts = np.flatnonzero(rng.random(n) < cfg.dropout_rate_per_tick)
    for s in starts:
        if s == 0:
            continue
        e = min(n, s + int(rng.integers(1, int(cfg.dropout_max_ticks) + 1)))
        y[s:e] = y[s - 1]
        stale[s:e] = True
    return y.astype(np.float32), stale
