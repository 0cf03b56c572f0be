"""Calibrate the budget's fallback cycle estimate on emulator measurements of the generated C kernel.

Usage: python benchmarks/cycle_estimate_calibration.py [--out reports/cycle_estimate_calibration.json] [--ticks 6]

For a set of model sizes (fresh encoders, seed 0, quantized as `firmware_sim budget` does) the kernel is built for
each emulated core and run for a few ticks of a button press; per MCU profile the kernel cycles per tick (max over
the ticks, at the nominal / low / high constants of its cycle table) are fitted by least squares to

    cycles = a * MACs + b * state elements + c * (n_layers * d_model) + d

(state elements = n_layers * n_channels * d_inner * d_state: the selective scan's per-element work, which the MAC
count does not weigh). The JSON holds the fitted coefficients, the measurements and each fit's largest relative
residual; `firmware_sim/cycle_estimate.py` carries the coefficients (copy them from `coefficients` after a rerun).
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


def _budget_sweep_check(path: Path, coeffs: dict) -> dict | None:
    """The fitted nominal estimate against every measured row of a budget report: {profile: {"max_abs_relative_error",
    "worst": [d_model, n_layers], "rows": [[d_model, n_layers, emulated, estimate], ...]}}; None without the file."""
    import json

    from firmware_sim.cycle_estimate import features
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
        x = [*features(header).values(), 1.0]
        est = float(sum(w * v for w, v in zip(coeffs[r["profile"]]["nominal"], x)))
        p = out.setdefault(r["profile"], {"max_abs_relative_error": 0.0, "worst": None, "rows": []})
        p["rows"].append([r["d_model"], r["n_layers"], float(r["kernel_cycles"]), est])
        err = abs(est / float(r["kernel_cycles"]) - 1.0)
        if err > p["max_abs_relative_error"]:
            p["max_abs_relative_error"], p["worst"] = err, [r["d_model"], r["n_layers"]]
    return {"budget_report": str(path), "profiles": out}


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
    from integer_step.image_layout import flash_weight_bytes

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
        fwb = flash_weight_bytes(image)
        row = {"d_model": d, "n_layers": nl, "d_state": n, "features": features(image.config),
               "kernel_cycles": {}}
        for p in PROFILES.values():
            m = meas[p.build_cpu]
            row["kernel_cycles"][p.name] = {b: p.cycles_for(m.classes, m.taken_branches, fwb, b)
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
    check = _budget_sweep_check(args.budget_json, coeffs)
    import os

    atomic_write_json(args.out, {"command": "python benchmarks/cycle_estimate_calibration.py", "ticks": args.ticks,
                                 "feature_names": [*points[0]["features"], "1"], "coefficients": coeffs,
                                 "max_relative_residual": residual, "points": points,
                                 "budget_sweep_check": check,
                                 "seconds": round(time.time() - t0, 1), "load_avg": list(os.getloadavg()),
                                 "machine": "shared 2-core machine; cycles are emulator counts x the cycle table, "
                                            "seconds is wall time"})
    print(f"wrote {args.out}")
    for name in PROFILES:
        print(f"    {name!r}: {coeffs[name]!r},  # max rel. residual {residual[name]}")
    if check:
        for name, p in check["profiles"].items():
            print(f"budget sweep {name}: estimate within {100 * p['max_abs_relative_error']:.1f} % of the emulator "
                  f"(worst d_model, n_layers = {p['worst']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
