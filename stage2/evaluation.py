"""Closed-loop evaluation of a Stage-2 policy on a simulated task, and the scripted expert on the same episodes.

Episodes: ``n_positions`` initial positions x ``n_trials`` trials, with seeds disjoint from the demonstrations'
and the same for every training seed and variant (paired comparisons; the intervals resample positions).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from tacmamba.packed_step import PackedStep

# The encoder's step in the rollouts: at a batch of 150 rollouts the packed step takes 2/3 of the reference
# `encoder.step`'s time and the chunked scan twice it; its features are within 1e-6 of the reference's.
ENCODER_STEP = "packed float step (tacmamba.packed_step.PackedStep)"


def eval_seeds(n_positions: int, n_trials: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(init seeds, trial seeds), (n_positions * n_trials,) each: every position repeated n_trials times."""
    init = np.repeat(np.arange(n_positions), n_trials) + 10_000 * (seed + 7)
    trial = np.arange(n_positions * n_trials) + 20_000 * (seed + 7)
    return init, trial


@dataclass(frozen=True)
class Rollouts:
    """Per episode: global (B,) bool, atomic (B,) float in [0, 1], position (B,) int initial-position index; and
    the task's outcome fractions."""

    global_ok: np.ndarray
    atomic: np.ndarray
    position: np.ndarray
    outcomes: dict


def _subset(state, idx: torch.Tensor):
    """The encoder state of the episodes `idx` (one force channel: batch * C = batch in every tensor)."""
    return type(state)(revin=state.revin[idx], conv=tuple(c[idx] for c in state.conv),
                       ssm=tuple(x[idx] for x in state.ssm))


def evaluate(task, policy, source: str, encoder, n_positions: int, n_trials: int, seed: int) -> Rollouts:
    """Closed-loop rollouts of `policy` whose z_tac token is filled from `source`: "encoder" (the frozen encoder
    steps once per force tick through ENCODER_STEP, O(1) per tick as on the device, and the policy reads its latest
    h_t at each decision), "true_state" (the simulator's ground truth), "none" (vision only).
    ``source="expert"`` runs the scripted expert instead of `policy`. Each decision's action chunk runs
    ``ticks_per_step`` ticks."""
    vis, prop = task.reset(*eval_seeds(n_positions, n_trials, seed))
    B = n_positions * n_trials
    if source == "encoder":
        encoder_step = PackedStep(encoder)
        state = encoder.init_state(B)
        live = np.arange(B)          # episodes the encoder still steps (a finished one needs no more h_t)
        h = torch.zeros(B, encoder.feature_dim)
        valid = torch.zeros(B, dtype=torch.bool)
    elif source in ("true_state", "none", "expert"):
        # vision only: the masked token still has the width the policy was built with (the encoder's)
        h = torch.zeros(B, encoder.feature_dim if source == "none" else task.state_dim)
        valid = torch.full((B,), source == "true_state")
    else:
        raise ValueError(f"source {source!r}")
    if policy is not None:
        policy.eval()
    with torch.no_grad():
        while not task.done.all():
            if source == "expert":
                a = task.expert_action()
            else:
                if source == "true_state":
                    h = torch.from_numpy(task.true_state())
                a = policy(torch.from_numpy(vis), torch.from_numpy(prop), h, valid).argmax(1).numpy()
            force, vis, prop = task.step(a)
            if source == "encoder":
                keep = ~task.done[live]
                if not keep.all():
                    state, live = _subset(state, torch.from_numpy(np.flatnonzero(keep))), live[keep]
                ft = torch.from_numpy(force[live])
                feat = h[live]
                for k in range(ft.shape[1]):
                    feat, state = encoder_step(ft[:, k:k + 1], state)
                h[torch.from_numpy(live)] = feat
                valid = torch.ones(B, dtype=torch.bool)
    glob, atomic = task.metrics()
    return Rollouts(glob.astype(bool), atomic.astype(float), np.repeat(np.arange(n_positions), n_trials),
                    task.outcomes())
