"""The readout stage: count + phase at every tick, ticks weighted by Phase-Uniform Sampling (Eq. 4).

The encoder is fine-tuned with the head unless ``TrainConfig.finetune_encoder`` is False (then only the head
learns, on frozen Stage-1 features). The first ``short_steps`` steps use the dense short windows, the rest the
long ones; the learning rate follows a cosine from ``lr`` down to ``lr * lr_final_frac``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
import torch
from torch import nn

from tacbase.progress import progress

from .evaluation import query_features
from .readout import ClickEventHead, Readout, click_event_targets, clip_count, readout_tick_weights
from .train_config import NON_CAUSAL, TrainConfig
from .window_sampling import Pool, draw_indices, sample_batch


def readout_lr(cfg: TrainConfig, step: int) -> float:
    """Adam learning rate of readout step `step`: cosine decay from cfg.lr to cfg.lr * cfg.lr_final_frac."""
    frac = step / max(1, cfg.stage2_steps - 1)
    return cfg.lr * (cfg.lr_final_frac + (1 - cfg.lr_final_frac) * 0.5 * (1 + math.cos(math.pi * frac)))


def readout_loss(cfg: TrainConfig, model: nn.Module, head: Readout, x: torch.Tensor, c: np.ndarray, p: np.ndarray,
                 seg: np.ndarray, rng: np.random.Generator,
                 click_head: ClickEventHead | None = None) -> tuple[torch.Tensor, float]:
    """Weighted count + phase cross entropy on windows x (B, L, 1) [N] with labels c, p, seg (B, L), plus (causal
    models, ``cfg.click_loss_weight`` > 0) the auxiliary click-event loss of `click_head`;
    returns (loss, count accuracy of the ticks it was computed on)."""
    w = readout_tick_weights(seg, cfg.uniform_tick_weight)
    target_c = torch.as_tensor(clip_count(c, cfg.n_count))
    target_p = torch.as_tensor(p)
    causal = cfg.model not in NON_CAUSAL
    with torch.set_grad_enabled(cfg.finetune_encoder):
        if causal:
            feats = model(x)
        else:
            qb = np.repeat(np.arange(x.shape[0]), cfg.noncausal_queries)
            qt = np.concatenate([rng.choice(w.shape[1], cfg.noncausal_queries, p=w[k] / w[k].sum())
                                 for k in range(x.shape[0])])
            feats = query_features(model, cfg.model, x, qb, qt)
    lc, lp = head(feats)
    if causal:
        wt = torch.as_tensor(w, dtype=torch.float32).reshape(-1)
        ce_c = nn.functional.cross_entropy(lc.reshape(-1, cfg.n_count), target_c.reshape(-1), reduction="none")
        ce_p = nn.functional.cross_entropy(lp.reshape(-1, lp.shape[-1]), target_p.reshape(-1), reduction="none")
        loss = ((ce_c + cfg.phase_loss_weight * ce_p) * wt).sum() / wt.sum()
        if click_head is not None and cfg.click_loss_weight > 0:
            # a click completed within the last few ticks: positives are rare, so they are weighted to half the loss
            tgt = torch.as_tensor(click_event_targets(c, cfg.click_window_ticks))
            pos = float(tgt.mean().clamp(min=1e-4))
            ce_k = nn.functional.binary_cross_entropy_with_logits(click_head(feats), tgt, reduction="none")
            wk = torch.where(tgt > 0, 0.5 / pos, 0.5 / (1 - pos))
            loss = loss + cfg.click_loss_weight * (ce_k * wk).mean()
        return loss, float((lc.argmax(-1) == target_c).float().mean())
    tc, tp = target_c[qb, qt], target_p[qb, qt]
    loss = nn.functional.cross_entropy(lc, tc) + cfg.phase_loss_weight * nn.functional.cross_entropy(lp, tp)
    return loss, float((lc.argmax(-1) == tc).float().mean())


def run_readout(cfg: TrainConfig, model: nn.Module, head: Readout, opt: torch.optim.Optimizer,
                short_pool: Pool, long_pool: Pool, log: dict, start: int = 0, quiet: bool = True,
                on_checkpoint: Callable[[int], None] | None = None) -> None:
    """Readout steps `start` .. cfg.stage2_steps - 1; appends to ``log["stage2_loss"]`` / ``["stage2_count_acc"]``,
    sets ``log["samples_per_s"]["readout_short" | "readout_long"]`` and calls `on_checkpoint(steps done)` every
    cfg.ckpt_every steps."""
    params = [*(model.parameters() if cfg.finetune_encoder else []), *head.parameters()]
    # the auxiliary click head is a training signal only: its own optimiser, not saved (a resumed run starts it
    # afresh; it is relearnt within a few steps)
    click_head = click_opt = None
    if cfg.click_loss_weight > 0 and cfg.model not in NON_CAUSAL and cfg.finetune_encoder:
        torch.manual_seed(cfg.seed + 17)
        click_head = ClickEventHead(head.trunk[0].in_features)
        click_opt = torch.optim.Adam(click_head.parameters(), lr=cfg.lr)
    bar = progress(total=cfg.stage2_steps - start, desc=f"{cfg.model} readout", quiet=quiet)
    spent = {"readout_short": [0.0, 0], "readout_long": [0.0, 0]}
    model.train(cfg.finetune_encoder)
    for step in range(start, cfg.stage2_steps):
        for g in opt.param_groups:
            g["lr"] = readout_lr(cfg, step)
        rng = np.random.default_rng([cfg.seed, 2, step])
        t0 = time.perf_counter()
        short = step < cfg.short_steps
        pool, bs = (short_pool, cfg.batch_size) if short else (long_pool, cfg.long_batch)
        idx = draw_indices(pool, bs, rng, "readout (TrainConfig.batch_size / long_batch_size vs the episodes)")
        x, c, p, seg = sample_batch(pool, idx, rng, cfg.augment_config())
        loss, acc = readout_loss(cfg, model, head, x, c, p, seg, rng, click_head)
        opt.zero_grad()
        if click_opt is not None:
            click_opt.zero_grad()
            for g in click_opt.param_groups:
                g["lr"] = readout_lr(cfg, step)
        loss.backward()
        nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        if click_opt is not None:
            click_opt.step()
        cost = spent["readout_short" if short else "readout_long"]
        cost[0] += time.perf_counter() - t0
        cost[1] += len(idx)
        log["stage2_loss"].append(loss.item())
        log["stage2_count_acc"].append(acc)
        bar.set_postfix(loss=f"{loss.item():.3f}", acc=f"{acc:.2f}")
        bar.update()
        if on_checkpoint is not None and (step + 1) % cfg.ckpt_every == 0:
            on_checkpoint(step + 1)
    bar.close()
    for k, (sec, n) in spent.items():
        if n:
            log["samples_per_s"][k] = n / sec
