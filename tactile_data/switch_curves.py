"""Measured key-switch force-displacement curves (ThereminGoat's data) as press/release profiles.

Data credit (required by the data's author): this is **ThereminGoat's data**,
https://github.com/ThereminGoat/force-curves (commit 092947f59883090b8baf792e9f1789a5959bdcda),
obtained through jsejcksn/force-curves-tidy. The curated subset ships with the package
(``tacmamba/data/switch_force_curves/``, with its README) so a fresh checkout needs no download.

The tester exports are quasi-static (about 0.03 mm/s, ~10 samples/s), so the sample index is not a
time base: we keep force as a function of displacement, F(d), and let
:mod:`tactile_data.click_model` synthesise the time profile from a press trajectory d(t).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy.signal import medfilt

from .errors import TactileDataError

DATA_CREDIT = (
    "Key-switch force curves: ThereminGoat's data, https://github.com/ThereminGoat/force-curves "
    "(commit 092947f5), via jsejcksn/force-curves-tidy."
)

#: Environment variable that overrides the default location of the real data set.
DATA_DIR_ENV = "TACMAMBA_SWITCH_CURVES"

_GF_TO_N = 0.00980665
# the README's class rule ignores the preload below 10 gf when it looks for the bump's drop
CLASS_FLOOR_N = 10 * _GF_TO_N
#: grid step of the resampled F(d) profiles [mm]; the raw displacement resolution is 0.005 mm.
GRID_STEP_MM = 0.01


def default_data_dir() -> Path:
    """``$TACMAMBA_SWITCH_CURVES`` or the copy shipped in this package (``switch_force_curves/``)."""
    env = os.environ.get(DATA_DIR_ENV)
    if env:
        return Path(env)
    return Path(__file__).resolve().parent / "switch_force_curves"


@dataclass(frozen=True)
class SwitchCurve:
    """One measured switch, resampled on a uniform displacement grid.

    ``disp_mm`` (G,) starts at 0 = first contact (force > 2 gf) and ends at the press turn-around
    (bottom-out). ``press_force_N`` (G,) and ``release_force_N`` (G,) are F(d) on the down- and
    up-stroke (the release curve lies lower: hysteresis). Bump fields are recomputed from the curve
    with the README's class rule and agree with ``meta.json`` (tested).
    """

    slug: str
    group: str
    detected_class: str
    disp_mm: np.ndarray
    press_force_N: np.ndarray
    release_force_N: np.ndarray
    bump_drop_frac: float
    bump_peak_disp_mm: float
    bump_valley_disp_mm: float
    bottom_stiffness_N_per_mm: float

    @property
    def travel_mm(self) -> float:
        """Total travel of the switch in mm (last displacement sample)."""
        return float(self.disp_mm[-1])

    @property
    def is_tactile(self) -> bool:
        """True for switches the data classifies as tactile (a bump in the force curve)."""
        return self.detected_class == "tactile"


def bump_statistics(force: np.ndarray, disp: np.ndarray | None = None, min_running_max: float = 0.0):
    """README class rule on a press profile: largest relative drop below the running maximum.

    Returns ``(drop_frac, i_peak, i_valley)``; indices into ``force``. ``min_running_max`` (same
    unit as ``force``) ignores the preload region, as the README's 10 gf floor does.
    """
    f = np.asarray(force, dtype=float)
    runmax = np.maximum.accumulate(f)
    with np.errstate(divide="ignore", invalid="ignore"):
        drop = np.where(runmax >= max(min_running_max, 1e-12), (runmax - f) / runmax, 0.0)
    i_valley = int(np.argmax(drop))
    frac = float(drop[i_valley])
    i_peak = int(np.argmax(f[: i_valley + 1])) if frac > 0 else i_valley
    return frac, i_peak, i_valley


def _binned_profile(disp: np.ndarray, force: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Mean force per unique displacement (the tester dwells on each 0.005 mm step), then F(grid)."""
    u, inv = np.unique(disp, return_inverse=True)
    sums = np.bincount(inv, weights=force)
    cnt = np.bincount(inv)
    return np.interp(grid, u, sums / cnt)


def _build_curve(meta: dict, force_N: np.ndarray, disp_mm: np.ndarray) -> SwitchCurve:
    slug = meta["slug"]
    ic, ipe, ire = int(meta["i_contact"]), int(meta["i_press_end"]), int(meta["i_release_end"])
    if not (0 <= ic < ipe < ire <= force_N.size - 1):
        raise TactileDataError(f"switch curve {slug}: inconsistent indices i_contact={ic} i_press_end={ipe} "
                               f"i_release_end={ire} for {force_N.size} samples")
    # 5-sample running median as in the README: removes isolated tester spikes before binning
    f = medfilt(force_N, 5)
    d0 = disp_mm[ic]
    dp = np.maximum.accumulate(disp_mm[ic: ipe + 1]) - d0
    travel = float(dp[-1])
    grid = np.arange(0.0, travel + 1e-9, GRID_STEP_MM)
    press = _binned_profile(dp, f[ic: ipe + 1], grid)
    dr = disp_mm[ipe: ire + 1] - d0
    rel = _binned_profile(np.clip(dr, 0.0, travel), f[ipe: ire + 1], grid)
    rel = np.minimum(rel, press)  # hysteresis: the up-stroke never pushes harder than the down-stroke
    frac, ip, iv = bump_statistics(press, min_running_max=CLASS_FLOOR_N)
    # bottom-out stiffness from the last 0.05 mm (the tester turns around at a force limit)
    n = max(2, int(round(0.05 / GRID_STEP_MM)))
    k_bot = float((press[-1] - press[-n]) / (grid[-1] - grid[-n]))
    return SwitchCurve(slug=slug, group=meta["group"], detected_class=meta["detected_class"],
                       disp_mm=grid, press_force_N=press, release_force_N=rel, bump_drop_frac=frac,
                       bump_peak_disp_mm=float(grid[ip]), bump_valley_disp_mm=float(grid[iv]),
                       bottom_stiffness_N_per_mm=max(k_bot, 5.0))


@lru_cache(maxsize=4)
def _load_cached(data_dir: str) -> tuple[tuple[SwitchCurve, ...], tuple[dict, ...]]:
    d = Path(data_dir)
    npz, meta_path = d / "curves.npz", d / "meta.json"
    for p in (npz, meta_path):
        if not p.is_file():
            raise TactileDataError(f"real switch force curves not found: {p} (set ${DATA_DIR_ENV} to the "
                                   "directory holding curves.npz and meta.json)")
    try:
        meta = json.loads(meta_path.read_text())
        z = np.load(npz)
    except (OSError, ValueError) as e:
        raise TactileDataError(f"cannot read switch force curves in {d}: {e}") from e
    curves, metas = [], []
    for m in meta.get("switches", []):
        kf, kd = "force_N__" + m["slug"], "disp_mm__" + m["slug"]
        if kf not in z or kd not in z:
            raise TactileDataError(f"{npz}: missing arrays {kf}/{kd} listed in meta.json")
        curves.append(_build_curve(m, np.asarray(z[kf], float), np.asarray(z[kd], float)))
        metas.append(m)
    if not curves:
        raise TactileDataError(f"{meta_path}: no switches listed")
    return tuple(curves), tuple(metas)


def load_switch_curves(data_dir: str | Path | None = None) -> list[SwitchCurve]:
    """All 44 measured curves (cached)."""
    return list(_load_cached(str(data_dir or default_data_dir()))[0])


def load_switch_meta(data_dir: str | Path | None = None) -> list[dict]:
    """The per-switch records of ``meta.json`` in the same order as :func:`load_switch_curves`."""
    return list(_load_cached(str(data_dir or default_data_dir()))[1])


def click_curves(data_dir: str | Path | None = None) -> list[SwitchCurve]:
    """Curves usable as a button click: detected tactile, excluding the README's 'unusual' group
    (G Pro 3.0 Yellow's preload dip and Sherbet's spike artefact are not snap-through clicks)."""
    return [c for c in load_switch_curves(data_dir) if c.is_tactile and c.group != "unusual"]
