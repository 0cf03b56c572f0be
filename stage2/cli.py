"""``python -m stage2 bench``: Stage 2 of the paper re-measured on the simulated button / fries / cloth tasks."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sim_tasks import MAX_DEMOS, TASKS
from sim_tasks.registry import POLICY_HZ
from stage2.config import ENCODER_SOURCES, HELDOUT_DEMOS, MAX_TRAIN_STEPS, PHASE_SOURCES, BenchConfig
from stage2.errors import Stage2Error
from tacbase.cli_runner import add_quiet, bounded_float, bounded_int, run


def _steps(text: str) -> tuple[int, ...]:
    try:
        steps = tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"--steps: {text!r} is not a comma-separated list of integers") from None
    if not steps or any(not 1 <= s <= MAX_TRAIN_STEPS for s in steps) or list(steps) != sorted(set(steps)):
        raise argparse.ArgumentTypeError(f"--steps: {text!r}: expected strictly ascending integers in "
                                         f"1..{MAX_TRAIN_STEPS}")
    return steps


def _add_encoder_recipe(p, d: BenchConfig) -> None:
    """The sim encoder's training budget, shared by `bench` and `sim-encoder` so both train the same encoder."""
    p.add_argument("--encoder-demos", type=bounded_int(8, MAX_DEMOS, "--encoder-demos"), default=d.encoder_demos,
                   help=f"expert demonstrations the encoder trains on (default {d.encoder_demos})")
    p.add_argument("--encoder-stage1-steps", type=bounded_int(0, 100_000, "--encoder-stage1-steps"),
                   default=d.encoder_stage1_steps, help=f"Stage-1 steps (default {d.encoder_stage1_steps})")
    p.add_argument("--encoder-readout-steps", type=bounded_int(0, 100_000, "--encoder-readout-steps"),
                   default=d.encoder_readout_steps, help=f"readout steps (default {d.encoder_readout_steps})")


def _add_bench(sub) -> None:
    d = BenchConfig()
    p = sub.add_parser("bench", help="train and evaluate the stand-in VLA (true-state, vision-only, tactile "
                                     "uniform, tactile phase-uniform) beside the scripted expert on one simulated "
                                     "task",
                       description=__doc__.splitlines()[0])
    p.add_argument("--task", choices=TASKS, required=True)
    p.add_argument("--steps", type=_steps, default=d.train_steps,
                   help="comma-separated training steps to evaluate at (snapshots of one cosine-schedule run; "
                        f"default {','.join(map(str, d.train_steps))})")
    p.add_argument("--demos", type=bounded_int(10, MAX_DEMOS, "--demos"), default=d.n_demos,
                   help=f"expert demonstrations (default {d.n_demos})")
    p.add_argument("--checkpoint", default=None,
                   help="trained TacMamba checkpoint (default: --encoder decides)")
    p.add_argument("--encoder", choices=ENCODER_SOURCES, default=d.encoder,
                   help="without --checkpoint: 'sim' trains Stage 1 + readout on the simulator's own force streams "
                        "(default), 'random' keeps a seeded random initialisation")
    _add_encoder_recipe(p, d)
    p.add_argument("--policy-hz", type=int, choices=POLICY_HZ, default=d.policy_hz,
                   help="policy decisions per second: 1 = one 100-tick action chunk per decision (the paper's "
                        f"System 2), 10 = 10 ticks (default {d.policy_hz})")
    p.add_argument("--seeds", type=bounded_int(1, 20, "--seeds"), default=d.n_seeds,
                   help=f"training seeds per point (default {d.n_seeds})")
    p.add_argument("--phases", choices=PHASE_SOURCES, default=d.phases,
                   help="phases of Phase-Uniform Sampling: the simulator's ground-truth sub-tasks (default), "
                        "contact + action events, or the force-only Stage-1 segmentation")
    p.add_argument("--seed", type=bounded_int(0, 2**31 - 1, "--seed"), default=d.seed)
    p.add_argument("--positions", type=bounded_int(1, 1000, "--positions"), default=d.n_positions,
                   help=f"evaluation initial positions (default {d.n_positions})")
    p.add_argument("--trials", type=bounded_int(1, 100, "--trials"), default=d.n_trials,
                   help=f"evaluation trials per position (default {d.n_trials})")
    p.add_argument("--width", type=bounded_int(4, 2048, "--width"), default=d.width,
                   help=f"stand-in VLA width, a multiple of 4 (default {d.width})")
    p.add_argument("--max-steps", type=bounded_int(20, 1000, "--max-steps"), default=None,
                   help="task time limit [decisions] (default: the task's own at the policy rate)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="directory for stage2.json / stage2_success.png / stage2.md (the committed report: "
                        "--out reports)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace DIR/stage2.json instead of merging into it (needed when it holds results on "
                        "another number of evaluation episodes)")
    add_quiet(p, no_progress_alias=True)
    p.set_defaults(func=_run_bench)


def _run_bench(args) -> int:
    from stage2.bench import run_bench

    cfg = BenchConfig(task=args.task, n_demos=args.demos, train_steps=args.steps, seed=args.seed,
                      checkpoint=args.checkpoint, n_positions=args.positions, n_trials=args.trials,
                      width=args.width, max_steps=args.max_steps, n_seeds=args.seeds, policy_hz=args.policy_hz,
                      phases=args.phases, encoder=args.encoder, encoder_demos=args.encoder_demos,
                      encoder_stage1_steps=args.encoder_stage1_steps,
                      encoder_readout_steps=args.encoder_readout_steps)
    if not args.quiet:
        from stage2.evaluation import ENCODER_STEP

        print(f"[stage2] encoder rollouts: {ENCODER_STEP}", file=sys.stderr)
    report = run_bench(cfg, Path(args.out), overwrite=args.overwrite, quiet=args.quiet)
    if not args.quiet:
        for r in report["results"]:
            if r["task"] == cfg.task and r.get("policy_hz") == cfg.policy_hz:
                lo, hi = r["ci95_global"]
                print(f"{r['task']:6s} {r['variant']:22s} steps {r['train_steps']:6d}  "
                      f"global {100 * r['global_success']:5.1f} % [{100 * lo:.0f}, {100 * hi:.0f}]  "
                      f"atomic {100 * r['atomic_success']:5.1f} %")
    print(f"wrote {Path(args.out) / 'stage2.json'}, stage2_success.png, stage2.md")
    return 0


def _add_sim_encoder(sub) -> None:
    d = BenchConfig()
    p = sub.add_parser("sim-encoder", help="train the encoder on one task's simulated force streams and score it "
                                           "on held-out demonstrations (the bench's encoder, without the policy "
                                           "rows)",
                       description="Train Stage 1 + readout on the simulator's expert demonstrations and print the "
                                   "count head's accuracy (every tick, decision ticks, where its errors sit) and "
                                   "a probe's per-decision accuracy on held-out demonstrations.")
    p.add_argument("--task", choices=TASKS, required=True)
    p.add_argument("--policy-hz", type=int, choices=POLICY_HZ, default=d.policy_hz,
                   help=f"policy decisions per second of the recorded demonstrations (default {d.policy_hz})")
    p.add_argument("--demos", type=bounded_int(10, MAX_DEMOS, "--demos"), default=d.n_demos,
                   help=f"policy demonstrations the probe trains on (default {d.n_demos}, as the bench)")
    _add_encoder_recipe(p, d)
    p.add_argument("--heldout", type=bounded_int(1, MAX_DEMOS, "--heldout"), default=HELDOUT_DEMOS,
                   help=f"held-out demonstrations scored (default {HELDOUT_DEMOS}, as the bench)")
    p.add_argument("--click-drop-frac", type=bounded_float(0.0, 1.0, "--click-drop-frac", lo_open=True),
                   default=None, help="button only: where a click happens, as the fraction of the switch curve's "
                                      "peak-to-valley force drop (default: the task's own; 1.0 = at the valley)")
    p.add_argument("--short-step-frac", type=bounded_float(0.0, 1.0, "--short-step-frac"), default=None,
                   help="share of the readout steps on the short windows (default: the task's own, "
                        "stage2.sim_encoder.SHORT_STEP_FRAC)")
    p.add_argument("--seed", type=bounded_int(0, 2**31 - 1, "--seed"), default=d.seed)
    p.add_argument("--out", default=None, metavar="FILE",
                   help="also write the scores as JSON to FILE (refused if it exists, unless --overwrite)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    add_quiet(p)
    p.set_defaults(func=_run_sim_encoder)


def _run_sim_encoder(args) -> int:
    from tacbase.atomic_output import atomic_write_json, check_writable_dir

    if args.click_drop_frac is not None and args.task != "button":
        raise Stage2Error(f"--click-drop-frac {args.click_drop_frac}: only the button task has clicks, not "
                          f"{args.task!r}")
    out = Path(args.out) if args.out else None
    if out is not None:
        if out.exists() and not args.overwrite:
            raise Stage2Error(f"{out}: exists (pass --overwrite to replace it)")
        check_writable_dir(out.parent)
    cfg = BenchConfig(task=args.task, n_demos=args.demos, seed=args.seed, policy_hz=args.policy_hz,
                      encoder_demos=args.encoder_demos, encoder_stage1_steps=args.encoder_stage1_steps,
                      encoder_readout_steps=args.encoder_readout_steps)
    from stage2.sim_encoder import measure_sim_encoder

    res = measure_sim_encoder(cfg, args.heldout, args.click_drop_frac, args.short_step_frac)
    cmd = (f"python -m stage2 sim-encoder --task {args.task} --policy-hz {args.policy_hz} --demos {args.demos} "
           f"--encoder-demos {args.encoder_demos} --encoder-stage1-steps {args.encoder_stage1_steps} "
           f"--encoder-readout-steps {args.encoder_readout_steps} --heldout {args.heldout} --seed {args.seed}"
           + (f" --click-drop-frac {args.click_drop_frac}" if args.click_drop_frac is not None else "")
           + (f" --short-step-frac {args.short_step_frac}" if args.short_step_frac is not None else ""))
    res["command"] = cmd
    sc, errs = res["scores"], res["scores"]["count_head_errors"]
    print(f"{args.task} {args.policy_hz} Hz seed {args.seed}: count head tick accuracy "
          f"{100 * sc['count_head_tick_accuracy']:.2f} % (errors within +-{errs['near_event_ticks']} ticks of an "
          f"event {100 * errs['error_rate_near_event']:.2f} %, farther {100 * errs['error_rate_far_from_events']:.2f} "
          f"% in {errs['streams_with_far_errors']} of {args.heldout} streams), decision accuracy "
          f"{100 * sc['count_head_decision_accuracy']:.2f} %, probe decision accuracy "
          f"{100 * sc['probe_decision_accuracy']:.2f} %; wall {res['wall_s'] / 60:.1f} min (encoder "
          f"{res['train_wall_s'] / 60:.1f} min), load {res['loadavg_start'][0]:.1f} -> {res['loadavg_end'][0]:.1f}")
    if out is not None:
        atomic_write_json(out, res)
        print(f"wrote {out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m stage2", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    _add_bench(sub)
    _add_sim_encoder(sub)
    return p


def main(argv=None) -> int:
    return run(build_parser, argv, error_types=(Stage2Error,))
