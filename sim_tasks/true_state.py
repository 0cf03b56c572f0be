"""The ground-truth state a true-state policy sees instead of h_t: task progress one-hot, then event flags."""

from __future__ import annotations

import numpy as np


def progress_state(progress: np.ndarray, levels: int, *flags: np.ndarray) -> np.ndarray:
    """(B, levels + len(flags)) float32: `progress` (B,) int, clipped to levels - 1, one-hot in the first
    `levels` columns (the last level stands for "that many or more"), then each (B,) bool flag as 0/1."""
    b = progress.shape[0]
    state = np.zeros((b, levels + len(flags)), np.float32)
    state[np.arange(b), np.minimum(progress, levels - 1)] = 1.0
    for k, flag in enumerate(flags):
        state[:, levels + k] = flag
    return state
