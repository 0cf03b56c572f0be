"""How the TacMamba training recipe for Table I was chosen: an ablation on the *validation* episodes.

    python benchmarks/readout_recipe_study.py [--seeds 2] [--jobs 2] [--only NAME ...] [--out reports]

(--only re-runs those recipes and keeps the other rows of an existing report.)

Each named recipe below is TrainConfig's defaults with a few fields put back to earlier values; each
is trained for every seed and scored like Table I (count accuracy at 100 uniformly drawn query ticks
per 5000-tick episode), but on the validation pool (generator seed VALIDATION_POOL_SEED) that the
recipe was tuned on, never on Table I's test pool. The steps go from the first budget (the recipe
of the first Table I, 79.8%) to today's defaults, one change at a time, in the order they were found.

Writes reports/encoder_recipe_study.json and reports/encoder_recipe_study.md.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

# the first budget: Table I's recipe before this study (600-tick short windows, few short steps)
FIRST = {"dt_min": 1e-4, "dt_rank": 0, "uniform_tick_weight": 0.0, "short_window_ticks": 600,
         "short_attempts_per_5000": (10, 25), "n_short_episodes": 128, "short_steps": 150, "stage2_steps": 600,
         "lr": 5e-3}
RECIPES = {   # key: (what changed, TrainConfig overrides)
    "first": ("first budget (Table I before this study)", FIRST),
    "memory": ("+ dt_min 1e-5, uniform tick weight 0.5, dt rank 4",
               {**FIRST, "dt_min": 1e-5, "uniform_tick_weight": 0.5, "dt_rank": 4}),
    "dense": ("+ dense 1000-tick windows: 1500 short + 300 long readout steps",
              {**FIRST, "dt_min": 1e-5, "uniform_tick_weight": 0.5, "dt_rank": 4, "short_window_ticks": 1000,
               "short_attempts_per_5000": (15, 30), "n_short_episodes": 512, "short_steps": 1500,
               "stage2_steps": 1800}),
    "lr": ("+ lr 1e-2", {"dt_min": 1e-5}),
    "dt": ("+ back to the encoder's own dt_min 1e-4 (today's TrainConfig defaults)", {}),
}


def run_one(name: str, overrides: dict, seed: int, eval_episodes: int) -> dict:
    import torch

    from tacmamba.accuracy_benchmark import VALIDATION_POOL_SEED
    from tacmamba.evaluation import evaluate
    from tacmamba.train_config import TrainConfig
    from tacmamba.training import train
    from tacmamba.window_sampling import make_pool, make_pools
    torch.set_num_threads(1)
    cfg = TrainConfig(seed=seed, **overrides)
    t0 = time.perf_counter()
    res = train(cfg, progress=False, pools=make_pools(cfg))
    train_s = time.perf_counter() - t0
    pool = make_pool(cfg.task, eval_episodes, cfg.eval_ticks, VALIDATION_POOL_SEED)
    ev = evaluate(res.model, res.readout, cfg.model, pool, cfg.n_count, cfg.eval_queries_per_episode, seed=0)
    print(f"[study] {name!r} seed {seed}: {ev['accuracy']:.4f} ({train_s:.0f} s)", file=sys.stderr, flush=True)
    return {"recipe": name, "seed": seed, "accuracy": ev["accuracy"], "train_seconds": train_s,
            "config": cfg.to_dict()}


def markdown(report: dict) -> str:
    lines = ["# TacMamba training recipe study (validation episodes, not Table I's test episodes)", "",
             "| Recipe | Accuracy (mean +- std) | per seed | train s / seed |", "|---|---|---|---|"]
    for name, rows in report["recipes"].items():
        acc = [r["accuracy"] for r in rows]
        lines.append(f"| `{name}`: {RECIPES[name][0]} | {100 * np.mean(acc):.1f}% +- {100 * np.std(acc):.1f} | "
                     + ", ".join(f"{100 * a:.1f}%" for a in acc)
                     + f" | {np.mean([r['train_seconds'] for r in rows]):.0f} |")
    lines += ["", f"TacMamba, task button, {report['eval_episodes']} validation episodes of 5000 ticks (generator "
              f"seed {report['validation_pool_seed']}), 100 query ticks each. Each recipe lists only what "
              "differs from today's TrainConfig defaults in `benchmarks/readout_recipe_study.py`; training "
              "times are wall seconds with two runs sharing the 2 cores. "
              "Command: `python benchmarks/readout_recipe_study.py` (all rows; `--only NAME` re-runs one row, "
              f"last run: `{report['command']}`).", ""]
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    from tacbase.cli_runner import bounded_int
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=bounded_int(1, 100, "--seeds"), default=2)
    ap.add_argument("--jobs", type=bounded_int(1, 64, "--jobs"), default=2)
    ap.add_argument("--eval-episodes", type=bounded_int(1, 10_000, "--eval-episodes"), default=24)
    ap.add_argument("--only", nargs="*", choices=list(RECIPES), help="recipe names to run (default: all)")
    ap.add_argument("--out", default=str(ROOT / "reports"), help="report directory (default: reports/)")
    ap.set_defaults(func=study)
    return ap


def _kept_rows(old: Path, only) -> dict:
    """The rows of an existing report that an --only run keeps (it updates its recipes' rows, keeps the others)."""
    from tacbase.atomic_output import OutputError
    if not (only and old.is_file()):
        return {}
    try:
        kept = json.loads(old.read_text())["recipes"]
    except (ValueError, KeyError, TypeError) as e:
        raise OutputError(f"cannot merge into {old}: {e!r} (delete it or run every recipe)") from None
    if not isinstance(kept, dict):
        raise OutputError(f"cannot merge into {old}: 'recipes' is not a mapping (delete it or run every recipe)")
    return kept


def main(argv=None) -> int:
    from tacbase.cli_runner import run
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser
    return run(lambda: _with_command(parser(), argv), argv)


def _with_command(parser: argparse.ArgumentParser, argv: list[str]) -> argparse.ArgumentParser:
    # the report records the command line that produced it
    parser.set_defaults(command_line=" ".join(["python benchmarks/readout_recipe_study.py", *argv]))
    return parser


def study(args) -> int:
    from tacbase.atomic_output import atomic_write_bytes, atomic_write_json
    from tacmamba.accuracy_benchmark import VALIDATION_POOL_SEED
    names = args.only or list(RECIPES)
    out = Path(args.out)
    kept = _kept_rows(out / "encoder_recipe_study.json", args.only)
    tasks = [(n, RECIPES[n][1], s, args.eval_episodes) for n in names for s in range(args.seeds)]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.jobs, mp_context=get_context("spawn")) as ex:
        rows = list(ex.map(run_one, *zip(*tasks)))
    recipes = {n: kept.get(n) for n in RECIPES if n in kept or n in names}
    recipes.update({n: [r for r in rows if r["recipe"] == n] for n in names})
    report = {"model": "tacmamba", "task": "button", "eval_episodes": args.eval_episodes,
              "validation_pool_seed": VALIDATION_POOL_SEED, "wall_seconds": time.perf_counter() - t0,
              "command": args.command_line,
              "descriptions": {n: RECIPES[n][0] for n in recipes}, "recipes": recipes}
    atomic_write_json(out / "encoder_recipe_study.json", report)
    atomic_write_bytes(out / "encoder_recipe_study.md", markdown(report).encode("utf-8"))
    print(markdown(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
