"""Per-step breakdown of the emulated tick before and after a kernel change, one report.

    .venv/bin/python benchmarks/firmware_step_breakdown.py [--image build/fwsim_report/export/tacmamba.fwimg]
        [--before-rev c5ca87c] [--committed-rev 383370a] [--out reports/firmware_step_breakdown]

Runs `python -m firmware_sim run` on the emulated Cortex-M4F @168 MHz (5000 ticks) and Cortex-M0+ @64 MHz (1000 ticks)
twice on the same image: with this tree's kernel (after) and with firmware_sim as of --before-rev (`git archive`, run
from that tree: before). Writes OUT/steps.json (per profile: the after run's per-step split of its worst tick, the
before run's, and the numbers of the report committed at --committed-rev), OUT/steps.md (the before/after table and
the after table) and OUT/steps_<profile>.png. Emulator runs are single-threaded and run one after another.
"""

from __future__ import annotations

import argparse
import json
import os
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


def _run(tree: Path, image: Path, profile: str, ticks: int, out: Path) -> dict:
    """One `python -m firmware_sim run` with firmware_sim imported from `tree`; returns its timing.json."""
    if out.exists():
        shutil.rmtree(out)
    cmd = [sys.executable, "-m", "firmware_sim", "run", "--image", str(image), "--profile", profile,
           "--ticks", str(ticks), "--out", str(out), "--quiet"]
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(tree))
    subprocess.run(cmd, cwd=tree, env=env, check=True)
    return json.loads((out / "timing.json").read_text())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--image", type=Path, default=ROOT / "build/fwsim_report/export/tacmamba.fwimg")
    ap.add_argument("--before-rev", default="c5ca87c", help="git revision of the kernel before the change")
    ap.add_argument("--committed-rev", default="383370a", help="git revision of the committed report before it")
    ap.add_argument("--out", type=Path, default=ROOT / "reports/firmware_step_breakdown")
    args = ap.parse_args()
    from firmware_sim.step_breakdown import steps_markdown

    image = args.image.resolve()
    work = Path(tempfile.mkdtemp(prefix="step_breakdown_"))
    before_tree = work / "before"
    before_tree.mkdir()
    blob = subprocess.run(["git", "archive", args.before_rev, "firmware_sim"], cwd=ROOT, check=True,
                          capture_output=True).stdout
    (work / "before.tar").write_bytes(blob)
    with tarfile.open(work / "before.tar") as tf:
        tf.extractall(before_tree)
    committed = json.loads(subprocess.run(["git", "show", f"{args.committed_rev}:reports/firmware_step_breakdown/"
                                           "steps.json"], cwd=ROOT, check=True, capture_output=True, text=True).stdout)
    load = os.getloadavg()
    out, md = {}, [
        "# Per-step breakdown of the emulated tick (default image), before and after the optimized kernel", "",
        f"Image: `{os.path.relpath(image, ROOT)}` (`python -m encoder_export --out build/fwsim_report/export "
        "--ticks 500 --eval-episodes 1`, the image of reports/firmware_sim_run; int16 SSM state; d_model 16, "
        "2 layers, d_state 16). "
        "Each table is the worst tick of the run, from the emulator's block trace split at the TM_STEP_MARK markers "
        "(firmware_sim.step_breakdown); cycles are modelled (instructions x the tick's CPI from the profile's cycle "
        "table, which includes the flash wait states of the weight reads). Instruction counts are emulator counts and "
        "do not depend on machine load (a shared 2-core machine, load average "
        f"{load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} while measured).", "",
        f"Before = firmware_sim of git {args.before_rev} run on the same image with the same commands (`git archive "
        f"{args.before_rev} firmware_sim`, run from that tree); `before ({args.committed_rev})` = the committed report "
        "before this change (an image exported before the tactile data generator changed). After = this tree's "
        "kernel. Every run is bit-exact with the numpy reference on every tick. Regenerate with "
        "`python benchmarks/firmware_step_breakdown.py`.", ""]
    for prof, ticks in RUNS.items():
        ta = _run(ROOT, image, prof, ticks, work / f"after_{prof}")
        tb = _run(before_tree, image, prof, ticks, work / f"before_{prof}")
        flags = "--out DIR" if ticks == 5000 else f"--ticks {ticks} --out DIR"
        cmd = f"python -m firmware_sim run --image {os.path.relpath(image, ROOT)} --profile {prof} {flags}"
        macs = sum(r["macs"] for r in ta["steps"])
        before = {"kernel": f"firmware_sim of git {args.before_rev}, same image, same command",
                  "us_per_tick_max": tb["us_per_tick"]["max"],
                  "kernel_cycles_per_tick_max": tb["kernel_cycles_per_tick"]["max"],
                  "kernel_cycles_per_mac": tb["kernel_cycles_per_tick"]["max"] / macs,
                  "instructions_per_tick_max": tb["emulator"]["instructions_per_tick_max"],
                  "bit_exact_vs_reference": tb["emulator"]["bit_exact_vs_reference"],
                  "text_bytes": tb["emulator"]["text_bytes"], "stack_bytes": tb["emulator"]["stack_bytes"],
                  "steps": tb["steps"]}
        entry = {"command": cmd, "ticks": ticks, "us_per_tick_max": ta["us_per_tick"]["max"],
                 "kernel_cycles_per_tick_max": ta["kernel_cycles_per_tick"]["max"],
                 "kernel_cycles_per_mac": ta["kernel_cycles_per_tick"]["max"] / macs,
                 "tick_cycles_per_mac": ta["cycles_per_tick"]["max"] / macs,
                 "instructions_per_tick_max": ta["emulator"]["instructions_per_tick_max"],
                 "bit_exact_vs_reference": ta["emulator"]["bit_exact_vs_reference"],
                 "text_bytes": ta["emulator"]["text_bytes"], "stack_bytes": ta["emulator"]["stack_bytes"],
                 "steps": ta["steps"], "steps_note": ta.get("steps_note"), "before": before,
                 f"before_committed_{args.committed_rev}": {k: committed[prof][k] for k in
                                                           ("us_per_tick_max", "instructions_per_tick_max", "steps")},
                 "load_avg": list(load), "machine": "shared 2-core machine (several jobs)"}
        out[prof] = entry
        md += [f"## {prof}", "",
               f"`{cmd}`: max **{entry['us_per_tick_max']:.1f} us** per tick (before: {before['us_per_tick_max']:.1f} "
               f"us on this image, {committed[prof]['us_per_tick_max']:.1f} us in the committed report), "
               f"{ta['overruns']} overruns in {ticks} ticks, bit-exact vs numpy: {entry['bit_exact_vs_reference']}. "
               f"Kernel {entry['kernel_cycles_per_tick_max']} cycles per tick = **{entry['kernel_cycles_per_mac']:.1f} "
               f"cycles/MAC** for the whole tick (before {before['kernel_cycles_per_mac']:.1f}); code + tables "
               f"{entry['text_bytes']} B of flash (before {before['text_bytes']} B), stack {entry['stack_bytes']} B "
               f"(before {before['stack_bytes']} B).", "", "Before / after, per step (worst tick):", ""]
        oc = {r["name"]: r for r in committed[prof]["steps"]}
        bb = {r["name"]: r for r in tb["steps"]}
        rows, tot = [], [0, 0, 0, 0.0, 0.0]
        for r in ta["steps"]:
            b = bb[r["name"]]
            rows.append([r["name"], str(oc[r["name"]]["instructions"]), str(b["instructions"]), str(r["instructions"]),
                         f"{100.0 * (r['instructions'] / b['instructions'] - 1):+.0f} %", f"{b['cycles']:.0f}",
                         f"{r['cycles']:.0f}", str(r["macs"]), f"{r['cycles'] / r['macs']:.1f}" if r["macs"] else "-"])
            for i, v in enumerate((oc[r["name"]]["instructions"], b["instructions"], r["instructions"], b["cycles"],
                                   r["cycles"])):
                tot[i] += v
        rows.append(["total", str(tot[0]), str(tot[1]), str(tot[2]), f"{100.0 * (tot[2] / tot[1] - 1):+.0f} %",
                     f"{tot[3]:.0f}", f"{tot[4]:.0f}", str(macs), f"{tot[4] / macs:.1f}"])
        md.append(markdown_table(["step", f"instr. before ({args.committed_rev})",
                                  f"instr. before ({args.before_rev}, this image)", "instr. after", "change",
                                  "cycles before", "cycles after", "MACs", "cycles/MAC after"], rows,
                                 ["l", "r", "r", "r", "r", "r", "r", "r", "r"]))
        md += ["", "After, in full:", "", steps_markdown(ta["steps"], prof), f"![{prof}](steps_{prof}.png)", ""]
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
