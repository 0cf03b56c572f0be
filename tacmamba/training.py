"""Two-step training of a tactile encoder on generated task data, and its evaluation.

1. Stage 1 - Ternary Temporal Discrimination (:mod:`tacmamba.temporal_discrimination`, Eq. 3) on the
   automatic phase segmentation of the *measured* force (no labels).
2. Readout - a small head (:mod:`tacmamba.readout`) predicts the event count and phase at every tick;
   ticks are weighted by Phase-Uniform Sampling (Eq. 4). The encoder is fine-tuned with it unless
   ``finetune_encoder`` is False (then only the head learns, on frozen Stage-1 features).

The same protocol runs TacMamba and every baseline of :mod:`tacmamba.baselines`. Causal models give all
per-tick features in one pass (``model(x)``, no Python loop over time); the non-causal Bi-LSTM is
queried the way it would be deployed, ``history_feature(x[:, :t+1])`` per query tick.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from torch import nn

from tactile_data.augmentation import AugmentConfig, augment
from tactile_data.errors import TactileDataError
from tactile_data.phase_segmentation import segment_index, segment_phases
from tactile_data.task_generators import TASKS, GeneratorConfig, generate_episode

from .baselines import BASELINES, build_baseline
from .config import EncoderConfig
from .encoder import TacMambaEncoder
from .readout import Readout, clip_count, readout_tick_weights
from .temporal_discrimination import TemporalDiscriminator, discrimination_loss, sample_balanced_pairs

MODELS = ("tacmamba", *BASELINES)
NON_CAUSAL = ("bilstm",)


@dataclass(frozen=True)
class TrainConfig:
    """Sizes and budgets. Windows in ticks of the 100 Hz stream; lr for Adam."""

    task: str = "button"
    model: str = "tacmamba"
    d_model: int = 16
    n_layers: int = 2
    d_state: int = 8
    revin: str = "none"                  # RevIN mode of every model's front end (EncoderConfig.revin)
    # TacMamba's smallest initial Delta (EncoderConfig.dt_min). 1e-5 held counts longer under the first,
    # short budget, but with the full recipe the encoder's own 1e-4 scored as well (96.8% vs 96.1% on the
    # validation episodes, benchmarks/readout_recipe_study.py), so the default is kept.
    dt_min: float = 1e-4
    # TacMamba's Delta rank (EncoderConfig.dt_rank). The auto rank ceil(16 / 16) = 1 drives all 32
    # channels' Delta (the write gate) from one scalar; rank 4 costs 384 parameters and scored 83.1%
    # against 82.0% in one paired run of the old budget (within seed noise, kept as the cheaper bet).
    dt_rank: int = 4
    baseline_kwargs: tuple = ()          # ((name, value), ...) passed to the baseline constructor
    window_ticks: int = 5000             # long training windows: the evaluation's length and event density
    train_attempts_per_5000: tuple[int, int] = (2, 6)
    n_train_episodes: int = 64
    # curriculum: Stage 1 and the first `short_steps` readout steps use short, dense windows (fast steps
    # that teach event detection: 3-6 presses per 1000-tick window, so counts up to ~7 appear), the
    # rest the long windows (long idle gaps teach retention). Most of the budget goes to the short
    # windows: a 1000-tick step costs ~1/4 of a 5000-tick one and holds about as many presses.
    short_window_ticks: int = 1000
    short_attempts_per_5000: tuple[int, int] = (15, 30)
    n_short_episodes: int = 512
    short_steps: int = 1500
    batch_size: int = 4
    long_batch_size: int = 2             # batch of the long-window readout steps (0 = batch_size)
    stage1_steps: int = 20
    stage2_steps: int = 1800             # readout steps in all (short_steps of them on short windows)
    lr: float = 1e-2                     # 5e-3 left one of two seeds counting overshoots / failed presses
    lr_final_frac: float = 0.1           # cosine decay of the readout-stage learning rate to lr * this
    pairs_per_class: int = 16
    noncausal_pairs_per_class: int = 2
    noncausal_queries: int = 8
    n_count: int = 8
    phase_loss_weight: float = 0.3
    # readout tick weights: (1 - u) * Phase-Uniform (Eq. 4) + u * uniform (readout_tick_weights)
    uniform_tick_weight: float = 0.5
    finetune_encoder: bool = True
    use_augmentation: bool = True
    seed: int = 0
    eval_episodes: int = 16
    eval_ticks: int = 5000
    eval_queries_per_episode: int = 100
    ckpt_every: int = 50

    def __post_init__(self):
        if self.task not in TASKS:
            raise TactileDataError(f"TrainConfig.task={self.task!r} must be one of {TASKS}")
        if self.model not in MODELS:
            raise TactileDataError(f"TrainConfig.model={self.model!r} must be one of {MODELS}")
        for n in ("d_model", "n_layers", "d_state", "batch_size", "pairs_per_class", "noncausal_pairs_per_class",
                  "noncausal_queries", "eval_episodes", "eval_queries_per_episode", "ckpt_every", "n_train_episodes"):
            if int(getattr(self, n)) < 1:
                raise TactileDataError(f"TrainConfig.{n}={getattr(self, n)!r} must be >= 1")
        if int(self.long_batch_size) < 0:
            raise TactileDataError(f"TrainConfig.long_batch_size={self.long_batch_size!r} must be >= 0")
        if int(self.short_window_ticks) < 500:
            raise TactileDataError(f"TrainConfig.short_window_ticks={self.short_window_ticks!r} must be >= 500")
        for n in ("stage1_steps", "stage2_steps", "short_steps"):
            if int(getattr(self, n)) < 0:
                raise TactileDataError(f"TrainConfig.{n}={getattr(self, n)!r} must be >= 0")
        if int(self.window_ticks) < 500 or int(self.eval_ticks) < 500:
            raise TactileDataError(f"TrainConfig.window_ticks={self.window_ticks!r} and eval_ticks="
                                   f"{self.eval_ticks!r} must be >= 500")
        from .config import REVIN_MODES
        if self.revin not in REVIN_MODES:
            raise TactileDataError(f"TrainConfig.revin={self.revin!r} must be one of {REVIN_MODES}")
        if not 2 <= int(self.n_count) <= 64:
            raise TactileDataError(f"TrainConfig.n_count={self.n_count!r} must be in [2, 64]")
        if not 0 <= self.uniform_tick_weight <= 1:
            raise TactileDataError(f"TrainConfig.uniform_tick_weight={self.uniform_tick_weight!r} must be in [0, 1]")
        if not 0 < self.dt_min < 0.1:
            raise TactileDataError(f"TrainConfig.dt_min={self.dt_min!r} must be in (0, 0.1)")
        if not 0 < self.lr_final_frac <= 1:
            raise TactileDataError(f"TrainConfig.lr_final_frac={self.lr_final_frac!r} must be in (0, 1]")
        if not (math.isfinite(self.lr) and self.lr > 0):
            raise TactileDataError(f"TrainConfig.lr={self.lr!r} must be > 0")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["baseline_kwargs"] = [list(kv) for kv in self.baseline_kwargs]
        d["train_attempts_per_5000"] = list(self.train_attempts_per_5000)
        d["short_attempts_per_5000"] = list(self.short_attempts_per_5000)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        d = dict(d)
        d["baseline_kwargs"] = tuple(tuple(kv) for kv in d.get("baseline_kwargs", ()))
        for k in ("train_attempts_per_5000", "short_attempts_per_5000"):
            if k in d:
                d[k] = tuple(d[k])
        return cls(**d)


def build_model(cfg: TrainConfig) -> nn.Module:
    if cfg.model == "tacmamba":
        return TacMambaEncoder(EncoderConfig(d_model=cfg.d_model, n_layers=cfg.n_layers, d_state=cfg.d_state,
                                             revin=cfg.revin, dt_min=cfg.dt_min,
                                             dt_rank=cfg.dt_rank))
    model = build_baseline(cfg.model, **dict(cfg.baseline_kwargs))
    if cfg.revin != "streaming":
        # same front end as TacMamba: the baselines are built with streaming RevIN, so swap in the
        # shared ChannelFrontEnd with this RevIN mode (same embedding width)
        from .baselines.front_end import ChannelFrontEnd
        front = model.front
        model.front = ChannelFrontEnd(front.n_channels, front.embed.out_features, EncoderConfig(revin=cfg.revin))
    return model


def n_params(m: nn.Module) -> int:
    return sum(p.numel() for p in m.parameters())


# ----------------------------------------------------------------------------- data

@dataclass
class Pool:
    """Episodes stacked: force (N, L, 1) float32, count/phase labels (N, L) int64, segments (N, L) int64
    from the automatic segmentation of the measured force (the Stage-1 phases)."""

    force: np.ndarray
    count: np.ndarray
    phase: np.ndarray
    segments: np.ndarray


def make_pool(task: str, n: int, ticks: int, seed: int, attempts_per_5000=(2, 5), desc: str | None = None) -> Pool:
    rng = np.random.default_rng(seed)
    gcfg = GeneratorConfig(task=task, length_ticks=ticks, attempts_per_5000=tuple(attempts_per_5000))
    xs, cs, ps, ss = [], [], [], []
    it = range(n)
    if desc:
        from tqdm import tqdm
        it = tqdm(it, desc=desc, leave=False)
    for _ in it:
        ep = generate_episode(gcfg, rng)
        xs.append(ep.force_N)
        cs.append(ep.labels["label_count"])
        ps.append(ep.labels["label_phase"])
        ss.append(segment_index(segment_phases(ep.force_N)))
    return Pool(np.stack(xs)[..., None].astype(np.float32), np.stack(cs), np.stack(ps), np.stack(ss))


def _batch(pool: Pool, idx: np.ndarray, rng: np.random.Generator, use_aug: bool):
    x, c, p, s = pool.force[idx, :, 0], pool.count[idx], pool.phase[idx], pool.segments[idx]
    if use_aug:
        acfg = AugmentConfig()
        out = [augment(x[k], {"c": c[k], "p": p[k], "s": s[k]}, rng, acfg) for k in range(len(idx))]
        x = np.stack([o[0] for o in out])
        c, p, s = (np.stack([o[1][k] for o in out]) for k in ("c", "p", "s"))
    return torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))[..., None], c, p, s


# ----------------------------------------------------------------------------- features

def query_features(model: nn.Module, name: str, x: torch.Tensor, b: np.ndarray, t: np.ndarray) -> torch.Tensor:
    """Features at (window b, tick t) pairs as the deployed model would output them: (Q, F)."""
    if name not in NON_CAUSAL:
        feats = model(x)
        return feats[torch.as_tensor(b), torch.as_tensor(t)]
    out = [model.history_feature(x[bi: bi + 1, : ti + 1])[0] for bi, ti in zip(b.tolist(), t.tolist())]
    return torch.stack(out)


# ----------------------------------------------------------------------------- training

@dataclass
class TrainResult:
    model: nn.Module
    readout: Readout
    discriminator: TemporalDiscriminator
    log: dict = field(default_factory=dict)


def _progress(total: int, desc: str, enabled: bool):
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, disable=not enabled, leave=False, dynamic_ncols=True)


def make_pools(cfg: TrainConfig, progress: bool = False) -> tuple[Pool, Pool]:
    """(short, long) training pools of :class:`TrainConfig` (seeded independently of the model seed, so
    every model and seed of a comparison sees the same episodes)."""
    short = make_pool(cfg.task, cfg.n_short_episodes, cfg.short_window_ticks, 1001, cfg.short_attempts_per_5000,
                      desc="short training windows" if progress else None)
    long = make_pool(cfg.task, cfg.n_train_episodes, cfg.window_ticks, 1000, cfg.train_attempts_per_5000,
                     desc="long training windows" if progress else None)
    return short, long


def train(cfg: TrainConfig, progress: bool = True, checkpoint_path: str | Path | None = None,
          resume: dict | None = None, pools: tuple[Pool, Pool] | None = None) -> TrainResult:
    """Stage 1 then readout training. ``resume`` is a dict saved by :func:`save_training` (continue from
    its step); ``checkpoint_path`` (TacMamba only) gets a checkpoint every ``ckpt_every`` steps."""
    torch.manual_seed(cfg.seed)
    model = build_model(cfg)
    disc = TemporalDiscriminator(model.feature_dim)
    head = Readout(model.feature_dim, cfg.n_count)
    opt1 = torch.optim.Adam([*model.parameters(), *disc.parameters()], lr=cfg.lr)
    enc_params = list(model.parameters()) if cfg.finetune_encoder else []
    opt2 = torch.optim.Adam([*enc_params, *head.parameters()], lr=cfg.lr)
    log = {"stage1_loss": [], "stage1_acc": [], "stage2_loss": [], "stage2_count_acc": [],
           "samples_per_s": {}, "params": n_params(model)}
    start1 = start2 = 0
    if resume:
        model.load_state_dict(resume["model"])
        disc.load_state_dict(resume["discriminator"])
        head.load_state_dict(resume["readout"])
        opt1.load_state_dict(resume["opt1"])
        opt2.load_state_dict(resume["opt2"])
        log = resume["log"]
        start1, start2 = resume["stage1_step"], resume["stage2_step"]
    short_pool, long_pool = pools if pools is not None else make_pools(cfg, progress)
    causal = cfg.model not in NON_CAUSAL
    ppc = cfg.pairs_per_class if causal else cfg.noncausal_pairs_per_class

    def ckpt(s1, s2):
        if checkpoint_path is not None and isinstance(model, TacMambaEncoder):
            save_training(checkpoint_path, cfg, model, disc, head, opt1, opt2, log, s1, s2)

    # ---- Stage 1: ternary temporal discrimination (Eq. 3) with Relation-Balanced Sampling
    model.train()
    bar = _progress(cfg.stage1_steps - start1, f"{cfg.model} stage 1", progress)
    t0, n_seen = time.perf_counter(), 0
    for step in range(start1, cfg.stage1_steps):
        step_rng = np.random.default_rng([cfg.seed, 1, step])
        pool = short_pool
        idx = step_rng.choice(len(pool.force), cfg.batch_size, replace=False)
        x, _, _, seg = _batch(pool, idx, step_rng, cfg.use_augmentation)
        b, i, j, y = sample_balanced_pairs(seg, ppc, step_rng)
        if causal:
            feats = model(x)
            hi, hj = feats[torch.as_tensor(b), torch.as_tensor(i)], feats[torch.as_tensor(b), torch.as_tensor(j)]
        else:
            hi = query_features(model, cfg.model, x, b, i)
            hj = query_features(model, cfg.model, x, b, j)
        loss, acc = discrimination_loss(disc, hi, hj, torch.as_tensor(y))
        opt1.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_([*model.parameters(), *disc.parameters()], 1.0)
        opt1.step()
        n_seen += len(idx)
        log["stage1_loss"].append(loss.item())
        log["stage1_acc"].append(acc)
        bar.set_postfix(loss=f"{loss.item():.3f}", acc=f"{acc:.2f}")
        bar.update()
        if (step + 1) % cfg.ckpt_every == 0:
            ckpt(step + 1, 0)
    bar.close()
    if cfg.stage1_steps > start1:
        log["samples_per_s"]["stage1"] = n_seen / (time.perf_counter() - t0)

    # ---- readout (count + phase), ticks weighted by Phase-Uniform Sampling (Eq. 4)
    bar = _progress(cfg.stage2_steps - start2, f"{cfg.model} readout", progress)
    spent = {"readout_short": [0.0, 0], "readout_long": [0.0, 0]}
    model.train(cfg.finetune_encoder)
    for step in range(start2, cfg.stage2_steps):
        frac = step / max(1, cfg.stage2_steps - 1)
        for g in opt2.param_groups:
            g["lr"] = cfg.lr * (cfg.lr_final_frac + (1 - cfg.lr_final_frac) * 0.5 * (1 + math.cos(math.pi * frac)))
        step_rng = np.random.default_rng([cfg.seed, 2, step])
        t0 = time.perf_counter()
        pool = short_pool if step < cfg.short_steps else long_pool
        bs = cfg.batch_size if pool is short_pool or cfg.long_batch_size < 1 else cfg.long_batch_size
        idx = step_rng.choice(len(pool.force), bs, replace=False)
        x, c, p, seg = _batch(pool, idx, step_rng, cfg.use_augmentation)
        w = readout_tick_weights(seg, cfg.uniform_tick_weight)
        target_c = torch.as_tensor(clip_count(c, cfg.n_count))
        target_p = torch.as_tensor(p)
        with torch.set_grad_enabled(cfg.finetune_encoder):
            if causal:
                feats = model(x)
            else:
                qb = np.repeat(np.arange(len(idx)), cfg.noncausal_queries)
                qt = np.concatenate([step_rng.choice(w.shape[1], cfg.noncausal_queries, p=w[k] / w[k].sum())
                                     for k in range(len(idx))])
                feats = query_features(model, cfg.model, x, qb, qt)
        lc, lp = head(feats)
        if causal:
            wt = torch.as_tensor(w, dtype=torch.float32)
            ce_c = nn.functional.cross_entropy(lc.reshape(-1, cfg.n_count), target_c.reshape(-1), reduction="none")
            ce_p = nn.functional.cross_entropy(lp.reshape(-1, 4), target_p.reshape(-1), reduction="none")
            loss = ((ce_c + cfg.phase_loss_weight * ce_p) * wt.reshape(-1)).sum() / wt.sum()
            acc = float((lc.argmax(-1) == target_c).float().mean())
        else:
            tc, tp = target_c[qb, qt], target_p[qb, qt]
            loss = nn.functional.cross_entropy(lc, tc) + cfg.phase_loss_weight * nn.functional.cross_entropy(lp, tp)
            acc = float((lc.argmax(-1) == tc).float().mean())
        opt2.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_([*enc_params, *head.parameters()], 1.0)
        opt2.step()
        acc_t = spent["readout_short" if pool is short_pool else "readout_long"]
        acc_t[0] += time.perf_counter() - t0
        acc_t[1] += len(idx)
        log["stage2_loss"].append(loss.item())
        log["stage2_count_acc"].append(acc)
        bar.set_postfix(loss=f"{loss.item():.3f}", acc=f"{acc:.2f}")
        bar.update()
        if (step + 1) % cfg.ckpt_every == 0:
            ckpt(cfg.stage1_steps, step + 1)
    bar.close()
    for k, (sec, n) in spent.items():
        if n:
            log["samples_per_s"][k] = n / sec
    log["window_ticks"] = cfg.window_ticks
    log["short_window_ticks"] = cfg.short_window_ticks
    ckpt(cfg.stage1_steps, cfg.stage2_steps)
    model.eval()
    return TrainResult(model=model, readout=head, discriminator=disc, log=log)


# ----------------------------------------------------------------------------- evaluation

@torch.no_grad()
def predict_counts(model: nn.Module, head: Readout, force: np.ndarray, name: str = "tacmamba") -> tuple[np.ndarray,
                                                                                                         np.ndarray]:
    """Per-tick predicted count and phase for force (B, L) or (B, L, C) [N] with a causal model."""
    if name in NON_CAUSAL:
        raise TactileDataError(f"predict_counts: {name} is not causal; use evaluate() (query ticks)")
    x = torch.as_tensor(np.asarray(force, dtype=np.float32))
    x = x[..., None] if x.ndim == 2 else x
    model.eval()
    lc, lp = head(model(x))
    return lc.argmax(-1).numpy().astype(np.int64), lp.argmax(-1).numpy().astype(np.int64)


@torch.no_grad()
def evaluate(model: nn.Module, head: Readout, name: str, pool: Pool, n_count: int, queries: int,
             seed: int = 0, progress: bool = False) -> dict:
    """Count accuracy at ``queries`` uniformly drawn query ticks per episode (same ticks for every model),
    plus all-tick count/phase accuracy for causal models."""
    model.eval()
    rng = np.random.default_rng([seed, 77])
    N, L = pool.count.shape
    qt = np.stack([np.sort(rng.choice(L, queries, replace=False)) for _ in range(N)])
    correct, total, all_c, all_p, n_all = 0, 0, 0, 0, 0
    from tqdm import tqdm
    for k in tqdm(range(N), desc=f"{name} eval", disable=not progress, leave=False):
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


# ----------------------------------------------------------------------------- checkpoints

def save_training(path, cfg: TrainConfig, model: TacMambaEncoder, disc, head, opt1, opt2, log: dict,
                  stage1_step: int, stage2_step: int) -> None:
    from .checkpoint import save_checkpoint
    extra = {"kind": "tacmamba-stage1+readout", "train_config": cfg.to_dict(), "stage1_step": stage1_step,
             "stage2_step": stage2_step, "n_count": cfg.n_count, "log": log}
    save_checkpoint(path, model, extra=json.loads(json.dumps(extra)),
                    modules={"readout": head, "discriminator": disc, "opt1": opt1.state_dict(),
                             "opt2": opt2.state_dict()})


def load_training(path) -> tuple[TacMambaEncoder, Readout, dict]:
    """(encoder, readout, extra) from a checkpoint written by :func:`save_training`."""
    from .checkpoint import load_checkpoint
    enc, extra = load_checkpoint(path)
    sd = extra.get("state_dicts", {})
    if "readout" not in sd or "train_config" not in extra:
        raise TactileDataError(f"{path}: checkpoint has no readout (train it with `python -m tacmamba train`)")
    head = Readout(enc.feature_dim, int(extra["n_count"]))
    head.load_state_dict(sd["readout"])
    head.eval()
    return enc, head, extra


def resume_state(path) -> tuple[TrainConfig, dict]:
    """Training config and the ``resume`` dict for :func:`train` from a checkpoint."""
    enc, head, extra = load_training(path)
    sd = extra["state_dicts"]
    cfg = TrainConfig.from_dict(extra["train_config"])
    disc = TemporalDiscriminator(enc.feature_dim)
    disc.load_state_dict(sd["discriminator"])
    return cfg, {"model": enc.state_dict(), "discriminator": disc.state_dict(), "readout": head.state_dict(),
                 "opt1": sd["opt1"], "opt2": sd["opt2"], "log": extra["log"],
                 "stage1_step": int(extra["stage1_step"]), "stage2_step": int(extra["stage2_step"])}


def with_overrides(cfg: TrainConfig, **kw) -> TrainConfig:
    return replace(cfg, **{k: v for k, v in kw.items() if v is not None})
