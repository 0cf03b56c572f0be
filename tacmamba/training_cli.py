"""``python -m tacmamba train`` and ``python -m tacmamba eval`` (wired into the CLI by tacmamba.cli).

train: Stage 1 (ternary temporal discrimination) + readout on generated task data; writes
``DIR/encoder.ckpt`` (encoder + readout + discriminator + optimiser states: ``--resume`` continues it),
``DIR/train_log.json`` and ``DIR/loss_curves.png``.
eval: runs a trained checkpoint over a recording (CSV/NPZ, resampled to the encoder's rate). With
``label_count`` in the recording it prints ``accuracy=<float>`` as its last line (fraction of ticks
whose predicted count is right); ``--predictions OUT.npz`` writes ``pred_count`` (and ``pred_phase``).
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from tacbase.atomic_output import atomic_write_bytes, atomic_write_with
from tactile_data.errors import TactileDataError
from tactile_data.task_generators import TASKS


def add_parser(subparsers) -> None:
    t = subparsers.add_parser("train", help="Stage-1 temporal discrimination + readout on generated task data")
    t.add_argument("--task", choices=TASKS, default="button")
    t.add_argument("--out", required=True, help="output directory")
    t.add_argument("--stage1-steps", type=int, default=None)
    t.add_argument("--stage2-steps", type=int, default=None, help="readout (count + phase) steps")
    t.add_argument("--window", type=int, default=None, help="training window in ticks")
    t.add_argument("--episodes", type=int, default=None, help="training episodes generated (per window length)")
    t.add_argument("--short-steps", type=int, default=None, help="readout steps on short windows first")
    t.add_argument("--d-model", type=int, default=None)
    t.add_argument("--n-layers", type=int, default=None)
    t.add_argument("--d-state", type=int, default=None)
    t.add_argument("--lr", type=float, default=None)
    t.add_argument("--seed", type=int, default=None)
    t.add_argument("--frozen-encoder", action="store_true", help="train only the readout on Stage-1 features")
    t.add_argument("--eval-episodes", type=int, default=8, help="held-out 5000-tick episodes for the final accuracy")
    t.add_argument("--resume", action="store_true", help="continue from OUT/encoder.ckpt")
    t.add_argument("--quiet", action="store_true", help="no progress bars")
    t.set_defaults(func=run_train)
    e = subparsers.add_parser("eval", help="per-tick count predictions / accuracy of a trained checkpoint")
    e.add_argument("--checkpoint", required=True)
    e.add_argument("--data", required=True, help="recording (.csv or .npz)")
    e.add_argument("--predictions", help="write per-tick predictions (pred_count, pred_phase) to this .npz")
    e.add_argument("--nan-policy", choices=["reject", "mask"], default="reject")
    e.set_defaults(func=run_eval)


def plot_curves(log: dict, path: Path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axs = plt.subplots(1, 2, figsize=(10, 3.6))
    for ax, key_l, key_a, name in ((axs[0], "stage1_loss", "stage1_acc", "Stage 1: ternary discrimination (Eq. 3)"),
                                   (axs[1], "stage2_loss", "stage2_count_acc", "readout: count + phase")):
        loss = np.asarray(log.get(key_l, []))
        if loss.size:
            ax.plot(loss, lw=0.8, color="C0", label="loss")
            k = max(1, loss.size // 20)
            ax.plot(np.convolve(loss, np.ones(k) / k, mode="valid"), color="C0", lw=2)
            ax2 = ax.twinx()
            ax2.plot(log.get(key_a, []), color="C1", lw=0.8, alpha=0.7)
            ax2.set_ylabel("train accuracy", color="C1")
            ax2.set_ylim(0, 1)
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("step")
        ax.set_ylabel("cross entropy")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    atomic_write_with(path, lambda fh: fig.savefig(fh, format="png", dpi=100))
    plt.close(fig)


def run_train(args) -> int:
    import torch

    from .checkpoint import CheckpointError
    from .training import TrainConfig, evaluate, make_pool, resume_state, train, with_overrides
    try:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        ckpt = out / "encoder.ckpt"
        resume = None
        if args.resume:
            if not ckpt.is_file():
                raise TactileDataError(f"--resume: {ckpt} does not exist")
            cfg, resume = resume_state(ckpt)
            print(f"[train] resuming {ckpt} at stage-1 step {resume['stage1_step']}, "
                  f"readout step {resume['stage2_step']}")
        else:
            cfg = with_overrides(TrainConfig(task=args.task), stage1_steps=args.stage1_steps,
                                 stage2_steps=args.stage2_steps, window_ticks=args.window,
                                 n_train_episodes=args.episodes, n_short_episodes=args.episodes,
                                 short_steps=args.short_steps, d_model=args.d_model, n_layers=args.n_layers,
                                 d_state=args.d_state, lr=args.lr, seed=args.seed,
                                 finetune_encoder=False if args.frozen_encoder else None)
        torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))
        t0 = time.perf_counter()
        res = train(cfg, progress=not args.quiet, checkpoint_path=ckpt, resume=resume)
        train_s = time.perf_counter() - t0
        ev_pool = make_pool(cfg.task, args.eval_episodes, cfg.eval_ticks, cfg.seed + 5000)
        ev = evaluate(res.model, res.readout, cfg.model, ev_pool, cfg.n_count, cfg.eval_queries_per_episode,
                      seed=cfg.seed)
        log = dict(res.log, train_config=cfg.to_dict(), train_seconds=train_s, eval=ev,
                   eval_episodes=args.eval_episodes, eval_ticks=cfg.eval_ticks)
        atomic_write_bytes(out / "train_log.json", json.dumps(log, indent=1).encode("utf-8"))
        plot_curves(res.log, out / "loss_curves.png", f"TacMamba on '{cfg.task}' (seed {cfg.seed})")
        sps = res.log["samples_per_s"]
        print(f"[train] {cfg.task}: {res.log['params']} params, {train_s:.0f} s, training samples/s "
              + ", ".join(f"{k} {v:.1f}" for k, v in sps.items()) + f" (windows of {cfg.window_ticks} ticks)")
        print(f"[train] wrote {ckpt}, {out / 'train_log.json'}, {out / 'loss_curves.png'}")
        print(f"[train] held-out count accuracy over {args.eval_episodes} x {cfg.eval_ticks} ticks: "
              f"{ev['accuracy_all_ticks']:.4f} (phase {ev['phase_accuracy_all_ticks']:.4f})")
        print(f"accuracy={ev['accuracy_all_ticks']:.6f}")
        return 0
    except (TactileDataError, CheckpointError, ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


def run_eval(args) -> int:
    import torch

    from tactile_data.recordings import load_recording, resample

    from .checkpoint import CheckpointError
    from .training import load_training
    try:
        enc, head, extra = load_training(args.checkpoint)
        rec = load_recording(args.data, nan_policy=args.nan_policy)
        rate = enc.config.sample_rate_hz
        if abs(rec.sample_rate_hz - rate) > 1e-6 * rate:
            print(f"[eval] resampling {rec.sample_rate_hz:.4g} Hz -> {rate:.4g} Hz", file=sys.stderr)
            rec = resample(rec, rate)
        if rec.n_channels != enc.config.n_channels:
            raise TactileDataError(f"{args.data}: {rec.n_channels} force channel(s), the checkpoint's encoder "
                                   f"expects {enc.config.n_channels}")
        with torch.no_grad():
            lc, lp = head(enc(torch.as_tensor(rec.force_N[None])))
        pred_count = lc[0].argmax(-1).numpy().astype(np.int64)
        pred_phase = lp[0].argmax(-1).numpy().astype(np.int64)
        if args.predictions:
            p = Path(args.predictions)
            atomic_write_with(p, lambda fh: np.savez(fh, pred_count=pred_count, pred_phase=pred_phase,
                                                      t_s=rec.t_s, valid=rec.valid))
            print(f"[eval] wrote {p} ({pred_count.size} ticks)")
        print(f"[eval] {rec.n_samples} ticks, predicted final count {int(pred_count[-1])}")
        if "label_count" in rec.labels:
            n_count = int(extra["n_count"])
            target = np.minimum(rec.labels["label_count"], n_count - 1)
            ok = rec.valid
            acc = float(np.mean(pred_count[ok] == target[ok]))
            print(f"accuracy={acc:.6f}")
        else:
            print("[eval] no label_count in the recording: predictions only")
        return 0
    except (TactileDataError, CheckpointError, ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2



def demo(out: str | Path = "build/demo/encoder", task: str = "button", seed: int = 0, quiet: bool = False) -> dict:
    """Fast end-to-end demo (< 2 min on 2 cores): generate data, train a small TacMamba briefly (Stage 1 +
    readout), write its checkpoint and a held-out recording, run ``eval`` on it and print the accuracy.
    Returns {"accuracy": float, "checkpoint": str, "recording": str, "train_seconds": float}."""
    import torch

    from tactile_data.recordings import from_arrays, save_recording
    from tactile_data.task_generators import GeneratorConfig, generate_episode

    from .training import TrainConfig, train
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))
    # short, dense 600-tick windows only (the fast part of the curriculum); the held-out recording comes
    # from the same distribution, so this shows learning, not the 5000-tick benchmark (bench-accuracy)
    cfg = TrainConfig(task=task, seed=seed, window_ticks=600, n_train_episodes=4, n_short_episodes=96,
                      short_window_ticks=600, short_attempts_per_5000=(10, 25),
                      stage1_steps=10, short_steps=220, stage2_steps=220)
    t0 = time.perf_counter()
    res = train(cfg, progress=not quiet, checkpoint_path=out / "encoder.ckpt")
    train_s = time.perf_counter() - t0
    plot_curves(res.log, out / "loss_curves.png", f"demo: TacMamba on '{task}'")
    rng = np.random.default_rng(seed + 777)
    gcfg = GeneratorConfig(task=task, length_ticks=cfg.short_window_ticks,
                           attempts_per_5000=cfg.short_attempts_per_5000)
    eps = [generate_episode(gcfg, rng) for _ in range(8)]
    rec_path = out / f"demo_{task}_recording.npz"
    save_recording(rec_path, from_arrays(eps[0].force_N, eps[0].labels))
    with torch.no_grad():
        lc, _ = res.readout(res.model(torch.as_tensor(np.stack([e.force_N for e in eps])[..., None])))
    pred = lc.argmax(-1).numpy()
    true = np.minimum(np.stack([e.labels["label_count"] for e in eps]), cfg.n_count - 1)
    acc = float(np.mean(pred == true))
    print(f"[tactile] trained {res.log['params']}-parameter TacMamba on '{task}' for {train_s:.0f} s "
          f"({cfg.stage1_steps} Stage-1 + {cfg.stage2_steps} readout steps on {cfg.short_window_ticks}-tick windows); "
          f"per-tick count accuracy on 8 held-out {cfg.short_window_ticks}-tick episodes: {acc:.3f} "
          f"(first one: true final count {int(true[0, -1])}, predicted {int(pred[0, -1])}; saved as {rec_path})")
    print(f"[tactile] try: python -m tacmamba eval --checkpoint {out / 'encoder.ckpt'} --data {rec_path}")
    return {"accuracy": acc, "checkpoint": str(out / "encoder.ckpt"), "recording": str(rec_path),
            "train_seconds": train_s}
