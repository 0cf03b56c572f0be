"""Expert demonstrations with the frozen encoder's state at every decision: what a policy is trained on.

The encoder runs once over each demonstration's whole 100 Hz force stream (the parallel scan: the same h_t the
device's O(1) step reaches tick by tick); a decision at policy step s sees h at the last tick before it,
s * ticks_per_step - 1, and nothing at step 0 (no force yet: ``h_valid`` False, h zeros).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from sim_tasks.expert_demos import ExpertDemos

_BATCH = 50  # demonstrations per encoder call: bounds the (batch, ticks, D) feature tensor


@dataclass(frozen=True)
class DemoFeatures:
    """`demos` plus h (N, D) float32, the encoder feature at each decision, and h_valid (N,) bool."""

    demos: ExpertDemos
    h: np.ndarray
    h_valid: np.ndarray


def embed_demos(demos: ExpertDemos, encoder: torch.nn.Module) -> DemoFeatures:
    """Run the frozen `encoder` ((B, L, 1) force [N] -> (B, L, D) features) over `demos` and pick decision ticks."""
    n = demos.force.shape[0]
    h_rows, ok_rows = [], []
    with torch.no_grad():
        for i in range(0, n, _BATCH):
            # causal: the streams after the batch's last decision tick change no h at a decision
            last = int(max(demos.decision_ticks(j)[-1] for j in range(i, min(n, i + _BATCH)))) + 1
            force = demos.force[i:i + _BATCH, :max(1, last), None]
            feats = encoder(torch.from_numpy(np.ascontiguousarray(force))).numpy()
            for b in range(feats.shape[0]):
                dec = demos.decision_ticks(i + b)
                h = np.zeros((dec.size, feats.shape[-1]), np.float32)
                h[1:] = feats[b, dec[1:]]
                h_rows.append(h)
                ok_rows.append(np.arange(dec.size) > 0)
    return DemoFeatures(demos, np.concatenate(h_rows), np.concatenate(ok_rows))
