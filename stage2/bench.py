"""The Stage-2 bench (``python -m stage2 bench --task button|fries|cloth --out DIR``): Stage 2 re-measured on
the simulated tasks.

Protocol (paper Sec. IV-C): demonstrations from a scripted expert; the TacMamba encoder is frozen (trained by
default on the simulator's own force streams, ``stage2.sim_encoder``; or a ``--checkpoint``; or a seeded random
initialisation, reported as such); the stand-in VLA and its soft-prompt projector are trained by behaviour cloning
for each variant and training seed (``stage2.training``) and evaluated closed loop at several training steps on
n_positions x n_trials episodes (``stage2.evaluation``) at the policy rate (default 1 Hz: one 100-tick action
chunk per decision), reporting global task success and atomic action success with 95 % intervals
(``stage2.statistics``). Rows: the scripted expert, a true-state policy (ground-truth count / phase in place of
h_t), vision-only, tactile uniform, tactile phase-uniform (Eq. 2).

Outputs in the ``--out`` directory: ``stage2.json`` (``stage2.report``; results of other tasks / rates are
merged), ``stage2_success.png`` and ``stage2.md``. The earlier report is checked before any training, so a
malformed one costs no compute. Timings are wall-clock on whatever machine runs it, with ``os.getloadavg()``
recorded beside them.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import torch

from sim_tasks import TASKS, make_task, record_expert_demos
from sim_tasks.expert_demos import segmentation_f1
from stage2.config import HELDOUT_DEMOS, TRAINED_VARIANTS, VARIANTS, BenchConfig
from stage2.evaluation import ENCODER_STEP, Rollouts, evaluate
from stage2.markdown_report import render_markdown
from stage2.plot import plot_report
from stage2.report import REPORT_NAME, load_earlier_report, merge_rows
from stage2.statistics import cell_means, ci95, efficiency_ratio
from stage2.training import PolicyData, train_checkpoints
from tacbase.atomic_output import (
    atomic_write_json,
    atomic_write_text,
    check_writable_dir,
    refuse_output_onto_inputs,
)
from tacbase.progress import progress
from vla_adapter.demo_features import embed_demos
from vla_adapter.frozen_encoder import load_frozen_encoder

__all__ = ["TASKS", "VARIANTS", "BenchConfig", "run_bench"]
PLOT_NAME = "stage2_success.png"
MARKDOWN_NAME = "stage2.md"
SOURCE = {"true_state": "true_state", "vision_only": "none", "tactile_uniform": "encoder",
          "tactile_phase_uniform": "encoder"}


def _row(cfg: BenchConfig, variant: str, steps: int, runs: list[Rollouts], losses: list[float], seeds) -> dict:
    pos = runs[0].position
    g_cells = cell_means([r.global_ok for r in runs], pos)
    a_cells = cell_means([r.atomic for r in runs], pos)
    outcomes = {k: float(np.mean([r.outcomes[k] for r in runs])) for k in runs[0].outcomes}
    return {"task": cfg.task, "variant": variant, "train_steps": int(steps), "policy_hz": cfg.policy_hz,
            "seed": cfg.seed, "training_seeds": list(seeds),
            "global_success": float(g_cells.mean()), "atomic_success": float(a_cells.mean()),
            "ci95_global": ci95(g_cells, seed=steps), "ci95_atomic": ci95(a_cells, seed=steps),
            "per_seed_global": [float(r.global_ok.mean()) for r in runs],
            "per_seed_atomic": [float(r.atomic.mean()) for r in runs],
            "episodes": int(sum(r.global_ok.size for r in runs)),
            "train_loss_last100": float(np.mean(losses)) if losses else None, "outcomes": outcomes}


def _encoder(cfg: BenchConfig, task):
    """(frozen encoder, its readout head or None, description, training info)."""
    if cfg.checkpoint or cfg.encoder == "random":
        enc, desc = load_frozen_encoder(cfg.checkpoint, cfg.seed)
        return enc, None, desc, {}
    from stage2.sim_encoder import train_sim_encoder

    t0 = time.perf_counter()
    enc, head, info = train_sim_encoder(task, cfg.encoder_demos, cfg.encoder_stage1_steps,
                                        cfg.encoder_readout_steps, cfg.seed)
    info["wall_s"] = time.perf_counter() - t0
    desc = (f"trained on the simulator's force: Stage 1 {cfg.encoder_stage1_steps} + readout "
            f"{cfg.encoder_readout_steps} steps on {cfg.encoder_demos} expert demonstrations of {cfg.task} at "
            f"{cfg.policy_hz} Hz (tacmamba.training.train)")
    return enc, head, desc, info


def run_bench(cfg: BenchConfig, out_dir: Path, *, overwrite: bool = False, quiet: bool = False) -> dict:
    """Run every variant of `cfg`, merge the rows into `out_dir`/stage2.json and redraw the plot and page.
    Returns the merged report dict."""
    t0 = time.perf_counter()
    load_start = os.getloadavg()
    out_dir = Path(out_dir)
    outputs = [out_dir / n for n in (REPORT_NAME, PLOT_NAME, MARKDOWN_NAME)]
    refuse_output_onto_inputs(outputs, [cfg.checkpoint])
    check_writable_dir(out_dir)
    earlier = load_earlier_report(out_dir / REPORT_NAME, cfg.episodes, overwrite=overwrite)
    torch.set_num_threads(1)
    task = make_task(cfg.task, cfg.max_steps, cfg.policy_hz)
    encoder, readout, enc_desc, enc_info = _encoder(cfg, task)
    t_enc = time.perf_counter() - t0
    demos = record_expert_demos(task, cfg.n_demos, cfg.seed)
    features = embed_demos(demos, encoder)
    enc_scores = {}
    if cfg.encoder == "sim" or cfg.checkpoint:
        from stage2.sim_encoder import score_encoder

        enc_scores = score_encoder(encoder, readout, task, features, HELDOUT_DEMOS, cfg.seed)
    phases = demos.phases(cfg.phases)
    tactile = PolicyData(demos.vis, demos.prop, features.h, features.h_valid, demos.action, phases)
    truth = PolicyData(demos.vis, demos.prop, demos.true_state, np.ones(len(demos.action), bool), demos.action,
                       phases)
    seeds = [cfg.seed + k for k in range(cfg.n_seeds)]
    expert = evaluate(task, None, "expert", None, cfg.n_positions, cfg.n_trials, cfg.seed)
    rows = [_row(cfg, "expert", 0, [expert], [], [])]
    cells = {}
    with progress(total=len(TRAINED_VARIANTS) * len(seeds) * cfg.train_steps[-1], desc=f"stage2 {cfg.task}",
                  unit="step", quiet=quiet, mininterval=2.0) as bar:
        for v in TRAINED_VARIANTS:
            runs = {s: [] for s in cfg.train_steps}
            losses = {s: [] for s in cfg.train_steps}
            for seed in seeds:
                data = truth if v == "true_state" else tactile
                for steps, policy, loss in train_checkpoints(v, data, task, cfg, seed, on_step=lambda: bar.update(1)):
                    r = evaluate(task, policy, SOURCE[v], encoder, cfg.n_positions, cfg.n_trials, cfg.seed)
                    runs[steps].append(r)
                    losses[steps].append(loss)
                    bar.set_postfix_str(f"{v} seed {seed} @{steps}: global {r.global_ok.mean():.2f}")
            for steps in cfg.train_steps:
                rows.append(_row(cfg, v, steps, runs[steps], losses[steps], seeds))
                cells[v, steps] = cell_means([r.global_ok for r in runs[steps]], runs[steps][0].position)
    ratio = efficiency_ratio(list(cfg.train_steps), [cells["tactile_uniform", s] for s in cfg.train_steps],
                             [cells["tactile_phase_uniform", s] for s in cfg.train_steps], seed=cfg.seed)
    wall = time.perf_counter() - t0
    meta = {
        "encoder": enc_desc,
        "encoder_training": enc_info,
        "encoder_scores": enc_scores,
        "feature_dim": encoder.feature_dim,
        "policy_hz": cfg.policy_hz,
        "ticks_per_decision": int(task.cfg.ticks_per_step),
        "task_config": {k: list(v) if isinstance(v, tuple) else v for k, v in task.cfg.__dict__.items()},
        "max_decisions": int(task.cfg.max_steps),
        "n_demos": cfg.n_demos,
        "demo_steps": int(demos.action.size),
        "phases": cfg.phases,
        "mean_phases_per_demo": float(np.mean([np.unique(p).size for p in phases])),
        "segmentation_boundary_f1": {k: segmentation_f1(demos, k) for k in ("force", "events")},
        "expert_on_eval_episodes": {"global_success": float(expert.global_ok.mean()),
                                    "atomic_success": float(expert.atomic.mean())},
        "sample_efficiency": ratio,
        "config": {**cfg.__dict__, "train_steps": list(cfg.train_steps)},
        "wall_s": wall,
        "encoder_wall_s": t_enc,
        "encoder_step": ENCODER_STEP,
        "loadavg_start": list(load_start),
        "loadavg_end": list(os.getloadavg()),
        "timing_note": "wall-clock on a shared 2-core machine (other jobs running; load averages beside), "
                       "torch.set_num_threads(1)",
        "command": cfg.command(),
    }
    report = merge_rows(earlier, cfg.task, rows, meta, cfg.policy_hz)
    atomic_write_json(out_dir / REPORT_NAME, report)
    plot_report(report, out_dir / PLOT_NAME)
    atomic_write_text(out_dir / MARKDOWN_NAME, render_markdown(report))
    return report
