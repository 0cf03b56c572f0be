"""Stage 1: self-supervised Ternary Temporal Discrimination (paper Sec. III-B.1, Eq. 3).

The automatic segmentation (:mod:`tactile_data.phase_segmentation`) splits each stream into sub-task
phases P_1..P_K. A pair of encoder states (h_i, h_j) at ticks t_i, t_j is labelled by the order of
their phases: y_ij = 0 (t_i earlier: phase(i) < phase(j)), 1 (t_i ~ t_j: same phase), 2 (t_i later).
Because the encoder is causal, h_t can only tell which phase it is in by remembering how many
contact events it has lived through: the task forces event memory into the state.

Relation-Balanced Sampling draws exactly the same number of pairs of each class, so the
discriminator cannot win by always answering "later" (most random pairs cross a boundary), and

    L_pre = -E_{(h_i, h_j) ~ D_bal} sum_c 1[y_ij = c] log D(h_i, h_j)_c          (Eq. 3)

is the cross entropy of the discriminator D (an MLP used only in training) on the balanced pairs.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from tactile_data.errors import TactileDataError

EARLIER, SAME, LATER = 0, 1, 2


def relation_labels(seg_i: np.ndarray, seg_j: np.ndarray) -> np.ndarray:
    """y_ij from the phase (segment) indices of the two ticks."""
    return np.where(seg_i < seg_j, EARLIER, np.where(seg_i == seg_j, SAME, LATER)).astype(np.int64)


def sample_balanced_pairs(segments: np.ndarray, pairs_per_class: int,
                          rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Relation-Balanced Sampling.

    ``segments`` (B, L) int: non-decreasing segment index per tick (``segment_index`` of each window).
    Returns ``(b, i, j, y)`` int64 arrays of length 3 * pairs_per_class * B' where B' counts windows with
    at least two segments; every window contributes ``pairs_per_class`` pairs of each class.
    """
    seg = np.asarray(segments)
    if seg.ndim != 2:
        raise TactileDataError(f"sample_balanced_pairs: segments must be (B, L), got shape {seg.shape}")
    if pairs_per_class < 1:
        raise TactileDataError(f"sample_balanced_pairs: pairs_per_class={pairs_per_class!r} must be >= 1")
    B, L = seg.shape
    out_b, out_i, out_j, out_y = [], [], [], []
    n = pairs_per_class
    for b in range(B):
        s = seg[b]
        if np.any(np.diff(s) < 0):
            raise TactileDataError(f"sample_balanced_pairs: segments[{b}] is not non-decreasing")
        if s[-1] == s[0]:
            continue   # one phase only: no ordered pair exists
        # end (exclusive) and start tick of the segment of every tick
        starts = np.searchsorted(s, s, side="left")
        ends = np.searchsorted(s, s, side="right")
        # SAME: i uniform, j uniform inside i's segment
        i1 = rng.integers(0, L, n)
        j1 = starts[i1] + (rng.random(n) * (ends[i1] - starts[i1])).astype(np.int64)
        # EARLIER: i uniform over ticks before the last segment, j uniform over the later segments
        n_early = int(np.searchsorted(s, s[-1], side="left"))
        i0 = rng.integers(0, n_early, n)
        j0 = ends[i0] + (rng.random(n) * (L - ends[i0])).astype(np.int64)
        # LATER: the mirrored pairs of freshly drawn EARLIER pairs
        a = rng.integers(0, n_early, n)
        c = ends[a] + (rng.random(n) * (L - ends[a])).astype(np.int64)
        i = np.concatenate([i0, i1, c])
        j = np.concatenate([j0, j1, a])
        y = relation_labels(s[i], s[j])
        out_b.append(np.full(3 * n, b))
        out_i.append(i)
        out_j.append(j)
        out_y.append(y)
    if not out_b:
        raise TactileDataError("sample_balanced_pairs: no window has more than one phase")
    return tuple(np.concatenate(v).astype(np.int64) for v in (out_b, out_i, out_j, out_y))


class TemporalDiscriminator(nn.Module):
    """D(h_i, h_j) -> 3 logits (earlier / same / later). Training-time only (paper Fig. 2, right).

    Input features are symmetric-aware: [h_i, h_j, h_i - h_j, h_i * h_j] of width 4 F.
    """

    def __init__(self, feature_dim: int, hidden: int = 64):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(4 * feature_dim, hidden), nn.GELU(), nn.Linear(hidden, hidden),
                                 nn.GELU(), nn.Linear(hidden, 3))

    def forward(self, h_i: torch.Tensor, h_j: torch.Tensor) -> torch.Tensor:
        """(P, F), (P, F) -> (P, 3) logits."""
        return self.net(torch.cat([h_i, h_j, h_i - h_j, h_i * h_j], dim=-1))


def discrimination_loss(disc: TemporalDiscriminator, feats_i: torch.Tensor, feats_j: torch.Tensor,
                        y: torch.Tensor) -> tuple[torch.Tensor, float]:
    """Eq. (3) on balanced pairs; returns (loss, accuracy)."""
    logits = disc(feats_i, feats_j)
    loss = nn.functional.cross_entropy(logits, y)
    acc = float((logits.argmax(-1) == y).float().mean())
    return loss, acc
