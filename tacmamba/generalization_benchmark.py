"""``python -m tacmamba bench-generalization``: does the encoder count the click, or the generator's press shape?

TacMamba (and any causal baseline named) is trained with the project's current default recipe
(:class:`~tacmamba.train_config.TrainConfig`, :func:`tacmamba.training.train`) on the project's generator
restricted to the *training* switches of a fixed leave-switches-out split
(:mod:`tactile_data.switch_splits`) -- or a given checkpoint is evaluated as it is -- and scored per split:

* ``in_distribution``: the project's generator on the training switches (what it was trained on);
* ``leave_switches_out``: the project's generator on the held-out switches (tactile and linear);
* ``independent_all_switches`` / ``independent_held_out_switches``: the independent press process
  (:mod:`tactile_data.independent_presses`: 70% tactile / 30% linear, other dynamics, fingertip low-pass,
  other sensor chain) on all labelled switches / on the held-out ones only;
* ``out_of_range_slow`` / ``out_of_range_fast_hard``: the independent process with press dynamics outside
  the generator's training ranges (slower presses and long dwells; faster presses at higher peak force);
* ``out_of_range_sensor``: the independent process through a narrower fingertip and a noisier sensor.

Per split: per-tick count accuracy over every tick of every episode, final-count exactness per episode,
and the failure kinds per press (a linear press counted, a click counted more than once, a click missed,
a tactile press that did not click counted).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from tacbase.atomic_output import atomic_write_json, atomic_write_text, staged_output_dir
from tacbase.cli_runner import add_quiet, bounded_int
from tacbase.markdown_table import markdown_table
from tacbase.run_provenance import run_provenance
from tactile_data.independent_presses import PressProcessConfig, click_visible, generate_press_episodes
from tactile_data.switch_splits import SPLIT_SEED, leave_switches_out
from tactile_data.task_generators import GeneratorConfig, generate_episode

from .config import ConfigError
from .train_config import MAX_EPISODES, MAX_STEPS, MAX_WINDOW_TICKS, MODELS, NON_CAUSAL

COMMAND = "tacmamba bench-generalization"
DEFAULT_OUT = "reports/generalization"
# targets for TacMamba: split name -> (per-tick count accuracy, final count exact); None = no target
TARGETS = {"leave_switches_out": (0.95, 0.90), "independent_held_out_switches": (0.95, 0.90),
           "out_of_range_slow": (0.90, None), "out_of_range_fast_hard": (0.90, None)}
# the Makefile's demo training size: minutes instead of the default recipe's half hour
QUICK_OVERRIDES = {"stage1_steps": 20, "short_steps": 300, "stage2_steps": 400, "window_ticks": 2000,
                   "n_train_episodes": 24, "n_short_episodes": 24}
TEST_SEED = 7_210_000
FAILURE_KINDS = ("linear_press_counted", "double_count", "missed_click", "unclicked_press_counted")

# out of the project generator's training ranges: press 15-35 mm/s, release 25-50 mm/s, hold 0.08-0.25 s,
# peak force 1-8 N (5th-95th percentile, overshoots up to ~12 N)
OOD_SLOW = PressProcessConfig(press_speed_mm_s=(3.0, 8.0), release_speed_mm_s=(4.0, 12.0), dwell_s=(0.6, 2.5),
                              presses_per_5000=(3, 6))
OOD_FAST_HARD = PressProcessConfig(press_speed_mm_s=(60.0, 150.0), release_speed_mm_s=(80.0, 200.0),
                                   dwell_s=(0.0, 0.05), peak_force_N=(9.0, 15.0), full_scale_N=(20.0, 30.0))
# a worse sensor than the generator's (white noise 0.008 N, drift 0.002 N/sqrt(s), no fingertip low-pass)
OOD_SENSOR = PressProcessConfig(lowpass_hz=(10.0, 15.0), white_noise_N=(0.03, 0.06), drift_N_per_s=(0.005, 0.02),
                                drift_walk_N_per_sqrt_s=0.01, full_scale_N=(25.0, 40.0))


def training_ranges() -> dict:
    """The press dynamics and sensor the default training sees: the generator's ranges
    (:class:`tactile_data.button_presses.ButtonPressRanges`) through the training augmentation
    (:data:`tactile_data.augmentation.TRAINING_AUGMENT`): {quantity: [lo, hi]}. The out-of-range splits lie
    outside these (tested)."""
    from tactile_data.augmentation import TRAINING_AUGMENT as A
    from tactile_data.button_presses import ButtonPressRanges
    from tactile_data.sensor_model import SensorConfig
    r, sensor = ButtonPressRanges(), SensorConfig()
    slow, fast = A.stretch_range[0] * (1 - A.warp_strength), A.stretch_range[1] * (1 + A.warp_strength)
    white_hi = float(np.hypot(sensor.white_noise_N * r.noise_scale[1], A.white_noise_N))
    return {"press_speed_mm_s": [r.press_speed_mm_s[0] * slow, r.press_speed_mm_s[1] * fast],
            "release_speed_mm_s": [r.release_speed_mm_s[0] * slow, r.release_speed_mm_s[1] * fast],
            "dwell_s": [r.dwell_s[0] / fast, r.dwell_s[1] / slow],
            "peak_force_N": [r.peak_force_N[0] * A.scale_range[0], r.peak_force_N[1] * A.scale_range[1]],
            "lowpass_hz_per_stage": [A.lowpass_hz[0], None],
            "white_noise_N": [float(np.hypot(sensor.white_noise_N * r.noise_scale[0], A.white_noise_N)), white_hi],
            "drift_slope_N_per_s": list(r.drift_slope_N_per_s),
            "full_scale_N": [sensor.range_N * r.range_scale[0], sensor.range_N * r.range_scale[1]],
            "linear_fraction": r.linear_fraction}


@dataclass
class ScoredEpisode:
    """What scoring needs: force (L,) [N], true count (L,) int64, presses as (start, end, linear, clicks), and
    how many clicked presses still show a force drop in the contact force (the split's observability)."""

    force: np.ndarray
    count: np.ndarray
    presses: list[tuple[int, int, bool, int]]
    visible_clicks: int = 0
    hidden_presses: tuple[int, ...] = ()      # indices into presses: clicks that leave no drop in the force

    def visible_click_count(self) -> np.ndarray:
        """The count (L,) that a perfect counter of the clicks the force shows would report: the true count
        without the rises inside the presses of `hidden_presses` (a press owns the ticks up to the next one)."""
        rise = np.diff(self.count, prepend=0)
        ends = [s for s, _, _, _ in self.presses[1:]] + [self.count.size]
        for j in self.hidden_presses:
            rise[self.presses[j][0]: ends[j]] = 0
        return np.cumsum(rise)


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("bench-generalization",
                              help="count accuracy on held-out switches, an independent press process and "
                                   "out-of-range press dynamics")
    p.add_argument("--out", default=DEFAULT_OUT, metavar="DIR",
                   help=f"report directory (default: {DEFAULT_OUT}, the committed report)")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier bench-generalization output")
    p.add_argument("--models", default="tacmamba", help=f"comma-separated causal models of {MODELS} "
                   f"(not {', '.join(NON_CAUSAL)})")
    p.add_argument("--checkpoint", default=None, metavar="CK",
                   help="evaluate this trained TacMamba checkpoint (tacmamba train) instead of training")
    p.add_argument("--quick", action="store_true", help="the Makefile demo's training size (minutes)")
    p.add_argument("--save-checkpoint", action="store_true",
                   help="also write the trained TacMamba as DIR/tacmamba.ckpt (for a later --checkpoint)")
    p.add_argument("--tiny", action="store_true", help=argparse.SUPPRESS)
    steps = bounded_int(0, MAX_STEPS, "steps")
    p.add_argument("--stage1-steps", type=steps, default=None)
    p.add_argument("--short-steps", type=steps, default=None, help="readout steps on short windows first")
    p.add_argument("--readout-steps", type=steps, default=None, help="readout (count + phase) steps in all")
    p.add_argument("--window", type=bounded_int(500, MAX_WINDOW_TICKS, "--window"), default=None,
                   help="long training window in 100 Hz ticks")
    p.add_argument("--episodes", type=bounded_int(1, MAX_EPISODES, "--episodes"), default=None,
                   help="training episodes (short and long pools)")
    p.add_argument("--seed", type=bounded_int(0, 2 ** 31 - 1, "--seed"), default=0, help="model seed")
    p.add_argument("--test-episodes", type=bounded_int(1, 1000, "--test-episodes"), default=8,
                   help="test episodes per split")
    p.add_argument("--ticks", type=bounded_int(500, MAX_WINDOW_TICKS, "--ticks"), default=5000,
                   help="length of a test episode in 100 Hz ticks")
    add_quiet(p)
    p.set_defaults(func=run)


# ----------------------------------------------------------------------------- data

def training_pools(cfg, curves):
    """(short, long) pools as :func:`tacmamba.window_sampling.make_pools` builds them, on `curves` only."""
    from .window_sampling import make_pools
    return make_pools(cfg, quiet=True, curves=list(curves))


def _generator_episodes(curves, n: int, ticks: int, seed: int) -> list[ScoredEpisode]:
    rng = np.random.default_rng(seed)
    cfg = GeneratorConfig(task="button", length_ticks=ticks, button_presses="diverse")   # the training generator
    out = []
    for _ in range(n):
        ep = generate_episode(cfg, rng, list(curves))
        presses = [(s, s + e.force_N.size, bool(e.info.get("linear", False)), len(e.event_ticks))
                   for s, e in ep.events]
        out.append(_scored(ep.force_N, ep.labels["label_count"], presses, ep.true_force_N))
    return out


def _scored(force, count, presses, true_force) -> ScoredEpisode:
    """A ScoredEpisode whose clicked presses are checked for a visible drop in the contact force `true_force`."""
    hidden = tuple(j for j, (s, t, _, c) in enumerate(presses) if c and not click_visible(true_force, s, t))
    return ScoredEpisode(force, count, presses, sum(1 for p in presses if p[3]) - len(hidden), hidden)


def _independent_episodes(cfg: PressProcessConfig, curves, n: int, ticks: int, seed: int) -> list[ScoredEpisode]:
    eps = generate_press_episodes(replace(cfg, length_ticks=ticks), n, seed, list(curves))
    return [_scored(e.force_N, e.label_count, [(p.start_tick, p.end_tick, not p.tactile, p.clicks) for p in e.presses],
                    e.true_force_N) for e in eps]


def build_splits(split, n: int, ticks: int) -> list[tuple[str, str, list[ScoredEpisode]]]:
    """(name, description, episodes) of every split; each split has its own generator seed."""
    all_curves = split.train + split.test
    specs = [
        ("in_distribution", "project generator, training switches (tactile and linear)",
         lambda s: _generator_episodes(split.train, n, ticks, s)),
        ("leave_switches_out", "project generator, held-out switches (tactile and linear)",
         lambda s: _generator_episodes(split.test, n, ticks, s)),
        ("independent_all_switches", "independent press process, all switches (70% tactile / 30% linear)",
         lambda s: _independent_episodes(PressProcessConfig(), all_curves, n, ticks, s)),
        ("independent_held_out_switches", "independent press process, held-out switches only",
         lambda s: _independent_episodes(PressProcessConfig(), split.test, n, ticks, s)),
        ("out_of_range_slow", "independent process, press 3-8 mm/s, release 4-12 mm/s, dwell 0.6-2.5 s",
         lambda s: _independent_episodes(OOD_SLOW, all_curves, n, ticks, s)),
        ("out_of_range_fast_hard", "independent process, press 60-150 mm/s, release 80-200 mm/s, "
         "peak force 9-15 N", lambda s: _independent_episodes(OOD_FAST_HARD, all_curves, n, ticks, s)),
        ("out_of_range_sensor", "independent process, fingertip low-pass 10-15 Hz, white noise 0.03-0.06 N, "
         "drift 0.005-0.02 N/s, 25-40 N ADC full scale", lambda s: _independent_episodes(OOD_SENSOR, all_curves, n,
                                                                                         ticks, s)),
    ]
    return [(name, desc, make(TEST_SEED + 1000 * k)) for k, (name, desc, make) in enumerate(specs)]


# ----------------------------------------------------------------------------- scoring

def score_split(pred: np.ndarray, episodes: list[ScoredEpisode], n_count: int) -> dict:
    """Scores of predicted per-tick counts `pred` (N, L) against `episodes`.

    Each press owns the ticks from its start to the next press's start (the count may rise late); its
    predicted increment is compared with its true clicks.
    """
    from .readout import clip_count
    true = np.stack([clip_count(e.count, n_count) for e in episodes])
    fails = dict.fromkeys(FAILURE_KINDS, 0)
    by_count = {}      # true count before the press -> [presses, wrong]
    n_press = n_linear = n_clicks = n_clicked = 0
    for k, e in enumerate(episodes):
        L = pred.shape[1]
        starts = [s for s, _, _, _ in e.presses] + [L]
        for j, (s, _end, linear, clicks) in enumerate(e.presses):
            if s >= L:
                continue
            before = int(pred[k, s - 1]) if s > 0 else 0
            got = int(pred[k, min(starts[j + 1], L) - 1]) - before
            n_press += 1
            n_linear += int(linear)
            n_clicks += clicks
            n_clicked += int(clicks > 0)
            tally = by_count.setdefault(int(true[k, s - 1]) if s > 0 else 0, [0, 0])
            tally[0] += 1
            tally[1] += int(got != clicks)
            if linear and got > 0:
                fails["linear_press_counted"] += 1
            elif clicks >= 1 and got > clicks:
                fails["double_count"] += 1
            elif got < clicks:
                fails["missed_click"] += 1
            elif clicks == 0 and got > 0:
                fails["unclicked_press_counted"] += 1
    seen = np.stack([clip_count(e.visible_click_count(), n_count) for e in episodes])
    return {"count_accuracy": float(np.mean(pred == true)),
            # the per-tick accuracy of a perfect counter of the drops the force signal shows; beyond it a model
            # must infer clicks from the press shape alone
            "visible_click_ceiling": float(np.mean(seen == true)),
            "final_count_accuracy": float(np.mean(pred[:, -1] == true[:, -1])),
            "failures": fails,
            # do errors grow with the count already held (as they would where the state keeps it as an analog level)
            "press_errors_by_count_before": {str(c): {"presses": n, "wrong": w}
                                             for c, (n, w) in sorted(by_count.items())},
            "presses": n_press, "linear_presses": n_linear, "clicks": n_clicks,
            "clicked_presses": n_clicked,
            "clicked_presses_with_visible_drop": int(sum(e.visible_clicks for e in episodes)),
            "episodes": len(episodes), "ticks": int(pred.shape[1])}


def _predict(model, head, name: str, episodes: list[ScoredEpisode]) -> np.ndarray:
    from .evaluation import predict_counts
    x = np.stack([e.force for e in episodes]).astype(np.float32)
    return np.concatenate([predict_counts(model, head, x[k: k + 4], name)[0] for k in range(0, len(x), 4)])


# ----------------------------------------------------------------------------- benchmark

def _trained_models(models, checkpoint, overrides: dict, seed: int, tiny: bool, split, progress: bool,
                    save_to: Path | None):
    """[(name, model, readout, n_count)] and the recipes: the checkpoint loaded, or every model trained on the
    split's training switches (TacMamba's training state saved to `save_to` if given, for --checkpoint)."""
    from .accuracy_benchmark import default_config
    from .train_config import with_overrides
    from .training import train
    from .training_checkpoint import load_training
    trained, recipes = [], {}
    if checkpoint is not None:
        enc, head, extra = load_training(checkpoint)
        trained.append(("tacmamba", enc, head, int(extra["n_count"])))
        recipes["tacmamba"] = {"checkpoint": str(checkpoint), "train_config": extra.get("train_config")}
        return trained, recipes
    for m in models:
        cfg = with_overrides(default_config(m, "button", seed, tiny), **overrides)
        t1 = time.perf_counter()
        res = train(cfg, progress=progress, pools=training_pools(cfg, split.train),
                    checkpoint_path=save_to if m == "tacmamba" else None)
        recipes[m] = {"train_config": cfg.to_dict(), "train_seconds": time.perf_counter() - t1,
                      "train_switches": "the split's training switches (tactile and linear)"}
        trained.append((m, res.model, res.readout, cfg.n_count))
    return trained, recipes


def run_benchmark(models=("tacmamba",), out_dir=DEFAULT_OUT, overrides: dict | None = None, quick: bool = False,
                  tiny: bool = False, checkpoint: str | None = None, seed: int = 0, test_episodes: int = 8,
                  ticks: int = 5000, overwrite: bool = False, progress: bool = True, command_line: str = "",
                  save_checkpoint: bool = False) -> dict:
    """Train (or load) every model, score it on every split, write generalization.json / .md whole."""
    import torch

    for m in models:
        if m not in MODELS or m in NON_CAUSAL:
            raise ConfigError(f"bench-generalization: model {m!r}: expected causal models of {MODELS} "
                              f"(not {', '.join(NON_CAUSAL)})")
    if checkpoint is not None and list(models) != ["tacmamba"]:
        raise ConfigError(f"bench-generalization: --checkpoint evaluates one TacMamba; got --models {models!r}")
    t0 = time.perf_counter()
    torch.set_num_threads(max(1, min(2, torch.get_num_threads())))
    split = leave_switches_out()
    base = dict(QUICK_OVERRIDES) if quick else {}
    base.update({k: v for k, v in (overrides or {}).items() if v is not None})
    with staged_output_dir(out_dir, COMMAND, overwrite=overwrite,
                           inputs=[checkpoint] if checkpoint else ()) as stage:
        trained, recipes = _trained_models(models, checkpoint, base, seed, tiny, split, progress,
                                           stage / "tacmamba.ckpt" if save_checkpoint else None)
        rows = []
        for name, desc, episodes in build_splits(split, test_episodes, ticks):
            for m, model, head, n_count in trained:
                rows.append({"name": name, "model": m, "description": desc,
                             **score_split(_predict(model, head, m, episodes), episodes, n_count)})
        report = {"command": command_line, "splits": rows,
                  "targets": {k: {"count_accuracy": a, "final_count_accuracy": f} for k, (a, f) in TARGETS.items()},
                  "switch_split": {"seed": SPLIT_SEED, **split.slugs()}, "models": recipes,
                  "training_ranges": training_ranges(),
                  "protocol": {"test_episodes": test_episodes, "ticks": ticks, "test_seed": TEST_SEED,
                               "count_accuracy": "predicted count == true count (clipped to the readout's classes) "
                                                 "over every tick of every episode",
                               "final_count_accuracy": "fraction of episodes whose count at the last tick is exact"},
                  "environment": run_provenance(Path(__file__).resolve().parents[1]),
                  "wall_seconds": time.perf_counter() - t0}
        atomic_write_json(stage / "generalization.json", report)
        atomic_write_text(stage / "generalization.md", report_markdown(report))
    return report


def _met(row: dict) -> str:
    t = TARGETS.get(row["name"])
    if t is None or row["model"] != "tacmamba":
        return "-"
    ok = row["count_accuracy"] >= t[0] and (t[1] is None or row["final_count_accuracy"] >= t[1])
    want = f">= {100 * t[0]:.0f}%" + (f", final >= {100 * t[1]:.0f}%" if t[1] is not None else "")
    return ("met" if ok else "MISSED") + f" ({want})"


def _ranges_lines(r: dict | None) -> list[str]:
    if not r:
        return []
    def span(k, fmt):
        lo, hi = r[k]
        return f"{fmt.format(lo)}-{fmt.format(hi)}" if hi is not None else f">= {fmt.format(lo)}"
    return ["Training ranges (the generator through the training augmentation): press "
            f"{span('press_speed_mm_s', '{:.1f}')} mm/s, release {span('release_speed_mm_s', '{:.1f}')} mm/s, dwell "
            f"{span('dwell_s', '{:.2f}')} s, peak force {span('peak_force_N', '{:.1f}')} N, fingertip low-pass "
            f"{span('lowpass_hz_per_stage', '{:.0f}')} Hz per stage (or none), white noise "
            f"{span('white_noise_N', '{:.3f}')} N, drift slope {span('drift_slope_N_per_s', '{:.3f}')} N/s, ADC full "
            f"scale {span('full_scale_N', '{:.0f}')} N, {100 * r['linear_fraction']:.0f}% linear presses.", ""]


def _errors_by_count_lines(splits: list[dict]) -> list[str]:
    rows = [r for r in splits if "press_errors_by_count_before" in r]
    if not rows:
        return []
    counts = sorted({int(c) for r in rows for c in r["press_errors_by_count_before"]})
    body = [[r["name"], r["model"], *(
        f"{e['wrong']} / {e['presses']}" if (e := r["press_errors_by_count_before"].get(str(c))) else "-"
        for c in counts)] for r in rows]
    return ["Wrong presses / presses, by the true count before the press:", "",
            markdown_table(["Split", "Model", *(f"count {c}" for c in counts)], body, "ll" + "r" * len(counts)), ""]


def _environment_lines(env: dict | None, trained: bool) -> list[str]:
    if not env:
        return []
    head = env["git_head"][:12] or "unknown"
    dirty = env["uncommitted_recipe_or_generator_files"]
    return [f"Run at git {head}" + (" (a snapshot)" if env["run_in_snapshot"] else "")
            + (f", uncommitted recipe / generator files: {', '.join(dirty)}" if dirty else "")
            + f"; Python {env['python']}, numpy {env['numpy']}, torch {env['torch']} "
            f"(CPU kernels {env['torch_cpu_capability']}), {env['machine']}."
            + (" Training is chaotic in floating point: a retrain matches this one bit for bit only on the same "
               "stack." if trained else ""), ""]


def report_markdown(report: dict) -> str:
    headers = ["Split", "Model", "Per-tick count acc.", "Visible-click ceiling", "Final count exact",
               "Presses (linear)", "Clicked (visible)", "Linear counted", "Double count", "Missed click",
               "Unclicked counted", "Target"]
    rows = [[r["name"], r["model"], f"{100 * r['count_accuracy']:.1f}%",
             f"{100 * r['visible_click_ceiling']:.1f}%" if "visible_click_ceiling" in r else "-",
             f"{100 * r['final_count_accuracy']:.0f}%",
             f"{r['presses']} ({r['linear_presses']})",
             f"{r['clicked_presses']} ({r['clicked_presses_with_visible_drop']})",
             *(str(r["failures"][k]) for k in FAILURE_KINDS), _met(r)]
            for r in report["splits"]]
    p = report["protocol"]
    desc = dict((r["name"], r["description"]) for r in report["splits"]).items()   # in split order
    sw = report["switch_split"]
    lines = ["# Generalization: counting clicks on switches and press processes not trained on", "",
             f"Command: `{report['command']}`", "",
             markdown_table(headers, rows, "llrrrrrrrrrl"), "",
             f"{p['test_episodes']} test episodes of {p['ticks']} ticks (100 Hz) per split. Per-tick: "
             f"{p['count_accuracy']}. Final: {p['final_count_accuracy']}. A press owns the ticks up to the next "
             "press; its predicted count increment is compared with its true clicks. Clicked (visible): presses "
             "that click, and those of them that still show a >= 5% force drop below the running maximum in "
             "the contact force (after the fingertip low-pass, before sensor noise): the clicks the force signal "
             "carries at all. Visible-click ceiling: the per-tick accuracy of a perfect counter of those visible "
             "drops (the true count without the rises of the presses whose click shows none); a model beats it "
             "only by inferring a click from the press's shape where no drop shows.", "",
             "Splits:", "", *(f"- `{n}`: {d}" for n, d in desc), "",
             f"Switch split (seed {sw['seed']}): held-out tactile {', '.join(sw['test_tactile'])}; held-out linear "
             f"{', '.join(sw['test_linear'])}. Training uses the project's generator on the training switches only.",
             "",
             *_ranges_lines(report.get("training_ranges")),
             *_errors_by_count_lines(report["splits"]),
             *_environment_lines(report.get("environment"),
                                 not any("checkpoint" in m for m in report["models"].values())),
             f"Wall time: {report['wall_seconds'] / 60:.1f} min.", ""]
    if any("checkpoint" in m for m in report["models"].values()):
        lines += ["A given checkpoint was evaluated: the held-out switches are unseen only if it was trained on the "
                  "split's training switches (as this benchmark's own training run does).", ""]
    return "\n".join(lines)


def _command_line(args) -> str:
    parts = ["python -m tacmamba bench-generalization", "--out", str(args.out)]
    for flag, v in (("--models", args.models), ("--checkpoint", args.checkpoint), ("--stage1-steps", args.stage1_steps),
                    ("--short-steps", args.short_steps), ("--readout-steps", args.readout_steps),
                    ("--window", args.window), ("--episodes", args.episodes)):
        if v is not None and not (flag == "--models" and v == "tacmamba"):
            parts += [flag, str(v)]
    if args.seed:
        parts += ["--seed", str(args.seed)]
    if args.test_episodes != 8:
        parts += ["--test-episodes", str(args.test_episodes)]
    if args.ticks != 5000:
        parts += ["--ticks", str(args.ticks)]
    flags = (("--quick", args.quick), ("--tiny", args.tiny), ("--save-checkpoint", args.save_checkpoint),
             ("--overwrite", args.overwrite), ("--quiet", args.quiet))
    parts += [f for f, on in flags if on]
    return " ".join(parts)


def run(args) -> int:
    models = tuple(m.strip() for m in args.models.split(",") if m.strip())
    overrides = {"stage1_steps": args.stage1_steps, "short_steps": args.short_steps,
                 "stage2_steps": args.readout_steps, "window_ticks": args.window,
                 "n_train_episodes": args.episodes, "n_short_episodes": args.episodes}
    from tacbase.atomic_output import check_output_dir

    from .accuracy_benchmark import default_config
    from .train_config import with_overrides
    check_output_dir(args.out, COMMAND, overwrite=args.overwrite)   # before minutes of training
    base = dict(QUICK_OVERRIDES) if args.quick else {}
    base.update({k: v for k, v in overrides.items() if v is not None})
    for m in models if args.checkpoint is None else ():
        with_overrides(default_config(m, "button", args.seed, args.tiny), **base)   # validate every recipe first
    rep = run_benchmark(models, args.out, overrides, args.quick, args.tiny, args.checkpoint, args.seed,
                        args.test_episodes, args.ticks, args.overwrite, progress=not args.quiet,
                        command_line=_command_line(args), save_checkpoint=args.save_checkpoint)
    print(report_markdown(rep))
    print(f"wrote {Path(args.out) / 'generalization.json'} and {Path(args.out) / 'generalization.md'}")
    return 0
