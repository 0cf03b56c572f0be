"""Training-sample selection for Stage 2 (paper Sec. "Stage 2", Phase-Uniform Sampling, Eq. 2).

Standard uniform sampling draws a policy step t with p(t) = 1/T over all steps of all trajectories,
so long idle phases dominate the batch. Phase-Uniform Sampling decomposes each trajectory into its K
sub-task phases P_1..P_K (the Stage-1 automatic segmentation, ``tactile_data.phase_segmentation``) and
draws

    p(t in P_k) = 1 / (K * |P_k|)                                                        (Eq. 2)

i.e. a phase uniformly among the trajectory's K phases, then a step uniformly inside it; every
sub-task mode weighs the same regardless of its duration. Trajectories are drawn uniformly in both
schemes, so the only difference is the within-trajectory weighting.
"""

from __future__ import annotations

import numpy as np

from stage2.errors import Stage2Error


def step_weights(segment_ids: list[np.ndarray], scheme: str) -> np.ndarray:
    """Sampling probability of every step, concatenated over trajectories, summing to 1.

    ``segment_ids[i]`` (T_i,) int: phase-segment index of each policy step of trajectory i.
    ``scheme``: "uniform" (p(t) = 1/T within a trajectory) or "phase_uniform" (Eq. 2).
    """
    if scheme not in ("uniform", "phase_uniform"):
        raise Stage2Error(f"scheme must be 'uniform' or 'phase_uniform', got {scheme!r}")
    if not segment_ids:
        raise Stage2Error("no trajectories")
    out = []
    for seg in segment_ids:
        seg = np.asarray(seg)
        if seg.ndim != 1 or seg.size == 0:
            raise Stage2Error(f"each trajectory needs a non-empty 1-D segment id array, got shape {seg.shape}")
        if scheme == "uniform":
            w = np.full(seg.size, 1.0 / seg.size)
        else:
            _, inverse, counts = np.unique(seg, return_inverse=True, return_counts=True)
            w = 1.0 / (counts.size * counts[inverse])  # 1 / (K |P_k|)
        out.append(w / len(segment_ids))
    w = np.concatenate(out)
    return w / w.sum()


class StepSampler:
    """Draws batches of global step indices with the chosen scheme (seeded)."""

    def __init__(self, segment_ids: list[np.ndarray], scheme: str, seed: int = 0) -> None:
        self.p = step_weights(segment_ids, scheme)
        self.cdf = np.cumsum(self.p)
        self.rng = np.random.default_rng(seed)

    def sample(self, n: int) -> np.ndarray:
        """(n,) int64 global step indices drawn with the scheme's probabilities."""
        idx = np.searchsorted(self.cdf, self.rng.random(n) * self.cdf[-1], side="right")
        return np.minimum(idx, self.p.size - 1)
