"""Which change makes the encoder count the click: an ablation on the bench-generalization splits.

    python benchmarks/generalization_ablation.py [--budget reduced|default] [--out DIR] [--only NAME ...]
                                                  [--overwrite] [--table-only]

Every row trains TacMamba (d_model 16, 2 layers, the recipe's defaults otherwise) on the leave-switches-out
split's training switches, with the named change, and scores it on every split of
``tacmamba.generalization_benchmark``; one torch thread, one seed per row.

* ``--budget reduced`` (OUT reports/generalization_ablation): Stage 1 20 steps, 1000 readout steps (900 on
  1000-tick windows from 256 episodes, 100 on 3000-tick windows from 32 episodes), 8 test episodes of 5000 ticks
  per split: differences of a few points are within the noise of 8 test episodes.
* ``--budget default`` (OUT reports/generalization_ablation_default): the default recipe of ``tacmamba train
  --task button`` (the ``default`` row: that recipe as it trains today), 32 test episodes per split.

A row's "(not X)" names the value of the budget's recipe it changes.

Each row writes ROW/generalization.json under OUT/rows/ (kept: --only re-runs the named rows); the table is
OUT/ablation.md and OUT/ablation.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

BUDGETS = {   # name: (TrainConfig overrides under every row, test episodes per split, default OUT)
    "reduced": ({"stage1_steps": 20, "short_steps": 900, "stage2_steps": 1000, "window_ticks": 3000,
                 "n_train_episodes": 32, "n_short_episodes": 256}, 8, "reports/generalization_ablation"),
    "default": ({}, 32, "reports/generalization_ablation_default"),
}
ROWS = {   # name: (what, TrainConfig overrides on top of BUDGET)
    "narrow_classic": ("earlier generator (tactile presses at 15-35 mm/s, one sensor) + classic augmentation",
                       {"button_presses": "narrow", "augmentation": "classic", "click_loss_weight": 0.0}),
    "diverse_classic": ("+ diverse generator (linear switches, wide dynamics, per-episode sensor)",
                        {"augmentation": "classic", "click_loss_weight": 0.0}),
    "diverse_training_aug": ("+ training augmentation (stretch, amplitude, noise, low-pass)",
                             {"click_loss_weight": 0.0}),
    "diverse_training_aug_click": ("+ auxiliary click-event loss (the default recipe's changes)", {}),
    "click_window_15": ("default, click-event positives on 15 ticks after a count rise (not 5)",
                        {"click_window_ticks": 15}),
    "click_weight_3": ("default, click-event loss weight 3 (not 1)", {"click_loss_weight": 3.0}),
    "default": ("the default recipe", {}),
    "seed_1": ("default, training seed 1 (not 0)", {"seed": 1}),
    "seed_2": ("default, training seed 2 (not 0)", {"seed": 2}),
    "switch_warp": ("default, 75% of the training switches warped (tactile_data.switch_curve_warp; not 0)",
                    {"switch_warp_fraction": 0.75}),
    "steps_3600": ("default, 3600 readout steps, 3000 of them on short windows (not 1800 / 1500)",
                   {"short_steps": 3000, "stage2_steps": 3600}),
    "steps_3600_seed_1": ("default, 3600 readout steps (3000 short), training seed 1",
                          {"short_steps": 3000, "stage2_steps": 3600, "seed": 1}),
    "steps_3600_seed_2": ("default, 3600 readout steps (3000 short), training seed 2",
                          {"short_steps": 3000, "stage2_steps": 3600, "seed": 2}),
    "switch_warp_steps_3600": ("switch warp and 3600 readout steps (3000 short)",
                               {"switch_warp_fraction": 0.75, "short_steps": 3000, "stage2_steps": 3600}),
    "switch_warp_steps_3600_seed_1": ("switch warp and 3600 readout steps, training seed 1",
                                      {"switch_warp_fraction": 0.75, "short_steps": 3000, "stage2_steps": 3600,
                                       "seed": 1}),
    "switch_warp_steps_3600_seed_2": ("switch warp and 3600 readout steps, training seed 2",
                                      {"switch_warp_fraction": 0.75, "short_steps": 3000, "stage2_steps": 3600,
                                       "seed": 2}),
    "dense_short": ("default, denser short windows: 25-45 presses per 5000 ticks (not 15-30)",
                    {"short_attempts_per_5000": (25, 45)}),
    "dense_short_seed_1": ("denser short windows (25-45 per 5000 ticks), training seed 1",
                           {"short_attempts_per_5000": (25, 45), "seed": 1}),
    "dense_short_seed_2": ("denser short windows (25-45 per 5000 ticks), training seed 2",
                           {"short_attempts_per_5000": (25, 45), "seed": 2}),
    "dense_long": ("default, denser long windows: 4-10 presses per 5000 ticks (not 2-6)",
                   {"train_attempts_per_5000": (4, 10)}),
    "dense_long_seed_1": ("denser long windows (4-10 per 5000 ticks), training seed 1",
                          {"train_attempts_per_5000": (4, 10), "seed": 1}),
    "n_layers_3": ("default, 3 Mamba blocks (not 2)", {"n_layers": 3}),
    "n_layers_3_seed_1": ("3 Mamba blocks, training seed 1", {"n_layers": 3, "seed": 1}),
    "n_layers_3_seed_2": ("3 Mamba blocks, training seed 2", {"n_layers": 3, "seed": 2}),
    "n_layers_3_steps_3600": ("3 Mamba blocks and 3600 readout steps (3000 short)",
                              {"n_layers": 3, "short_steps": 3000, "stage2_steps": 3600}),
    "n_layers_3_steps_3600_seed_1": ("3 Mamba blocks and 3600 readout steps, training seed 1",
                                     {"n_layers": 3, "short_steps": 3000, "stage2_steps": 3600, "seed": 1}),
    "phase_weight_1": ("default, phase loss weight 1 (not 0.3)", {"phase_loss_weight": 1.0}),
    "phase_weight_1_seed_1": ("phase loss weight 1, training seed 1", {"phase_loss_weight": 1.0, "seed": 1}),
    "d_state_16": ("default, SSM state size N = 16 (not 8)", {"d_state": 16}),
    "d_model_32": ("default, d_model 32 (not 16)", {"d_model": 32}),
    "no_phase_loss": ("default, phase loss weight 0 (not 0.3)", {"phase_loss_weight": 0.0}),
    "uniform_ticks": ("default, uniform readout tick weights (no Phase-Uniform share)", {"uniform_tick_weight": 1.0}),
    "lr_5e-3": ("default, readout lr 5e-3 (not 1e-2)", {"lr": 5e-3}),
    "long_windows_half": ("default, half the readout steps on the long windows (short 900 of 1800, not 1500)",
                          {"short_steps": 900}),
    "data_x4": ("default, 4x the training episodes (2048 short, 256 long)",
                {"n_short_episodes": 2048, "n_train_episodes": 256}),
}
SPLITS = ("in_distribution", "leave_switches_out", "independent_held_out_switches", "out_of_range_slow",
          "out_of_range_fast_hard", "out_of_range_sensor")


def run_row(name: str, budget: str, out: Path, overwrite: bool) -> dict:
    import torch

    from tacmamba.generalization_benchmark import run_benchmark
    torch.set_num_threads(1)
    base, test_episodes, _ = BUDGETS[budget]
    return run_benchmark(("tacmamba",), out / "rows" / name, overrides={**base, **ROWS[name][1]},
                         quick=budget == "reduced", test_episodes=test_episodes, overwrite=overwrite,
                         progress=False,
                         command_line=f"python benchmarks/generalization_ablation.py --budget {budget} --only {name}")


REDUCED_NOTES = (
    "The test episodes of `in_distribution` come from today's (diverse) generator, so for the `narrow_classic` row "
    "they are not its training distribution.", "",
    "Tried and dropped (one scratch run, not a row): counting with a causal running sum of the click-event head's "
    "rising edges (p > 0.5) instead of the count head, on the `diverse_training_aug_click` model: 43.2% "
    "in_distribution, 24.3% leave_switches_out, 11.1% out_of_range_slow per-tick (the event head flickers: double "
    "counts), and a stateful readout would need every streaming consumer of the readout changed.", "")

DEFAULT_NOTES = (
    "Rows run at a recorded commit retrain bit for bit only on the same numeric stack; a row \"not recorded\" was "
    "measured on an earlier day's machine. From identical recipe code the default row gave 83.7 / 87.5 / 85.5% "
    "leave-switches-out (seeds 0 / 1 / 2) then, and 88.7 / 81.0 / 84.0% on the stack recorded in its row now: "
    "training is chaotic in floating point, so a single row is one draw of its recipe and the default alone "
    "spans 81-89% there.", "",
    "Tried and dropped (scratch runs, not rows; the knobs were not kept): Polyak averaging of the weights over the "
    "readout stage (EMA decay 0.999: 38.5 / 38.1% leave-switches-out, seeds 0 / 1: an average across the "
    "short-to-long-window curriculum is no counter; decay 0.99: 86.0%, seed 0) and count-class-balanced readout "
    "tick weights (every count class the same total weight per batch, capped at 4x: 70.9 / 66.6%).", "")


SEED_SUMMARY_SPLITS = ("in_distribution", "leave_switches_out", "independent_held_out_switches", "out_of_range_slow")


def seed_groups(rows: dict) -> dict[str, list[str]]:
    """Rows that differ only in the training seed, {first row's name: [row names]}, for recipes run with more than one
    seed (two rows of the same recipe and seed, such as `default` and `diverse_training_aug_click`, count once)."""
    groups: dict[str, dict[int, str]] = {}
    for name in rows:
        over = ROWS[name][1]
        key = json.dumps({k: v for k, v in sorted(over.items()) if k != "seed"})
        groups.setdefault(key, {}).setdefault(over.get("seed", 0), name)
    return {names[0]: names for names in (list(g.values()) for g in groups.values()) if len(names) > 1}


def seed_summary(rows: dict) -> list[str]:
    """Markdown lines: per recipe run with several seeds, the mean and range of per-tick accuracy per split."""
    from tacbase.markdown_table import markdown_table
    body = []
    for first, names in seed_groups(rows).items():
        cells = []
        for split in SEED_SUMMARY_SPLITS:
            acc = [100 * next(s["count_accuracy"] for s in rows[n]["splits"] if s["name"] == split) for n in names]
            cells.append(f"{sum(acc) / len(acc):.1f}% ({min(acc):.1f}-{max(acc):.1f})")
        body.append([first, str(len(names)), *cells])
    if not body:
        return []
    return ["Recipes run with several training seeds: mean per-tick count accuracy (lowest-highest seed):", "",
            markdown_table(["Recipe (first row)", "Seeds", *SEED_SUMMARY_SPLITS], body,
                           "lr" + "r" * len(SEED_SUMMARY_SPLITS)), ""]


def table(rows: dict, budget: str) -> str:
    from tacbase.markdown_table import markdown_table
    head = ["Row", "What", *SPLITS, "Run at (git, CPU kernels)"]
    body = []
    for name, rep in rows.items():
        by = {s["name"]: s for s in rep["splits"]}
        env = rep.get("environment")
        body.append([name, ROWS[name][0], *(f"{100 * by[s]['count_accuracy']:.1f}% / "
                                             f"{100 * by[s]['final_count_accuracy']:.0f}%" for s in SPLITS),
                     f"{env['git_head'][:7]}, {env['torch_cpu_capability']}" if env else "not recorded"])
    return "\n".join(["# Generalization ablation: what makes the encoder count the click", "",
                      f"Per split: per-tick count accuracy / final count exact ({BUDGETS[budget][1]} episodes of "
                      "5000 ticks).", "",
                      markdown_table(head, body, "ll" + "r" * len(SPLITS) + "l"), "",
                      *seed_summary(rows),
                      f"Budget `{budget}` of every row (TrainConfig overrides): `{json.dumps(BUDGETS[budget][0])}`"
                      " ({} = the default recipe); one seed, one torch thread, a shared 2-core machine.", "",
                      *(REDUCED_NOTES if budget == "reduced" else DEFAULT_NOTES),
                      "Each row's run as recorded in its generalization.json (`command`, `models.tacmamba."
                      "train_config`, `wall_seconds`): " + "; ".join(
                          f"{n}: `{r['command']}`, {r['wall_seconds']:.0f} s" for n, r in rows.items()), ""])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", choices=sorted(BUDGETS), default="reduced")
    ap.add_argument("--out", default=None, help="default: the budget's report folder (module docstring)")
    ap.add_argument("--only", nargs="*", choices=sorted(ROWS), default=None)
    ap.add_argument("--overwrite", action="store_true")
    ap.add_argument("--table-only", action="store_true", help="only rebuild the table from OUT/rows/")
    args = ap.parse_args(argv)
    out = Path(args.out or BUDGETS[args.budget][2])
    t0 = time.perf_counter()
    for name in () if args.table_only else args.only if args.only is not None else ROWS:
        run_row(name, args.budget, out, args.overwrite or args.only is not None)
    rows = {n: json.loads((out / "rows" / n / "generalization.json").read_text()) for n in ROWS
            if (out / "rows" / n / "generalization.json").is_file()}
    from tacbase.atomic_output import atomic_write_json, atomic_write_text
    atomic_write_json(out / "ablation.json",
                      {"budget": BUDGETS[args.budget][0], "budget_name": args.budget,
                       "rows": {n: {"what": ROWS[n][0], "overrides": ROWS[n][1], "splits": r["splits"]}
                                for n, r in rows.items()},
                       "wall_seconds_this_call": time.perf_counter() - t0})
    atomic_write_text(out / "ablation.md", table(rows, args.budget))
    print(table(rows, args.budget))
    return 0


if __name__ == "__main__":
    sys.exit(main())
