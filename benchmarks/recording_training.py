"""`tacmamba train --data DIR` on a folder of unlabelled + labelled recordings: held-out count accuracy, what Stage 1
buys, what the shipped checkpoint buys, wall time; and `tacmamba embed` speed against real time.

Usage: python benchmarks/recording_training.py [--unlabelled 40] [--labelled 8] [--test 16] [--ticks 5000]
                                               [--presses diverse|narrow] [--variants A,B] [--seeds 0,1]
                                               [--data-seed 0] [--work DIR] [--out reports/recording_training.json]

The training folder holds --unlabelled + --labelled + 2 labelled generated episodes of --ticks ticks (default 50 s):
`train --data` holds 2 of the labelled ones out by episode (--val-fraction), so the readout sees exactly --labelled.
A second folder of --test labelled episodes (another generator seed) is never trained on by any variant: every
variant is scored on it with `tacmamba eval` (per-tick count accuracy over all its ticks), beside `train`'s own
held-out line. Variants, each one `python -m tacmamba train --data` run on the same folder and split:

* ``stage1_then_readout``: the defaults (Stage 1 on all 48 training recordings, then the readout on the labelled);
* ``readout_only_random_encoder``: ``--stage1-steps 0`` (no Stage 1: the readout stage fine-tunes a randomly
  initialised encoder on the labelled recordings alone), what Stage 1 buys;
* ``readout_head_only_random_encoder``: ``--stage1-steps 0 --frozen-encoder`` (only the head learns, on a random
  encoder's features);
* ``init_default``: ``--init default`` (the shipped pretrained checkpoint, then both stages on the folder at the
  fine-tune learning rate);
* ``shipped_checkpoint_untrained``: the shipped checkpoint scored as it is (what the fine-tune adds);
* fine-tune recipes with explicit flags (so their meaning does not move with the defaults), not run unless named in
  ``--variants``: ``init_sN_lrX`` = ``--init default --stage1-steps N --lr X`` (``s0``: no Stage 1, the readout
  stage only); ``_r3600``: 3600 readout steps (3300 on the short windows) instead of 1800 (1500);
  ``init_head_only``: ``--init default --stage1-steps 0 --frozen-encoder`` (only the readout head fine-tunes);
  ``stage1_sN``: from scratch with N Stage-1 steps (``--stage1-steps N``; the default is 300).

``--seeds 0,1`` runs every trained variant once per training seed (``train --seed``: the held-out split, the
windows and the initialisation of what is not loaded); results are keyed ``variant@seedS`` and the markdown adds a
table of the mean and each seed. ``--data-seed K`` generates the training folder with generator seed 2K+1 and the
test folder with 2K+2 (K = 0: seeds 1 and 2).

``--presses diverse`` (default) generates the recordings with the press process the shipped checkpoint was trained
on, so for ``init_default`` they are in its training distribution; ``--presses narrow`` (the earlier generator) is
another press process, closer to a user's fingertip that the pretraining never saw.

Every command runs as its own process with OMP_NUM_THREADS=1 (one training job at a time); its wall and CPU time
and the 1-minute load average before and after are recorded (a shared machine: other jobs ran beside it).
Targets: stage1_then_readout and init_default each >= 0.90 count accuracy on the test recordings, train wall <= 900 s;
embed >= 50x real
time. Exit 1 when a target is missed.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tacbase.atomic_output import atomic_write_json, atomic_write_text  # noqa: E402
from tacbase.markdown_table import markdown_table  # noqa: E402

PRETRAINED_ONLY = "shipped_checkpoint_untrained"
VARIANTS = {
    "stage1_then_readout": [],
    "readout_only_random_encoder": ["--stage1-steps", "0"],
    "init_default": ["--init", "default"],
    "readout_head_only_random_encoder": ["--stage1-steps", "0", "--frozen-encoder"],
    PRETRAINED_ONLY: None,          # no training: the shipped checkpoint scored as it is
}
FINETUNE_VARIANTS = {
    "init_s300_lr1e-3": ["--init", "default", "--stage1-steps", "300", "--lr", "1e-3"],
    "init_s300_lr1e-4": ["--init", "default", "--stage1-steps", "300", "--lr", "1e-4"],
    "init_s100_lr1e-4": ["--init", "default", "--stage1-steps", "100", "--lr", "1e-4"],
    "init_s0_lr1e-4": ["--init", "default", "--stage1-steps", "0", "--lr", "1e-4"],
    "init_s0_lr3e-4": ["--init", "default", "--stage1-steps", "0", "--lr", "3e-4"],
    "init_s300_lr5e-5": ["--init", "default", "--stage1-steps", "300", "--lr", "5e-5"],
    "init_s300_lr2e-4": ["--init", "default", "--stage1-steps", "300", "--lr", "2e-4"],
    "init_s600_lr1e-4": ["--init", "default", "--stage1-steps", "600", "--lr", "1e-4"],
    # only the readout head adapts (the shipped encoder frozen, no Stage 1): 8 labelled recordings move a few
    # hundred head weights instead of the whole encoder
    "init_head_only": ["--init", "default", "--stage1-steps", "0", "--frozen-encoder"],
    # twice the readout steps, the extra ones on the short spliced windows
    "init_s300_lr1e-4_r3600": ["--init", "default", "--stage1-steps", "300", "--lr", "1e-4",
                               "--readout-steps", "3600", "--short-steps", "3300"],
}
# from scratch with a longer Stage 1 (the default is 300 steps): does self-supervision on the 40 unlabelled recordings
# buy more when it runs longer
STAGE1_VARIANTS = {
    "stage1_s1500": ["--stage1-steps", "1500"],
    "stage1_s3000": ["--stage1-steps", "3000"],
}
ALL_VARIANTS = {**VARIANTS, **FINETUNE_VARIANTS, **STAGE1_VARIANTS}
TARGET_ACCURACY = 0.90
TARGET_VARIANTS = ("stage1_then_readout", "init_default")   # from scratch, and the recipe for a user with few labels
TARGET_TRAIN_S = 900.0
TARGET_EMBED_X = 50.0
HELD_OUT_IN_FOLDER = 2


def _run(argv: list[str]) -> dict:
    """`python -m tacmamba ARGV` in a child process on one thread: exit code, stdout lines, wall / CPU s, load."""
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    load0 = os.getloadavg()[0]
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "tacmamba", *argv], cwd=ROOT, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode != 0:
        raise SystemExit(f"python -m tacmamba {' '.join(argv)} exited {p.returncode}: {p.stderr.strip()[-400:]}")
    return {"command": "python -m tacmamba " + " ".join(argv), "wall_s": round(wall, 2),
            "cpu_s": round((ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime), 2),
            "load_avg_1min_before": round(load0, 2), "load_avg_1min_after": round(os.getloadavg()[0], 2),
            "stdout": p.stdout.strip().splitlines()}


def _last_value(lines: list[str], key: str) -> float | None:
    for line in reversed(lines):
        if line.startswith(key + "="):
            return float(line.split("=", 1)[1])
    return None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--unlabelled", type=int, default=40)
    ap.add_argument("--labelled", type=int, default=8, help="labelled recordings the readout trains on")
    ap.add_argument("--test", type=int, default=16, help="labelled test recordings never trained on")
    ap.add_argument("--ticks", type=int, default=5000, help="ticks per recording (5000 = 50 s)")
    ap.add_argument("--presses", choices=("diverse", "narrow"), default="diverse",
                    help="press process of the generated recordings (`data generate --presses`): diverse, the one "
                         "the shipped checkpoint was trained on, or narrow, another one")
    ap.add_argument("--variants", default=",".join(VARIANTS),
                    help="comma-separated subset of " + ", ".join(ALL_VARIANTS))
    ap.add_argument("--seeds", default="", help="comma-separated training seeds (train --seed), each trained variant "
                                                "run once per seed (default: the recipe's seed, one run)")
    ap.add_argument("--data-seed", type=int, default=0, help="generator seeds 2K+1 (training) and 2K+2 (test)")
    ap.add_argument("--train-flags", default="", help="extra flags for every `train` run (a quick check of this "
                                                      "script, e.g. '--stage1-steps 2 --readout-steps 4'); the "
                                                      "report records them")
    ap.add_argument("--keep-others", action="store_true",
                    help="keep the other variants' results of the existing --out report (same folder sizes) and re-run "
                         "only --variants (e.g. after the shipped checkpoint changed: --variants init_default)")
    ap.add_argument("--work", help="folder for the generated recordings and runs (default: a temporary one)")
    ap.add_argument("--out", default="reports/recording_training.json", help="JSON report (the .md beside it)")
    args = ap.parse_args(argv)
    variants = [v for v in args.variants.split(",") if v]
    unknown = sorted(set(variants) - set(ALL_VARIANTS))
    if unknown:
        ap.error(f"--variants: unknown {unknown}")
    try:
        args.seed_list = [int(x) for x in args.seeds.split(",") if x.strip()]
    except ValueError:
        ap.error(f"--seeds {args.seeds!r}: expected comma-separated integers")
    if args.data_seed < 0:
        ap.error(f"--data-seed {args.data_seed}: expected >= 0")
    out = Path(args.out)

    def write(report: dict) -> None:   # after every variant, so a long run leaves what it measured
        atomic_write_json(out, report)
        atomic_write_text(out.with_suffix(".md"), _markdown(report))

    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.work) if args.work else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        report = _bench(args, variants, work, write)
    print(f"wrote {out} and {out.with_suffix('.md')}")
    return 0 if report["targets_met"] else 1


def _kept_results(args) -> tuple[dict, dict | None]:
    """--keep-others: the variants of the existing report other than the ones re-run now, and its embed result."""
    import json

    path = Path(args.out)
    if not args.keep_others or not path.is_file():
        return {}, None
    old = json.loads(path.read_text())
    f = old.get("folder", {})
    same = (f.get("unlabelled"), f.get("labelled_trained_on"), f.get("test_recordings"), f.get("ticks_per_recording"),
            old.get("extra_train_flags"), f.get("presses", "narrow"), f.get("generator_seeds", {}).get("train", 1)) == (
        args.unlabelled, args.labelled, args.test, args.ticks, args.train_flags, args.presses, 2 * args.data_seed + 1)
    if not same:
        raise SystemExit(f"--keep-others: {path} was measured on other folder sizes or train flags")
    # a kept variant keeps the provenance (commit, checkpoint hash) of the run that measured it
    return ({k: dict(v, kept_from_earlier_run=True, provenance=v.get("provenance", old.get("provenance")))
             for k, v in old.get("variants", {}).items()
             if k.split("@")[0] not in args.variants.split(",")}, old.get("embed"))


def _bench(args, variants: list[str], work: Path, write) -> dict:
    train_dir, test_dir = work / "train_recordings", work / "test_recordings"
    n_lab = args.labelled + HELD_OUT_IN_FOLDER
    total = args.unlabelled + n_lab
    gen = [_run(["data", "generate", "--episodes", str(total), "--labelled", str(n_lab), "--ticks", str(args.ticks),
                 "--seed", str(2 * args.data_seed + 1), "--presses", args.presses, "--out", str(train_dir),
                 "--overwrite", "--quiet"]),
           _run(["data", "generate", "--episodes", str(args.test), "--ticks", str(args.ticks),
                 "--seed", str(2 * args.data_seed + 2),
                 "--presses", args.presses, "--out", str(test_dir), "--overwrite", "--quiet"])]
    val_fraction = HELD_OUT_IN_FOLDER / n_lab
    results, embed = _kept_results(args)
    runs = [(name, seed) for name in variants
            for seed in ([None] if ALL_VARIANTS[name] is None or not args.seed_list else args.seed_list)]
    for base, seed in runs:
        name = base if seed is None else f"{base}@seed{seed}"
        if ALL_VARIANTS[base] is None:
            from tacmamba.pretrained import DEFAULT_CHECKPOINT
            ck, tr = DEFAULT_CHECKPOINT, None
        else:
            ck = work / f"run_{name.replace('@', '_')}" / "encoder.ckpt"
            tr = _run(["train", "--data", str(train_dir), "--out", str(ck.parent), "--overwrite", "--quiet",
                       "--val-fraction", f"{val_fraction:.6g}", *args.train_flags.split(), *ALL_VARIANTS[base],
                       *([] if seed is None else ["--seed", str(seed)])])
        ev = _run(["eval", "--checkpoint", str(ck), "--data", str(test_dir), "--quiet"])
        results[name] = {"variant": base, "seed": seed,
                         "train": {k: v for k, v in tr.items() if k != "stdout"} if tr else None,
                         "train_stdout_tail": tr["stdout"][-4:] if tr else [],
                         "heldout_accuracy_in_folder": _last_value(tr["stdout"], "heldout_accuracy") if tr else None,
                         "test_accuracy": _last_value(ev["stdout"], "accuracy"),
                         "test_per_recording": [ln for ln in ev["stdout"] if ln.startswith("[eval]")]}
        print(f"{name}: test accuracy {results[name]['test_accuracy']}, held-out (folder) "
              f"{results[name]['heldout_accuracy_in_folder']}, train {tr['wall_s'] if tr else 0:.0f} s wall",
              flush=True)
        if base == "stage1_then_readout" and embed is None:
            embed = _embed_speed(args, ck, test_dir, work / "embed")
        write(_report(args, gen, results, embed, val_fraction, complete=False))
    report = _report(args, gen, results, embed, val_fraction, complete=True)
    write(report)
    return report


def _embed_speed(args, ck: Path, test_dir: Path, out: Path) -> dict:
    """`embed` over the test folder: wall time of the whole command against the recorded time."""
    emb = _run(["embed", "--checkpoint", str(ck), "--data", str(test_dir), "--out", str(out), "--overwrite", "--quiet"])
    seconds = args.test * args.ticks / 100.0
    embed = {k: v for k, v in emb.items() if k != "stdout"}
    embed.update(recorded_seconds=seconds, real_time_factor_wall=round(seconds / emb["wall_s"], 1),
                 note="wall time of the whole command: interpreter start, imports, checkpoint load, validation of "
                      "every recording, the encoder and readout over every tick, one NPZ per recording")
    return embed


def _report(args, gen: list[dict], results: dict, embed: dict | None, val_fraction: float, complete: bool) -> dict:
    checks = {}
    for name, run in results.items():
        if name.split("@")[0] in TARGET_VARIANTS:
            checks[f"{name}_test_accuracy_ge_0.90"] = (run["test_accuracy"] or 0.0) >= TARGET_ACCURACY
            checks[f"{name}_train_wall_le_900_s"] = run["train"]["wall_s"] <= TARGET_TRAIN_S
    if embed:
        checks["embed_ge_50x_real_time"] = embed["real_time_factor_wall"] >= TARGET_EMBED_X
    return {
        "what": "train --data on generated button recordings; test accuracy = tacmamba eval's per-tick count accuracy "
                "over all ticks of recordings no variant trained on",
        "folder": {"unlabelled": args.unlabelled, "labelled_trained_on": args.labelled,
                   "labelled_held_out_in_folder": HELD_OUT_IN_FOLDER, "val_fraction": val_fraction,
                   "ticks_per_recording": args.ticks, "seconds_per_recording": args.ticks / 100.0,
                   "test_recordings": args.test,
                   "generator_seeds": {"train": 2 * args.data_seed + 1, "test": 2 * args.data_seed + 2},
                   "presses": args.presses},
        "extra_train_flags": args.train_flags, "training_seeds": args.seed_list or None,
        "generate": [{k: v for k, v in g.items() if k != "stdout"} for g in gen],
        "complete": complete, "variants": results, "embed": embed, "checks": checks,
        "targets_met": all(checks.values()),
        "targets": {"test_accuracy": TARGET_ACCURACY, "train_wall_s": TARGET_TRAIN_S,
                    "embed_real_time_x": TARGET_EMBED_X},
        "provenance": _provenance(),
        "threads": 1, "cpu_count": os.cpu_count(),
        "machine": "shared 2-core machine: other engineers' jobs ran beside these (see the load averages)",
    }


def _provenance() -> dict:
    """What the numbers depend on besides this script (tacbase.run_provenance: the git commit, recipe / generator
    files with uncommitted edits, the numeric stack) and the shipped checkpoint `--init default` read."""
    from tacbase.atomic_output import file_sha256
    from tacbase.run_provenance import run_provenance
    from tacmamba.pretrained import DEFAULT_CHECKPOINT

    return {**run_provenance(ROOT),
            "default_checkpoint_sha256": file_sha256(DEFAULT_CHECKPOINT) if DEFAULT_CHECKPOINT.is_file() else None}


def _seed_summary(variants: dict) -> str:
    """A table of the mean test accuracy and each seed's, per variant run with more than one training seed."""
    by = {}
    for name, v in variants.items():
        if v.get("seed") is not None and v["test_accuracy"] is not None:
            by.setdefault(v.get("variant", name.split("@")[0]), []).append((v["seed"], v["test_accuracy"]))
    if not by:
        return ""
    rows = [[base, f"{sum(a for _, a in runs) / len(runs):.4f}", f"{min(a for _, a in runs):.4f}",
             ", ".join(f"seed {s}: {a:.4f}" for s, a in sorted(runs))] for base, runs in by.items()]
    return "\nPer variant over training seeds (test accuracy):\n\n" + markdown_table(
        ["variant", "mean", "worst", "each seed"], rows, ["l", "r", "r", "l"])


def _markdown(r: dict) -> str:
    f = r["folder"]
    rows = [[name, f"{v['test_accuracy']:.4f}" if v["test_accuracy"] is not None else "-",
             f"{v['heldout_accuracy_in_folder']:.4f}" if v["heldout_accuracy_in_folder"] is not None else "-",
             *((f"{v['train']['wall_s']:.0f}", f"{v['train']['cpu_s']:.0f}",
                f"{v['train']['load_avg_1min_before']:.1f} / {v['train']['load_avg_1min_after']:.1f}")
               if v["train"] else ("-", "-", "-"))]
            for name, v in r["variants"].items()]
    text = "# train --data on recordings\n\n" + ("" if r["complete"] else "(partial: the run was still going)\n\n")
    text += (f"{f['unlabelled']} unlabelled + {f['labelled_trained_on']} labelled {f['seconds_per_recording']:.0f}-s "
            f"recordings of the `{f.get('presses', 'narrow')}` press process (generator seed "
            f"{f['generator_seeds']['train']}, test {f['generator_seeds']['test']}) trained on "
            f"({f['labelled_held_out_in_folder']} more labelled ones in the folder are held out "
            f"by `--val-fraction {f['val_fraction']:.3g}`); test: {f['test_recordings']} more labelled recordings no "
            "variant trained on (`tacmamba eval`, per-tick count accuracy over all ticks). One thread per process; "
            f"{r['machine']}.\n\n")
    text += markdown_table(["variant", "test accuracy", "held-out (folder)", "train wall s", "train CPU s",
                            "load before / after"], rows, ["l", "r", "r", "r", "r", "r"])
    text += _seed_summary(r["variants"])
    if r["embed"]:
        e = r["embed"]
        text += (f"\n`embed` over the {f['test_recordings']} test recordings ({e['recorded_seconds']:.0f} s recorded): "
                 f"{e['wall_s']:.1f} s wall, {e['real_time_factor_wall']:.0f}x real time (whole command).\n")
    pv = r.get("provenance", {})
    if pv:
        snap = " (in a `git archive` snapshot of it)" if pv.get("run_in_snapshot") else ""
        text += (f"\nMeasured at git {pv['git_head'][:12]}{snap} (uncommitted recipe / generator files: "
                 f"{', '.join(pv['uncommitted_recipe_or_generator_files']) or 'none'}); `--init default` read "
                 f"tacmamba/pretrained/default.ckpt sha256 {str(pv['default_checkpoint_sha256'])[:16]}.\n")
        earlier = {}
        for name, v in r["variants"].items():
            kpv = v.get("provenance") if v.get("kept_from_earlier_run") else None
            if kpv and (kpv.get("git_head"), kpv.get("default_checkpoint_sha256")) != (
                    pv.get("git_head"), pv.get("default_checkpoint_sha256")):
                earlier.setdefault((kpv.get("git_head", "")[:12], str(kpv.get("default_checkpoint_sha256"))[:16]),
                                   []).append(name)
        for (head, sha), names in earlier.items():
            text += (f"Kept from an earlier run, measured at git {head} with default.ckpt sha256 {sha}: "
                     f"{', '.join(f'`{n}`' for n in names)}.\n")
    text += "\nChecks: " + ", ".join(f"{k} {'met' if v else 'MISSED'}" for k, v in r["checks"].items()) + "\n"
    for name, v in r["variants"].items():
        text += (f"\n- `{name}`: `{v['train']['command']}`" if v["train"] else
                 f"\n- `{name}`: no training, `tacmamba eval --checkpoint tacmamba/pretrained/default.ckpt`")
    return text + "\n"


if __name__ == "__main__":
    sys.exit(main())
