"""New switches from measured ones: a random, physically plausible warp of a real force-displacement curve.

The diverse button process (:mod:`tactile_data.button_presses`) trains on the leave-switches-out split's 16 tactile
and 16 linear curves; an encoder trained on so few learns their individual bumps as much as the click itself, and
on the held-out switches it misses clicks. A warp makes every training episode's switch a new one while keeping
what makes a press a click or not:

* the travel is scaled by ``travel_scale`` (a longer or shorter switch, same shape);
* on a tactile curve the bump's peak moves along the travel by ``bump_position_scale`` (piecewise-linear in
  displacement, so the curve stays a function of depth and the bottom-out stays at the end), and the snap-through
  is made deeper or shallower by ``bump_drop_scale``: the drop below the running maximum of the press curve,
  ``max_{d' <= d} F(d') - F(d)``, is multiplied by it (where the curve is at its running maximum, on the rise
  and, unless the bottom-out stays below the bump's peak, at the bottom-out, nothing changes). The release curve
  keeps its ratio to the press curve (the hysteresis), capped by the new press curve;
* a linear curve only gets the travel scale: its smooth rise has no drop to scale, and must stay a non-click.

The bump statistics (drop fraction, peak and valley displacement: where the click label falls) are recomputed
from the warped press curve with the data's class rule, as for a measured curve. A warp that would leave a tactile
curve with a drop under ``min_drop_frac`` (no longer a tactile switch by any reading) returns the curve unwarped.

Measured (``benchmarks/generalization_ablation.py --budget default``, rows ``switch_warp*``): warping 75 % of the
training switches did not move leave-switches-out accuracy beyond the run-to-run spread of three training seeds, at
the default readout budget or at twice it, so training leaves it off (``TrainConfig.switch_warp_fraction``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .errors import TactileDataError
from .switch_curves import CLASS_FLOOR_N, GRID_STEP_MM, SwitchCurve, bump_statistics


@dataclass(frozen=True)
class SwitchWarp:
    """How often and how far a generated episode's switch curves are warped (factors drawn uniformly)."""

    fraction: float = 0.75                              # of the episodes' switches that are warped
    travel_scale: tuple[float, float] = (0.8, 1.25)
    bump_position_scale: tuple[float, float] = (0.8, 1.2)
    bump_drop_scale: tuple[float, float] = (0.7, 1.5)
    min_drop_frac: float = 0.05

    def __post_init__(self):
        if not 0.0 <= self.fraction <= 1.0:
            raise TactileDataError(f"SwitchWarp.fraction={self.fraction!r} must be in [0, 1]")
        for name in ("travel_scale", "bump_position_scale", "bump_drop_scale"):
            lo, hi = getattr(self, name)
            if not 0.0 < lo <= hi <= 3.0:
                raise TactileDataError(f"SwitchWarp.{name}={getattr(self, name)!r}: expected 0 < lo <= hi <= 3")
        if not 0.0 <= self.min_drop_frac < 1.0:
            raise TactileDataError(f"SwitchWarp.min_drop_frac={self.min_drop_frac!r} must be in [0, 1)")


def warp_switch_curve(curve: SwitchCurve, rng: np.random.Generator, warp: SwitchWarp) -> SwitchCurve:
    """`curve` warped with probability ``warp.fraction`` (else returned as is); the slug gains ``~warp``."""
    if rng.random() >= warp.fraction:
        return curve
    d, travel = curve.disp_mm, curve.travel_mm
    # the warped travel is a whole number of grid steps, so the resampled curve keeps its last (bottom-out) sample
    s = round(travel * rng.uniform(*warp.travel_scale) / GRID_STEP_MM) * GRID_STEP_MM / travel
    press, release = curve.press_force_N, curve.release_force_N
    if curve.is_tactile:
        peak = float(np.clip(curve.bump_peak_disp_mm * rng.uniform(*warp.bump_position_scale),
                             0.1 * travel, 0.9 * travel))
        new_d = np.interp(d, [0.0, curve.bump_peak_disp_mm, travel], [0.0, peak, travel]) * s
        k = rng.uniform(*warp.bump_drop_scale)
        running_max = np.maximum.accumulate(press)
        new_press = np.maximum(running_max - k * (running_max - press), 0.0)
        ratio = np.divide(new_press, press, out=np.ones_like(press), where=press > 1e-9)
        release, press = np.minimum(release * ratio, new_press), new_press
    else:
        new_d = d * s
    grid = np.arange(round(new_d[-1] / GRID_STEP_MM) + 1) * GRID_STEP_MM
    press, release = np.interp(grid, new_d, press), np.interp(grid, new_d, release)
    frac, i_peak, i_valley = bump_statistics(press, min_running_max=CLASS_FLOOR_N)
    if curve.is_tactile and frac < warp.min_drop_frac:
        return curve
    return replace(curve, slug=f"{curve.slug}~warp", disp_mm=grid, press_force_N=press, release_force_N=release,
                   bump_drop_frac=float(frac), bump_peak_disp_mm=float(grid[i_peak]),
                   bump_valley_disp_mm=float(grid[i_valley]))
