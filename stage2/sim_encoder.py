"""The frozen encoder of Stage 2 trained on the task simulator's own force: Stage 1 + readout on the streams of
its expert demonstrations, and how well it reads the simulator's events.

Why: an encoder trained on the data generator's press profiles reads the simulator's streams badly (its count
head is far from perfect there) although the information is in h_t; 1-2 % errors per decision compound over an
episode. So the simulator's demonstrations are the encoder's training data here (rather than the data generator
made to match the simulator): Stage 1 (Ternary Temporal Discrimination on the force-only segmentation, no labels)
and the readout (count + contact phase at every tick, the simulator's ground-truth labels) run through
``tacmamba.training.train`` on pools built from those streams, without the training augmentation: the encoder
is trained and scored on the simulator's own streams, and the augmentation's time stretch and low-pass change
the very cues that separate the events (a fry slipping out in 1-2 ticks vs released over 3-5; the ticks from a
click's snap-through to its valley).

Scores on held-out demonstrations (other seeds): the readout's count-head accuracy at every tick and at the
policy's decision ticks, and a probe (a small MLP trained on h at the training demonstrations' decisions, tested
on the held-out ones) -- what a policy could read from h_t at its decisions.
"""

from __future__ import annotations

import numpy as np
import torch

from sim_tasks import record_expert_demos
from sim_tasks.expert_demos import ExpertDemos
from tacmamba.readout import N_PHASES
from tacmamba.train_config import TrainConfig
from tacmamba.training import train
from tacmamba.window_sampling import Pool

SHORT_TICKS = 1000      # the dense short windows of Stage 1 and the first readout steps
SHORT_PER_DEMO = 4      # short windows cut from each demonstration
N_COUNT = 8             # count classes of the readout (the last one meaning ">= 7")
_BATCH = 16             # streams per encoder call when scoring
# share of the readout steps on the short windows, the rest on whole demonstrations. Cloth's four edges span
# ~2500 ticks of a 1 Hz demonstration (a 1000-tick short window holds at most two), so its count memory is
# learned on the long windows: with 0.7 its count head (256 demonstrations x 3200 steps) lost or doubled the
# 3rd / 4th edge of the three weakest-fabric demonstrations of 32 held out at seed 0 (tick accuracy 98.5 %;
# seed 1: 99.90 %); with 0.4, 99.99 % / 99.97 %
SHORT_STEP_FRAC = {"button": 0.7, "fries": 0.7, "cloth": 0.4}
NEAR_EVENT_TICKS = 30   # a count-head error this close to a change of the true count is a timing error


def _segments(force: np.ndarray) -> np.ndarray:
    from tactile_data.phase_segmentation import segment_index, segment_phases

    return np.stack([segment_index(segment_phases(f)) for f in force])


def sim_pools(demos: ExpertDemos, seed: int) -> tuple[Pool, Pool]:
    """(short, long) training pools from the demonstrations' whole streams: long = every stream as recorded,
    short = SHORT_PER_DEMO windows of SHORT_TICKS ticks per stream at seeded starts (counts relative to the
    window's first tick: the encoder starts from rest there)."""
    # the streams rest after ``done``: the long windows end a second after the longest demonstration's last decision
    L = min(demos.force.shape[1], max(int(demos.steps.max()) * demos.ticks_per_step + 100, SHORT_TICKS))
    short_ticks = min(SHORT_TICKS, L)    # a 10 Hz recording can be shorter than the usual short window
    force, count = demos.force[:, :L], demos.tick_count[:, :L]
    phase = np.clip(demos.tick_phase[:, :L], 0, N_PHASES - 1)
    # Stage-1 phases from the whole stream (its noise floor is estimated from the idle parts), cropped with the
    # short windows: a crop of continuous contact (cloth sliding) alone shows no phase boundary
    seg_long = _segments(force)
    long = Pool(force[..., None].astype(np.float32), count.astype(np.int64), phase.astype(np.int64), seg_long)
    rng = np.random.default_rng(seed + 55)
    xs, cs, ps, ss = [], [], [], []
    for b in range(force.shape[0]):
        end = min(L, int(demos.steps[b]) * demos.ticks_per_step + 200)   # mostly the active part
        for _ in range(SHORT_PER_DEMO):
            st = int(rng.integers(0, max(1, end - short_ticks)))
            st = min(st, L - short_ticks)
            base = count[b, st - 1] if st > 0 else 0
            xs.append(force[b, st:st + short_ticks])
            cs.append(count[b, st:st + short_ticks] - base)
            ps.append(phase[b, st:st + short_ticks])
            ss.append(seg_long[b, st:st + short_ticks] - seg_long[b, st])
    xs = np.stack(xs)
    short = Pool(xs[..., None].astype(np.float32), np.stack(cs).astype(np.int64), np.stack(ps).astype(np.int64),
                 np.stack(ss).astype(np.int64))
    return short, long


def train_sim_encoder(task, n_demos: int, stage1_steps: int, readout_steps: int, seed: int,
                      short_step_frac: float | None = None):
    """(frozen encoder, readout head, training log): Stage 1 + readout on `n_demos` expert demonstrations of
    `task` (recording seed ``seed + 100``, disjoint from the policy's demonstrations and the evaluation)."""
    demos = record_expert_demos(task, n_demos, seed + 100)
    short, long = sim_pools(demos, seed)
    L = long.force.shape[1]
    cfg = sim_train_config(task.name, short, long, stage1_steps, readout_steps, seed, short_step_frac)
    res = train(cfg, progress=False, pools=(short, long))
    enc = res.model.eval()
    for p in enc.parameters():
        p.requires_grad_(False)
    return enc, res.readout.eval(), {"train_config": {"stage1_steps": stage1_steps, "readout_steps": readout_steps,
                                                      "short_window_steps": cfg.short_steps,
                                                      "demos": n_demos, "short_windows": len(short),
                                                      "long_window_ticks": L,
                                                      "augmentation": cfg.use_augmentation}}


def sim_train_config(task_name: str, short: Pool, long: Pool, stage1_steps: int, readout_steps: int,
                     seed: int, short_step_frac: float | None = None) -> TrainConfig:
    """The recipe for `short` / `long` (``sim_pools``): long windows = whole demonstrations (the count memory
    must span one), `short_step_frac` (default: the task's ``SHORT_STEP_FRAC``) of the readout steps on the
    short windows, no augmentation (module docstring)."""
    frac = SHORT_STEP_FRAC[task_name] if short_step_frac is None else short_step_frac
    L = long.force.shape[1]
    # measured on 32 held-out fries demonstrations (800 readout steps, 96 demonstrations): count-head tick
    # accuracy 79.5 % with the augmentation, 91.8 % without
    return TrainConfig(task=task_name, window_ticks=max(500, L), short_window_ticks=max(500, short.force.shape[1]),
                       n_short_episodes=len(short), n_train_episodes=len(long),
                       stage1_steps=stage1_steps, stage2_steps=readout_steps,
                       short_steps=int(round(frac * readout_steps)), n_count=N_COUNT,
                       seed=seed,
                       eval_ticks=max(500, min(L, 5000)), use_augmentation=False)


def _features(encoder, force: np.ndarray) -> torch.Tensor:
    with torch.no_grad():
        return torch.cat([encoder(torch.from_numpy(np.ascontiguousarray(force[i:i + _BATCH, :, None])))
                          for i in range(0, force.shape[0], _BATCH)])


def _decision_rows(demos: ExpertDemos) -> tuple[np.ndarray, np.ndarray]:
    """(stream index, tick) of every decision after the first (the first sees no force)."""
    b, t = [], []
    for i in range(len(demos.steps)):
        dec = demos.decision_ticks(i)[1:]
        b.append(np.full(dec.size, i))
        t.append(dec)
    return np.concatenate(b), np.concatenate(t)


def _probe_accuracy(h_tr, y_tr, h_te, y_te, seed: int) -> float:
    torch.manual_seed(seed)
    probe = torch.nn.Sequential(torch.nn.Linear(h_tr.shape[1], 64), torch.nn.GELU(), torch.nn.Linear(64, N_COUNT))
    opt = torch.optim.Adam(probe.parameters(), lr=3e-3)
    mu, sd = h_tr.mean(0), h_tr.std(0) + 1e-6
    xtr, xte = (h_tr - mu) / sd, (h_te - mu) / sd
    ytr = torch.from_numpy(y_tr)
    for _ in range(400):
        loss = torch.nn.functional.cross_entropy(probe(xtr), ytr)
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        return float((probe(xte).argmax(1).numpy() == y_te).mean())


def decision_counts(demos: ExpertDemos) -> np.ndarray:
    """(N,) int64 ground-truth event count at the last tick before each decision (0 at a demonstration's first)."""
    out = []
    for i in range(len(demos.steps)):
        dec = demos.decision_ticks(i)
        out.append(np.where(dec >= 0, demos.tick_count[i, np.maximum(dec, 0)], 0))
    return np.minimum(np.concatenate(out), N_COUNT - 1).astype(np.int64)


def error_breakdown(pred: np.ndarray, truth: np.ndarray, active: np.ndarray,
                    near_ticks: int = NEAR_EVENT_TICKS) -> dict:
    """Where the count head's errors sit. pred / truth (n, L) int count per tick, active (n, L) bool (the ticks
    scored). Errors within `near_ticks` of a tick where the true count changes are timing errors (the event
    is read early or late); the rest are whole missed / extra / forgotten events. Returns the error rate split
    into the two (fractions of the active ticks) and, per stream, its number of errors of each kind."""
    err = (pred != truth) & active
    near = np.zeros_like(err)
    for b in range(truth.shape[0]):
        ch = np.flatnonzero(truth[b, 1:] != truth[b, :-1]) + 1
        if ch.size and err[b].any():
            e = np.flatnonzero(err[b])
            near[b, e] = np.abs(e[:, None] - ch[None, :]).min(1) <= near_ticks
    n_active = max(1, int(active.sum()))
    far = err & ~near
    return {"near_event_ticks": near_ticks,
            "error_rate_near_event": float(near.sum() / n_active),
            "error_rate_far_from_events": float(far.sum() / n_active),
            "streams_with_far_errors": int((far.sum(1) > 0).sum()),
            "errors_near_event_per_stream": near.sum(1).astype(int).tolist(),
            "errors_far_per_stream": far.sum(1).astype(int).tolist()}


def score_encoder(encoder, readout, task, train_features, n_heldout: int, seed: int) -> dict:
    """Count-head accuracy on `n_heldout` held-out demonstrations' streams (every tick up to ``done``, and the
    decision ticks) and a probe's per-decision accuracy, trained on `train_features` (the policy's embedded
    demonstrations, ``vla_adapter.demo_features.DemoFeatures``) and tested on the held-out decisions."""
    held = record_expert_demos(task, n_heldout, seed + 200)
    feats = _features(encoder, held.force)
    b, t = _decision_rows(held)
    truth = np.minimum(held.tick_count, N_COUNT - 1)
    out = {}
    if readout is not None:
        with torch.no_grad():
            pred = readout(feats)[0].argmax(-1).numpy()
        active = np.arange(held.force.shape[1])[None, :] < (held.steps * held.ticks_per_step)[:, None]
        out["count_head_tick_accuracy"] = float((pred == truth)[active].mean())
        out["count_head_decision_accuracy"] = float((pred[b, t] == truth[b, t]).mean())
        out["count_head_errors"] = error_breakdown(pred, truth, active)
    ok = train_features.h_valid
    y_tr = decision_counts(train_features.demos)[ok]
    out["probe_decision_accuracy"] = _probe_accuracy(torch.from_numpy(train_features.h[ok]), y_tr, feats[b, t],
                                                     truth[b, t], seed)
    out["heldout_demos"] = n_heldout
    return out


def measure_sim_encoder(cfg, n_heldout: int, click_drop_frac: float | None = None,
                        short_step_frac: float | None = None) -> dict:
    """Train the sim encoder of a ``stage2.config.BenchConfig`` and score it exactly as the bench does (the
    probe trained on the bench's ``cfg.n_demos`` policy demonstrations), without the policy rows.
    `click_drop_frac` (button only) overrides where the task puts a click (``ButtonTaskConfig``),
    `short_step_frac` the task's ``SHORT_STEP_FRAC``. Returns the
    scores (``score_encoder``) with the training info, wall-clock seconds and load averages."""
    import os
    import time

    from sim_tasks import make_task
    from vla_adapter.demo_features import embed_demos

    t0 = time.perf_counter()
    load_start = os.getloadavg()
    torch.set_num_threads(1)
    task = make_task(cfg.task, cfg.max_steps, cfg.policy_hz,
                     **({} if click_drop_frac is None else {"click_drop_frac": click_drop_frac}))
    enc, head, info = train_sim_encoder(task, cfg.encoder_demos, cfg.encoder_stage1_steps,
                                        cfg.encoder_readout_steps, cfg.seed, short_step_frac)
    t_train = time.perf_counter() - t0
    features = embed_demos(record_expert_demos(task, cfg.n_demos, cfg.seed), enc)
    scores = score_encoder(enc, head, task, features, n_heldout, cfg.seed)
    return {"task": cfg.task, "policy_hz": cfg.policy_hz, "seed": cfg.seed,
            "click_drop_frac": getattr(task.cfg, "click_drop_frac", None), "scores": scores, **info,
            "train_wall_s": t_train, "wall_s": time.perf_counter() - t0, "loadavg_start": list(load_start),
            "loadavg_end": list(os.getloadavg())}
