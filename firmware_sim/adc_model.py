"""The force ADC of the fingertip: range, resolution and noise, as the firmware's timer ISR reads it.

code = clip(round((F - min_N) / lsb_N + noise), 0, 2**bits - 1),  noise ~ N(0, noise_lsb_rms^2) in LSB,
with lsb_N = (max_N - min_N) / (2**bits - 1). The firmware only ever sees the integer code; the
kernel's input scale (newtons per code) comes from the same numbers, so the host can map back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import FirmwareSimError


@dataclass(frozen=True)
class ADCConfig:
    """bits: resolution; min_N/max_N: force at code 0 / full scale [N]; noise_lsb_rms: input-referred noise [LSB]."""

    bits: int = 12
    min_N: float = -2.0
    max_N: float = 20.0
    noise_lsb_rms: float = 0.5
    seed: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.bits, int) or not 6 <= self.bits <= 16:
            raise FirmwareSimError(f"ADCConfig.bits={self.bits!r} must be an integer in [6, 16] "
                                   "(the kernel input is int16)")
        for name in ("min_N", "max_N", "noise_lsb_rms"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise FirmwareSimError(f"ADCConfig.{name}={v!r} must be a finite number")
        if self.max_N <= self.min_N:
            raise FirmwareSimError(f"ADCConfig.max_N={self.max_N} must exceed min_N={self.min_N}")
        if self.noise_lsb_rms < 0:
            raise FirmwareSimError(f"ADCConfig.noise_lsb_rms={self.noise_lsb_rms} must be >= 0")

    @property
    def full_scale_code(self) -> int:
        """The largest code, 2**bits - 1 (the code of max_N)."""
        return (1 << self.bits) - 1

    @property
    def lsb_N(self) -> float:
        """Newtons per code step."""
        return (self.max_N - self.min_N) / self.full_scale_code

    def sample(self, force_N: np.ndarray) -> np.ndarray:
        """force_N (T,) newtons -> ADC codes (T,) int32, with noise and clipping (saturation)."""
        f = np.asarray(force_N, dtype=np.float64)
        if f.ndim != 1:
            raise FirmwareSimError(f"ADC input must be one channel (T,), got shape {f.shape}")
        if not np.isfinite(f).all():
            bad = int(np.flatnonzero(~np.isfinite(f))[0])
            raise FirmwareSimError(f"force stream has a non-finite value at tick {bad}: {f[bad]!r}")
        rng = np.random.default_rng(self.seed)
        noise = rng.normal(0.0, self.noise_lsb_rms, f.shape) if self.noise_lsb_rms > 0 else 0.0
        code = np.rint((f - self.min_N) / self.lsb_N + noise)
        return np.clip(code, 0, self.full_scale_code).astype(np.int32)

    def to_newtons(self, code: np.ndarray) -> np.ndarray:
        """ADC codes (any shape) -> force in newtons (float64, same shape), the centre of each code's step."""
        return self.min_N + np.asarray(code, dtype=np.float64) * self.lsb_N

    @property
    def q12_constants(self) -> tuple[int, int]:
        """(min_q12, lsb_q24): the firmware's integer scaling constants, computed once at build time."""
        return int(round(self.min_N * 4096)), int(round(self.lsb_N * (1 << 24)))

    def to_q12(self, code: np.ndarray) -> np.ndarray:
        """ADC codes -> kernel input, int32 Q12 newtons, as the ISR computes it in integers:
        x = min_q12 + ((code * lsb_q24 + 2^11) >> 12)."""
        min_q12, lsb_q24 = self.q12_constants
        c = np.asarray(code, dtype=np.int64)
        return (min_q12 + ((c * lsb_q24 + (1 << 11)) >> 12)).astype(np.int32)
