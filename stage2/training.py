"""Behaviour cloning of the stand-in VLA on embedded expert demonstrations, one variant at a time.

``vision_only`` masks z_tac out and samples uniformly; ``tactile_uniform`` uses z_tac with standard uniform
sampling; ``tactile_phase_uniform`` uses z_tac with Phase-Uniform Sampling (Eq. 2, ``stage2.phase_sampling``).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import torch

from stage2.config import BenchConfig
from stage2.phase_sampling import StepSampler
from stage2.policy import StandInVLA
from vla_adapter.demo_features import DemoFeatures


def train_checkpoints(variant: str, features: DemoFeatures, task, feature_dim: int, cfg: BenchConfig,
                      on_step=None) -> Iterator[tuple[int, StandInVLA, float]]:
    """Train one policy; at each of ``cfg.train_steps`` yield (steps so far, the policy, mean loss of the
    last 100 steps [nats]). `on_step()` is called after every optimiser step (progress)."""
    torch.manual_seed(cfg.seed + 101)
    policy = StandInVLA(task.visual_dim, task.proprio_dim, feature_dim, task.n_actions, width=cfg.width,
                        use_tactile=variant != "vision_only")
    scheme = "phase_uniform" if variant == "tactile_phase_uniform" else "uniform"
    d = features.demos
    sampler = StepSampler(d.segments, scheme, seed=cfg.seed + 202)
    opt = torch.optim.AdamW(policy.parameters(), lr=cfg.lr, weight_decay=1e-4)
    data = [torch.from_numpy(x) for x in (d.vis, d.prop, features.h, features.h_valid, d.action)]
    losses: list[float] = []
    step = 0
    for target in cfg.train_steps:
        policy.train()
        while step < target:
            idx = torch.from_numpy(sampler.sample(cfg.batch_size))
            v, p, h, ok, a = (x[idx] for x in data)
            loss = torch.nn.functional.cross_entropy(policy(v, p, h, ok), a)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(loss.item())
            step += 1
            if on_step is not None:
                on_step()
        yield target, policy, float(np.mean(losses[-100:]))
