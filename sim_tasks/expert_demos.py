"""Scripted-expert demonstrations of a simulated task, recorded without any encoder.

Each demonstration runs to the task's time limit (the arm rests after ``done``), so a demonstration does not
depend on the batch it was recorded in, and its whole force stream is kept: an encoder embeds it later (the host
adapter for a dataset export, Stage 2 for training), and the Stage-1 automatic segmentation
(``tactile_data.phase_segmentation``) cuts it into the phases Phase-Uniform Sampling draws from.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_tasks.errors import SimTaskError

MAX_DEMOS = 10_000  # demonstrations per recording; the force streams alone take n x max_steps x ticks x 4 bytes


@dataclass(frozen=True)
class ExpertDemos:
    """n demonstrations, steps concatenated over demonstrations (N = steps.sum() rows).

    vis (N, V) float32 camera feature, prop (N, P) float32 proprioception, action (N,) int64 expert action id;
    force (n, max_steps * ticks_per_step) float32 measured force [N] at 100 Hz over the whole recording;
    steps (n,) int64 policy steps of each demonstration until ``done``; segments: per demonstration, (steps[i],)
    int64 Stage-1 phase-segment index of each step; ticks_per_step: force ticks per policy step.
    """

    vis: np.ndarray
    prop: np.ndarray
    action: np.ndarray
    force: np.ndarray
    steps: np.ndarray
    segments: list[np.ndarray]
    ticks_per_step: int

    @property
    def n_phases(self) -> list[int]:
        """Number of distinct phase segments each demonstration's steps fall into."""
        return [int(np.unique(s).size) for s in self.segments]

    def decision_ticks(self, i: int) -> np.ndarray:
        """(steps[i],) int64: the last force tick seen before each decision of demonstration i (-1 at step 0)."""
        return np.arange(int(self.steps[i]), dtype=np.int64) * self.ticks_per_step - 1

    def rows(self, i: int) -> slice:
        """The rows of demonstration i in vis / prop / action."""
        start = int(self.steps[:i].sum())
        return slice(start, start + int(self.steps[i]))


def record_expert_demos(task, n: int, seed: int) -> ExpertDemos:
    """Record `n` scripted-expert demonstrations of `task` (a ``sim_tasks`` simulator), seeded by `seed`."""
    if not (isinstance(n, (int, np.integer)) and 1 <= n <= MAX_DEMOS):
        raise SimTaskError(f"demonstrations: {n!r} is outside 1..{MAX_DEMOS}")
    # scipy (the segmentation's filters) costs ~2 s to import: only recording needs it, not a command line's --help
    from tactile_data.phase_segmentation import segment_index, segment_phases

    init = np.arange(n) + 1_000_000 * (seed + 1)
    vis, prop = task.reset(init, init + 500_000)
    V, P, A, F, alive = [vis], [prop], [], [], []
    while task.t < task.cfg.max_steps:
        a = task.expert_action()
        alive.append(~task.done.copy())
        A.append(a)
        f, vis, prop = task.step(a)
        F.append(f)
        V.append(vis)
        P.append(prop)
    steps = np.stack(alive, 1).sum(1).astype(np.int64)        # (n,)
    V, P, A = np.stack(V[:-1], 1), np.stack(P[:-1], 1), np.stack(A, 1)
    force = np.concatenate(F, 1).astype(np.float32)          # (n, S * ticks)
    segments = []
    for b in range(n):
        # Segment the whole recording: the segmentation estimates the noise floor from a mostly idle stream,
        # which a contact-heavy fries episode cut at ``done`` is not (it then finds no phase at all).
        seg_tick = segment_index(segment_phases(force[b]))
        dec = np.arange(int(steps[b])) * task.cfg.ticks_per_step - 1
        segments.append(seg_tick[np.maximum(dec, 0)])
    return ExpertDemos(
        vis=np.concatenate([V[b, :steps[b]] for b in range(n)]),
        prop=np.concatenate([P[b, :steps[b]] for b in range(n)]),
        action=np.concatenate([A[b, :steps[b]] for b in range(n)]).astype(np.int64),
        force=force, steps=steps, segments=segments, ticks_per_step=int(task.cfg.ticks_per_step))
