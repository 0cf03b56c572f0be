"""Calibrate the budget's fallback cycle estimate on emulator measurements of the generated C kernel.

Usage: python benchmarks/cycle_estimate_calibration.py [--out reports/cycle_estimate_calibration.json] [--ticks 6]

For a set of model sizes (fresh encoders, seed 0, quantized as `firmware_sim budget` does) the kernel is built for
each emulated core and run for a few ticks of a button press; per MCU profile the kernel cycles per tick without
flash wait states (max over the ticks, at the nominal / low / high constants of its cycle table, `cycles_for(...,
0)`; the estimate adds the wait states of the weights its placement leaves in flash) are fitted by least squares to

    cycles = a * MACs + b * state elements + c * (n_layers * d_model) + d

(state elements = n_layers * n_channels * d_inner * d_state: the selective scan's per-element work, which the MAC
count does not weigh). The JSON holds the fitted coefficients, the measurements and each fit's largest relative
residual; `firmware_sim/cycle_estimate.py` carries the coefficients (copy them from `coefficients` after a rerun).
With --budget-json the fallback estimate of the fresh fit is checked against every emulated row of that budget
report (requirement: within 25 % on every profile; the table is printed and kept in `budget_sweep_check`).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tacbase.atomic_output import atomic_write_json  # noqa: E402

SIZES = [  # (d_model, n_layers, d_state)
    (8, 1, 16), (8, 2, 16), (16, 1, 16), (16, 2, 16), (32, 1, 16), (32, 2, 16), (64, 1, 16), (16, 1, 8),
    (16, 1, 32), (24, 3, 16),
]


def _image(d_model: int, n_layers: int, d_state: int):
    import torch

    from encoder_export.calibration import calibration_ranges, tactile_streams
    from encoder_export.quantize import quantize_encoder
    from tacmamba import EncoderConfig, TacMambaEncoder

    torch.manual_seed(0)
    enc = TacMambaEncoder(EncoderConfig(d_model=d_model, n_layers=n_layers, d_state=d_state)).eval()
    return quantize_encoder(enc, calibration_ranges(enc, tactile_streams(2, 600, 1, seed=0)))


def _budget_sweep_check(path: Path, coeffs: dict, residual: dict) -> dict | None:
    """The fallback estimate with the fresh fit (cycle_estimate.estimate_kernel_cycles: the placement rule on
    estimated sizes, flash wait states only for weights it leaves in flash) against every emulated row of a budget
    report. Per profile: max_abs_relative_error of the nominal kernel cycles, within_25_percent, and per row the
    emulated and estimated kernel cycles, both placements, whether the emulated nominal lies in the estimate's
    low-high band, and the fit verdicts: the estimate's as `firmware_sim budget --no-emulator` would print it
    (fits only when its high bound and its estimated RAM fit) against the emulated row's `fits`.
    None without the file."""
    import json

    from firmware_sim.budget import _tick_cycles
    from firmware_sim.cycle_estimate import estimate_kernel_cycles, estimate_placement
    from firmware_sim.mcu_profiles import get_profile
    from firmware_sim.weight_placement import STACK_RESERVE_BYTES
    from tacmamba.config import EncoderConfig

    if not path.is_file():
        return None
    rows = json.loads(path.read_text())["rows"]
    out: dict = {}
    for r in rows:
        # emulated rows, and the ESP32-S3 rows the budget models from the emulated ARMv7E-M counts (instructions set)
        if r["profile"] not in coeffs or not (r.get("source") == "emulator" or r.get("instructions")):
            continue
        cfg = EncoderConfig(d_model=int(r["d_model"]), n_layers=int(r["n_layers"]))
        header = {"d_model": cfg.d_model, "n_layers": cfg.n_layers, "d_state": cfg.d_state, "d_conv": cfg.d_conv,
                  "n_channels": cfg.n_channels, "d_inner": cfg.d_inner, "dt_rank": cfg.dt_rank_resolved}
        name = r["profile"]
        prof = get_profile(name)
        fwb, rsb = int(r["flash_weight_bytes"]), int(r["ram_state_bytes"])
        est = estimate_kernel_cycles(name, header, fwb, rsb, coefficients=coeffs[name],
                                     max_relative_residual=residual[name])
        pl = estimate_placement(name, header, fwb, rsb)
        tick = _tick_cycles(prof, est, cfg.feature_dim)
        period = int(round(prof.clock_hz / 100.0))
        est_fits = bool(tick["high"] <= period and pl.ram_used_bytes + STACK_RESERVE_BYTES <= prof.memory.sram_bytes)
        emu = float(r["kernel_cycles"])
        err = est["nominal"] / emu - 1.0
        p = out.setdefault(name, {"max_abs_relative_error": 0.0, "worst": None, "rows": []})
        p["rows"].append({"d_model": r["d_model"], "n_layers": r["n_layers"], "emulated_kernel_cycles": emu,
                          "emulated_weights_in": r.get("weights_in"), "estimate_kernel_cycles": est,
                          "estimate_weights_in": pl.weights_in, "relative_error": err,
                          "emulated_in_estimate_band": bool(est["low"] <= emu <= est["high"]),
                          "emulated_fits": bool(r["fits"]), "estimate_fits": est_fits,
                          "estimate_fits_but_emulated_not": bool(est_fits and not r["fits"])})
        if abs(err) > p["max_abs_relative_error"]:
            p["max_abs_relative_error"], p["worst"] = abs(err), [r["d_model"], r["n_layers"]]
    for p in out.values():
        p["within_25_percent"] = p["max_abs_relative_error"] <= 0.25
        p["rows_outside_band"] = sum(not x["emulated_in_estimate_band"] for x in p["rows"])
        p["rows_estimate_fits_but_emulated_not"] = sum(x["estimate_fits_but_emulated_not"] for x in p["rows"])
        p["rows_fit_verdict_differs"] = sum(x["estimate_fits"] != x["emulated_fits"] for x in p["rows"])
    return {"budget_report": str(path), "requirement": "nominal estimate within 25 % of the emulated kernel cycles "
            "on every row of the budget sweep", "profiles": out}


def _check_table(check: dict) -> str:
    """The budget-sweep check as a markdown table (one row per profile and model size)."""
    lines = ["| profile | d_model | n_layers | emulated kernel cycles | weights | estimate (low-high) | weights (est.) "
             "| error | emulated fits | estimate fits |", "|---|---|---|---|---|---|---|---|---|---|"]
    for name, p in check["profiles"].items():
        for x in p["rows"]:
            e = x["estimate_kernel_cycles"]
            lines.append(f"| {name} | {x['d_model']} | {x['n_layers']} | {x['emulated_kernel_cycles']:.0f} | "
                         f"{x['emulated_weights_in']} | estimate {e['nominal']:.0f} ({e['low']:.0f}-{e['high']:.0f}) | "
                         f"{x['estimate_weights_in']} | {100 * x['relative_error']:+.1f} % | "
                         f"{'yes' if x['emulated_fits'] else 'no'} | "
                         f"{'yes (estimate)' if x['estimate_fits'] else 'no (estimate; high bound over)'} |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("reports/cycle_estimate_calibration.json"))
    ap.add_argument("--ticks", type=int, default=6)
    ap.add_argument("--budget-json", type=Path, default=Path("reports/firmware_budget.json"),
                    help="a `firmware_sim budget` report whose emulated rows the fitted estimate is checked against "
                         "(skipped when missing)")
    args = ap.parse_args()

    from firmware_sim.budget import measure_kernel, probe_stream
    from firmware_sim.cross_build import have_arm_gcc
    from firmware_sim.cycle_estimate import features
    from firmware_sim.mcu_profiles import PROFILES

    if not have_arm_gcc():
        print("error: arm-none-eabi-gcc is needed to measure the emulated kernel", file=sys.stderr)
        return 3
    t0 = time.time()
    xq, warm = probe_stream(args.ticks), probe_stream(40, seed=1)[:4]
    cpus = sorted({p.build_cpu for p in PROFILES.values()})
    points = []
    for d, nl, n in SIZES:
        image = _image(d, nl, n)
        meas = {cpu: measure_kernel(image, cpu, xq, warmup=warm, check_reference=False) for cpu in cpus}
        row = {"d_model": d, "n_layers": nl, "d_state": n, "features": features(image.config),
               "kernel_cycles": {}}
        for p in PROFILES.values():
            m = meas[p.build_cpu]
            # wait-state free: the estimate adds the flash wait states of the weights its placement leaves in
            # flash
            row["kernel_cycles"][p.name] = {b: p.cycles_for(m.classes, m.taken_branches, 0, b)
                                            for b in ("nominal", "low", "high")}
        points.append(row)
        print(f"d_model={d} n_layers={nl} d_state={n}: " + ", ".join(
            f"{k} {v['nominal']:.0f}" for k, v in row["kernel_cycles"].items()), file=sys.stderr)
    X = np.array([[*pt["features"].values(), 1.0] for pt in points], np.float64)
    coeffs, residual = {}, {}
    for name in PROFILES:
        coeffs[name], residual[name] = {}, {}
        for b in ("nominal", "low", "high"):
            y = np.array([pt["kernel_cycles"][name][b] for pt in points])
            w, *_ = np.linalg.lstsq(X, y, rcond=None)
            coeffs[name][b] = [float(v) for v in w]
            residual[name][b] = float(np.max(np.abs(X @ w - y) / y))
    check = _budget_sweep_check(args.budget_json, coeffs, residual)
    import os

    atomic_write_json(args.out, {"command": "python benchmarks/cycle_estimate_calibration.py", "ticks": args.ticks,
                                 "fit_includes_flash_ws": False,
                                 "feature_names": [*points[0]["features"], "1"], "coefficients": coeffs,
                                 "max_relative_residual": residual, "points": points,
                                 "budget_sweep_check": check,
                                 "seconds": round(time.time() - t0, 1), "load_avg": list(os.getloadavg()),
                                 "machine": "shared 2-core machine; cycles are emulator counts x the cycle table, "
                                            "seconds is wall time"})
    print(f"wrote {args.out}")
    for name in PROFILES:
        print(f"    {name!r}: {coeffs[name]!r},  # max rel. residual {residual[name]}")
    for name in PROFILES:
        print(f"    {name!r}: {residual[name]!r},")
    if check:
        print(_check_table(check))
        for name, p in check["profiles"].items():
            print(f"budget sweep {name}: estimate within {100 * p['max_abs_relative_error']:.1f} % of the emulator "
                  f"(worst d_model, n_layers = {p['worst']}; target 25 %: "
                  f"{'met' if p['within_25_percent'] else 'MISSED'}); emulated outside the estimate's band on "
                  f"{p['rows_outside_band']} of {len(p['rows'])} rows; estimate says fits where the emulator does "
                  f"not on {p['rows_estimate_fits_but_emulated_not']} rows")
    return 0


if __name__ == "__main__":
    sys.exit(main())
