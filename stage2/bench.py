"""The Stage-2 bench (``python -m stage2 bench --task button|fries --out DIR``): Stage 2 re-measured on the
simulated tasks.

Protocol (paper Sec. IV-C): demonstrations from a scripted expert; the TacMamba encoder is frozen
(a trained checkpoint via ``--checkpoint``, otherwise a seeded random initialisation, reported as
such); the stand-in VLA and its soft-prompt projector are trained by behaviour cloning for each
variant (``stage2.training``) and evaluated closed loop at several training steps on n_positions x n_trials
episodes (``stage2.evaluation``; paper: 10 x 5 = 50), reporting global task success and atomic action success.

Outputs in the ``--out`` directory: ``stage2.json`` (``stage2.report``; results of both tasks are merged:
running one task replaces only its rows), ``stage2_success.png`` and ``stage2.md``. The earlier report is
checked before any training, so a malformed one costs no compute.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from sim_tasks import TASKS, make_task, record_expert_demos
from stage2.config import VARIANTS, BenchConfig
from stage2.evaluation import evaluate, expert_ceiling
from stage2.markdown_report import render_markdown
from stage2.plot import plot_report
from stage2.report import REPORT_NAME, load_earlier_report, merge_rows
from stage2.training import train_checkpoints
from tacbase.atomic_output import (
    atomic_write_json,
    atomic_write_text,
    check_writable_dir,
    refuse_output_onto_inputs,
)
from tacbase.progress import progress
from vla_adapter.demo_features import DemoFeatures, embed_demos
from vla_adapter.frozen_encoder import load_frozen_encoder

__all__ = ["TASKS", "VARIANTS", "BenchConfig", "run_bench"]
PLOT_NAME = "stage2_success.png"
MARKDOWN_NAME = "stage2.md"


def _variant_rows(variant: str, features: DemoFeatures, task, encoder, cfg: BenchConfig, bar) -> list[dict]:
    rows = []
    for steps, policy, loss in train_checkpoints(variant, features, task, encoder.feature_dim, cfg,
                                                 on_step=lambda: bar.update(1)):
        g, at, outcomes = evaluate(task, encoder, policy, cfg.n_positions, cfg.n_trials, cfg.seed)
        rows.append({"task": task.name, "variant": variant, "train_steps": int(steps), "global_success": g,
                     "atomic_success": at, "train_loss_last100": loss, "outcomes": outcomes})
        bar.set_postfix_str(f"{variant}@{steps}: global {g:.2f} atomic {at:.2f}")
    return rows


def run_bench(cfg: BenchConfig, out_dir: Path, *, overwrite: bool = False, quiet: bool = False) -> dict:
    """Run every variant of `cfg`, merge the rows into `out_dir`/stage2.json and redraw the plot and page.
    Returns the merged report dict."""
    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    outputs = [out_dir / n for n in (REPORT_NAME, PLOT_NAME, MARKDOWN_NAME)]
    refuse_output_onto_inputs(outputs, [cfg.checkpoint])
    check_writable_dir(out_dir)
    earlier = load_earlier_report(out_dir / REPORT_NAME, cfg.episodes, overwrite=overwrite)
    torch.set_num_threads(1)
    task = make_task(cfg.task, cfg.max_steps)
    encoder, enc_desc = load_frozen_encoder(cfg.checkpoint, cfg.seed)
    features = embed_demos(record_expert_demos(task, cfg.n_demos, cfg.seed), encoder)
    rows = []
    with progress(total=len(VARIANTS) * cfg.train_steps[-1], desc=f"stage2 {cfg.task}", unit="step",
                  quiet=quiet, mininterval=2.0) as bar:
        for v in VARIANTS:
            rows += _variant_rows(v, features, task, encoder, cfg, bar)
    meta = {
        "encoder": enc_desc,
        "feature_dim": encoder.feature_dim,
        "n_demos": cfg.n_demos,
        "demo_steps": int(features.demos.action.size),
        "mean_phases_per_demo": float(np.mean(features.demos.n_phases)),
        "expert_on_eval_episodes": expert_ceiling(task, cfg.n_positions, cfg.n_trials, cfg.seed),
        "config": {**cfg.__dict__, "train_steps": list(cfg.train_steps)},
        "wall_s": time.perf_counter() - t0,
        "command": cfg.command(),
    }
    report = merge_rows(earlier, cfg.task, rows, meta)
    atomic_write_json(out_dir / REPORT_NAME, report)
    plot_report(report, out_dir / PLOT_NAME)
    atomic_write_text(out_dir / MARKDOWN_NAME, render_markdown(report))
    return report
