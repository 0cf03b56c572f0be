"""Means and 95 % intervals of closed-loop success over training seeds x initial positions, and the
sample-efficiency ratio of two training curves.

Interval: a two-level (cluster) bootstrap. Episodes of one initial position are not independent (the same layout
and arm start, trials differ only in the switch, gap and noise), and neither are checkpoints of one training run,
so each resample draws the training seeds with replacement and, independently, the initial positions with
replacement, and takes the mean success over the drawn (seed, position) cells; the 2.5 / 97.5 percentiles of
``N_BOOT`` resamples bound the interval. A t interval over seeds alone (3 values) would be very wide; one over all
episodes would pretend they are independent.
"""

from __future__ import annotations

import numpy as np

N_BOOT = 2000
TARGET_GLOBAL = 0.8   # the sample-efficiency ratio compares the training steps to reach this global success


def cell_means(per_seed: list[np.ndarray], position: np.ndarray) -> np.ndarray:
    """(n_seeds, n_positions) mean of per-episode values (each (B,)) per seed and initial position."""
    n_pos = int(position.max()) + 1
    counts = np.bincount(position, minlength=n_pos)
    return np.stack([np.bincount(position, weights=np.asarray(v, float), minlength=n_pos) / counts
                     for v in per_seed])


def bootstrap_resamples(cells: np.ndarray, rng: np.random.Generator, n_boot: int = N_BOOT) -> np.ndarray:
    """(n_boot,) means of `cells` (n_seeds, n_positions) over resampled seeds x resampled positions."""
    s, p = cells.shape
    si = rng.integers(0, s, (n_boot, s))
    pi = rng.integers(0, p, (n_boot, p))
    return np.stack([cells[si[k]][:, pi[k]].mean() for k in range(n_boot)])


def ci95(cells: np.ndarray, seed: int = 0) -> list[float]:
    """[lo, hi] of the mean of `cells` (n_seeds, n_positions): the cluster bootstrap's 2.5 / 97.5 percentiles."""
    boot = bootstrap_resamples(cells, np.random.default_rng(seed))
    return [float(np.percentile(boot, 2.5)), float(np.percentile(boot, 97.5))]


def steps_to_reach(steps: np.ndarray, success: np.ndarray, target: float = TARGET_GLOBAL) -> float:
    """Training steps at which the curve first reaches `target`, interpolated linearly in log(steps) between the
    checkpoints; inf when it never does."""
    steps, success = np.asarray(steps, float), np.asarray(success, float)
    above = np.flatnonzero(success >= target)
    if above.size == 0:
        return float("inf")
    k = int(above[0])
    if k == 0:
        return float(steps[0])
    s0, s1, y0, y1 = np.log(steps[k - 1]), np.log(steps[k]), success[k - 1], success[k]
    return float(np.exp(s0 + (target - y0) / (y1 - y0) * (s1 - s0)))


def efficiency_ratio(steps: list[int], cells_a: list[np.ndarray], cells_b: list[np.ndarray],
                     seed: int = 0) -> dict:
    """Steps to TARGET_GLOBAL of curve a over those of curve b (a = uniform, b = phase-uniform: > 1 means b needs
    fewer steps), with a 95 % interval from the same cluster bootstrap applied to both curves jointly (the same
    seeds and positions drawn for every checkpoint and both variants). `cells_*`: per checkpoint
    (n_seeds, n_positions) global success. Values: a number, or None when a curve does not reach the target
    (``reached_a`` / ``reached_b`` say which)."""
    rng = np.random.default_rng(seed)
    ca, cb = np.stack(cells_a), np.stack(cells_b)              # (n_ckpt, n_seeds, n_positions)
    sa = steps_to_reach(steps, ca.mean((1, 2)))
    sb = steps_to_reach(steps, cb.mean((1, 2)))
    _, s, p = ca.shape
    ratios = []
    for _ in range(N_BOOT):
        si, pi = rng.integers(0, s, s), rng.integers(0, p, p)
        ra = steps_to_reach(steps, ca[:, si][:, :, pi].mean((1, 2)))
        rb = steps_to_reach(steps, cb[:, si][:, :, pi].mean((1, 2)))
        ratios.append(ra / rb if np.isfinite(rb) else (np.inf if np.isfinite(ra) else np.nan))
    ratios = np.asarray(ratios)

    def finite(x):
        return float(x) if np.isfinite(x) else None

    with np.errstate(invalid="ignore"):   # inf resamples (a curve that never reaches 80 %) are the upper tail
        lo, hi = (np.percentile(np.where(np.isnan(ratios), np.inf, ratios), q) for q in (2.5, 97.5))
    return {"target_global": TARGET_GLOBAL, "steps_uniform": finite(sa), "steps_phase_uniform": finite(sb),
            "ratio": finite(sa / sb) if np.isfinite(sa) and np.isfinite(sb) else None,
            "ci95": [finite(lo), finite(hi)], "reached_uniform": bool(np.isfinite(sa)),
            "reached_phase_uniform": bool(np.isfinite(sb)),
            "note": "steps to 80 % global of uniform / phase-uniform; interval from the seeds x positions cluster "
                    "bootstrap; None where a curve (or a resample's upper tail) never reaches 80 % within the "
                    "evaluated steps"}
