"""Automatic sub-task phase segmentation from the tactile gradient magnitude ||grad x_t||.

The paper (Sec. III-B, Stage 1 "Automatic Segmentation") splits long trajectories into sub-task phases
from the gradient magnitude, detecting non-contact -> contact transitions. We label each tick with the
data stage's phase ids (0 free, 1 loading, 2 hold, 3 unloading) using a hysteresis state machine:

* the gradient g_t [N/s] is a Savitzky-Golay derivative (scipy) of the force; for C channels the
  magnitude is the L2 norm over channels and the sign that of the channel sum;
* a phase starts when |g| crosses ``grad_on`` and ends only when it falls below ``grad_off`` for
  ``settle_ticks`` ticks (two thresholds + dwell = hysteresis, so noise does not split phases);
  both thresholds (and the force thresholds) are raised to ``noise_k_on/off`` times the stream's own
  noise, estimated robustly (MAD) from the mostly idle stream;
* contact ends when the force is back within ``force_off`` of the baseline (running 10th percentile
  over 10 s: robust while contact covers < 90 % of any 10 s window, and it follows offset drift);
* a dip inside a loading ramp that goes back to loading (a snap-through click) stays loading, and a
  contact that never rises ``force_on`` above baseline is noise (free).

Offline (non-causal) on purpose: Stage 1 labels whole recorded trajectories before training.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import percentile_filter
from scipy.optimize import linear_sum_assignment
from scipy.signal import savgol_filter

from .click_model import PHASE_FREE, PHASE_HOLD, PHASE_LOADING, PHASE_UNLOADING
from .errors import TactileDataError


@dataclass(frozen=True)
class SegmentationConfig:
    """Thresholds in N/s (gradient) and N (force above baseline); windows in ticks."""

    sample_rate_hz: float = 100.0
    savgol_window_ticks: int = 9
    grad_on_N_per_s: float = 0.45
    grad_off_N_per_s: float = 0.2
    settle_ticks: int = 4
    force_on_N: float = 0.06
    force_off_N: float = 0.03
    baseline_window_ticks: int = 1001
    baseline_percentile: float = 10.0
    min_contact_ticks: int = 3
    noise_k_on: float = 4.0         # thresholds also scale with the measured noise: on >= k_on * sigma
    noise_k_off: float = 2.0
    confirm_ticks: int = 2          # leaving free/hold needs this many consecutive ticks beyond grad_on
    refine_half_window_ticks: int = 8

    def __post_init__(self):
        if not np.isfinite(self.sample_rate_hz) or self.sample_rate_hz <= 0:
            raise TactileDataError(f"SegmentationConfig.sample_rate_hz={self.sample_rate_hz!r} must be > 0")
        w = int(self.savgol_window_ticks)
        if w < 5 or w % 2 == 0:
            raise TactileDataError(f"SegmentationConfig.savgol_window_ticks={w!r} must be odd and >= 5")
        if not 0 < self.grad_off_N_per_s < self.grad_on_N_per_s:
            raise TactileDataError(f"SegmentationConfig: need 0 < grad_off_N_per_s ({self.grad_off_N_per_s!r}) < "
                                   f"grad_on_N_per_s ({self.grad_on_N_per_s!r})")
        if not 0 < self.force_off_N < self.force_on_N:
            raise TactileDataError(f"SegmentationConfig: need 0 < force_off_N ({self.force_off_N!r}) < "
                                   f"force_on_N ({self.force_on_N!r})")
        for n in ("settle_ticks", "baseline_window_ticks", "min_contact_ticks", "confirm_ticks",
                  "refine_half_window_ticks"):
            if int(getattr(self, n)) < 1:
                raise TactileDataError(f"SegmentationConfig.{n}={getattr(self, n)!r} must be >= 1")


def gradient(force: np.ndarray, cfg: SegmentationConfig) -> tuple[np.ndarray, np.ndarray]:
    """Smoothed force (L,) [N] (channel sum) and signed gradient (L,) [N/s] with |g| = ||grad x_t||."""
    x = np.asarray(force, dtype=float)
    x = x[:, None] if x.ndim == 1 else x
    if x.shape[0] < cfg.savgol_window_ticks:
        raise TactileDataError(f"segment_phases: need at least {cfg.savgol_window_ticks} samples, got {x.shape[0]}")
    if not np.all(np.isfinite(x)):
        raise TactileDataError("segment_phases: force contains NaN/inf (load recordings with nan_policy='mask')")
    w = int(cfg.savgol_window_ticks)
    xs = savgol_filter(x, w, 2, axis=0)
    g = savgol_filter(x, w, 2, deriv=1, delta=1.0 / cfg.sample_rate_hz, axis=0)
    mag = np.linalg.norm(g, axis=1)
    return xs.sum(axis=1), np.where(g.sum(axis=1) >= 0, mag, -mag)


def segment_phases(force: np.ndarray, cfg: SegmentationConfig | None = None) -> np.ndarray:
    """Phase id per tick (L,) int64 for a force stream (L,) or (L, C) [N]."""
    cfg = cfg or SegmentationConfig()
    xs, g = gradient(force, cfg)
    L = xs.size
    base = percentile_filter(xs, cfg.baseline_percentile, size=min(int(cfg.baseline_window_ticks), L),
                             mode="nearest")
    lev = xs - base
    # robust noise estimates (contact covers a few % of ticks, so the MAD sees the idle noise)
    sig_g = 1.4826 * float(np.median(np.abs(g - np.median(g))))
    sig_x = 1.4826 * float(np.median(np.abs(lev - np.median(lev))))
    on = max(cfg.grad_on_N_per_s, cfg.noise_k_on * sig_g)
    off = max(cfg.grad_off_N_per_s, cfg.noise_k_off * sig_g)
    f_on = max(cfg.force_on_N, cfg.noise_k_on * sig_x)
    f_off = max(cfg.force_off_N, cfg.noise_k_off * sig_x)
    settle = int(cfg.settle_ticks)
    ph = np.zeros(L, np.int64)
    state, quiet, last = PHASE_FREE, 0, 0

    def back(t, sign):
        # move a detected start back to where the gradient first left the dead band, but never before
        # the previous boundary
        s = t
        while s > last + 1 and sign * g[s - 1] > off:
            s -= 1
        return s

    conf = int(cfg.confirm_ticks)
    up = np.convolve(g > on, np.ones(conf), mode="full")[:L] >= conf      # g > on for `conf` ticks up to t
    down = np.convolve(g < -on, np.ones(conf), mode="full")[:L] >= conf
    for t in range(L):
        start = t   # first tick of the new phase if the state changes at this tick
        if state == PHASE_FREE:
            if up[t]:
                state, start = PHASE_LOADING, back(t, +1)
        elif state == PHASE_HOLD:
            if down[t]:
                state, start = PHASE_UNLOADING, back(t, -1)
            elif up[t]:
                state, start = PHASE_LOADING, back(t, +1)
        else:
            if state == PHASE_UNLOADING and lev[t] < f_off:
                state = PHASE_FREE
            elif state != PHASE_HOLD and abs(g[t]) < off:
                quiet += 1
                if quiet >= settle:
                    # quiet at a raised level: hold; quiet at baseline: the contact ended
                    state = PHASE_HOLD if lev[t] > f_off else PHASE_FREE
                    start, quiet = t - settle + 1, 0
            elif g[t] < -on and state != PHASE_UNLOADING:
                state, start = PHASE_UNLOADING, back(t, -1)
            elif g[t] > on and state != PHASE_LOADING:
                state, start = PHASE_LOADING, back(t, +1)
            if abs(g[t]) >= off:
                quiet = 0
        if state != ph[t - 1] if t else False:
            ph[start: t + 1] = state
            last = start
        else:
            ph[t] = state
    return _refine(_clean(ph, lev, cfg, f_on), xs, cfg)


def _hinge_sse(y: np.ndarray, h: int) -> float:
    t = np.arange(y.size, dtype=float)
    a = np.stack([np.ones_like(t), t, np.maximum(t - h, 0.0)], axis=1)
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    r = y - a @ coef
    return float(r @ r)


def _refine(ph: np.ndarray, xs: np.ndarray, cfg: SegmentationConfig) -> np.ndarray:
    """Move each boundary to the corner of a continuous two-line (hinge) fit of the force around it.

    The centred Savitzky-Golay derivative spreads a slope change over half its window, so threshold
    crossings sit a few ticks before onsets and after ramp ends; the hinge is the least-squares corner.
    The fit window stops half-way to the neighbouring boundaries, so one corner cannot steal another.
    """
    b = boundaries(ph)
    if b.size == 0:
        return ph
    w = int(cfg.refine_half_window_ticks)
    edges = np.concatenate([[0], b, [ph.size]])
    new_b = b.copy()
    for k, bk in enumerate(b):
        lo = max(bk - w, (edges[k] + bk) // 2)
        hi = min(bk + w, (bk + edges[k + 2]) // 2)
        if hi - lo < 6:
            continue
        y = xs[lo:hi]
        cands = range(1, hi - lo - 2)
        sse = [_hinge_sse(y, h) for h in cands]
        # boundary = first tick of the new phase = one tick after the corner
        new_b[k] = lo + cands[int(np.argmin(sse))] + 1
    out = ph.copy()
    for k in range(b.size):
        s = new_b[k]
        e = new_b[k + 1] if k + 1 < b.size else ph.size
        out[s:e] = ph[b[k]]
    out[: new_b[0]] = ph[0]
    return out


def _runs(ph: np.ndarray) -> list[tuple[int, int, int]]:
    """(start, end_exclusive, value) of constant runs."""
    edges = np.flatnonzero(ph[1:] != ph[:-1]) + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges, [ph.size]])
    return [(int(s), int(e), int(ph[s])) for s, e in zip(starts, ends)]


def _clean(ph: np.ndarray, lev: np.ndarray, cfg: SegmentationConfig, f_on: float) -> np.ndarray:
    ph = ph.copy()
    # a dip inside a ramp (loading -> unloading -> loading) is a click, not a release
    runs = _runs(ph)
    for k in range(1, len(runs) - 1):
        s, e, v = runs[k]
        if v == PHASE_UNLOADING and runs[k - 1][2] == PHASE_LOADING and runs[k + 1][2] == PHASE_LOADING:
            ph[s:e] = PHASE_LOADING
    # contacts (maximal non-free stretches) that are too short or too weak are noise
    contact = (ph != PHASE_FREE).astype(np.int64)
    for s, e, v in _runs(contact):
        if v and (e - s < cfg.min_contact_ticks or lev[s:e].max() < f_on):
            ph[s:e] = PHASE_FREE
    return ph


def boundaries(phase: np.ndarray) -> np.ndarray:
    """Ticks t with phase[t] != phase[t-1]."""
    p = np.asarray(phase)
    return np.flatnonzero(p[1:] != p[:-1]) + 1


def segment_index(phase: np.ndarray) -> np.ndarray:
    """Running index k of the phase segment P_k each tick belongs to (L,) int64 (0 for the first)."""
    p = np.asarray(phase)
    return np.concatenate([[0], np.cumsum(p[1:] != p[:-1])]).astype(np.int64)


def boundary_f1(true_b: np.ndarray, pred_b: np.ndarray, tol_ticks: int) -> tuple[float, float, float]:
    """(precision, recall, F1) of boundary ticks with one-to-one matching within +-tol_ticks
    (optimal assignment, scipy linear_sum_assignment)."""
    tb, pb = np.asarray(true_b), np.asarray(pred_b)
    if tb.size == 0 and pb.size == 0:
        return 1.0, 1.0, 1.0
    if tb.size == 0 or pb.size == 0:
        return (0.0 if pb.size else 1.0), (0.0 if tb.size else 1.0), 0.0
    d = np.abs(tb[:, None] - pb[None, :]).astype(float)
    cost = np.where(d <= tol_ticks, d, 1e6)
    r, c = linear_sum_assignment(cost)
    tp = int(np.sum(cost[r, c] <= tol_ticks))
    prec, rec = tp / pb.size, tp / tb.size
    f1 = 2 * prec * rec / (prec + rec) if tp else 0.0
    return prec, rec, f1
