"""Closed-loop evaluation of a Stage-2 policy on a simulated task, and the scripted expert's ceiling.

Both use the same episodes: ``n_positions`` initial positions x ``n_trials`` trials (the paper's 10 x 5), with
seeds disjoint from the demonstrations'.
"""

from __future__ import annotations

import numpy as np
import torch


def eval_seeds(n_positions: int, n_trials: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(init seeds, trial seeds), (n_positions * n_trials,) each: every position repeated n_trials times."""
    init = np.repeat(np.arange(n_positions), n_trials) + 10_000 * (seed + 7)
    trial = np.arange(n_positions * n_trials) + 20_000 * (seed + 7)
    return init, trial


def evaluate(task, encoder, policy, n_positions: int, n_trials: int, seed: int) -> tuple[float, float, dict]:
    """Closed-loop rollouts: (global success, atomic success, outcome fractions), fractions in [0, 1].

    The encoder steps once per force tick (O(1) per tick, as on the device); the policy decides every
    ``ticks_per_step`` ticks from the camera feature, proprioception and the encoder's latest h_t.
    """
    vis, prop = task.reset(*eval_seeds(n_positions, n_trials, seed))
    B = n_positions * n_trials
    state = encoder.init_state(B)
    h = torch.zeros(B, encoder.feature_dim)
    valid = torch.zeros(B, dtype=torch.bool)
    policy.eval()
    with torch.no_grad():
        while not task.done.all():
            logits = policy(torch.from_numpy(vis), torch.from_numpy(prop), h, valid)
            force, vis, prop = task.step(logits.argmax(1).numpy())
            ft = torch.from_numpy(force)
            for k in range(ft.shape[1]):
                h, state = encoder.step(ft[:, k:k + 1], state)
            valid = torch.ones(B, dtype=torch.bool)
    glob, atomic = task.metrics()
    return float(glob.mean()), float(atomic.mean()), task.outcomes()


def expert_ceiling(task, n_positions: int, n_trials: int, seed: int) -> dict:
    """The scripted expert (true state) on the evaluation episodes: the best the metrics allow
    (fries: grasp misses and slips are physics, so atomic success stays below 1 even for it)."""
    task.reset(*eval_seeds(n_positions, n_trials, seed))
    while not task.done.all():
        task.step(task.expert_action())
    glob, atomic = task.metrics()
    return {"global_success": float(glob.mean()), "atomic_success": float(atomic.mean())}
