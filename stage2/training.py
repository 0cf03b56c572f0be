"""Behaviour cloning of the stand-in VLA on embedded expert demonstrations, one variant and seed at a time.

``vision_only`` masks z_tac out and samples uniformly; ``tactile_uniform`` uses z_tac (the frozen encoder's h_t)
with standard uniform sampling; ``tactile_phase_uniform`` uses z_tac with Phase-Uniform Sampling (Eq. 2,
``stage2.phase_sampling``); ``true_state`` puts the simulator's ground-truth count / phase where h_t goes (same
projector, same uniform sampling): the ceiling of the policy and the task. One run per (variant, seed): AdamW
with a cosine learning rate from ``lr`` to ``lr * lr_final_frac`` over the last checkpoint's steps; the earlier
checkpoints are snapshots of that run.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import torch

from stage2.config import BenchConfig
from stage2.phase_sampling import StepSampler
from stage2.policy import StandInVLA


@dataclass(frozen=True)
class PolicyData:
    """Training rows (N = decisions over all demonstrations): vis (N, V), prop (N, P), state (N, D) float32 what
    fills the z_tac token (h_t or the true state), state_valid (N,) bool, action (N,) int64, and per demonstration
    the phase id of each decision (what Phase-Uniform Sampling draws from)."""

    vis: np.ndarray
    prop: np.ndarray
    state: np.ndarray
    state_valid: np.ndarray
    action: np.ndarray
    phases: list[np.ndarray]


def cosine_lr(cfg: BenchConfig, step: int) -> float:
    """Learning rate at optimiser step `step` (0-based) of a run to ``cfg.train_steps[-1]`` steps."""
    frac = step / max(1, cfg.train_steps[-1] - 1)
    return cfg.lr * (cfg.lr_final_frac + (1 - cfg.lr_final_frac) * 0.5 * (1 + math.cos(math.pi * frac)))


def train_checkpoints(variant: str, data: PolicyData, task, cfg: BenchConfig, seed: int,
                      on_step=None) -> Iterator[tuple[int, StandInVLA, float]]:
    """Train one policy; at each of ``cfg.train_steps`` yield (steps so far, the policy, mean loss of the
    last 100 steps [nats]). `on_step()` is called after every optimiser step (progress)."""
    torch.manual_seed(seed + 101)
    policy = StandInVLA(task.visual_dim, task.proprio_dim, data.state.shape[1], task.n_actions, width=cfg.width,
                        use_tactile=variant != "vision_only")
    scheme = "phase_uniform" if variant == "tactile_phase_uniform" else "uniform"
    sampler = StepSampler(data.phases, scheme, seed=seed + 202)
    opt = torch.optim.AdamW(policy.parameters(), lr=cfg.lr, weight_decay=1e-4)
    tensors = [torch.from_numpy(x) for x in (data.vis, data.prop, data.state, data.state_valid, data.action)]
    losses: list[float] = []
    step = 0
    for target in cfg.train_steps:
        policy.train()
        while step < target:
            for g in opt.param_groups:
                g["lr"] = cosine_lr(cfg, step)
            idx = torch.from_numpy(sampler.sample(cfg.batch_size))
            v, p, h, ok, a = (x[idx] for x in tensors)
            loss = torch.nn.functional.cross_entropy(policy(v, p, h, ok), a)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(loss.item())
            step += 1
            if on_step is not None:
                on_step()
        yield target, policy, float(np.mean(losses[-100:]))
