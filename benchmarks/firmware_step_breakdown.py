"""Per-step breakdown of the emulated tick before and after a kernel change, one report.

    .venv/bin/python benchmarks/firmware_step_breakdown.py [--image build/fwsim_report/export/tacmamba.fwimg]
        [--before-rev b9aa34d] [--committed-rev b1ca890] [--out reports/firmware_step_breakdown]

Runs `python -m firmware_sim run` on the emulated Cortex-M4F @168 MHz (5000 ticks) and Cortex-M0+ @64 MHz (1000 ticks)
with this tree (after, weights placed by the rule, and after with `--weights flash`, which separates the kernel's
gain from the placement's) and with the toolkit as of --before-rev (`git archive` of its Python packages, run from
that tree: before). The before tree runs on the same image when its reader accepts it; when it cannot read this
image format, the before tree's own encoder_export exports the image from the same weights (the same command, a
fresh seeded encoder; the fp32 ONNX files of both exports are compared byte for byte) and the report says so.
Writes OUT/steps.json (per profile: the after runs' per-step split of the worst tick, the before run's, each run's
weight placement, and the numbers of the report committed at --committed-rev), OUT/steps.md (the before/after table
and the after table) and OUT/steps_<profile>.png. Emulator runs are single-threaded and run one after another.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shlex
import shutil
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tacbase.atomic_output import atomic_write_json, atomic_write_text  # noqa: E402
from tacbase.markdown_table import markdown_table  # noqa: E402

RUNS = {"cortex-m4f-168": 5000, "cortex-m0plus-64": 1000}
# what the before tree needs to export and run an image; everything else stays out of the archive
PACKAGES = ("tacbase", "tactile_data", "sim_tasks", "tacmamba", "integer_step", "encoder_export", "firmware_sim",
            "tacwire")
EXPORT_ARGS = "--ticks 500 --eval-episodes 1"      # the export command of reports/firmware_sim_run


def _env(tree: Path) -> dict:
    return dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(tree))


def _run(tree: Path, image: Path, profile: str, ticks: int, out: Path, weights: str | None = None) -> dict:
    """One `python -m firmware_sim run` with firmware_sim imported from `tree`; returns its timing.json."""
    if out.exists():
        shutil.rmtree(out)
    cmd = [sys.executable, "-m", "firmware_sim", "run", "--image", str(image), "--profile", profile,
           "--ticks", str(ticks), "--out", str(out), "--quiet"] + (["--weights", weights] if weights else [])
    subprocess.run(cmd, cwd=tree, env=_env(tree), check=True)
    return json.loads((out / "timing.json").read_text())


def _reads_image(tree: Path, image: Path) -> tuple[bool, str]:
    """Whether the tree's integer_step reads `image` (and, if not, its one-line refusal)."""
    code = "import sys; from integer_step.image_format import read_image; read_image(sys.argv[1])"
    proc = subprocess.run([sys.executable, "-c", code, str(image)], cwd=tree, env=_env(tree), capture_output=True,
                          text=True)
    lines = (proc.stderr or "").strip().splitlines()
    return proc.returncode == 0, lines[-1] if lines else ""


def _sha256(path: Path) -> str | None:
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None


def _placement(t: dict) -> str:
    """A run's weight placement as timing.json states it (trees without placement read every weight from flash)."""
    if "weights_in" not in t:
        return "flash (this revision has no placement: every build reads its weights from flash)"
    return f"{t['weights_in']} (requested {t.get('weight_placement', {}).get('requested', 'auto')})"


def _summary(t: dict, kernel: str, macs: int) -> dict:
    """One run's figures for steps.json (kernel cycles per MAC over the whole tick's `macs`)."""
    return {"kernel": kernel, "weights": _placement(t), "us_per_tick_max": t["us_per_tick"]["max"],
            "kernel_cycles_per_tick_max": t["kernel_cycles_per_tick"]["max"],
            "kernel_cycles_per_mac": t["kernel_cycles_per_tick"]["max"] / macs,
            "instructions_per_tick_max": t["emulator"]["instructions_per_tick_max"],
            "bit_exact_vs_reference": t["emulator"]["bit_exact_vs_reference"],
            "ticks_compared": t["emulator"]["ticks_compared"],
            "text_bytes": t["emulator"]["text_bytes"], "stack_bytes": t["emulator"]["stack_bytes"],
            "steps": t["steps"]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--image", type=Path, default=ROOT / "build/fwsim_report/export/tacmamba.fwimg",
                    help="the after image (an encoder_export output directory's tacmamba.fwimg)")
    ap.add_argument("--before-rev", default="b9aa34d", help="git revision of the toolkit before the change")
    ap.add_argument("--committed-rev", default="b1ca890", help="git revision of the committed report before it")
    ap.add_argument("--export-args", default=EXPORT_ARGS,
                    help="encoder_export arguments the image was made with (for a before-tree export)")
    ap.add_argument("--out", type=Path, default=ROOT / "reports/firmware_step_breakdown")
    args = ap.parse_args()
    from firmware_sim.step_breakdown import steps_markdown

    image = args.image.resolve()
    if not image.is_file():
        print(f"error: --image {image}: no such file (run the export command of reports/firmware_sim_run first)",
              file=sys.stderr)
        return 3
    work = Path(tempfile.mkdtemp(prefix="step_breakdown_"))
    before_tree = work / "before"
    before_tree.mkdir()
    blob = subprocess.run(["git", "archive", args.before_rev, *PACKAGES], cwd=ROOT, check=True,
                          capture_output=True).stdout
    (work / "before.tar").write_bytes(blob)
    with tarfile.open(work / "before.tar") as tf:
        tf.extractall(before_tree)
    committed = json.loads(subprocess.run(["git", "show", f"{args.committed_rev}:reports/firmware_step_breakdown/"
                                           "steps.json"], cwd=ROOT, check=True, capture_output=True, text=True).stdout)
    readable, refusal = _reads_image(before_tree, image)
    before_image, image_note = image, "the same image"
    export_cmd = f"python -m encoder_export --out DIR {args.export_args}"
    if not readable:
        # the same command in the before tree: the same seeded fresh encoder, quantized by that tree's exporter
        exp = work / "before_export"
        subprocess.run([sys.executable, "-m", "encoder_export", "--out", str(exp), "--quiet",
                        *shlex.split(args.export_args)], cwd=before_tree, env=_env(before_tree), check=True)
        before_image = exp / "tacmamba.fwimg"
        fp_after, fp_before = _sha256(image.parent / "step_fp32.onnx"), _sha256(exp / "step_fp32.onnx")
        same = fp_after is not None and fp_after == fp_before
        image_note = (f"its own export (git {args.before_rev}'s reader refuses this image: \"{refusal}\"; "
                      f"`{export_cmd}` run in the {args.before_rev} tree, {before_image.stat().st_size} B vs "
                      f"{image.stat().st_size} B; same float weights: step_fp32.onnx of both exports "
                      f"{'byte-identical' if same else 'DIFFERENT'} (sha256 {str(fp_before)[:12]})")
    load = os.getloadavg()
    out, md = {}, [
        "# Per-step breakdown of the emulated tick (default image), before and after the factored state scale "
        "and the weights in SRAM", "",
        f"Image: `{os.path.relpath(image, ROOT)}` (`python -m encoder_export --out build/fwsim_report/export "
        f"{args.export_args}`, the image of reports/firmware_sim_run; int16 SSM state; d_model 16, "
        "2 layers, d_state 16). "
        "Each table is the worst tick of the run, from the emulator's block trace split at the TM_STEP_MARK markers "
        "(firmware_sim.step_breakdown); cycles are modelled (instructions x the tick's CPI from the profile's cycle "
        "table, which includes the flash wait states of the weight reads left in flash). Instruction counts are "
        "emulator counts and do not depend on machine load (a shared 2-core machine, load average "
        f"{load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} while measured).", "",
        f"Before = the toolkit of git {args.before_rev} (`git archive {args.before_rev} {' '.join(PACKAGES)}`, run "
        f"from that tree: spec_version 1 kernel, weights always in flash) on {image_note}. "
        "After = this tree (spec_version 2 factored-scale scan; weights placed by firmware_sim/weight_placement.py), "
        "and after with `--weights flash` (the same kernel with its weight tables left in flash: the difference to "
        f"before is the kernel's, the rest the placement's). `committed ({args.committed_rev})` = the report "
        "committed before this one. Weight placement of every run is stated per profile below. "
        "Regenerate with `python benchmarks/firmware_step_breakdown.py`.", ""]
    for prof, ticks in RUNS.items():
        ta = _run(ROOT, image, prof, ticks, work / f"after_{prof}")
        tf_ = _run(ROOT, image, prof, ticks, work / f"after_flash_{prof}", weights="flash")
        tb = _run(before_tree, before_image, prof, ticks, work / f"before_{prof}")
        flags = "--out DIR" if ticks == 5000 else f"--ticks {ticks} --out DIR"
        cmd = f"python -m firmware_sim run --image {os.path.relpath(image, ROOT)} --profile {prof} {flags}"
        macs = sum(r["macs"] for r in ta["steps"])

        before = _summary(tb, f"toolkit of git {args.before_rev} on {image_note}", macs)
        after_flash = _summary(tf_, "this tree, --weights flash", macs)
        entry = {"command": cmd, "ticks": ticks, "weights": _placement(ta), "boot_copy": ta.get("boot_copy"),
                 "us_per_tick_max": ta["us_per_tick"]["max"],
                 "kernel_cycles_per_tick_max": ta["kernel_cycles_per_tick"]["max"],
                 "kernel_cycles_per_mac": ta["kernel_cycles_per_tick"]["max"] / macs,
                 "tick_cycles_per_mac": ta["cycles_per_tick"]["max"] / macs,
                 "instructions_per_tick_max": ta["emulator"]["instructions_per_tick_max"],
                 "bit_exact_vs_reference": ta["emulator"]["bit_exact_vs_reference"],
                 "ticks_compared": ta["emulator"]["ticks_compared"],
                 "text_bytes": ta["emulator"]["text_bytes"], "stack_bytes": ta["emulator"]["stack_bytes"],
                 "steps": ta["steps"], "steps_note": ta.get("steps_note"), "after_weights_flash": after_flash,
                 "before": before, "before_image": image_note,
                 f"committed_{args.committed_rev}": {k: committed[prof][k] for k in
                                                    ("us_per_tick_max", "instructions_per_tick_max", "steps")},
                 "load_avg": list(load), "machine": "shared 2-core machine (several jobs)"}
        out[prof] = entry
        exact = all(e["bit_exact_vs_reference"] for e in (entry, after_flash, before))
        md += [f"## {prof}", "",
               f"`{cmd}`: max **{entry['us_per_tick_max']:.1f} us** per tick, weights in {entry['weights']} "
               f"(with `--weights flash` {after_flash['us_per_tick_max']:.1f} us; before: "
               f"{before['us_per_tick_max']:.1f} us, weights in {before['weights']}; "
               f"{committed[prof]['us_per_tick_max']:.1f} us in the committed report), {ta['overruns']} overruns in "
               f"{ticks} ticks; bit-exact vs numpy on every tick of all three runs: {exact}. "
               f"Kernel {entry['kernel_cycles_per_tick_max']} cycles per tick = **{entry['kernel_cycles_per_mac']:.1f} "
               f"cycles/MAC** for the whole tick (weights in flash {after_flash['kernel_cycles_per_mac']:.1f}, before "
               f"{before['kernel_cycles_per_mac']:.1f}); code + tables {entry['text_bytes']} B of flash (before "
               f"{before['text_bytes']} B), stack {entry['stack_bytes']} B (before {before['stack_bytes']} B)"
               + (f"; the reset copies {ta['boot_copy']['bytes']} B of tables to SRAM in {ta['boot_copy']['us']:.0f} "
                  "us, once" if ta.get("boot_copy") else "") + ".", "",
               "Before / after, per step (worst tick):", ""]
        oc = {r["name"]: r for r in committed[prof]["steps"]}
        bb = {r["name"]: r for r in tb["steps"]}
        ff = {r["name"]: r for r in tf_["steps"]}
        rows, tot = [], [0, 0, 0, 0.0, 0.0, 0.0]
        for r in ta["steps"]:
            b, f = bb[r["name"]], ff[r["name"]]
            rows.append([r["name"], str(oc[r["name"]]["instructions"]), str(b["instructions"]), str(r["instructions"]),
                         f"{100.0 * (r['instructions'] / b['instructions'] - 1):+.0f} %", f"{b['cycles']:.0f}",
                         f"{f['cycles']:.0f}", f"{r['cycles']:.0f}", str(r["macs"]),
                         f"{r['cycles'] / r['macs']:.1f}" if r["macs"] else "-"])
            for i, v in enumerate((oc[r["name"]]["instructions"], b["instructions"], r["instructions"], b["cycles"],
                                   f["cycles"], r["cycles"])):
                tot[i] += v
        rows.append(["total", str(tot[0]), str(tot[1]), str(tot[2]), f"{100.0 * (tot[2] / tot[1] - 1):+.0f} %",
                     f"{tot[3]:.0f}", f"{tot[4]:.0f}", f"{tot[5]:.0f}", str(macs), f"{tot[5] / macs:.1f}"])
        md.append(markdown_table(["step", f"instr. committed ({args.committed_rev})",
                                  f"instr. before ({args.before_rev})", "instr. after", "change",
                                  "cycles before (flash)", "cycles after, weights flash",
                                  f"cycles after, weights {ta.get('weights_in')}", "MACs", "cycles/MAC after"], rows,
                                 ["l", "r", "r", "r", "r", "r", "r", "r", "r", "r"]))
        md += ["", f"After (weights in {ta.get('weights_in')}), in full:", "", steps_markdown(ta["steps"], prof),
               f"![{prof}](steps_{prof}.png)", ""]
        args.out.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(work / f"after_{prof}" / "steps.png", args.out / f"steps_{prof}.png")
    m4, m0 = out["cortex-m4f-168"]["us_per_tick_max"], out["cortex-m0plus-64"]["us_per_tick_max"]
    md += ["## Targets", "",
           f"* Cortex-M4F @168 MHz: max tick {m4:.1f} us, target <= 500 us: **{'met' if m4 <= 500 else 'missed'}**.",
           f"* Cortex-M0+ @64 MHz: max tick {m0:.1f} us, target <= 8000 us: **{'met' if m0 <= 8000 else 'missed'}**.",
           ""]
    atomic_write_json(args.out / "steps.json", out)
    atomic_write_text(args.out / "steps.md", "\n".join(md) + "\n")
    shutil.rmtree(work, ignore_errors=True)
    print(f"wrote {args.out}/steps.json, steps.md; M4F max {m4:.1f} us, M0+ max {m0:.1f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
