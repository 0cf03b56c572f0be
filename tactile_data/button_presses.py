"""The project generator's button presses over wide press dynamics, on tactile and linear real switch curves.

What a press model must vary so that an encoder learns the click (the snap-through force drop below the running
maximum on the press stroke) rather than one press shape:

* the switch: each press is a tactile one (it clicks if it passes the bump's valley) or, with probability
  ``linear_fraction``, a linear one (never a click: its smooth rise must not count);
* the peak force (the press stops at the depth where the contact force reaches it; a peak below the scaled bump
  force stops before the bump: no click), the press and release speed and their velocity profile (constant, or
  a half-cosine stroke whose peak speed is the drawn one), the bottom-out dwell with a slow sway of the finger;
* the release stroke runs on the measured release curve, so a tactile switch's bump passes again in reverse,
  lower (hysteresis): not a click, the count never changes on a release;
* the sensor per episode: noise and random-walk drift scaled, a linear thermal drift of random sign, and the
  ADC's full scale (12-bit quantisation over it), see :func:`episode_sensor`.

The ranges are the training side of the generalization benchmark's out-of-range splits
(``tacmamba.generalization_benchmark``): with the training augmentation's time stretch and amplitude scale
(:data:`tactile_data.augmentation.TRAINING_AUGMENT`, speed factor 0.72-1.375, amplitude 0.77-1.3) the trained
presses stay inside press 8-60 mm/s, release 12-80 mm/s, dwell < 0.6 s, peak force 1-8 N, and never reach the
tested slow (press 3-8, release 4-12 mm/s, dwell 0.6-2.5 s) or fast / hard (press 60-150, release 80-200 mm/s,
9-15 N) ranges.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .click_model import PHASE_FREE, PHASE_HOLD, PHASE_LOADING, PHASE_UNLOADING, switch_force
from .errors import TactileDataError
from .sensor_model import SensorConfig
from .switch_curves import SwitchCurve

_RANGES = ("press_speed_mm_s", "release_speed_mm_s", "dwell_s", "peak_force_N", "force_scale",
           "pad_stiffness_N_per_mm", "double_gap_ticks", "sway_mm", "noise_scale", "range_scale",
           "drift_slope_N_per_s")


@dataclass(frozen=True)
class ButtonPressRanges:
    """Ranges (lo, hi) drawn uniformly per press (dynamics) or per episode (sensor). Speeds are the stroke's
    peak speed in mm/s; the sensor scales multiply the :class:`SensorConfig` the generator is given."""

    linear_fraction: float = 0.3          # presses on the episode's linear switch (never a click)
    failed_fraction: float = 0.12         # tactile presses whose peak stays below the bump force (no click)
    double_fraction: float = 0.12         # two presses in quick succession
    smooth_fraction: float = 0.5          # half-cosine strokes (else constant speed)
    press_speed_mm_s: tuple[float, float] = (12.0, 42.0)
    release_speed_mm_s: tuple[float, float] = (17.0, 58.0)
    dwell_s: tuple[float, float] = (0.0, 0.42)
    peak_force_N: tuple[float, float] = (1.3, 6.0)
    force_scale: tuple[float, float] = (0.8, 2.5)   # button springs are stiffer than key switches
    pad_stiffness_N_per_mm: tuple[float, float] = (10.0, 35.0)
    double_gap_ticks: tuple[float, float] = (12.0, 40.0)
    sway_mm: tuple[float, float] = (0.0, 0.02)     # slow finger sway during the dwell (amplitude)
    noise_scale: tuple[float, float] = (0.25, 2.5)  # white, pink and random-walk drift of the sensor
    range_scale: tuple[float, float] = (0.5, 1.25)  # ADC full scale (20 N by default: 10-25 N)
    drift_slope_N_per_s: tuple[float, float] = (0.0, 0.003)

    def __post_init__(self):
        for n in ("linear_fraction", "failed_fraction", "double_fraction", "smooth_fraction"):
            v = getattr(self, n)
            if not 0.0 <= v <= 1.0:
                raise TactileDataError(f"ButtonPressRanges.{n}={v!r} must be in [0, 1]")
        for n in _RANGES:
            r = getattr(self, n)
            if len(r) != 2 or not all(np.isfinite(r)) or r[0] > r[1] or r[0] < 0:
                raise TactileDataError(f"ButtonPressRanges.{n}={r!r} must be a finite (lo, hi) with 0 <= lo <= hi")
        for n in ("press_speed_mm_s", "release_speed_mm_s", "peak_force_N", "force_scale", "pad_stiffness_N_per_mm",
                  "range_scale"):
            if getattr(self, n)[0] <= 0:
                raise TactileDataError(f"ButtonPressRanges.{n}={getattr(self, n)!r} must be > 0")


@dataclass
class Stroke:
    """One press at the 100 Hz ticks: force (n,) [N], phase ids (n,), the click tick (index) or None, and the
    commanded depth below first contact [mm]."""

    force_N: np.ndarray
    phase: np.ndarray
    click_tick: int | None
    depth_mm: float


def _u(rng: np.random.Generator, r: tuple[float, float]) -> float:
    return float(rng.uniform(r[0], r[1])) if r[1] > r[0] else float(r[0])


def _stroke_depth(t: np.ndarray, depth: float, duration: float, smooth: bool) -> np.ndarray:
    """Depth [mm] at times t in [0, duration] of a stroke from 0 to `depth`: constant speed or half-cosine."""
    s = np.clip(t / duration, 0.0, 1.0)
    return depth * (0.5 - 0.5 * np.cos(np.pi * s)) if smooth else depth * s


def depth_for_peak(curve: SwitchCurve, peak_N: float, scale: float, pad: float) -> float:
    """Depth [mm] at which the press stroke first reaches `peak_N` (the bottom-out pad beyond the travel)."""
    grid = np.arange(0.0, curve.travel_mm + peak_N / pad + 0.01, 0.005)
    f = switch_force(curve, grid, False, scale, pad)
    hit = np.flatnonzero(f >= peak_N)
    return float(grid[hit[0]]) if hit.size else float(grid[-1])


def button_stroke(rng: np.random.Generator, ranges: ButtonPressRanges, curve: SwitchCurve, failed: bool,
                  sample_rate_hz: float = 100.0) -> Stroke:
    """One press of `curve` with dynamics drawn from `ranges`, sampled at the ticks with a random sub-tick phase.

    A tactile press clicks when its stroke passes the bump's valley (the count rises at the first tick past it:
    the first tick at which a causal observer can know); `failed` draws a peak below the scaled bump force.
    """
    dt = 1.0 / sample_rate_hz
    scale = _u(rng, ranges.force_scale)
    pad = _u(rng, ranges.pad_stiffness_N_per_mm)
    if failed and curve.is_tactile:
        bump_N = scale * float(np.interp(curve.bump_peak_disp_mm, curve.disp_mm, curve.press_force_N))
        peak = bump_N * rng.uniform(0.35, 0.92)
    else:
        peak = _u(rng, ranges.peak_force_N)
    depth = max(depth_for_peak(curve, peak, scale, pad), 0.02)
    smooth_down, smooth_up = rng.random() < ranges.smooth_fraction, rng.random() < ranges.smooth_fraction
    # peak speed v: a constant stroke takes depth / v, a half-cosine one pi / 2 * depth / v
    t_down = depth / _u(rng, ranges.press_speed_mm_s) * (np.pi / 2 if smooth_down else 1.0)
    t_up = depth / _u(rng, ranges.release_speed_mm_s) * (np.pi / 2 if smooth_up else 1.0)
    t_hold = _u(rng, ranges.dwell_s)
    total = t_down + t_hold + t_up
    t = (np.arange(int(np.ceil(total / dt)) + 1) + rng.uniform()) * dt
    t = t[t < total]
    if t.size == 0:
        t = np.array([0.5 * total])
    down, hold = t < t_down, (t >= t_down) & (t < t_down + t_hold)
    up = ~(down | hold)
    d = np.empty(t.size)
    d[down] = _stroke_depth(t[down], depth, t_down, smooth_down)
    sway = _u(rng, ranges.sway_mm) * min(1.0, depth / curve.travel_mm)
    f_sway = rng.uniform(0.5, 3.0)
    d[hold] = depth + sway * np.sin(2 * np.pi * f_sway * (t[hold] - t_down) + rng.uniform(0, 2 * np.pi))
    d[up] = depth - _stroke_depth(t[up] - t_down - t_hold, depth, t_up, smooth_up)
    d = np.maximum(d, 0.0)
    d[0] = max(d[0], 1e-3)   # the first tick of the press is in contact
    rel = up.copy()
    f = np.where(rel, switch_force(curve, d, True, scale, pad), switch_force(curve, d, False, scale, pad))
    phase = np.where(down, PHASE_LOADING, np.where(hold, PHASE_HOLD, PHASE_UNLOADING)).astype(np.int64)
    phase[f <= 0.0] = PHASE_FREE
    click = None
    if curve.is_tactile:
        passed = np.flatnonzero(~up & (d >= curve.bump_valley_disp_mm))
        click = int(passed[0]) if passed.size else None
    return Stroke(force_N=f, phase=phase, click_tick=click, depth_mm=depth)


def episode_sensor(rng: np.random.Generator, ranges: ButtonPressRanges, base: SensorConfig) -> SensorConfig:
    """The episode's sensor: `base` with its noise and random-walk drift scaled, a linear drift slope and a full
    scale drawn from `ranges` (a zero-noise `base` stays noise-free)."""
    noisy = base.with_noise_scale(_u(rng, ranges.noise_scale))
    slope = _u(rng, ranges.drift_slope_N_per_s) if base.drift_N_per_sqrt_s > 0 or base.drift_N_per_s > 0 else 0.0
    return replace(noisy, range_N=base.range_N * _u(rng, ranges.range_scale), drift_N_per_s=noisy.drift_N_per_s + slope)
