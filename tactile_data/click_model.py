"""Time profile of a fingertip pressing a real tactile switch, sampled at the sensor rate.

The switch's measured F(d) (:mod:`tactile_data.switch_curves`) is driven by a kinematic press
trajectory d(t): approach at constant speed, hold at the commanded depth, retract. Beyond the switch's
travel the key has bottomed out and the force rises with the fingertip pad's stiffness. At 10-30 mm/s
the 0.5-1.5 mm snap-through region lasts a few 10 ms ticks, so the click shows as a sharp force drop
that recovers to bottom-out, as on the real tester (force-drop fraction and bump position are kept:
see ``tests/test_data_click_shape.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import TactileDataError
from .switch_curves import SwitchCurve

# phase ids shared by the whole data stage (generator labels and the automatic segmentation)
PHASE_FREE, PHASE_LOADING, PHASE_HOLD, PHASE_UNLOADING = 0, 1, 2, 3
PHASE_NAMES = ("free", "loading", "hold", "unloading")


@dataclass(frozen=True)
class PressProfile:
    """One press: ``force_N`` (n,), ``phase`` (n,) ids, ``disp_mm`` (n,), ``click_tick`` (index into
    the arrays of the tick at which the snap-through completed, or None), ``peak_tick`` (bump peak)."""

    force_N: np.ndarray
    phase: np.ndarray
    disp_mm: np.ndarray
    click_tick: int | None
    peak_tick: int | None


def switch_force(curve: SwitchCurve, d_mm: np.ndarray, release: bool, force_scale: float,
                 pad_stiffness_N_per_mm: float) -> np.ndarray:
    """F(d) [N] of the scaled switch plus the pad spring once the key has bottomed out."""
    prof = curve.release_force_N if release else curve.press_force_N
    d = np.asarray(d_mm, dtype=float)
    inside = np.interp(np.clip(d, 0.0, curve.travel_mm), curve.disp_mm, prof)
    f = force_scale * inside + pad_stiffness_N_per_mm * np.maximum(d - curve.travel_mm, 0.0)
    return np.where(d > 0.0, f, 0.0)


def press_profile(curve: SwitchCurve, depth_mm: float, press_speed_mm_s: float, release_speed_mm_s: float,
                  hold_s: float, force_scale: float = 1.0, pad_stiffness_N_per_mm: float = 20.0,
                  sample_rate_hz: float = 100.0, phase_offset: float = 0.0) -> PressProfile:
    """Sample one press at ``sample_rate_hz``.

    ``depth_mm`` is the commanded depth below first contact (> travel = bottom-out / overshoot,
    < bump peak = a failed press without click). ``phase_offset`` in [0, 1) shifts the sampling grid
    by a fraction of a tick so that clicks do not always fall on the same sub-tick position.
    """
    for name, v in (("depth_mm", depth_mm), ("press_speed_mm_s", press_speed_mm_s),
                    ("release_speed_mm_s", release_speed_mm_s), ("force_scale", force_scale),
                    ("sample_rate_hz", sample_rate_hz)):
        if not np.isfinite(v) or v <= 0:
            raise TactileDataError(f"press_profile: {name}={v!r} must be a finite positive number")
    if hold_s < 0 or not 0.0 <= phase_offset < 1.0:
        raise TactileDataError(f"press_profile: hold_s={hold_s!r} must be >= 0 and phase_offset="
                               f"{phase_offset!r} in [0, 1)")
    dt = 1.0 / sample_rate_hz
    n_down = max(1, int(np.ceil(depth_mm / (press_speed_mm_s * dt) - phase_offset)))
    t_down = (np.arange(n_down) + phase_offset) * dt
    d_down = np.minimum(press_speed_mm_s * t_down, depth_mm)
    d_down[0] = max(d_down[0], 1e-3)  # the first tick of the profile is already in contact
    n_hold = int(round(hold_s * sample_rate_hz))
    d_hold = np.full(n_hold, depth_mm)
    n_up = max(1, int(np.ceil(depth_mm / (release_speed_mm_s * dt))))
    d_up = depth_mm - release_speed_mm_s * (np.arange(1, n_up + 1) - 0.5) * dt
    d_up = np.maximum(d_up, 0.0)
    f = np.concatenate([
        switch_force(curve, d_down, False, force_scale, pad_stiffness_N_per_mm),
        switch_force(curve, d_hold, False, force_scale, pad_stiffness_N_per_mm),
        switch_force(curve, d_up, True, force_scale, pad_stiffness_N_per_mm),
    ])
    d = np.concatenate([d_down, d_hold, d_up])
    phase = np.concatenate([np.full(n_down, PHASE_LOADING), np.full(n_hold, PHASE_HOLD),
                            np.full(n_up, PHASE_UNLOADING)])
    phase[f <= 0.0] = PHASE_FREE  # the finger has left the key before the last retract tick
    click = peak = None
    if curve.is_tactile and depth_mm >= curve.bump_valley_disp_mm:
        # the count increments when the snap-through has completed (first sample past the valley):
        # that is the first tick at which a causal observer can know the click happened.
        click = int(np.argmax(d_down >= curve.bump_valley_disp_mm))
        peak = int(np.argmin(np.abs(d_down - curve.bump_peak_disp_mm)))
    return PressProfile(force_N=f, phase=phase.astype(np.int64), disp_mm=d, click_tick=click, peak_tick=peak)
