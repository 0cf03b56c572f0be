"""``python -m tacmamba train``: Stage 1 (ternary temporal discrimination) + readout, on generated task data
(``--task``) or on a folder of the user's recordings (``--data DIR``).

Writes ``OUT/encoder.ckpt`` (encoder + readout + discriminator + optimiser states: ``--resume`` continues it),
``OUT/train_log.json`` and ``OUT/loss_curves.png``, and a manifest that says whether the run finished. A run
directory that holds a run needs ``--resume`` (continue it) or ``--overwrite`` (start again: the old run's files
are removed first, so its log and plot never sit beside a new checkpoint). An interrupted run keeps its last
periodic checkpoint and a manifest marked incomplete.

``--data DIR`` (:mod:`tacmamba.recording_training`): Stage 1 on every recording, the readout on the labelled ones
(``label_count``), a held-out split by episode over the labelled ones (``--val-fraction``); the last line is
``heldout_accuracy=<float>`` when held-out recordings exist. Without labelled recordings the run stops after
Stage 1 (the checkpoint then has no readout). ``--init CKPT|default`` starts from a checkpoint's weights (``default``:
the one shipped in :mod:`tacmamba.pretrained`) and fine-tunes at ``FINETUNE_LR`` unless ``--lr`` says otherwise;
with ``--data`` the run then keeps whichever of the init and the fine-tuned weights scores higher on the held-out
recordings (``--keep-last``: the fine-tuned ones), and says which.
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
    refuse_output_onto_inputs,
    write_manifest,
)
from tacbase.cli_runner import add_quiet, bounded_float, bounded_int
from tacbase.errors import EXIT_INTERRUPTED
from tactile_data.task_generators import TASKS

from .eval_cli import add_recording_policies
from .train_config import MAX_EPISODES, MAX_STEPS, MAX_WINDOW_TICKS

COMMAND = "tacmamba train"
RUN_FILES = ("encoder.ckpt", "train_log.json", "loss_curves.png")
MAX_EVAL_EPISODES = 1000
FINETUNE_LR = 1e-3          # Adam rate when --init gives the starting weights and --lr is not given


def add_parser(subparsers) -> None:
    t = subparsers.add_parser("train", help="Stage-1 temporal discrimination + readout on generated task data or "
                                            "on a folder of recordings")
    src = t.add_mutually_exclusive_group()
    src.add_argument("--task", choices=TASKS, default=None, help="generated episodes of this task (default button)")
    src.add_argument("--data", metavar="DIR", help="a folder of recordings (.csv / .npz, one episode each; a "
                                                   "label_count column or key makes one labelled)")
    t.add_argument("--val-fraction", type=bounded_float(0.0, 0.9, "--val-fraction"), default=None,
                   help="with --data: fraction of the labelled recordings held out by episode (default 0.2)")
    t.add_argument("--init", metavar="CKPT|default", help="fine-tune from this checkpoint's weights ('default': the "
                                                          "pretrained checkpoint shipped in the package)")
    t.add_argument("--out", required=True, help="run directory (encoder.ckpt, train_log.json, loss_curves.png)")
    steps = bounded_int(0, MAX_STEPS, "steps")
    t.add_argument("--stage1-steps", type=steps, default=None)
    t.add_argument("--readout-steps", type=steps, default=None, help="readout (count + phase) steps in all")
    t.add_argument("--stage2-steps", dest="readout_steps", type=steps, default=None, help=argparse.SUPPRESS)
    t.add_argument("--window", type=bounded_int(500, MAX_WINDOW_TICKS, "--window"), default=None,
                   help=f"long training window in 100 Hz ticks (500 .. {MAX_WINDOW_TICKS})")
    t.add_argument("--episodes", type=bounded_int(1, MAX_EPISODES, "--episodes"), default=None,
                   help="training episodes generated (per window length); with --data: windows cropped")
    t.add_argument("--short-steps", type=steps, default=None, help="readout steps on short windows first")
    t.add_argument("--d-model", type=bounded_int(1, 4096, "--d-model"), default=None)
    t.add_argument("--n-layers", type=bounded_int(1, 64, "--n-layers"), default=None)
    t.add_argument("--d-state", type=bounded_int(1, 256, "--d-state"), default=None)
    t.add_argument("--lr", type=bounded_float(0.0, 10.0, "--lr", lo_open=True), default=None,
                   help=f"Adam learning rate (default: the recipe's, or {FINETUNE_LR:g} with --init)")
    t.add_argument("--seed", type=bounded_int(0, 2**32 - 1, "--seed"), default=None)
    t.add_argument("--frozen-encoder", action="store_true", help="train only the readout on Stage-1 features")
    t.add_argument("--keep-last", action="store_true",
                   help="with --init and --data: keep the fine-tuned weights even when the --init checkpoint "
                        "scores higher on the held-out recordings (by default the better of the two is kept)")
    t.add_argument("--eval-episodes", type=bounded_int(1, MAX_EVAL_EPISODES, "--eval-episodes"), default=8,
                   help="held-out 5000-tick episodes for the final accuracy")
    t.add_argument("--resume", action="store_true", help="continue the run in OUT from OUT/encoder.ckpt")
    t.add_argument("--overwrite", action="store_true", help="replace an earlier run in OUT")
    add_recording_policies(t)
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

    from .config import ConfigError
    from .recording_training import RECORDING_STAGE1_STEPS, fit_config, load_training_folder, split_by_episode
    from .train_config import TrainConfig, with_overrides
    from .training_checkpoint import resume_state

    out = Path(args.out)
    ckpt = out / "encoder.ckpt"
    if args.init and args.resume:
        raise ConfigError("--init starts a new run from a checkpoint and --resume continues the run in --out: "
                          "give one of them")
    if args.data is None and args.val_fraction is not None:
        raise ConfigError("--val-fraction splits the labelled recordings of --data DIR: it needs --data")
    if args.keep_last and not (args.init and args.data is not None):
        raise ConfigError("--keep-last chooses between the --init and the fine-tuned weights of a --data run: it "
                          "needs --init and --data")
    resume = init = split = None
    if args.resume:
        _refuse_finished_stage1_only(ckpt)
        prepare_run_dir(out, resume=True, overwrite=args.overwrite)
        cfg, resume = resume_state(ckpt)
        trained_on = resume["log"].get("data")
        if (trained_on is None) != (args.data is None):
            raise OutputError(f"--resume: the run in {out} trained on "
                              + (f"the recordings of {trained_on.get('folder')!r}: resume it with --data DIR"
                                 if trained_on is not None else "generated episodes: resume it without --data"))
        print(f"[train] resuming {ckpt} at stage-1 step {resume['stage1_step']}, "
              f"readout step {resume['stage2_step']}")
    else:
        base = TrainConfig(task=args.task or "button")
        if args.data is not None and args.stage1_steps is None:
            base = with_overrides(base, stage1_steps=RECORDING_STAGE1_STEPS)
        cfg = with_overrides(base, stage1_steps=args.stage1_steps,
                             stage2_steps=args.readout_steps, window_ticks=args.window,
                             n_train_episodes=args.episodes, n_short_episodes=args.episodes,
                             short_steps=args.short_steps, d_model=args.d_model, n_layers=args.n_layers,
                             d_state=args.d_state, lr=args.lr, seed=args.seed,
                             finetune_encoder=False if args.frozen_encoder else None)
        if args.init:
            from .pretrained import load_init
            cfg, init = load_init(args.init, cfg, asked={"d_model": args.d_model, "n_layers": args.n_layers,
                                                         "d_state": args.d_state})
            if args.lr is None:
                # the from-scratch rate (1e-2) unlearns the pretrained counting on a few recordings
                # (benchmarks/recording_training.py: 0.77 vs 0.86-0.91 held-out at FINETUNE_LR)
                cfg = with_overrides(cfg, lr=FINETUNE_LR)
            print(f"[train] starting from {init.path} ({', '.join(init.parts)}), lr {cfg.lr:g}")
    if args.data is not None:
        # every recording is validated before anything is trained or any earlier run is touched
        refuse_output_onto_inputs([out], [args.data])
        recs = load_training_folder(args.data, args.nan_policy, args.timing_policy, quiet=args.quiet)
        val = resume["log"]["data"].get("val_fraction", 0.2) if resume else (
            0.2 if args.val_fraction is None else args.val_fraction)
        split = split_by_episode(recs, val, cfg.seed, args.data)
        if resume:
            _check_same_split(resume["log"]["data"], split.describe())
        else:
            cfg = fit_config(cfg, split)
    if not args.resume:
        prepare_run_dir(out, resume=False, overwrite=args.overwrite)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"--out {out}: cannot create it ({exc.strerror or exc})") from None
    write_manifest(out, COMMAND, complete=False)
    # at most 2 threads: the model is small, more threads only add synchronisation; a lower setting is kept
    torch.set_num_threads(max(1, min(2, torch.get_num_threads())))
    t0 = time.perf_counter()
    weights = init.state_dicts if init is not None else None
    try:
        if split is not None:
            from .recording_training import train_on_recordings
            res = train_on_recordings(cfg, split, progress_bars=not args.quiet, checkpoint_path=ckpt,
                                      resume=resume, init=weights)
        else:
            from .training import train
            res = train(cfg, progress=not args.quiet, checkpoint_path=ckpt, resume=resume, init=weights)
    except KeyboardInterrupt:
        write_manifest(out, COMMAND, complete=False, extra={"interrupted": True})
        print(f"interrupted: {out} holds an incomplete run (marked so in its manifest); "
              f"--resume continues it from {ckpt.name}" if ckpt.is_file() else
              f"interrupted: {out} holds an incomplete run (marked so in its manifest) and no checkpoint yet",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    train_s = time.perf_counter() - t0
    extra_log = {"init": str(init.path)} if init is not None else {}
    if split is not None:
        return _finish_recordings_run(args, out, cfg, split, res, train_s, extra_log,
                                      init_weights=None if args.keep_last else weights)
    return _finish_task_run(args, out, cfg, res, train_s, extra_log)


def _refuse_finished_stage1_only(ckpt: Path) -> None:
    """--resume of a finished run without labelled recordings: nothing is left to train."""
    from .checkpoint import read_checkpoint
    from .recording_training import STAGE1_ONLY_KIND

    if ckpt.is_file() and read_checkpoint(ckpt)[1].get("kind") == STAGE1_ONLY_KIND:
        raise OutputError(f"--resume: {ckpt} is a finished Stage-1-only run (no labelled recordings): nothing is left "
                          "to train; add labelled recordings and start from it with --init "
                          f"{ckpt}, or --overwrite to start again")


def _check_same_split(stored: dict, now: dict) -> None:
    """--resume with --data: the folder must hold the recordings the run was split into."""
    for key in ("train_labelled", "train_unlabelled", "heldout"):
        a, b = set(stored.get(key, [])), set(now.get(key, []))
        if a != b:
            diff = sorted(a ^ b)
            raise OutputError(f"--resume --data {now['folder']}: the {key.replace('_', ' ')} recordings differ from "
                              f"the run's ({len(diff)} file(s) differ, e.g. {diff[:3]}): resume with the same folder "
                              "and --seed, or start a new run")


def _finish_task_run(args, out: Path, cfg, res, train_s: float, extra_log: dict) -> int:
    from .evaluation import evaluate
    from .loss_plot import plot_curves
    from .window_sampling import make_pool

    ckpt = out / "encoder.ckpt"
    ev_pool = make_pool(cfg.task, args.eval_episodes, cfg.eval_ticks, cfg.seed + 5000)
    ev = evaluate(res.model, res.readout, cfg.model, ev_pool, cfg.n_count, cfg.eval_queries_per_episode,
                  seed=cfg.seed)
    log = dict(res.log, train_config=cfg.to_dict(), train_seconds=train_s, eval=ev,
               eval_episodes=args.eval_episodes, eval_ticks=cfg.eval_ticks, **extra_log)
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


def _keep_better_init(cfg, split, res, ev: dict, init_weights: dict, ckpt: Path) -> dict | None:
    """A fine-tune can lose what the --init checkpoint knew (8 labelled recordings like its own training data
    are too few to improve it), and the held-out recordings are the only evidence the run has: when the init's
    weights score strictly higher on them, they replace the fine-tuned ones in `res` and in `ckpt` (the run is
    then the init checkpoint, scored on this folder). Returns the comparison (or None when it cannot be made)."""
    import copy

    from .recording_training import evaluate_recordings
    from .training import build_optimizers
    from .training_checkpoint import save_training

    if "readout" not in init_weights or ev is None or ev["accuracy"] is None:
        return None
    model, head, disc = copy.deepcopy(res.model), copy.deepcopy(res.readout), copy.deepcopy(res.discriminator)
    for module, name in ((model, "model"), (head, "readout"), (disc, "discriminator")):
        if name in init_weights:
            module.load_state_dict(init_weights[name])
    ev_init = evaluate_recordings(model.eval(), head.eval(), split.heldout, cfg.n_count)
    kept = "init" if ev_init["accuracy"] is not None and ev_init["accuracy"] > ev["accuracy"] else "fine-tuned"
    choice = {"heldout_accuracy_init": ev_init["accuracy"], "heldout_accuracy_finetuned": ev["accuracy"],
              "kept": kept, "heldout_init": ev_init}
    if kept == "init":
        res.model, res.readout, res.discriminator = model, head, disc
        # fresh optimiser states: the run is finished, a --resume has no step left to take
        save_training(ckpt, cfg, model, disc, head, *build_optimizers(cfg, model, disc, head),
                      dict(res.log, kept_init_weights=True), cfg.stage1_steps, cfg.stage2_steps)
    return choice


def _finish_recordings_run(args, out: Path, cfg, split, res, train_s: float, extra_log: dict,
                           init_weights: dict | None = None) -> int:
    from .loss_plot import plot_curves
    from .recording_training import evaluate_recordings

    ckpt = out / "encoder.ckpt"
    labelled = split.train_labelled
    ev = evaluate_recordings(res.model, res.readout, split.heldout, cfg.n_count) if labelled and split.heldout \
        else None
    choice = _keep_better_init(cfg, split, res, ev, init_weights, ckpt) if init_weights is not None else None
    if choice is not None:
        extra_log = dict(extra_log, init_or_finetuned=choice)
        if choice["kept"] == "init":
            ev = choice["heldout_init"]
    log = dict(res.log, train_config=cfg.to_dict(), train_seconds=train_s, heldout=ev, **extra_log)
    atomic_write_json(out / "train_log.json", log)
    plot_curves(res.log, out / "loss_curves.png", f"TacMamba on {split.folder} (seed {cfg.seed})")
    write_manifest(out, COMMAND, complete=True)
    n_unl = len(split.train) - len(labelled)
    print(f"[train] {split.folder}: {len(split.train) + len(split.heldout)} recordings: Stage 1 on {len(split.train)} "
          f"({n_unl} unlabelled), readout on {len(labelled)} labelled, {len(split.heldout)} held out; "
          f"{res.log['params']} params, {train_s:.0f} s (windows of {cfg.short_window_ticks} / "
          f"{cfg.window_ticks} ticks)")
    print(f"[train] wrote {ckpt}, {out / 'train_log.json'}, {out / 'loss_curves.png'}")
    if not labelled:
        print(f"[train] no labelled training recording (no label_count column/key): stopped after Stage 1; {ckpt} "
              "holds the encoder and the Stage-1 discriminator, no readout")
        return 0
    if ev is None or ev["accuracy"] is None:
        print("[train] no held-out recordings (--val-fraction 0, a single labelled recording, or no valid tick): "
              "no held-out accuracy")
        return 0
    for row in ev["recordings"]:
        print(f"[train] held out {row['name']}: {row['ticks']} ticks, count accuracy {row['accuracy']:.4f}, "
              f"final count {row['pred_final_count']} (true {row['final_count']})")
    print(f"[train] held-out count accuracy over {len(ev['recordings'])} recording(s), {ev['ticks']} valid ticks: "
          f"{ev['accuracy']:.4f} (phase {ev['phase_accuracy']:.4f})")
    if choice is not None:
        kept = ("--init weights (the fine-tune did not help; --keep-last keeps it anyway)" if choice["kept"] == "init"
                else "fine-tuned weights")
        print(f"[train] on the held-out recordings the fine-tuned weights scored "
              f"{choice['heldout_accuracy_finetuned']:.4f}, the --init checkpoint's "
              f"{choice['heldout_accuracy_init']:.4f}: kept the {kept}")
    print(f"heldout_accuracy={ev['accuracy']:.6f}")
    return 0
