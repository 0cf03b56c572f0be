"""Checkpoints of a training run: encoder + readout + discriminator + both optimisers + the log, resumable.

The file is an ordinary encoder checkpoint (:mod:`tacmamba.checkpoint`) whose ``extra`` holds the training
config and step counters; :func:`load_training` checks that structure and names what is missing.
"""

from __future__ import annotations

import json

from .checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from .config import ConfigError
from .encoder import TacMambaEncoder
from .readout import Readout
from .temporal_discrimination import TemporalDiscriminator
from .train_config import TrainConfig

CHECKPOINT_KIND = "tacmamba-stage1+readout"


def save_training(path, cfg: TrainConfig, model: TacMambaEncoder, disc, head, opt1, opt2, log: dict,
                  stage1_step: int, stage2_step: int) -> None:
    """Write the whole training state to `path` atomically (steps done: `stage1_step`, `stage2_step`)."""
    extra = {"kind": CHECKPOINT_KIND, "train_config": cfg.to_dict(), "stage1_step": stage1_step,
             "stage2_step": stage2_step, "n_count": cfg.n_count, "log": log}
    save_checkpoint(path, model, extra=json.loads(json.dumps(extra)),
                    modules={"readout": head, "discriminator": disc, "opt1": opt1.state_dict(),
                             "opt2": opt2.state_dict()})


def load_training(path) -> tuple[TacMambaEncoder, Readout, dict]:
    """(encoder, readout, extra) from a checkpoint written by :func:`save_training`, both in eval mode.

    The readout maps features (..., feature_dim) to count logits (..., n_count) and phase logits (..., 4).
    """
    enc, extra = load_checkpoint(path)
    sd = extra.get("state_dicts", {})
    if not isinstance(sd, dict) or "readout" not in sd or "train_config" not in extra:
        raise CheckpointError(f"{path}: checkpoint has no readout (train one with `python -m tacmamba train`)")
    n_count = extra.get("n_count")
    if not isinstance(n_count, int) or isinstance(n_count, bool) or not 2 <= n_count <= 64:
        raise CheckpointError(f"{path}: extra.n_count = {n_count!r}: expected an integer in [2, 64]")
    head = Readout(enc.feature_dim, n_count)
    _load_state(path, "readout", head, sd["readout"])
    head.eval()
    return enc, head, extra


def _load_state(path, name: str, module, state) -> None:
    try:
        module.load_state_dict(state)
    except (RuntimeError, KeyError, TypeError, AttributeError, ValueError) as exc:
        # load_state_dict reports a missing key or a shape mismatch as RuntimeError; from a file that is bad input
        raise CheckpointError(f"{path}: state_dicts.{name} does not fit the model: "
                              f"{' '.join(str(exc).split())[:300]}") from None


def resume_state(path) -> tuple[TrainConfig, dict]:
    """Training config and the ``resume`` dict for :func:`tacmamba.training.train` from a checkpoint."""
    enc, head, extra = load_training(path)
    sd = extra["state_dicts"]
    try:
        cfg = TrainConfig.from_dict(extra["train_config"])
    except (ConfigError, TypeError) as exc:
        raise CheckpointError(f"{path}: extra.train_config is invalid: {exc}") from None
    missing = [k for k in ("discriminator", "opt1", "opt2") if k not in sd]
    missing += [k for k in ("log", "stage1_step", "stage2_step") if k not in extra]
    if missing:
        raise CheckpointError(f"{path}: cannot resume: the checkpoint lacks {missing}")
    disc = TemporalDiscriminator(enc.feature_dim)
    _load_state(path, "discriminator", disc, sd["discriminator"])
    steps = {}
    for k, hi in (("stage1_step", cfg.stage1_steps), ("stage2_step", cfg.stage2_steps)):
        v = extra[k]
        if not isinstance(v, int) or isinstance(v, bool) or not 0 <= v <= hi:
            raise CheckpointError(f"{path}: extra.{k} = {v!r}: expected an integer in [0, {hi}]")
        steps[k] = v
    log = extra["log"]
    if not isinstance(log, dict) or not all(isinstance(log.get(k), list) for k in
                                            ("stage1_loss", "stage1_acc", "stage2_loss", "stage2_count_acc")):
        raise CheckpointError(f"{path}: extra.log is not a training log (loss and accuracy lists)")
    return cfg, {"model": enc.state_dict(), "discriminator": disc.state_dict(), "readout": head.state_dict(),
                 "opt1": sd["opt1"], "opt2": sd["opt2"], "log": log, **steps}
