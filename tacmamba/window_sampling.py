"""Training and evaluation windows: generated episodes stacked into pools, and augmented batches drawn from them.

A pool holds N episodes of L ticks (100 Hz) with their count / phase labels and the automatic segmentation
of the *measured* force (the Stage-1 phases, which need no labels).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from tacbase.progress import progress
from tactile_data.augmentation import AugmentConfig, augment
from tactile_data.phase_segmentation import segment_index, segment_phases
from tactile_data.switch_curve_warp import SwitchWarp
from tactile_data.task_generators import BUTTON_PRESSES, GeneratorConfig, generate_episode

from .config import ConfigError

# the training pools are seeded independently of the model seed, so every model and seed of a comparison
# sees the same episodes
SHORT_POOL_SEED = 1001
LONG_POOL_SEED = 1000


@dataclass
class Pool:
    """Episodes stacked: ``force`` (N, L, 1) float32 [N], ``count`` / ``phase`` labels (N, L) int64, and
    ``segments`` (N, L) int64, the automatic segmentation of the measured force (the Stage-1 phases)."""

    force: np.ndarray
    count: np.ndarray
    phase: np.ndarray
    segments: np.ndarray

    def __len__(self) -> int:
        return int(self.force.shape[0])


def make_pool(task: str, n: int, ticks: int, seed: int, attempts_per_5000=(2, 5), desc: str | None = None,
              quiet: bool = True, curves=None, button_presses: str = "diverse",
              switch_warp_fraction: float = 0.0) -> Pool:
    """`n` generated episodes of `ticks` 100 Hz ticks of `task` (generator seed `seed`), stacked as a :class:`Pool`.

    `desc` labels a progress bar (drawn only when stderr is a terminal and not `quiet`); `curves` restricts the
    generator to those switch curves (default: all it uses), e.g. a leave-switches-out training side;
    `button_presses` names the button press process (:data:`tactile_data.task_generators.BUTTON_PRESSES`);
    `switch_warp_fraction` > 0 warps that share of the diverse process's switches
    (:mod:`tactile_data.switch_curve_warp`).
    """
    if int(n) < 1:
        raise ConfigError(f"make_pool: n = {n!r} episodes of {task!r}: expected at least 1 (no window to draw from)")
    if button_presses not in BUTTON_PRESSES:
        raise ConfigError(f"make_pool: button_presses = {button_presses!r}: expected one of {BUTTON_PRESSES}")
    rng = np.random.default_rng(seed)
    warp = SwitchWarp(fraction=switch_warp_fraction) if switch_warp_fraction > 0 else None
    gcfg = GeneratorConfig(task=task, length_ticks=ticks, attempts_per_5000=tuple(attempts_per_5000),
                           button_presses=button_presses, switch_warp=warp)
    xs, cs, ps, ss = [], [], [], []
    for _ in progress(range(n), desc=desc, quiet=quiet or desc is None):
        ep = generate_episode(gcfg, rng, curves)
        xs.append(ep.force_N)
        cs.append(ep.labels["label_count"])
        ps.append(ep.labels["label_phase"])
        ss.append(segment_index(segment_phases(ep.force_N)))
    return Pool(np.stack(xs)[..., None].astype(np.float32), np.stack(cs), np.stack(ps), np.stack(ss))


def make_pools(cfg, quiet: bool = True, curves=None) -> tuple[Pool, Pool]:
    """(short, long) training pools of a :class:`~tacmamba.train_config.TrainConfig`: dense short windows
    (Stage 1 and the first readout steps) and long windows of the evaluation's length; `curves` as in make_pool."""
    short = make_pool(cfg.task, cfg.n_short_episodes, cfg.short_window_ticks, SHORT_POOL_SEED,
                      cfg.short_attempts_per_5000, desc="short training windows", quiet=quiet, curves=curves,
                      button_presses=cfg.button_presses, switch_warp_fraction=cfg.switch_warp_fraction)
    long = make_pool(cfg.task, cfg.n_train_episodes, cfg.window_ticks, LONG_POOL_SEED, cfg.train_attempts_per_5000,
                     desc="long training windows", quiet=quiet, curves=curves, button_presses=cfg.button_presses,
                     switch_warp_fraction=cfg.switch_warp_fraction)
    return short, long


def draw_indices(pool: Pool, batch: int, rng: np.random.Generator, what: str) -> np.ndarray:
    """`batch` distinct episode indices of `pool`; a pool smaller than the batch is a named error."""
    if batch > len(pool):
        raise ConfigError(f"{what}: a batch of {batch} windows cannot be drawn from a pool of {len(pool)} episodes; "
                          "generate more episodes (--episodes) or use a smaller batch")
    return rng.choice(len(pool), batch, replace=False)


def sample_batch(pool: Pool, idx: np.ndarray, rng: np.random.Generator, aug: bool | AugmentConfig | None):
    """Windows `idx` of `pool`, augmented by `aug` (an :class:`AugmentConfig`; True = the default one; False /
    None = none): force (B, L, 1) float32 tensor [N] and count, phase, segment labels (B, L) int64 arrays (the
    labels follow the augmentation's time warps)."""
    x, c, p, s = pool.force[idx, :, 0], pool.count[idx], pool.phase[idx], pool.segments[idx]
    if aug:
        acfg = aug if isinstance(aug, AugmentConfig) else AugmentConfig()
        out = [augment(x[k], {"c": c[k], "p": p[k], "s": s[k]}, rng, acfg) for k in range(len(idx))]
        x = np.stack([o[0] for o in out])
        c, p, s = (np.stack([o[1][k] for o in out]) for k in ("c", "p", "s"))
    return torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))[..., None], c, p, s
