"""A second press process, independent of :mod:`tactile_data.task_generators`, on the same real switch curves.

Used to test whether an encoder counts the click (the snap-through force drop) rather than the training
generator's press shape. Everything the project's generator fixes is drawn differently here:

* each press picks its own switch: tactile with probability ``tactile_fraction`` (0.7), else linear;
* the fingertip follows a minimum-jerk depth trajectory (not constant speed) to the depth at which the
  contact force reaches the press's peak force (1-8 N): a peak below the scaled bump force stops before the
  bump, so that press does not click; a linear switch never clicks;
* a bottom-out dwell with physiological tremor (8-12 Hz), then a minimum-jerk release on the measured release
  curve (hysteresis: the release stroke passes a tactile bump in reverse, which is not a click);
* the force is synthesised at 1 kHz, low-passed by the fingertip (two first-order stages, random bandwidth)
  and sampled at 100 Hz with a random sub-tick phase;
* the sensor chain: gain, offset, linear thermal drift plus a random walk, white noise, saturation and a
  12-bit ADC over a random full scale.

Labels per 100 Hz tick: ``label_count`` (clicks completed so far; +1 at the first tick at or after the
snap-through completed, i.e. the fingertip passed the bump's valley on the press stroke) and ``label_phase``
(0 free, 1 loading, 2 hold, 3 unloading, as :mod:`tactile_data.click_model`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.signal import lfilter

from .click_model import PHASE_FREE, PHASE_HOLD, PHASE_LOADING, PHASE_UNLOADING
from .errors import TactileDataError
from .switch_curves import SwitchCurve
from .switch_splits import counts_as_click, labelled_curves

SAMPLE_RATE_HZ = 100.0
INTERNAL_RATE_HZ = 1000.0
_UP = int(INTERNAL_RATE_HZ / SAMPLE_RATE_HZ)
MAX_EPISODE_TICKS = 200_000   # one episode is synthesised at 1 kHz: 2e6 samples, ~16 MB per array

_RANGES = ("press_speed_mm_s", "release_speed_mm_s", "dwell_s", "peak_force_N", "force_scale",
           "pad_stiffness_N_per_mm", "lowpass_hz", "white_noise_N", "drift_N_per_s", "full_scale_N")


@dataclass(frozen=True)
class PressProcessConfig:
    """Ranges (lo, hi) drawn uniformly per press (speeds, dwell, peak, scale, pad) or per episode (sensor).

    Speeds are the peak speed of the minimum-jerk stroke; ``drift_N_per_s`` is the slope of the thermal
    drift (its sign is drawn too); ``full_scale_N`` the ADC's range.
    """

    length_ticks: int = 5000
    presses_per_5000: tuple[int, int] = (3, 8)
    min_gap_s: float = 0.5
    tactile_fraction: float = 0.7
    press_speed_mm_s: tuple[float, float] = (8.0, 60.0)
    release_speed_mm_s: tuple[float, float] = (10.0, 80.0)
    dwell_s: tuple[float, float] = (0.0, 0.6)
    peak_force_N: tuple[float, float] = (1.0, 8.0)
    force_scale: tuple[float, float] = (0.8, 3.0)
    pad_stiffness_N_per_mm: tuple[float, float] = (8.0, 40.0)
    tremor_mm: float = 0.01
    # fingertip bandwidth: below ~15 Hz a 60 mm/s snap-through no longer shows as a force drop at all, and a
    # count label the force does not carry tests nothing (clicks_visible measures how many still show)
    lowpass_hz: tuple[float, float] = (15.0, 40.0)
    white_noise_N: tuple[float, float] = (0.002, 0.02)
    drift_N_per_s: tuple[float, float] = (0.0, 0.002)
    drift_walk_N_per_sqrt_s: float = 0.003
    full_scale_N: tuple[float, float] = (10.0, 25.0)
    adc_bits: int = 12

    def __post_init__(self):
        if not 500 <= int(self.length_ticks) <= MAX_EPISODE_TICKS:
            raise TactileDataError(f"PressProcessConfig.length_ticks={self.length_ticks!r}: expected ticks in "
                                   f"[500, {MAX_EPISODE_TICKS}] (MAX_EPISODE_TICKS)")
        lo, hi = self.presses_per_5000
        if not 1 <= lo <= hi <= 40:
            raise TactileDataError(f"PressProcessConfig.presses_per_5000={self.presses_per_5000!r} must satisfy "
                                   "1 <= lo <= hi <= 40")
        if not 0.0 <= self.tactile_fraction <= 1.0:
            raise TactileDataError(f"PressProcessConfig.tactile_fraction={self.tactile_fraction!r} must be in [0, 1]")
        for name in _RANGES:
            r = getattr(self, name)
            if len(r) != 2 or not all(np.isfinite(r)) or r[0] > r[1]:
                raise TactileDataError(f"PressProcessConfig.{name}={r!r} must be a finite (lo, hi) with lo <= hi")
        for name in ("press_speed_mm_s", "release_speed_mm_s", "peak_force_N", "force_scale",
                     "pad_stiffness_N_per_mm", "lowpass_hz", "full_scale_N"):
            if getattr(self, name)[0] <= 0:
                raise TactileDataError(f"PressProcessConfig.{name}={getattr(self, name)!r} must be > 0")
        if self.lowpass_hz[1] >= INTERNAL_RATE_HZ / 2:
            raise TactileDataError(f"PressProcessConfig.lowpass_hz={self.lowpass_hz!r} must stay below "
                                   f"{INTERNAL_RATE_HZ / 2} Hz")
        for name in ("dwell_s", "white_noise_N", "drift_N_per_s"):
            if getattr(self, name)[0] < 0:
                raise TactileDataError(f"PressProcessConfig.{name}={getattr(self, name)!r} must be >= 0")
        if self.min_gap_s < 0.1 or self.tremor_mm < 0 or self.drift_walk_N_per_sqrt_s < 0:
            raise TactileDataError("PressProcessConfig: min_gap_s must be >= 0.1 s, tremor_mm and "
                                   "drift_walk_N_per_sqrt_s >= 0")
        if not 8 <= int(self.adc_bits) <= 24:
            raise TactileDataError(f"PressProcessConfig.adc_bits={self.adc_bits!r} must be in [8, 24]")


@dataclass(frozen=True)
class PressRecord:
    """One press in 100 Hz ticks: [start_tick, end_tick) in contact; ``clicks`` is 1 for a counted click."""

    start_tick: int
    end_tick: int
    switch: str
    tactile: bool
    clicks: int
    peak_force_N: float


@dataclass
class PressEpisode:
    """One stream: ``force_N`` (L,) float32 sensor reading [N], ``true_force_N`` (L,) contact force [N],
    ``label_count`` / ``label_phase`` (L,) int64, ``presses`` in time order."""

    force_N: np.ndarray
    true_force_N: np.ndarray
    label_count: np.ndarray
    label_phase: np.ndarray
    presses: list[PressRecord] = field(default_factory=list)


def click_visible(force_N: np.ndarray, start: int, end: int, min_drop_frac: float = 0.05) -> bool:
    """True if the force (L,) [N] of the press [start, end) drops by >= `min_drop_frac` below its running
    maximum before it first reaches 90% of its peak: the snap-through still shows in the signal (the dwell's
    tremor at bottom-out is not looked at)."""
    seg = np.asarray(force_N[start:end], dtype=float)
    if seg.size < 2:
        return False
    rise = int(np.argmax(seg >= 0.9 * seg.max()))
    runmax = np.maximum.accumulate(seg[: rise + 1])
    drop = (runmax - seg[: rise + 1]) / np.maximum(runmax, 1e-9)
    return bool(drop.max() >= min_drop_frac)


def _uniform(rng: np.random.Generator, r: tuple[float, float]) -> float:
    return float(rng.uniform(r[0], r[1])) if r[1] > r[0] else float(r[0])


def _min_jerk(n: int) -> np.ndarray:
    """Minimum-jerk position profile from 0 to 1 over n samples (n >= 1)."""
    s = np.arange(1, n + 1) / n
    return 10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5


def _force(curve: SwitchCurve, d: np.ndarray, release: bool, scale: float, pad: float) -> np.ndarray:
    prof = curve.release_force_N if release else curve.press_force_N
    inside = np.interp(np.clip(d, 0.0, curve.travel_mm), curve.disp_mm, prof)
    f = scale * inside + pad * np.maximum(d - curve.travel_mm, 0.0)
    return np.where(d > 0.0, f, 0.0)


def _depth_for_peak(curve: SwitchCurve, peak_N: float, scale: float, pad: float) -> float:
    """Depth [mm] at which the press stroke first reaches `peak_N`: before the bump if it is stronger."""
    grid = np.arange(0.0, curve.travel_mm + peak_N / pad + 0.01, 0.005)
    f = _force(curve, grid, False, scale, pad)
    hit = np.flatnonzero(f >= peak_N)
    return float(grid[hit[0]]) if hit.size else float(grid[-1])


def _press(rng: np.random.Generator, cfg: PressProcessConfig, curve: SwitchCurve) -> dict:
    """One press at 1 kHz: force, depth, phase arrays and the click sample (or None)."""
    dt = 1.0 / INTERNAL_RATE_HZ
    scale = _uniform(rng, cfg.force_scale)
    pad = _uniform(rng, cfg.pad_stiffness_N_per_mm)
    peak = _uniform(rng, cfg.peak_force_N)
    depth = max(_depth_for_peak(curve, peak, scale, pad), 0.02)
    # a minimum-jerk stroke of length D and duration T peaks at 1.875 D / T
    n_down = max(2, int(round(1.875 * depth / _uniform(rng, cfg.press_speed_mm_s) / dt)))
    n_up = max(2, int(round(1.875 * depth / _uniform(rng, cfg.release_speed_mm_s) / dt)))
    n_hold = int(round(_uniform(rng, cfg.dwell_s) / dt))
    d_down = depth * _min_jerk(n_down)
    t_hold = np.arange(n_hold) * dt
    tremor = cfg.tremor_mm * rng.uniform(0.3, 1.0) * np.sin(2 * np.pi * rng.uniform(8.0, 12.0) * t_hold)
    d_hold = depth + tremor * min(1.0, depth / curve.travel_mm)
    d_up = depth * (1.0 - _min_jerk(n_up))
    f = np.concatenate([_force(curve, d_down, False, scale, pad), _force(curve, d_hold, False, scale, pad),
                        _force(curve, d_up, True, scale, pad)])
    phase = np.concatenate([np.full(n_down, PHASE_LOADING), np.full(n_hold, PHASE_HOLD),
                            np.full(n_up, PHASE_UNLOADING)])
    phase[f <= 0.0] = PHASE_FREE
    click = None
    if counts_as_click(curve):
        reached = np.flatnonzero(np.concatenate([d_down, d_hold]) >= curve.bump_valley_disp_mm)
        click = int(reached[0]) if reached.size else None
    return {"force": f, "phase": phase, "click": click, "peak": float(f.max()), "curve": curve}


def _sensor(rng: np.random.Generator, cfg: PressProcessConfig, f: np.ndarray) -> np.ndarray:
    """100 Hz contact force [N] -> the ADC's reading [N] (float32)."""
    n = f.size
    t = np.arange(n) / SAMPLE_RATE_HZ
    fs = _uniform(rng, cfg.full_scale_N)
    slope = _uniform(rng, cfg.drift_N_per_s) * rng.choice([-1.0, 1.0])
    walk = np.cumsum(rng.standard_normal(n)) * cfg.drift_walk_N_per_sqrt_s / np.sqrt(SAMPLE_RATE_HZ)
    y = (1.0 + 0.05 * rng.standard_normal()) * f + rng.uniform(-0.08, 0.08) + slope * t + walk
    y = y + _uniform(rng, cfg.white_noise_N) * rng.standard_normal(n)
    lo, hi = -0.05 * fs, fs
    lsb = (hi - lo) / 2 ** int(cfg.adc_bits)
    y = np.clip(np.round((y - lo) / lsb), 0, 2 ** int(cfg.adc_bits) - 1) * lsb + lo
    return y.astype(np.float32)


def generate_press_episode(cfg: PressProcessConfig, rng: np.random.Generator, tactile: list[SwitchCurve],
                           linear: list[SwitchCurve]) -> PressEpisode:
    """One episode of ``cfg.length_ticks`` 100 Hz ticks whose presses use the given curves."""
    if not tactile and not linear:
        raise TactileDataError("generate_press_episode: no switch curves given")
    L = int(cfg.length_ticks)
    n_int = L * _UP
    lo, hi = cfg.presses_per_5000
    scale = L / 5000.0
    n_press = int(rng.integers(max(1, round(lo * scale)), max(1, round(hi * scale)) + 1))
    presses = []
    for _ in range(n_press):
        use_tactile = bool(tactile) and (not linear or rng.random() < cfg.tactile_fraction)
        pool = tactile if use_tactile else linear
        presses.append(_press(rng, cfg, pool[int(rng.integers(len(pool)))]))
    gap = int(round(cfg.min_gap_s * INTERNAL_RATE_HZ))
    while presses and sum(p["force"].size for p in presses) + gap * (len(presses) + 1) > n_int:
        presses = presses[:-1]   # too many long presses for this length
    free = n_int - sum(p["force"].size for p in presses) - gap * (len(presses) + 1)
    gaps = np.floor(rng.dirichlet(np.ones(len(presses) + 1)) * free).astype(int) + gap
    f_int = np.zeros(n_int)
    ph_int = np.zeros(n_int, np.int64)
    lp_hz = _uniform(rng, cfg.lowpass_hz)
    offset = int(rng.integers(_UP))   # the 100 Hz sampling instant inside each 10-sample block
    inc = np.zeros(L, np.int64)
    records, s = [], 0
    for g, p in zip(gaps[:-1], presses):
        s += int(g)
        e = s + p["force"].size
        f_int[s:e] = p["force"]
        ph_int[s:e] = p["phase"]
        clicks = 0
        if p["click"] is not None:
            tick = int(np.ceil((s + p["click"] - offset) / _UP))
            if tick < L:
                inc[tick] += 1
                clicks = 1
        records.append(PressRecord(start_tick=int(np.ceil((s - offset) / _UP)),
                                   end_tick=min(L, int(np.ceil((e - offset) / _UP))), switch=p["curve"].slug,
                                   tactile=bool(p["curve"].is_tactile), clicks=clicks, peak_force_N=p["peak"]))
        s = e
    # the fingertip pad low-passes the contact force: two first-order stages at the same corner
    a = 1.0 - np.exp(-2 * np.pi * lp_hz / INTERNAL_RATE_HZ)
    f_lp = lfilter([a], [1.0, a - 1.0], lfilter([a], [1.0, a - 1.0], f_int))
    idx = np.arange(L) * _UP + offset
    true_f = f_lp[idx]
    return PressEpisode(force_N=_sensor(rng, cfg, true_f), true_force_N=true_f.astype(np.float32),
                        label_count=np.cumsum(inc), label_phase=ph_int[idx], presses=records)


def generate_press_episodes(cfg: PressProcessConfig, n: int, seed: int, curves: list[SwitchCurve] | None = None
                            ) -> list[PressEpisode]:
    """`n` episodes (generator seed `seed`) on `curves` (default: all 44, of which the labelled tactile and
    linear ones are used)."""
    if not 1 <= int(n) <= 10_000:
        raise TactileDataError(f"generate_press_episodes: n={n!r} must be in [1, 10000]")
    tactile, linear = labelled_curves(curves)
    rng = np.random.default_rng(seed)
    return [generate_press_episode(cfg, rng, tactile, linear) for _ in range(int(n))]
