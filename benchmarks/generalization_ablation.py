"""Which change makes the encoder count the click: an ablation on the bench-generalization splits.

    python benchmarks/generalization_ablation.py [--out reports/generalization_ablation] [--only NAME ...]
                                                  [--overwrite] [--table-only]

Every row trains TacMamba (d_model 16, 2 layers, the recipe's defaults otherwise) at a reduced budget (Stage 1 20
steps, 1000 readout steps: 900 on 1000-tick windows from 256 episodes, 100 on 3000-tick windows from 32 episodes,
one torch thread) on the leave-switches-out split's training switches, with the named changes put back, and scores
it on every split of ``tacmamba.generalization_benchmark`` (8 test episodes of 5000 ticks each). One seed per row:
differences of a few points are within the noise of 8 test episodes.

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

BUDGET = {"stage1_steps": 20, "short_steps": 900, "stage2_steps": 1000, "window_ticks": 3000,
          "n_train_episodes": 32, "n_short_episodes": 256}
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
}
SPLITS = ("in_distribution", "leave_switches_out", "independent_held_out_switches", "out_of_range_slow",
          "out_of_range_fast_hard", "out_of_range_sensor")


def run_row(name: str, out: Path, overwrite: bool) -> dict:
    import torch

    from tacmamba.generalization_benchmark import run_benchmark
    torch.set_num_threads(1)
    return run_benchmark(("tacmamba",), out / "rows" / name, overrides={**BUDGET, **ROWS[name][1]}, quick=True,
                         overwrite=overwrite, progress=False,
                         command_line=f"python benchmarks/generalization_ablation.py --only {name}")


def table(rows: dict) -> str:
    from tacbase.markdown_table import markdown_table
    head = ["Row", "What", *SPLITS]
    body = []
    for name, rep in rows.items():
        by = {s["name"]: s for s in rep["splits"]}
        body.append([name, ROWS[name][0], *(f"{100 * by[s]['count_accuracy']:.1f}% / "
                                             f"{100 * by[s]['final_count_accuracy']:.0f}%" for s in SPLITS)])
    return "\n".join(["# Generalization ablation: what makes the encoder count the click", "",
                      "Per split: per-tick count accuracy / final count exact (8 episodes of 5000 ticks).", "",
                      markdown_table(head, body, "ll" + "r" * len(SPLITS)), "",
                      f"Budget of every row (TrainConfig overrides): `{json.dumps(BUDGET)}`; one seed, one torch "
                      "thread, a shared 2-core machine. The test episodes of `in_distribution` come from today's "
                      "(diverse) generator, so for the `narrow_classic` row they are not its training "
                      "distribution.", "",
                      "Tried and dropped (one scratch run, not a row): counting with a causal running sum of the "
                      "click-event head's rising edges (p > 0.5) instead of the count head, on the "
                      "`diverse_training_aug_click` model: 43.2% in_distribution, 24.3% leave_switches_out, 11.1% "
                      "out_of_range_slow per-tick (the event head flickers: double counts), and a stateful readout "
                      "would need every streaming consumer of the readout changed.", "",
                      "Each row's run as recorded in its generalization.json (`command`, `models.tacmamba."
                      "train_config`, `wall_seconds`): " + "; ".join(
                          f"{n}: `{r['command']}`, {r['wall_seconds']:.0f} s" for n, r in rows.items()), ""])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="reports/generalization_ablation")
    ap.add_argument("--only", nargs="*", choices=sorted(ROWS), default=None)
    ap.add_argument("--overwrite", action="store_true")
    ap.add_argument("--table-only", action="store_true", help="only rebuild the table from OUT/rows/")
    args = ap.parse_args(argv)
    out = Path(args.out)
    t0 = time.perf_counter()
    for name in () if args.table_only else args.only if args.only is not None else ROWS:
        run_row(name, out, args.overwrite or args.only is not None)
    rows = {n: json.loads((out / "rows" / n / "generalization.json").read_text()) for n in ROWS
            if (out / "rows" / n / "generalization.json").is_file()}
    from tacbase.atomic_output import atomic_write_json, atomic_write_text
    atomic_write_json(out / "ablation.json",
                      {"budget": BUDGET,
                       "rows": {n: {"what": ROWS[n][0], "overrides": ROWS[n][1], "splits": r["splits"]}
                                for n, r in rows.items()},
                       "wall_seconds_this_call": time.perf_counter() - t0})
    atomic_write_text(out / "ablation.md", table(rows))
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
