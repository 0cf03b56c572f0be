"""Scripted-expert demonstrations of a simulated task, recorded without any encoder.

Each demonstration runs to the task's time limit (the arm rests after ``done``), so a demonstration does not
depend on the batch it was recorded in, and its whole force stream is kept: an encoder embeds it later (the host
adapter for a dataset export, Stage 2 for training), and the Stage-1 automatic segmentation
(``tactile_data.phase_segmentation``) cuts it into phases.

Three segmentations of every demonstration into phases are kept, at the policy's decisions:

* ``subtasks``: the simulator's ground-truth sub-task of each decision (approach / press / retract of button k,
  pick / transport / release of fry k, approach / pinch-and-fold of fold k, ...). These are the phases Stage 2's
  Phase-Uniform Sampling uses by default: the force-only segmentation cannot see sub-tasks that have no contact
  (all of button navigation is one idle phase to it) and over-splits long contacts (arm vibration, creep).
* ``segments``: the Stage-1 automatic segmentation of the measured force alone, runs shorter than
  ``MIN_SEGMENT_TICKS`` merged into their predecessor.
* ``event_segments``: contact plus task events, what a recording without ground truth has: a boundary where the
  commanded action changes or the contact state (force above ``CONTACT_N`` in the chunk before the decision)
  changes, segments shorter than ``MIN_SEGMENT_TICKS`` merged.

``segmentation_f1`` scores the two automatic ones against the ground truth (boundary F1).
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
    steps (n,) int64 policy decisions of each demonstration until ``done``; segments: per demonstration,
    (steps[i],) int64 Stage-1 force-only phase-segment index of each decision; ticks_per_step: force ticks per
    decision; true_state (N, S) float32 the ground-truth state at each decision (what the tactile history stands
    for); subtasks / event_segments: per demonstration (steps[i],) int64 ground-truth sub-task id / contact-plus-
    event segment index of each decision; tick_count / tick_phase (n, max_steps * ticks_per_step) int64 the
    ground-truth event count and contact phase of every tick (the encoder's training labels).
    """

    vis: np.ndarray
    prop: np.ndarray
    action: np.ndarray
    force: np.ndarray
    steps: np.ndarray
    segments: list[np.ndarray]
    ticks_per_step: int
    true_state: np.ndarray | None = None
    subtasks: list[np.ndarray] | None = None
    event_segments: list[np.ndarray] | None = None
    tick_count: np.ndarray | None = None
    tick_phase: np.ndarray | None = None

    def decision_ticks(self, i: int) -> np.ndarray:
        """(steps[i],) int64: the last force tick seen before each decision of demonstration i (-1 at step 0)."""
        return np.arange(int(self.steps[i]), dtype=np.int64) * self.ticks_per_step - 1

    def rows(self, i: int) -> slice:
        """The rows of demonstration i in vis / prop / action."""
        start = int(self.steps[:i].sum())
        return slice(start, start + int(self.steps[i]))

    def phases(self, kind: str) -> list[np.ndarray]:
        """Per-decision phase ids of every demonstration: "subtask" (ground truth), "events", "force"."""
        table = {"subtask": self.subtasks, "events": self.event_segments, "force": self.segments}
        if kind not in table or table[kind] is None:
            raise SimTaskError(f"phases {kind!r}: expected one of {sorted(k for k, v in table.items() if v)}")
        return table[kind]


MIN_SEGMENT_TICKS = 20   # shorter runs are merged into the one before (arm vibration, sensor noise)
CONTACT_N = 0.08         # contact: measured force above this [N] (the sensor noise is ~0.01 N)


def merge_short_runs(ids: np.ndarray, min_len: int) -> np.ndarray:
    """Running segment index (L,) of `ids` (any labels, a new run wherever they change) with runs shorter than
    `min_len` merged into the segment before them (a short first segment absorbs what follows until it is long
    enough); returns a running index 0..K-1."""
    ids = np.asarray(ids)
    out = np.zeros(ids.size, np.int64)
    if ids.size == 0:
        return out
    starts = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])
    lens = np.diff(np.r_[starts, ids.size])
    cur, cur_len = 0, 0
    for st, ln in zip(starts, lens):
        if cur_len >= min_len and ln >= min_len:
            cur, cur_len = cur + 1, 0
        out[st:st + ln] = cur
        cur_len += ln
    return out


def _runs_index(labels: np.ndarray) -> np.ndarray:
    return np.concatenate([[0], np.cumsum(labels[1:] != labels[:-1])]).astype(np.int64) if labels.size else labels


def _event_segments(actions: np.ndarray, force: np.ndarray, ticks: int) -> np.ndarray:
    """Contact-plus-event segment index of each decision of one demonstration (see the module docstring)."""
    n = actions.size
    contact = np.zeros(n, bool)
    for s in range(1, n):
        contact[s] = np.abs(force[(s - 1) * ticks:s * ticks]).max() > CONTACT_N
    change = np.r_[False, (actions[1:] != actions[:-1]) | (contact[1:] != contact[:-1])]
    raw = np.cumsum(change).astype(np.int64)
    min_dec = max(1, int(np.ceil(MIN_SEGMENT_TICKS / ticks)))
    return merge_short_runs(raw, min_dec)


def segmentation_f1(demos: ExpertDemos, kind: str) -> dict:
    """Boundary precision / recall / F1 of the `kind` segmentation ("force" or "events") against the ground-truth
    sub-tasks, boundaries at decisions, matched within +-1 decision; pooled over demonstrations."""
    from tactile_data.phase_segmentation import boundary_f1

    tp_p = tp_r = n_pred = n_true = 0.0
    for truth, pred in zip(demos.subtasks, demos.phases(kind)):
        tb = np.flatnonzero(truth[1:] != truth[:-1]) + 1
        pb = np.flatnonzero(pred[1:] != pred[:-1]) + 1
        p, r, _ = boundary_f1(tb, pb, 1)
        tp_p += p * pb.size
        tp_r += r * tb.size
        n_pred += pb.size
        n_true += tb.size
    prec = tp_p / n_pred if n_pred else 1.0
    rec = tp_r / n_true if n_true else 1.0
    f1 = 2 * prec * rec / (prec + rec) if prec + rec else 0.0
    return {"precision": prec, "recall": rec, "f1": f1, "true_boundaries": int(n_true),
            "predicted_boundaries": int(n_pred)}


def record_expert_demos(task, n: int, seed: int) -> ExpertDemos:
    """Record `n` scripted-expert demonstrations of `task` (a ``sim_tasks`` simulator), seeded by `seed`."""
    if not (isinstance(n, (int, np.integer)) and 1 <= n <= MAX_DEMOS):
        raise SimTaskError(f"demonstrations: {n!r} is outside 1..{MAX_DEMOS}")
    # scipy (the segmentation's filters) costs ~2 s to import: only recording needs it, not a command line's --help
    from tactile_data.phase_segmentation import segment_index, segment_phases

    init = np.arange(n) + 1_000_000 * (seed + 1)
    vis, prop = task.reset(init, init + 500_000)
    V, P, A, F, alive, S, G, TC, TP = [vis], [prop], [], [], [], [], [], [], []
    while task.t < task.cfg.max_steps:
        a = task.expert_action()
        alive.append(~task.done.copy())
        S.append(task.true_state())
        G.append(task.subtask())
        A.append(a)
        f, vis, prop = task.step(a)
        F.append(f)
        TC.append(task.tick_count.copy())
        TP.append(task.tick_phase.copy())
        V.append(vis)
        P.append(prop)
    steps = np.stack(alive, 1).sum(1).astype(np.int64)        # (n,)
    V, P, A = np.stack(V[:-1], 1), np.stack(P[:-1], 1), np.stack(A, 1)
    S, G = np.stack(S, 1), np.stack(G, 1)
    force = np.concatenate(F, 1).astype(np.float32)          # (n, S * ticks)
    ticks = int(task.cfg.ticks_per_step)
    segments, events, subtasks = [], [], []
    for b in range(n):
        # Segment the whole recording: the segmentation estimates the noise floor from a mostly idle stream,
        # which a contact-heavy fries episode cut at ``done`` is not (it then finds no phase at all).
        seg_tick = merge_short_runs(segment_index(segment_phases(force[b])), MIN_SEGMENT_TICKS)
        dec = np.arange(int(steps[b])) * ticks - 1
        segments.append(seg_tick[np.maximum(dec, 0)])
        events.append(_event_segments(A[b, :steps[b]], force[b], ticks))
        subtasks.append(_runs_index(G[b, :steps[b]]))
    return ExpertDemos(
        vis=np.concatenate([V[b, :steps[b]] for b in range(n)]),
        prop=np.concatenate([P[b, :steps[b]] for b in range(n)]),
        action=np.concatenate([A[b, :steps[b]] for b in range(n)]).astype(np.int64),
        force=force, steps=steps, segments=segments, ticks_per_step=ticks,
        true_state=np.concatenate([S[b, :steps[b]] for b in range(n)]).astype(np.float32),
        subtasks=subtasks, event_segments=events,
        tick_count=np.concatenate(TC, 1).astype(np.int64), tick_phase=np.concatenate(TP, 1).astype(np.int64))
