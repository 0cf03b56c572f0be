"""A training run of a tactile encoder on generated task data: Stage 1, then the readout, with checkpoints.

1. Stage 1 - Ternary Temporal Discrimination (:mod:`tacmamba.stage1_training`, Eq. 3) on the automatic phase
   segmentation of the *measured* force (no labels).
2. Readout - a small head (:mod:`tacmamba.readout_training`) predicts the event count and phase at every tick,
   ticks weighted by Phase-Uniform Sampling (Eq. 4).

The same protocol trains TacMamba and every baseline of :mod:`tacmamba.baselines`; the recipe is a
:class:`~tacmamba.train_config.TrainConfig`, the windows come from :mod:`tacmamba.window_sampling`, and the
held-out score from :mod:`tacmamba.evaluation`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch import nn

from .encoder import TacMambaEncoder
from .readout import Readout
from .readout_training import run_readout
from .stage1_training import run_stage1
from .temporal_discrimination import TemporalDiscriminator
from .train_config import TrainConfig, build_model, n_params
from .training_checkpoint import save_training
from .window_sampling import Pool, make_pools


@dataclass
class TrainResult:
    """The trained model (eval mode), its readout and Stage-1 discriminator, and the training log."""

    model: nn.Module
    readout: Readout
    discriminator: TemporalDiscriminator
    log: dict = field(default_factory=dict)


@dataclass
class _Run:
    cfg: TrainConfig
    model: nn.Module
    disc: TemporalDiscriminator
    head: Readout
    opt1: torch.optim.Optimizer
    opt2: torch.optim.Optimizer
    log: dict
    stage1_done: int = 0
    stage2_done: int = 0


def build_optimizers(cfg: TrainConfig, model: nn.Module, disc: TemporalDiscriminator,
                     head: Readout) -> tuple[torch.optim.Optimizer, torch.optim.Optimizer]:
    """(Stage-1 Adam over encoder + discriminator, readout Adam over the head and, when fine-tuned, the encoder):
    the optimisers whose states a training checkpoint holds."""
    opt1 = torch.optim.Adam([*model.parameters(), *disc.parameters()], lr=cfg.lr)
    enc_params = list(model.parameters()) if cfg.finetune_encoder else []
    return opt1, torch.optim.Adam([*enc_params, *head.parameters()], lr=cfg.lr)


def _build_run(cfg: TrainConfig, resume: dict | None, init: dict | None = None) -> _Run:
    """Models and optimisers for `cfg`, fresh (seeded by cfg.seed, weights from ``init`` where given) or restored
    from a ``resume`` dict."""
    torch.manual_seed(cfg.seed)
    model = build_model(cfg)
    disc = TemporalDiscriminator(model.feature_dim)
    head = Readout(model.feature_dim, cfg.n_count)
    for name, module in (("model", model), ("discriminator", disc), ("readout", head)):
        if init and name in init:
            module.load_state_dict(init[name])
    opt1, opt2 = build_optimizers(cfg, model, disc, head)
    log = {"stage1_loss": [], "stage1_acc": [], "stage2_loss": [], "stage2_count_acc": [],
           "samples_per_s": {}, "params": n_params(model)}
    run = _Run(cfg, model, disc, head, opt1, opt2, log)
    if resume:
        model.load_state_dict(resume["model"])
        disc.load_state_dict(resume["discriminator"])
        head.load_state_dict(resume["readout"])
        opt1.load_state_dict(resume["opt1"])
        opt2.load_state_dict(resume["opt2"])
        run.log = resume["log"]
        run.stage1_done, run.stage2_done = resume["stage1_step"], resume["stage2_step"]
    return run


def _checkpointer(run: _Run, path: str | Path | None):
    """save(stage1_steps_done, stage2_steps_done), a no-op without a path or for a baseline model."""
    def save(s1: int, s2: int) -> None:
        if path is not None and isinstance(run.model, TacMambaEncoder):
            save_training(path, run.cfg, run.model, run.disc, run.head, run.opt1, run.opt2, run.log, s1, s2)
    return save


def train(cfg: TrainConfig, progress: bool = True, checkpoint_path: str | Path | None = None,
          resume: dict | None = None, pools: tuple[Pool, Pool] | None = None, stage1_pool: Pool | None = None,
          init: dict | None = None, log_extra: dict | None = None) -> TrainResult:
    """Stage 1 then readout training of the model `cfg` names, on `pools` (default: :func:`make_pools`).

    ``resume`` is a dict from :func:`~tacmamba.training_checkpoint.resume_state` (continue from its steps);
    ``checkpoint_path`` (TacMamba only) gets the whole training state every ``cfg.ckpt_every`` steps and at
    the end. `progress` draws bars (only when stderr is a terminal). ``stage1_pool`` gives Stage 1 its own windows
    (default: the short readout pool; recordings train Stage 1 on unlabelled windows too); ``init`` holds state
    dicts (``model`` and optionally ``discriminator`` / ``readout``) a fresh run starts from (fine-tuning);
    ``log_extra`` is merged into a fresh run's log (kept in its checkpoints).
    """
    quiet = not progress
    run = _build_run(cfg, resume, init)
    if resume is None and log_extra:
        run.log.update(log_extra)
    save = _checkpointer(run, checkpoint_path)
    short_pool, long_pool = pools if pools is not None else make_pools(cfg, quiet=quiet)
    run_stage1(cfg, run.model, run.disc, run.opt1, stage1_pool if stage1_pool is not None else short_pool, run.log,
               start=run.stage1_done, quiet=quiet, on_checkpoint=lambda s1: save(s1, 0))
    run_readout(cfg, run.model, run.head, run.opt2, short_pool, long_pool, run.log, start=run.stage2_done,
                quiet=quiet, on_checkpoint=lambda s2: save(cfg.stage1_steps, s2))
    run.log["window_ticks"] = cfg.window_ticks
    run.log["short_window_ticks"] = cfg.short_window_ticks
    save(cfg.stage1_steps, cfg.stage2_steps)
    run.model.eval()
    return TrainResult(model=run.model, readout=run.head, discriminator=run.disc, log=run.log)
