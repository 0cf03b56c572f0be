"""``python -m tacmamba train``: Stage 1 (ternary temporal discrimination) + readout on generated task data.

Writes ``OUT/encoder.ckpt`` (encoder + readout + discriminator + optimiser states: ``--resume`` continues it),
``OUT/train_log.json`` and ``OUT/loss_curves.png``, and a manifest that says whether the run finished. A run
directory that holds a run needs ``--resume`` (continue it) or ``--overwrite`` (start again: the old run's files
are removed first, so its log and plot never sit beside a new checkpoint). An interrupted run keeps its last
periodic checkpoint and a manifest marked incomplete.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from tacbase.atomic_output import (
    MANIFEST_NAME,
    OutputError,
    atomic_write_json,
    check_output_dir,
    read_manifest,
    write_manifest,
)
from tacbase.cli_runner import add_quiet, bounded_float, bounded_int
from tacbase.errors import EXIT_INTERRUPTED
from tactile_data.task_generators import TASKS

from .train_config import MAX_EPISODES, MAX_STEPS, MAX_WINDOW_TICKS

COMMAND = "tacmamba train"
RUN_FILES = ("encoder.ckpt", "train_log.json", "loss_curves.png")
MAX_EVAL_EPISODES = 1000


def add_parser(subparsers) -> None:
    t = subparsers.add_parser("train", help="Stage-1 temporal discrimination + readout on generated task data")
    t.add_argument("--task", choices=TASKS, default="button")
    t.add_argument("--out", required=True, help="run directory (encoder.ckpt, train_log.json, loss_curves.png)")
    steps = bounded_int(0, MAX_STEPS, "steps")
    t.add_argument("--stage1-steps", type=steps, default=None)
    t.add_argument("--readout-steps", type=steps, default=None, help="readout (count + phase) steps in all")
    t.add_argument("--stage2-steps", dest="readout_steps", type=steps, default=None, help=argparse.SUPPRESS)
    t.add_argument("--window", type=bounded_int(500, MAX_WINDOW_TICKS, "--window"), default=None,
                   help=f"long training window in 100 Hz ticks (500 .. {MAX_WINDOW_TICKS})")
    t.add_argument("--episodes", type=bounded_int(1, MAX_EPISODES, "--episodes"), default=None,
                   help="training episodes generated (per window length)")
    t.add_argument("--short-steps", type=steps, default=None, help="readout steps on short windows first")
    t.add_argument("--d-model", type=bounded_int(1, 4096, "--d-model"), default=None)
    t.add_argument("--n-layers", type=bounded_int(1, 64, "--n-layers"), default=None)
    t.add_argument("--d-state", type=bounded_int(1, 256, "--d-state"), default=None)
    t.add_argument("--lr", type=bounded_float(0.0, 10.0, "--lr", lo_open=True), default=None)
    t.add_argument("--seed", type=bounded_int(0, 2**32 - 1, "--seed"), default=None)
    t.add_argument("--frozen-encoder", action="store_true", help="train only the readout on Stage-1 features")
    t.add_argument("--eval-episodes", type=bounded_int(1, MAX_EVAL_EPISODES, "--eval-episodes"), default=8,
                   help="held-out 5000-tick episodes for the final accuracy")
    t.add_argument("--resume", action="store_true", help="continue the run in OUT from OUT/encoder.ckpt")
    t.add_argument("--overwrite", action="store_true", help="replace an earlier run in OUT")
    add_quiet(t, no_progress_alias=True)
    t.set_defaults(func=run_train)


def prepare_run_dir(out: Path, *, resume: bool, overwrite: bool) -> None:
    """Make `out` ready for a run: new, or an earlier run to resume, or (with `overwrite`) one to replace.

    Raises :class:`OutputError` for a directory holding anything else, or a run without --resume/--overwrite.
    """
    ckpt = out / "encoder.ckpt"
    if resume:
        if not ckpt.is_file():
            raise OutputError(f"--resume: {ckpt} does not exist (start a new run without --resume)")
        m = read_manifest(out)
        if m is not None and m.get("command") != COMMAND:
            raise OutputError(f"--out {out}: holds the output of {m.get('command')!r}, not of a training run")
        return
    m = read_manifest(out)
    legacy = m is None and _is_run_without_manifest(out)
    if (legacy or (m is not None and m.get("command") == COMMAND)) and not overwrite:
        state = "an earlier" if legacy else "a finished" if m.get("complete") else "an interrupted"
        raise OutputError(f"--out {out}: holds {state} training run; pass --resume to continue it, --overwrite "
                          "to replace it, or choose another directory")
    if not legacy:
        check_output_dir(out, COMMAND, overwrite=overwrite)
    if m is not None or legacy:
        for name in {*(m or {}).get("files", {}), *RUN_FILES, MANIFEST_NAME}:
            p = out / name
            if p.is_file() and p.resolve().is_relative_to(out.resolve()):
                p.unlink()


def _is_run_without_manifest(out: Path) -> bool:
    """A directory that a training run wrote before runs carried a manifest: encoder.ckpt and nothing but run files."""
    if not (out / "encoder.ckpt").is_file():
        return False
    return all(p.name in RUN_FILES for p in out.iterdir())


def run_train(args) -> int:
    import torch

    from .evaluation import evaluate
    from .loss_plot import plot_curves
    from .train_config import TrainConfig, with_overrides
    from .training import train
    from .training_checkpoint import resume_state
    from .window_sampling import make_pool

    out = Path(args.out)
    ckpt = out / "encoder.ckpt"
    prepare_run_dir(out, resume=args.resume, overwrite=args.overwrite)
    resume = None
    if args.resume:
        cfg, resume = resume_state(ckpt)
        print(f"[train] resuming {ckpt} at stage-1 step {resume['stage1_step']}, "
              f"readout step {resume['stage2_step']}")
    else:
        cfg = with_overrides(TrainConfig(task=args.task), stage1_steps=args.stage1_steps,
                             stage2_steps=args.readout_steps, window_ticks=args.window,
                             n_train_episodes=args.episodes, n_short_episodes=args.episodes,
                             short_steps=args.short_steps, d_model=args.d_model, n_layers=args.n_layers,
                             d_state=args.d_state, lr=args.lr, seed=args.seed,
                             finetune_encoder=False if args.frozen_encoder else None)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"--out {out}: cannot create it ({exc.strerror or exc})") from None
    write_manifest(out, COMMAND, complete=False)
    # at most 2 threads: the model is small, more threads only add synchronisation; a lower setting is kept
    torch.set_num_threads(max(1, min(2, torch.get_num_threads())))
    t0 = time.perf_counter()
    try:
        res = train(cfg, progress=not args.quiet, checkpoint_path=ckpt, resume=resume)
    except KeyboardInterrupt:
        write_manifest(out, COMMAND, complete=False, extra={"interrupted": True})
        print(f"interrupted: {out} holds an incomplete run (marked so in its manifest); "
              f"--resume continues it from {ckpt.name}" if ckpt.is_file() else
              f"interrupted: {out} holds an incomplete run (marked so in its manifest) and no checkpoint yet",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    train_s = time.perf_counter() - t0
    ev_pool = make_pool(cfg.task, args.eval_episodes, cfg.eval_ticks, cfg.seed + 5000)
    ev = evaluate(res.model, res.readout, cfg.model, ev_pool, cfg.n_count, cfg.eval_queries_per_episode,
                  seed=cfg.seed)
    log = dict(res.log, train_config=cfg.to_dict(), train_seconds=train_s, eval=ev,
               eval_episodes=args.eval_episodes, eval_ticks=cfg.eval_ticks)
    atomic_write_json(out / "train_log.json", log)
    plot_curves(res.log, out / "loss_curves.png", f"TacMamba on '{cfg.task}' (seed {cfg.seed})")
    write_manifest(out, COMMAND, complete=True)
    sps = res.log["samples_per_s"]
    print(f"[train] {cfg.task}: {res.log['params']} params, {train_s:.0f} s, training samples/s "
          + ", ".join(f"{k} {v:.1f}" for k, v in sps.items()) + f" (windows of {cfg.window_ticks} ticks)")
    print(f"[train] wrote {ckpt}, {out / 'train_log.json'}, {out / 'loss_curves.png'}")
    print(f"[train] held-out count accuracy over {args.eval_episodes} x {cfg.eval_ticks} ticks: "
          f"{ev['accuracy_all_ticks']:.4f} (phase {ev['phase_accuracy_all_ticks']:.4f})")
    print(f"accuracy={ev['accuracy_all_ticks']:.6f}")
    return 0
