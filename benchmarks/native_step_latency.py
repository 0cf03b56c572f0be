"""Per-tick latency on the host, 1 thread, batch 1: the native integer C step against the other step forms, one run.

    .venv/bin/python benchmarks/native_step_latency.py [--export-dir DIR] [--ticks 2000] [--out FILE]

Measured in the same process on the same force stream, so the ratios compare like with like:
  native_step            firmware_sim.native_step.NativeStep.step (ctypes; the integer_step call shape: state in,
                         new state out, the given state untouched)
  native_c_tick          the same library's fw_tick alone with the state kept in C (the floor of the call shape)
  numpy_reference_step   integer_step.ReferenceStep (fewer ticks: it is the readable specification)
  onnxruntime_integer    the integer graph (step_int8.onnx) on onnxruntime
  onnxruntime_fp32       the float step graph (step_fp32.onnx) on onnxruntime
  packed_torch_step      tacmamba.packed_step.PackedStep, the optimised torch step
Without --export-dir the fresh default encoder (seed 0) is quantized (2 x 800 calibration ticks, as the tests do)
and both ONNX graphs are built into a temporary directory. native_step is checked bit-exact against the numpy
step on the ticks both ran. Writes FILE (default reports/native_step_latency.json).
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402


def _stats(ts: list[float], warmup: int) -> dict:
    a = np.asarray(ts[min(warmup, len(ts) // 2):]) * 1e6
    return {"median_us": float(np.median(a)), "p99_us": float(np.percentile(a, 99)), "ticks_timed": int(a.size)}


def bench_kernel(kernel, xq: np.ndarray, warmup: int) -> tuple[dict, np.ndarray]:
    st = kernel.init_state(1)
    ts, feats = [], []
    for t in range(xq.shape[0]):
        t0 = time.perf_counter()
        f, st = kernel.step(xq[t:t + 1], st)
        ts.append(time.perf_counter() - t0)
        feats.append(np.array(f))
    return _stats(ts, warmup), np.concatenate(feats)


def bench_c_tick(native, xq: np.ndarray, warmup: int) -> dict:
    import ctypes

    lib = native._lib
    fw_in = (ctypes.c_int32 * native.C).in_dll(lib, "fw_in")
    lib.fw_init()
    ts = []
    for t in range(xq.shape[0]):
        t0 = time.perf_counter()
        for c in range(native.C):
            fw_in[c] = int(xq[t, c])
        lib.fw_tick()
        ts.append(time.perf_counter() - t0)
    return _stats(ts, warmup)


def bench_ort(path: Path, x: np.ndarray, warmup: int) -> dict:
    from encoder_export.parity import ort_step_seconds

    return _stats(ort_step_seconds(path, x), warmup)


def bench_packed(enc, x: np.ndarray, warmup: int) -> dict:
    import torch

    from tacmamba.packed_step import PackedStep

    step = PackedStep(enc)
    st = enc.init_state(1)
    xt = torch.from_numpy(x)
    ts = []
    with torch.no_grad():
        for t in range(x.shape[0]):
            t0 = time.perf_counter()
            _, st = step.step(xt[t:t + 1], st)
            ts.append(time.perf_counter() - t0)
    return _stats(ts, warmup)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--export-dir", help="a `python -m encoder_export` output directory (tacmamba.fwimg, "
                                         "step_int8.onnx, step_fp32.onnx); default: the fresh default encoder")
    ap.add_argument("--ticks", type=int, default=2000)
    ap.add_argument("--reference-ticks", type=int, default=300, help="ticks of the (slow) numpy reference step")
    ap.add_argument("--warmup", type=int, default=200)
    ap.add_argument("--out", default="reports/native_step_latency.json")
    args = ap.parse_args(argv)

    import onnxruntime as ort
    import torch

    torch.set_num_threads(1)
    from encoder_export.calibration import calibration_ranges, tactile_streams
    from encoder_export.onnx_fp32 import export_fp32
    from encoder_export.onnx_integer import export_integer
    from encoder_export.quantize import quantize_encoder
    from firmware_sim.cross_build import C_FLAGS
    from firmware_sim.native_step import NativeStep, host_compiler, host_cpu_flags
    from integer_step import ReferenceStep, quantize_input, read_image
    from tacmamba import EncoderConfig, TacMambaEncoder

    torch.manual_seed(0)
    enc = TacMambaEncoder(EncoderConfig()).eval()
    tmp = tempfile.TemporaryDirectory()
    if args.export_dir:
        d = Path(args.export_dir)
        image = read_image(d / "tacmamba.fwimg")
        source = f"export directory {d}"
    else:
        d = Path(tmp.name)
        cal = tactile_streams(2, 800, enc.config.n_channels, seed=0)
        image = quantize_encoder(enc, calibration_ranges(enc, cal), ssm_state_bits=16)
        export_integer(image, d / "step_int8.onnx")
        export_fp32(enc, d / "step_fp32.onnx")
        source = "fresh default encoder, seed 0, calibrated on 2 x 800 ticks"
    x = tactile_streams(1, args.ticks, int(image.config["n_channels"]), seed=42)[0].astype(np.float32)
    xq = quantize_input(x)

    load_start = os.getloadavg()[0]
    t0 = time.perf_counter()
    native = NativeStep(image)
    first_use_s = time.perf_counter() - t0
    res, feats = {}, {}
    res["native_step"], feats["native"] = bench_kernel(native, xq, args.warmup)
    res["native_c_tick"] = bench_c_tick(native, xq, args.warmup)
    n_ref = min(args.reference_ticks, args.ticks)
    res["numpy_reference_step"], feats["ref"] = bench_kernel(ReferenceStep(image), xq[:n_ref], min(args.warmup, 50))
    res["onnxruntime_integer"] = bench_ort(d / "step_int8.onnx", x, args.warmup)
    if (d / "step_fp32.onnx").exists():
        res["onnxruntime_fp32"] = bench_ort(d / "step_fp32.onnx", x, args.warmup)
    res["packed_torch_step"] = bench_packed(enc, x, args.warmup) if not args.export_dir else None
    if res["packed_torch_step"] is None:
        del res["packed_torch_step"]
    base = res["native_step"]["median_us"]
    for v in res.values():
        v["median_vs_native_step"] = v["median_us"] / base
    cpu_flags, cpu_key = host_cpu_flags(host_compiler())
    march = re.search(r"^\s*-march=\s+(\S+)", cpu_key, re.M) if cpu_flags else None
    exact = bool(np.array_equal(feats["native"][:n_ref], feats["ref"]))
    cmd = " ".join(argv if argv is not None else sys.argv[1:])
    out = {"command": f"python benchmarks/native_step_latency.py {cmd}".strip(),
           "source": source, "config": dict(image.config), "ticks": args.ticks, "warmup": args.warmup, "threads": 1,
           "batch": 1, "native_first_use_s": first_use_s, "native_library": native.library.name,
           "native_bit_exact_vs_reference_ticks": n_ref if exact else 0, "native_bit_exact_vs_reference": exact,
           "native_build_flags": " ".join([*C_FLAGS, *cpu_flags]),
           "native_cpu_target": march.group(1) if march else "portable",
           "target_native_median_us": 20.0, "native_median_us": base, "native_meets_target": base <= 20.0,
           "native_speedup": {k: res[k]["median_vs_native_step"] for k in ("packed_torch_step", "onnxruntime_integer",
                                                                           "onnxruntime_fp32", "numpy_reference_step")
                              if k in res},
           "onnxruntime": ort.__version__, "torch": torch.__version__, "numpy": np.__version__,
           "cpu": platform.processor() or platform.machine(), "cpu_count": os.cpu_count(),
           "load_average_1min_start": load_start, "load_average_1min": os.getloadavg()[0], "results": res,
           "note": "wall-clock per call of one tick, batch 1, one thread, on a shared machine (load_average_1min); "
                   "median_vs_native_step > 1 means slower than the native step (native_speedup: the same ratios "
                   "for the other step forms). packed_torch_step uses the fresh "
                   "default encoder (the same weights the default image quantizes) and is left out with "
                   "--export-dir"}
    path = Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    from tacbase.atomic_output import atomic_write_json

    atomic_write_json(path, out)
    for k, v in res.items():
        print(f"{k:22s} median {v['median_us']:9.1f} us  p99 {v['p99_us']:9.1f} us  x{v['median_vs_native_step']:.1f}")
    print(f"native bit-exact vs numpy over {n_ref} ticks: {exact}; load average {load_start:.2f} -> "
          f"{out['load_average_1min']:.2f}; wrote {path}")
    tmp.cleanup()
    return 0 if exact else 1


if __name__ == "__main__":
    sys.exit(main())
