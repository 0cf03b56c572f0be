"""Scoring a trained model + readout the way Table I does: count accuracy at query ticks of held-out episodes.

Causal models give all per-tick features in one pass (``model(x)``, no Python loop over time); the non-causal
Bi-LSTM is queried the way it would be deployed, ``history_feature(x[:, :t+1])`` per query tick.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from tacbase.progress import progress

from .config import ConfigError
from .readout import Readout, clip_count
from .train_config import NON_CAUSAL
from .window_sampling import Pool


def query_features(model: nn.Module, name: str, x: torch.Tensor, b: np.ndarray, t: np.ndarray) -> torch.Tensor:
    """Features at (window b, tick t) pairs as the deployed model would output them.

    x: force (B, L, C) [N]; b, t: (Q,) int window and tick indices -> (Q, feature_dim).
    """
    if name not in NON_CAUSAL:
        feats = model(x)
        return feats[torch.as_tensor(b), torch.as_tensor(t)]
    out = [model.history_feature(x[bi: bi + 1, : ti + 1])[0] for bi, ti in zip(b.tolist(), t.tolist())]
    return torch.stack(out)


@torch.no_grad()
def predict_counts(model: nn.Module, head: Readout, force: np.ndarray,
                   name: str = "tacmamba") -> tuple[np.ndarray, np.ndarray]:
    """Per-tick predicted count and phase, both (B, L) int64, for force (B, L) or (B, L, C) [N], causal models."""
    if name in NON_CAUSAL:
        raise ConfigError(f"predict_counts: {name} is not causal; use evaluate() (query ticks)")
    x = torch.as_tensor(np.asarray(force, dtype=np.float32))
    x = x[..., None] if x.ndim == 2 else x
    model.eval()
    lc, lp = head(model(x))
    return lc.argmax(-1).numpy().astype(np.int64), lp.argmax(-1).numpy().astype(np.int64)


@torch.no_grad()
def evaluate(model: nn.Module, head: Readout, name: str, pool: Pool, n_count: int, queries: int,
             seed: int = 0, quiet: bool = True) -> dict:
    """Count accuracy at `queries` uniformly drawn query ticks per episode of `pool` (the same ticks for every
    model), plus all-tick count/phase accuracy for causal models.

    Returns ``{"accuracy", "query_ticks"}`` and, for causal models, ``"accuracy_all_ticks"``,
    ``"phase_accuracy_all_ticks"`` (fractions in [0, 1]).
    """
    model.eval()
    rng = np.random.default_rng([seed, 77])
    N, L = pool.count.shape
    if queries > L:
        raise ConfigError(f"evaluate: {queries} distinct query ticks per episode from {L}-tick episodes; "
                          f"use at most {L}")
    qt = np.stack([np.sort(rng.choice(L, queries, replace=False)) for _ in range(N)])
    correct, total, all_c, all_p, n_all = 0, 0, 0, 0, 0
    for k in progress(range(N), desc=f"{name} eval", quiet=quiet):
        x = torch.as_tensor(pool.force[k: k + 1])
        target = clip_count(pool.count[k], n_count)
        if name in NON_CAUSAL:
            feats = query_features(model, name, x, np.zeros(queries, np.int64), qt[k])
            pred_q = head(feats)[0].argmax(-1).numpy()
        else:
            lc, lp = head(model(x)[0])
            pred = lc.argmax(-1).numpy()
            pred_q = pred[qt[k]]
            all_c += int((pred == target).sum())
            all_p += int((lp.argmax(-1).numpy() == pool.phase[k]).sum())
            n_all += L
        correct += int((pred_q == target[qt[k]]).sum())
        total += queries
    out = {"accuracy": correct / total, "query_ticks": total}
    if n_all:
        out["accuracy_all_ticks"] = all_c / n_all
        out["phase_accuracy_all_ticks"] = all_p / n_all
    return out
