"""Per-tick latency of the exported step, 1 thread: onnxruntime fp32 vs the integer int16x8 graph (step_int8.onnx)
vs the float-QDQ variant vs the torch step.

    .venv/bin/python benchmarks/export_latency.py [--checkpoint C] [--export-dir DIR] [--ticks 2000]

Without --export-dir the default encoder (fresh, seed 0) is exported to a temporary directory first
(short calibration: latency does not depend on the scales). Writes reports/export_latency.json and
reports/export_latency.md. All timings are wall-clock per call of one tick (batch 1) on this machine,
measured in the same run, so the ratios compare like with like; the numpy integer kernel is listed for
reference only (it is a readable specification, not an optimised implementation).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from encoder_export.calibration import tactile_streams  # noqa: E402
from encoder_export.parity import ort_step_seconds  # noqa: E402
from integer_step import IntegerStep, quantize_input, read_image  # noqa: E402
from tacmamba import EncoderConfig  # noqa: E402


def _stats(ts):
    a = np.asarray(ts) * 1e6
    return {"median_us": float(np.median(a)), "p99_us": float(np.percentile(a, 99)), "mean_us": float(a.mean())}


def bench_ort(path, enc, x, warmup):
    return _stats(ort_step_seconds(path, x)[warmup:])


@torch.no_grad()
def bench_torch(enc, x, warmup):
    st = enc.init_state(1)
    xt = torch.from_numpy(x)
    ts = []
    for t in range(x.shape[0]):
        t0 = time.perf_counter()
        _, st = enc.step(xt[t:t + 1], st)
        ts.append(time.perf_counter() - t0)
    return _stats(ts[warmup:])


def bench_kernel(image, x, warmup, n):
    k = IntegerStep(image)
    xq = quantize_input(x[:n])
    st = k.init_state(1)
    ts = []
    for t in range(n):
        t0 = time.perf_counter()
        _, st = k.step(xq[t:t + 1], st)
        ts.append(time.perf_counter() - t0)
    return _stats(ts[min(warmup, n // 2):])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", help="encoder checkpoint (default: the fresh default encoder, seed 0)")
    ap.add_argument("--export-dir", help="directory written by `python -m encoder_export` from the same encoder "
                                         "(default: export now)")
    ap.add_argument("--ticks", type=int, default=2000)
    ap.add_argument("--warmup", type=int, default=200)
    ap.add_argument("--out", default="reports")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    from encoder_export.export import load_encoder, run_export

    enc = load_encoder(args.checkpoint, None, 0)[0]
    tmp = None
    if args.export_dir:
        d = Path(args.export_dir)
        cfg = EncoderConfig.from_dict(json.loads((d / "export_report.json").read_text())["config"])
        if cfg != enc.config:
            raise SystemExit(f"error: {d} was exported from a different config than the encoder given; pass the "
                             "same --checkpoint as the export")
    else:
        tmp = tempfile.TemporaryDirectory()
        d = Path(tmp.name)
        run_export(d, checkpoint=args.checkpoint, ticks=50, calib_streams=1, calib_ticks=2000, progress=False,
                   log=lambda *a: None)
    x = tactile_streams(1, args.ticks, enc.config.n_channels, seed=42)[0]
    res = {
        "onnxruntime_fp32": bench_ort(d / "step_fp32.onnx", enc, x, args.warmup),
        "onnxruntime_int8_integer": bench_ort(d / "step_int8.onnx", enc, x, args.warmup),
        "onnxruntime_qdq_float": bench_ort(d / "step_qdq_float.onnx", enc, x, args.warmup),
        "torch_step": bench_torch(enc, x, args.warmup),
        "numpy_integer_kernel": bench_kernel(read_image(d / "tacmamba.fwimg"), x, args.warmup, min(args.ticks, 500)),
    }
    base = res["torch_step"]["median_us"]
    # the machine is shared: latencies carry its load, ratios within the run do not
    load = os.getloadavg()[0]
    spec_version = int(read_image(d / "tacmamba.fwimg").config["spec_version"])
    for v in res.values():
        v["speedup_vs_torch_step"] = base / v["median_us"]
    out = {"command": "python benchmarks/export_latency.py " + " ".join(argv if argv is not None else sys.argv[1:]),
           "config": enc.config.to_dict(), "ticks": args.ticks, "warmup": args.warmup, "threads": 1,
           "onnxruntime": ort.__version__, "torch": torch.__version__,
           "cpu": platform.processor() or platform.machine(),
           "cpu_count": os.cpu_count(), "load_average_1min": load, "spec_version": spec_version, "results": res,
           "int8_vs_fp32_median_ratio": (res["onnxruntime_int8_integer"]["median_us"]
                                         / res["onnxruntime_fp32"]["median_us"]),
           "note": "step_int8.onnx computes the firmware's integer arithmetic as ~800 small int64 nodes (rounding "
                   "shifts as Mod/Sub/Div, table lookups as Gather), and the float-QDQ variant runs its "
                   "Quantize/Dequantize nodes as float ops; both show what onnxruntime computes, their speed is "
                   "not the firmware's (see firmware_sim for MCU timing)"}
    od = Path(args.out)
    od.mkdir(parents=True, exist_ok=True)
    (od / "export_latency.json").write_text(json.dumps(out, indent=2) + "\n")
    lines = ["| step | median us/tick | p99 us/tick | vs torch step |", "|---|---|---|---|"]
    for k, v in res.items():
        lines.append(f"| {k} | {v['median_us']:.1f} | {v['p99_us']:.1f} | {v['speedup_vs_torch_step']:.2f}x |")
    (od / "export_latency.md").write_text(f"Per-tick latency, 1 thread, batch 1, {args.ticks} ticks ({args.warmup} "
                                          f"warm-up), default encoder config, integer spec_version {spec_version}; "
                                          f"shared 2-core machine, load average {load:.2f} (1 min) at the end of "
                                          "the run: compare ratios, not absolute times, across runs.\n\n"
                                          + "\n".join(lines) + "\n")
    print("\n".join(lines))
    if tmp:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
