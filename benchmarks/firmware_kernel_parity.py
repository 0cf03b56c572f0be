"""How closely the firmware's integer step tracks the float encoder and the quantized ONNX model.

    .venv/bin/python benchmarks/firmware_kernel_parity.py [--image F --checkpoint C] [--ticks 5000]
        [--out reports/firmware_kernel_parity.json]

1. Float tracking: the same 5000-tick force stream through the float torch step and through
   firmware_sim's integer kernel (numpy, bit-identical to the generated C); relative error and cosine
   of the SSM state (all layers) and of the feature at the last tick, and the error over time.
2. Quantized ONNX `step_int8.onnx` (encoder_export's integer graph of the same image, onnx_integer.py) vs
   firmware_sim's integer kernel, both free-running from zero state over the whole stream: |difference| in
   LSB of the int16 feature (round(feature / feat scale)) and of every state integer (RevIN int64, conv
   int16, SSM int16/int32). The graph reproduces the spec's roundings, so the expected difference is 0.
3. For context, the float-QDQ variant `step_qdq_float.onnx` (float ops between Quantize/Dequantize),
   teacher-forced: at each tick it gets the integer kernel's own state (dequantized) and the same input;
   its new SSM state and feature, put back on the integer grid, are compared in LSB. This shows what a
   plain QDQ graph gets wrong (half-to-even ties, float scales vs M/2^s, float exp/sigmoid vs tables).
Writes one JSON; prints a short summary.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from encoder_export.quantize import image_encoder_config  # noqa: E402
from integer_step import ReferenceStep, Stream, act_scale, quantize_input, read_image  # noqa: E402


def _rel(a, b) -> float:
    nb = float(np.linalg.norm(b))
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / nb) if nb > 0 else float(np.linalg.norm(a))


def _cos(a, b) -> float:
    a, b = np.ravel(a).astype(np.float64), np.ravel(b).astype(np.float64)
    den = np.linalg.norm(a) * np.linalg.norm(b)
    return float(a @ b / den) if den > 0 else 1.0


def ssm_scale(image, li: int) -> np.ndarray:
    s = np.asarray(image[f"L{li}.ssm.scale"], np.float64)
    return s if s.ndim == 2 else s[:, None]


def default_image(seed: int = 0):
    import torch

    from encoder_export.calibration import calibration_ranges, tactile_streams
    from encoder_export.quantize import quantize_encoder
    from tacmamba import EncoderConfig, TacMambaEncoder

    torch.manual_seed(seed)
    enc = TacMambaEncoder(EncoderConfig()).eval()
    image = quantize_encoder(enc, calibration_ranges(enc, tactile_streams(6, 10000, 1, seed=1000 + seed), batch=2))
    return image, enc


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--image", help="firmware image; default: the freshly initialised default encoder (seed 0), "
                                    "quantized as encoder_export's CLI does")
    ap.add_argument("--checkpoint", help="the float checkpoint behind --image (required with --image)")
    ap.add_argument("--ticks", type=int, default=5000)
    ap.add_argument("--qdq-ticks", type=int, default=1000, help="ticks of the float-QDQ comparison (3.)")
    ap.add_argument("--out", default="reports/firmware_kernel_parity.json")
    args = ap.parse_args()

    import torch
    from tqdm import tqdm

    from encoder_export.onnx_integer import build_integer_model
    from encoder_export.onnx_qdq import build_qdq_model
    from encoder_export.parity import lsb_distribution, onnx_vs_kernel_lsb, ort_session
    from tacmamba.checkpoint import load_checkpoint
    from tactile_data import GeneratorConfig, generate_batch

    if args.image:
        if not args.checkpoint:
            print("error: --image needs --checkpoint (the float model it was quantized from)", file=sys.stderr)
            return 2
        image = read_image(args.image)
        enc, _ = load_checkpoint(args.checkpoint)
        enc.eval()
    else:
        image, enc = default_image()
    cfg = image_encoder_config(image)
    nl = cfg.n_layers
    x, _ = generate_batch(GeneratorConfig(task="button", length_ticks=max(args.ticks, 500)), 1, 21)
    force = x[0, :args.ticks].astype(np.float32)                       # (T, 1) N, as the ONNX input takes it
    xq = quantize_input(force)

    # ---- 1. float vs integer over the whole stream
    t0 = time.perf_counter()
    kern = Stream(ReferenceStep(image))
    st = enc.init_state(1)
    err_t, feats_i, feats_f = [], [], []
    with torch.no_grad():
        for t in tqdm(range(args.ticks), desc="float + integer rollouts", leave=False):
            f_f, st = enc.step(torch.from_numpy(force[t:t + 1].astype(np.float32)), st)
            f_i = kern.step(xq[t])
            feats_f.append(f_f.numpy()[0])
            feats_i.append(f_i * act_scale(image, "feat"))
            if t % 50 == 0 or t == args.ticks - 1:
                hf = np.concatenate([st.ssm[li].numpy()[0].ravel() for li in range(nl)])
                hi = np.concatenate([(kern.state.ssm[li][0] * ssm_scale(image, li)).ravel() for li in range(nl)])
                err_t.append((t, _rel(hi, hf), _cos(hi, hf)))
    hf = [st.ssm[li].numpy()[0] for li in range(nl)]
    hi = [kern.state.ssm[li][0] * ssm_scale(image, li) for li in range(nl)]
    feats_f, feats_i = np.array(feats_f), np.array(feats_i)
    float_track = {
        "ticks": args.ticks,
        "state_rel_err_last": _rel(np.concatenate([a.ravel() for a in hi]), np.concatenate([a.ravel() for a in hf])),
        "state_cosine_last": _cos(np.concatenate([a.ravel() for a in hi]), np.concatenate([a.ravel() for a in hf])),
        "state_rel_err_per_layer_last": [_rel(a, b) for a, b in zip(hi, hf)],
        "state_rel_err_max_over_ticks": max(e for _, e, _ in err_t),
        "feature_rel_err_median": float(np.median([_rel(a, b) for a, b in zip(feats_i, feats_f)])),
        "feature_cosine_min": float(min(_cos(a, b) for a, b in zip(feats_i, feats_f))),
        "state_rel_err_every_50_ticks": [[t, e] for t, e, _ in err_t],
        "wall_s": time.perf_counter() - t0,
    }

    # ---- 2. integer kernel vs step_int8.onnx (integer graph), free-running over the whole stream
    t0 = time.perf_counter()
    sess_i = ort_session(build_integer_model(image).SerializeToString())
    kern.reset()

    def fw_step(xq_t):
        """firmware_sim's kernel, returning its RAM in the ONNX model's state order."""
        f = kern.step(xq_t)
        s = kern.state
        return f, [s.revin[None]] + [a for li in range(nl) for a in (s.conv[li], s.ssm[li])]

    lsb = onnx_vs_kernel_lsb(sess_i, fw_step, force, act_scale(image, "feat"), progress=True)
    integer_onnx = {"file": "step_int8.onnx (encoder_export.onnx_integer.build_integer_model of the image)",
                    "kernel": "integer_step.ReferenceStep", **lsb,
                    "wall_s": time.perf_counter() - t0}

    # ---- 3. integer kernel vs the float-QDQ variant, teacher-forced and free-running
    sess = ort_session(build_qdq_model(image).SerializeToString())
    names = [i.name for i in sess.get_inputs()]
    n_onnx = min(args.qdq_ticks, args.ticks)
    kern.reset()
    fs = act_scale(image, "feat")
    x_scale = [act_scale(image, f"L{li}.x") for li in range(nl)]
    lsb_feat, lsb_ssm = [], []
    free_state = [s.numpy() for s in enc.init_state(1).tensors()]
    lsb_free = []
    rel_tf = []
    for t in tqdm(range(n_onnx), desc="float-QDQ variant", leave=False):
        # the integer state before this tick, in the float encoder's layout
        m, q, w, k = (int(v) for v in kern.state.revin[0])
        revin = np.array([[[m / 2.0**32, q / 2.0**30, w / 2.0**30, k / 2.0**12]]], np.float64)
        state = [revin]
        for li in range(nl):
            state += [(kern.state.conv[li].astype(np.float64) * x_scale[li]).astype(np.float32),
                      (kern.state.ssm[li].astype(np.float64) * ssm_scale(image, li)[None]).astype(np.float32)]
        xin = (xq[t:t + 1].astype(np.float64) / 4096.0).astype(np.float32)
        out = sess.run(None, dict(zip(names, [xin] + state)))
        f_i = kern.step(xq[t])
        lsb_feat.append(np.abs(np.round(out[0][0] / fs).astype(np.int64) - f_i.astype(np.int64)))
        rel_tf.append(_rel(out[0][0], f_i * fs))
        for li in range(nl):
            # outputs: feature, revin, conv_0, ssm_0, conv_1, ...
            o = np.round(out[3 + 2 * li][0] / ssm_scale(image, li)).astype(np.int64)
            lsb_ssm.append(np.abs(o - kern.state.ssm[li][0].astype(np.int64)).ravel())
        fr = sess.run(None, dict(zip(names, [xin] + free_state)))
        free_state = fr[1:]
        lsb_free.append(np.abs(np.round(fr[0][0] / fs).astype(np.int64) - f_i.astype(np.int64)))
    lf, ls, lfr = np.concatenate(lsb_feat), np.concatenate(lsb_ssm), np.concatenate(lsb_free)

    dist = lsb_distribution
    qdq = {
        "file": "step_qdq_float.onnx (encoder_export.onnx_qdq.build_qdq_model of the image)",
        "ticks": n_onnx,
        "teacher_forced": {"feature_lsb": dist(lf), "ssm_state_lsb": dist(ls),
                           "feature_rel_err_median": float(np.median(rel_tf))},
        "free_running_feature_lsb": dist(lfr),
    }
    result = {"image": args.image or "default encoder (seed 0), quantized like `python -m encoder_export`",
              "config": cfg.to_dict(), "float_tracking": float_track, "quantized_onnx": integer_onnx,
              "float_qdq_variant": qdq,
              "command": " ".join(["benchmarks/firmware_kernel_parity.py"] + sys.argv[1:])}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(json.dumps(result, indent=2) + "\n")
    tmp.replace(out)
    ft = float_track
    print(f"float tracking over {args.ticks} ticks: state rel err {ft['state_rel_err_last']:.4f} "
          f"(cosine {ft['state_cosine_last']:.5f}), max over ticks {ft['state_rel_err_max_over_ticks']:.4f}")
    io = integer_onnx
    print(f"step_int8.onnx vs integer kernel, free-running {io['ticks']} ticks: feature |diff| max "
          f"{io['feature_lsb']['max']} LSB (median {io['feature_lsb']['median']:g}), state |diff| max "
          f"{io['state_lsb']['max']} LSB (median {io['state_lsb']['median']:g}), first mismatch tick "
          f"{io['first_mismatch_tick']}")
    tf = qdq["teacher_forced"]
    print(f"float-QDQ variant, teacher-forced {n_onnx} ticks: feature |diff| max {tf['feature_lsb']['max']} LSB "
          f"(median {tf['feature_lsb']['median']:g}), SSM state max {tf['ssm_state_lsb']['max']} LSB")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
