"""``python -m tacmamba bench-accuracy``: the paper's Table I on our data.

Every model (TacMamba and the baselines of :mod:`tacmamba.baselines`, similar parameter counts) is
trained with the same protocol (:mod:`tacmamba.training`: Stage 1 + readout, same data, same budget,
several seeds) and scored on held-out episodes of ``history`` ticks: count accuracy at 100 uniformly
drawn query ticks per episode, the same ticks for every model, each answered from the whole history
before it. Latency and memory are measured per model in a fresh child process (one thread): the
median time of one per-tick output (``step``) with ``history`` ticks already seen, and the peak
resident-memory increase of that inference above the process's baseline after building the model.

Writes ``reports/encoder_accuracy.json`` and ``reports/encoder_table.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from tacbase.atomic_output import atomic_write_bytes, atomic_write_json, atomic_write_with
from tacbase.cli_runner import add_quiet, bounded_int
from tacbase.errors import ToolkitError
from tactile_data.task_generators import TASKS

from .config import ConfigError
from .train_config import MAX_EPISODES, MAX_STEPS, MAX_WINDOW_TICKS

TABLE_MODELS = ("cnn1d", "transformer", "bilstm", "lstm", "tacmamba")
PAPER_NAMES = {"cnn1d": "1D-CNN", "transformer": "Transformer", "bilstm": "Bi-LSTM", "lstm": "Single-LSTM",
               "tacmamba": "TacMamba"}
# baseline sizes chosen so every model has 5-7 k parameters (see the `params` column)
BASELINE_KWARGS = {"cnn1d": (), "transformer": (), "bilstm": (), "lstm": ()}
# Held-out test episodes. The training recipe (TrainConfig defaults) was chosen by looking at the
# episodes of VALIDATION_POOL_SEED; the table is scored on fresh ones, unseen while tuning.
VALIDATION_POOL_SEED = 424242
TEST_POOL_SEED = 20261212
# measured training cost relative to the 1D-CNN (schedules the slow models first when --jobs > 1)
RELATIVE_COST = {"tacmamba": 3.0, "transformer": 2.5, "bilstm": 2.0, "lstm": 1.0, "cnn1d": 1.0}


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("bench-accuracy", help="Table I: accuracy / latency / memory of TacMamba vs baselines")
    p.add_argument("--task", choices=TASKS, default="button")
    p.add_argument("--models", default=",".join(TABLE_MODELS), help="comma-separated subset")
    p.add_argument("--seeds", type=bounded_int(1, 100, "--seeds"), default=2)
    p.add_argument("--history", type=bounded_int(500, MAX_WINDOW_TICKS, "--history"), default=5000,
                   help="evaluation history in 100 Hz ticks")
    p.add_argument("--eval-episodes", type=bounded_int(1, MAX_EPISODES, "--eval-episodes"), default=24)
    steps = bounded_int(0, MAX_STEPS, "steps")
    p.add_argument("--stage1-steps", type=steps, default=None)
    p.add_argument("--readout-steps", type=steps, default=None, help="readout (count + phase) steps in all")
    p.add_argument("--stage2-steps", dest="readout_steps", type=steps, default=None, help=argparse.SUPPRESS)
    p.add_argument("--window", type=bounded_int(500, MAX_WINDOW_TICKS, "--window"), default=None,
                   help="long training window in 100 Hz ticks")
    p.add_argument("--short-steps", type=steps, default=None, help="readout steps on short windows first")
    p.add_argument("--episodes", type=bounded_int(1, MAX_EPISODES, "--episodes"), default=None,
                   help="training episodes")
    p.add_argument("--latency-steps", type=bounded_int(1, 100_000, "--latency-steps"), default=20)
    p.add_argument("--out", default="reports", help="report directory (default: reports/, the committed table)")
    p.add_argument("--tiny", action="store_true", help="tiny sizes for tests (minutes -> seconds)")
    p.add_argument("--jobs", type=bounded_int(1, 64, "--jobs"), default=2,
                   help="models trained in parallel (one torch thread each)")
    p.add_argument("--leave-switches-out", action="store_true",
                   help="button: train every model on the training switches of the fixed leave-switches-out split "
                        "and add the accuracy on episodes of the held-out switches (a column / JSON field)")
    add_quiet(p, no_progress_alias=True)
    p.set_defaults(func=run)


class BenchmarkError(ToolkitError):
    """A benchmark child process failed; the message carries the end of its stderr."""


# ----------------------------------------------------------------------------- latency / memory child

def _warm_state(model, name: str, x):
    """State after feeding x (1, L, C): history-type baselines get their history built directly from the
    front end (what their own step would have accumulated), the others are stepped tick by tick."""
    import torch
    if name in ("bilstm", "transformer"):
        rs = model.front.init_state(1)
        hs = []
        for t in range(x.shape[1]):
            h, rs = model.front.step(x[:, t], rs)
            hs.append(h)
        return (rs, torch.stack(hs, dim=1))
    state = model.init_state(1)
    for t in range(x.shape[1]):
        _, state = model.step(x[:, t], state)
    return state


def _child(spec_json: str) -> None:
    import torch

    from .train_config import TrainConfig, build_model
    torch.set_num_threads(1)
    spec = json.loads(spec_json)
    cfg = TrainConfig.from_dict(spec["train_config"])
    torch.manual_seed(0)
    model = build_model(cfg).eval()
    history, n_timed = int(spec["history"]), int(spec["steps"])
    x = 0.02 * torch.randn(1, history + n_timed + 3, 1)
    with torch.no_grad():
        s0 = model.init_state(1)
        for k in range(3):   # first-call allocations (kernels, caches) are not inference memory
            _, s0 = model.step(x[:, k], s0)
        del s0
        base_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        state = _warm_state(model, cfg.model, x[:, :history - 1])
        times = []
        for k in range(n_timed + 3):
            xt = x[:, history - 1 + k]
            t0 = time.perf_counter()
            _, new_state = model.step(xt, state)
            times.append(time.perf_counter() - t0)
            if cfg.model not in ("bilstm", "transformer"):
                state = new_state   # O(1) models advance; history models stay at `history` ticks
        peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({"median_us": float(np.median(times[3:]) * 1e6), "std_us": float(np.std(times[3:]) * 1e6),
                      "peak_mem_mb": (peak_kb - base_kb) / 1024.0, "state_kb": _nbytes(state) / 1024.0}))


def _nbytes(obj) -> int:
    """Bytes of all tensors in a (nested) recurrent state: what a deployed model carries between ticks."""
    import torch
    if isinstance(obj, torch.Tensor):
        return obj.numel() * obj.element_size()
    if isinstance(obj, (tuple, list)):
        return sum(_nbytes(o) for o in obj)
    if hasattr(obj, "tensors"):
        return sum(_nbytes(o) for o in obj.tensors())
    return 0


def measure_inference(train_config: dict, history: int, steps: int) -> dict:
    spec = json.dumps({"train_config": train_config, "history": history, "steps": steps})
    code = "import sys; from tacmamba.accuracy_benchmark import _child; _child(sys.argv[1])"
    root = str(Path(__file__).resolve().parents[1])
    env = dict(os.environ, PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-c", code, spec], capture_output=True, text=True, env=env, timeout=1800)
    if r.returncode != 0:
        raise BenchmarkError(f"latency child for {train_config['model']} failed: {r.stderr.strip()[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


# ----------------------------------------------------------------------------- benchmark

def default_config(model: str, task: str, seed: int, tiny: bool):
    from .train_config import TrainConfig
    # the default budget is TrainConfig's: Stage 1 on 20 short batches, readout 1500 steps on 1000-tick
    # dense windows (batch 4) then 300 steps on 5000-tick windows (batch 2). Event detection, not retention,
    # limits every model, and short dense steps teach it ~4x cheaper per press
    # (benchmarks/readout_recipe_study.py).
    cfg = TrainConfig(task=task, model=model, seed=seed, baseline_kwargs=BASELINE_KWARGS.get(model, ()))
    if tiny:
        cfg = replace(cfg, window_ticks=600, short_window_ticks=600, n_train_episodes=6, n_short_episodes=6,
                      stage1_steps=2, stage2_steps=3,
                      short_steps=1, batch_size=2, pairs_per_class=4, noncausal_queries=2, eval_queries_per_episode=10)
    return cfg


def _train_and_score(m: str, task: str, seeds: int, history: int, eval_episodes: int, overrides: dict | None,
                     tiny: bool, progress: bool, threads: int, leave_out: bool = False) -> tuple[dict, dict]:
    """Train ``m`` for every seed and score it on the held-out episodes: (row without latency, config).

    With `leave_out` the training episodes and the ``accuracy`` test episodes use the training switches of the
    leave-switches-out split only, and ``accuracy_leave_switches_out`` is scored on episodes of its held-out
    switches (never seen in training)."""
    import torch

    from .evaluation import evaluate
    from .train_config import with_overrides
    from .training import train
    from .window_sampling import make_pool, make_pools
    torch.set_num_threads(threads)
    train_curves = lo_pool = None
    if leave_out:
        from tactile_data.switch_splits import leave_switches_out
        split = leave_switches_out()
        train_curves = split.train
        lo_pool = make_pool(task, eval_episodes, history, TEST_POOL_SEED + 1, curves=split.test)
    eval_pool = make_pool(task, eval_episodes, history, TEST_POOL_SEED, curves=train_curves)
    accs, accs_all, accs_lo, sps, train_s, cfg, pools, res = [], [], [], [], [], None, None, None
    for s in range(seeds):
        cfg = with_overrides(default_config(m, task, s, tiny), **(overrides or {}))
        if pools is None:   # the same training episodes for every seed and every model (fixed pool seeds)
            pools = make_pools(cfg, curves=train_curves)
        t0 = time.perf_counter()
        res = train(cfg, progress=progress, pools=pools)
        train_s.append(time.perf_counter() - t0)
        ev = evaluate(res.model, res.readout, m, eval_pool, cfg.n_count, cfg.eval_queries_per_episode, seed=0)
        accs.append(ev["accuracy"])
        if lo_pool is not None:
            accs_lo.append(evaluate(res.model, res.readout, m, lo_pool, cfg.n_count, cfg.eval_queries_per_episode,
                                    seed=0)["accuracy"])
        if "accuracy_all_ticks" in ev:
            accs_all.append(ev["accuracy_all_ticks"])
        sps.append(res.log["samples_per_s"])
        print(f"[bench] {m} seed {s}: accuracy {ev['accuracy']:.4f} ({train_s[-1]:.0f} s training)",
              file=sys.stderr, flush=True)
    row = {"model": m, "accuracy": float(np.mean(accs)), "accuracy_std": float(np.std(accs)),
           "seeds": seeds, "params": int(res.log["params"]), "accuracy_per_seed": accs,
           "train_seconds_per_seed": float(np.mean(train_s)),
           "train_samples_per_s": {k: float(np.mean([d[k] for d in sps if k in d])) for k in sps[0]},
           "train_window_ticks": cfg.window_ticks}
    if accs_all:
        row["accuracy_all_ticks"] = float(np.mean(accs_all))
    if accs_lo:
        row.update(accuracy_leave_switches_out=float(np.mean(accs_lo)),
                   accuracy_leave_switches_out_std=float(np.std(accs_lo)), accuracy_leave_switches_out_per_seed=accs_lo)
    return row, cfg.to_dict()


def run_benchmark(task: str = "button", models=TABLE_MODELS, seeds: int = 2, history: int = 5000,
                  eval_episodes: int = 12, overrides: dict | None = None, latency_steps: int = 20,
                  out_dir: str | Path = "reports", tiny: bool = False, progress: bool = True, jobs: int = 1,
                  leave_switches_out: bool = False, command_line: str = "") -> dict:
    """Train/score every model (``jobs`` models at a time in spawned processes, one torch thread each),
    then measure latency and memory one model at a time, so the timings do not compete with training."""
    import torch
    for m in models:
        if m not in TABLE_MODELS:
            raise ConfigError(f"bench-accuracy: unknown model {m!r}; choose from {TABLE_MODELS}")
    if seeds < 1:
        raise ConfigError(f"bench-accuracy: --seeds={seeds!r} must be >= 1")
    if jobs < 1:
        raise ConfigError(f"bench-accuracy: --jobs={jobs!r} must be >= 1")
    if leave_switches_out and task != "button":
        raise ConfigError(f"bench-accuracy: --leave-switches-out splits the button switches; task is {task!r}")
    t_start = time.perf_counter()
    # at most 2 threads: the models are small, more threads only add synchronisation; a lower setting
    # (OMP_NUM_THREADS, torch.set_num_threads) is kept
    threads = 1 if jobs > 1 else max(1, min(2, torch.get_num_threads()))
    # slowest first, so parallel jobs finish together; rows go back to the table order afterwards
    run_order = sorted(models, key=lambda m: -RELATIVE_COST.get(m, 1.0))
    args = [(m, task, seeds, history, eval_episodes, overrides, tiny, progress and jobs == 1, threads,
             leave_switches_out) for m in run_order]
    if jobs == 1:
        done = [_train_and_score(*a) for a in args]
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor
        with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as ex:
            done = list(ex.map(_train_and_score, *zip(*args)))
    done = sorted(done, key=lambda d: list(models).index(d[0]["model"]))
    results = []
    for row, cfg in done:
        lat = measure_inference(cfg, history, latency_steps if not tiny else 3)
        row.update(median_us=lat["median_us"], peak_mem_mb=lat["peak_mem_mb"], latency_std_us=lat["std_us"],
                   state_kb=lat["state_kb"])
        results.append(row)
    order = ["model", "accuracy", "accuracy_std", "seeds", "params", "median_us", "peak_mem_mb"]
    results = [{**{k: r[k] for k in order}, **{k: v for k, v in r.items() if k not in order}} for r in results]
    train_cfg = done[-1][1]
    report = {"task": task, "history": history, "results": results, "command": command_line,
              "protocol": {"eval_episodes": eval_episodes, "test_pool_seed": TEST_POOL_SEED,
                           "validation_pool_seed": VALIDATION_POOL_SEED,
                           "switches": ("leave-switches-out split (tactile_data.switch_splits): training and "
                                        "`accuracy` on its training switches, `accuracy_leave_switches_out` on its "
                                        "held-out switches" if leave_switches_out else "all of the generator's"),
                           "queries_per_episode": train_cfg["eval_queries_per_episode"],
                           "metric": "count accuracy at uniformly drawn query ticks, whole history before each",
                           "training": {k: v for k, v in train_cfg.items() if k not in ("model", "seed",
                                                                                       "baseline_kwargs")},
                           "latency": "median per-tick step() time at this history, 1 thread, fresh process",
                           "memory": "peak RSS increase of that inference (history state + step) above the built, "
                                     "warmed-up model, fresh process"},
              "wall_seconds": time.perf_counter() - t_start, "jobs": jobs, "torch_threads_per_job": threads,
              "torch_version": torch.__version__}
    write_reports(report, Path(out_dir))
    return report


def table_markdown(report: dict) -> str:
    lo = all("accuracy_leave_switches_out" in r for r in report["results"])
    lines = [f"# Table I on our data: task `{report['task']}`, history {report['history']} ticks "
             f"({report['history'] / 100:.0f} s at 100 Hz)", "",
             "| Model | Acc. |" + (" Acc. held-out switches |" if lo else "") + " Lat. (ms) | Mem. (MB) | State (kB) "
             "| Params | Seeds | train samples/s (Stage 1 / readout short / readout long) |",
             "|---|---|" + ("---|" if lo else "") + "---|---|---|---|---|---|"]
    top = max(report["results"], key=lambda r: r["accuracy"])
    for r in report["results"]:
        acc = f"{100 * r['accuracy']:.2f}% +- {100 * r['accuracy_std']:.2f}"
        # bold: the best mean, and every model it does not beat by more than one seed-std (a tie)
        if r["accuracy"] >= top["accuracy"] - max(top["accuracy_std"], r["accuracy_std"]):
            acc = f"**{acc}**"
        sps = " / ".join(f"{v:.1f}" for v in r["train_samples_per_s"].values())
        state = f"{r['state_kb']:.1f}" if "state_kb" in r else "-"
        acc_lo = (f" {100 * r['accuracy_leave_switches_out']:.2f}% +- "
                  f"{100 * r['accuracy_leave_switches_out_std']:.2f} |" if lo else "")
        lines.append(f"| {PAPER_NAMES.get(r['model'], r['model'])} | {acc} |{acc_lo} {r['median_us'] / 1000:.3f} +- "
                     f"{r['latency_std_us'] / 1000:.3f} | {r['peak_mem_mb']:.2f} | {state} | {r['params']} | "
                     f"{r['seeds']} | {sps} |")
    p = report["protocol"]
    lines += ["", f"Accuracy: per-tick event count (`label_count`) at {p['queries_per_episode']} uniformly drawn "
              f"query ticks in each of {p['eval_episodes']} held-out test episodes (generator seed "
              f"{p.get('test_pool_seed', '?')}; the training recipe was tuned on other episodes, seed "
              f"{p.get('validation_pool_seed', '?')}), mean +- std over seeds; bold: the best mean and every "
              "model within one seed-std of it. "
              "Latency: median time of one per-tick output with the full history seen (1 thread). "
              "Memory: peak RSS increase of that inference (0.00 = below what the allocator shows in RSS). "
              "State: bytes carried between ticks at this history (Transformer/Bi-LSTM keep the whole history). "
              f"Training windows: {p['training']['short_window_ticks']} ticks (Stage 1, first "
              f"{p['training']['short_steps']} readout steps) and {p['training']['window_ticks']} ticks (the other "
              f"{p['training']['stage2_steps'] - p['training']['short_steps']} readout steps), Adam lr "
              f"{p['training']['lr']:g}, the same for every model. "
              f"Wall time of the whole run: {report['wall_seconds'] / 60:.1f} min.", ""]
    if lo:
        lines += [f"Switches: {p['switches']}.", ""]
    if report.get("command"):
        lines += [f"Command: `{report['command']}`", ""]
    return "\n".join(lines)


def plot_report(report: dict, path: Path) -> None:
    """Accuracy vs per-tick latency (the paper's accuracy-efficiency trade-off), one point per model."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for i, r in enumerate(sorted(report["results"], key=lambda r: -r["accuracy"])):
        ax.errorbar(r["median_us"] / 1000, 100 * r["accuracy"], yerr=100 * r["accuracy_std"], fmt="o", capsize=3)
        # labels alternate below / above in accuracy order, so models with equal accuracy stay readable
        ax.annotate(f"{PAPER_NAMES.get(r['model'], r['model'])} ({r['params']} p)",
                    (r["median_us"] / 1000, 100 * r["accuracy"]), textcoords="offset points",
                    xytext=(6, -13 if i % 2 == 0 else 5), fontsize=8)
    ax.axvline(10.0, color="gray", ls="--", lw=1)
    ax.text(10.0, 2, " 10 ms = one 100 Hz tick", fontsize=8, color="gray")
    ax.set_xscale("log")
    ax.set_xlabel(f"per-tick latency at history {report['history']} [ms] (1 thread)")
    ax.set_ylabel("count accuracy [%]")
    ax.set_ylim(0, 100)
    ax.set_title(f"Table I on our data: task '{report['task']}', mean +- std over seeds", fontsize=10)
    fig.tight_layout()
    atomic_write_with(path, lambda fh: fig.savefig(fh, format="png", dpi=110))
    plt.close(fig)


def write_reports(report: dict, out: Path) -> None:
    atomic_write_json(out / "encoder_accuracy.json", report)
    atomic_write_bytes(out / "encoder_table.md", table_markdown(report).encode("utf-8"))
    plot_report(report, out / "encoder_accuracy.png")


def _command_line(args) -> str:
    """The command as run (flags that differ from the defaults), for the report."""
    parts = ["python -m tacmamba bench-accuracy"]
    for flag, v, default in (("--task", args.task, "button"), ("--models", args.models, ",".join(TABLE_MODELS)),
                             ("--seeds", args.seeds, 2), ("--history", args.history, 5000),
                             ("--eval-episodes", args.eval_episodes, 24), ("--stage1-steps", args.stage1_steps, None),
                             ("--readout-steps", args.readout_steps, None), ("--window", args.window, None),
                             ("--short-steps", args.short_steps, None), ("--episodes", args.episodes, None),
                             ("--latency-steps", args.latency_steps, 20), ("--out", args.out, "reports"),
                             ("--jobs", args.jobs, 2)):
        if v != default:
            parts += [flag, str(v)]
    parts += [f for f, on in (("--tiny", args.tiny), ("--leave-switches-out", args.leave_switches_out)) if on]
    return " ".join(parts)


def run(args) -> int:
    models = [m.strip() for m in args.models.split(",") if m.strip()]
    overrides = {"stage1_steps": args.stage1_steps, "stage2_steps": args.readout_steps,
                 "short_steps": args.short_steps, "window_ticks": args.window,
                 "n_train_episodes": args.episodes, "n_short_episodes": args.episodes}
    # every recipe is validated before the first model trains, not in a worker minutes later
    from .train_config import with_overrides
    for m in models:
        with_overrides(default_config(m, args.task, 0, args.tiny), **overrides)
    rep = run_benchmark(args.task, models, args.seeds, args.history, args.eval_episodes, overrides,
                        args.latency_steps, args.out, args.tiny, progress=not args.quiet, jobs=args.jobs,
                        leave_switches_out=args.leave_switches_out, command_line=_command_line(args))
    print(table_markdown(rep))
    print(f"wrote {Path(args.out) / 'encoder_accuracy.json'} and {Path(args.out) / 'encoder_table.md'}")
    return 0
