"""Stage 1: Ternary Temporal Discrimination (Eq. 3) with Relation-Balanced Sampling, on unlabeled windows.

Pairs of ticks (i, j) of one window are labelled before / same phase / after from the automatic segmentation of
the measured force; the encoder learns features from which a small discriminator tells the three apart.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import torch
from torch import nn

from tacbase.progress import progress
from tactile_data.errors import TactileDataError

from .evaluation import query_features
from .temporal_discrimination import TemporalDiscriminator, discrimination_loss, sample_balanced_pairs
from .train_config import NON_CAUSAL, TrainConfig
from .window_sampling import Pool, draw_indices, sample_batch

STAGE1_BATCH_DRAWS = 32     # batches drawn at most per step before a pool without contacts is an error


def stage1_step(cfg: TrainConfig, model: nn.Module, disc: TemporalDiscriminator, opt: torch.optim.Optimizer,
                pool: Pool, step: int) -> tuple[float, float, int]:
    """One optimiser step of Stage 1 on a batch of `pool`; returns (loss, pair accuracy, windows seen).

    The batch and the pairs depend only on (cfg.seed, step), so a resumed run draws what the uninterrupted one did.
    """
    rng = np.random.default_rng([cfg.seed, 1, step])
    # A pool window holds a phase boundary, but the augmentation's time stretch can push it out of the window;
    # a batch in which that happened to every window has no pairs to discriminate, so it is drawn again.
    for _ in range(STAGE1_BATCH_DRAWS):
        idx = draw_indices(pool, cfg.batch_size, rng, "Stage 1 (TrainConfig.batch_size vs n_short_episodes)")
        x, _, _, seg = sample_batch(pool, idx, rng, cfg.augment_config())
        if np.any(seg[:, -1] != seg[:, 0]):     # segments are non-decreasing: first != last means two phases
            break
    else:
        raise TactileDataError(f"Stage 1 step {step}: {STAGE1_BATCH_DRAWS} batches of {cfg.batch_size} windows in a "
                               "row held no phase boundary (no contact detected in them): expected windows that "
                               "hold a contact (recordings with presses in them)")
    causal = cfg.model not in NON_CAUSAL
    b, i, j, y = sample_balanced_pairs(seg, cfg.pairs_per_class if causal else cfg.noncausal_pairs_per_class, rng)
    if causal:
        feats = model(x)
        hi, hj = feats[torch.as_tensor(b), torch.as_tensor(i)], feats[torch.as_tensor(b), torch.as_tensor(j)]
    else:
        hi = query_features(model, cfg.model, x, b, i)
        hj = query_features(model, cfg.model, x, b, j)
    loss, acc = discrimination_loss(disc, hi, hj, torch.as_tensor(y))
    opt.zero_grad()
    loss.backward()
    nn.utils.clip_grad_norm_([*model.parameters(), *disc.parameters()], 1.0)
    opt.step()
    return loss.item(), acc, len(idx)


def run_stage1(cfg: TrainConfig, model: nn.Module, disc: TemporalDiscriminator, opt: torch.optim.Optimizer,
               pool: Pool, log: dict, start: int = 0, quiet: bool = True,
               on_checkpoint: Callable[[int], None] | None = None) -> None:
    """Stage-1 steps `start` .. cfg.stage1_steps - 1; appends to ``log["stage1_loss"]`` / ``["stage1_acc"]``,
    sets ``log["samples_per_s"]["stage1"]`` and calls `on_checkpoint(steps done)` every cfg.ckpt_every steps."""
    model.train()
    bar = progress(total=cfg.stage1_steps - start, desc=f"{cfg.model} stage 1", quiet=quiet)
    t0, n_seen = time.perf_counter(), 0
    for step in range(start, cfg.stage1_steps):
        loss, acc, n = stage1_step(cfg, model, disc, opt, pool, step)
        n_seen += n
        log["stage1_loss"].append(loss)
        log["stage1_acc"].append(acc)
        bar.set_postfix(loss=f"{loss:.3f}", acc=f"{acc:.2f}")
        bar.update()
        if on_checkpoint is not None and (step + 1) % cfg.ckpt_every == 0:
            on_checkpoint(step + 1)
    bar.close()
    if cfg.stage1_steps > start:
        log["samples_per_s"]["stage1"] = n_seen / (time.perf_counter() - t0)
