"""A trained encoder (and readout) over one whole recording, in chunks that carry the state across.

Memory stays bounded by the chunk (the parallel scan of L ticks holds L x d_inner x d_state values), not by the
recording's length; the features equal one forward over the whole stream because the state is carried.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .encoder import TacMambaEncoder
from .readout import Readout

CHUNK_TICKS = 4096   # 4096 x 32 x 16 float32 scan values: ~8 MB per layer


@dataclass
class RecordingOutputs:
    """Per-tick outputs at the kept ticks (every `every`-th tick from tick 0): ``h`` (n, feature_dim) float32 encoder
    features, ``ticks`` (n,) int64 tick indices, and, with a readout, ``pred_count`` / ``pred_phase`` (n,) int64."""

    h: np.ndarray | None
    ticks: np.ndarray
    pred_count: np.ndarray | None = None
    pred_phase: np.ndarray | None = None


@torch.no_grad()
def run_on_recording(encoder: TacMambaEncoder, force_N: np.ndarray, head: Readout | None = None, every: int = 1,
                     keep_features: bool = True, chunk_ticks: int = CHUNK_TICKS) -> RecordingOutputs:
    """Encoder features (and readout predictions) of force (T, C) [N] on the encoder's tick grid, kept every
    `every` ticks. The state is carried from chunk to chunk (per-window RevIN is non-causal: one chunk then)."""
    encoder.eval()
    x = torch.as_tensor(np.asarray(force_N, dtype=np.float32))[None]
    total = x.shape[1]
    step = total if encoder.config.revin == "window" else max(1, int(chunk_ticks))
    keep = np.arange(0, total, every)
    hs, counts, phases, state = [], [], [], None
    for start in range(0, total, step):
        feats, state = encoder(x[:, start: start + step], state=state, return_state=True)
        local = keep[(keep >= start) & (keep < start + step)] - start
        f = feats[0, torch.as_tensor(local)]
        if keep_features:
            hs.append(f.numpy().astype(np.float32))
        if head is not None:
            lc, lp = head(f)
            counts.append(lc.argmax(-1).numpy().astype(np.int64))
            phases.append(lp.argmax(-1).numpy().astype(np.int64))
    return RecordingOutputs(h=np.concatenate(hs) if keep_features else None, ticks=keep.astype(np.int64),
                            pred_count=np.concatenate(counts) if head is not None else None,
                            pred_phase=np.concatenate(phases) if head is not None else None)
