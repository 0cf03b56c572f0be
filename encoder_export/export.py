"""The export pipeline behind `python -m encoder_export`: checkpoint -> calibration -> image, ONNX, report.

The output directory is written whole or not at all (tacbase.atomic_output.staged_output_dir): an
interrupted export leaves the earlier directory as it was, never a mix of new and old files, and a
directory that holds anything no export wrote is refused.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from integer_step import IntegerStep
from integer_step.image_format import FORMAT_VERSION, image_crc32, write_image
from tacbase.atomic_output import atomic_write_json, atomic_write_text, staged_output_dir
from tacmamba.checkpoint import CheckpointError, load_checkpoint
from tacmamba.config import EncoderConfig
from tacmamba.encoder import TacMambaEncoder
from tacmamba.model_cost import step_cost

from .c_header import write_c_header
from .calibration import calibration_ranges, tactile_streams, trained_presses
from .errors import ExportError
from .firmware_profile import FirmwareProfile, check_config, state_bytes
from .onnx_fp32 import export_fp32, op_types
from .onnx_integer import export_integer
from .onnx_qdq import export_qdq
from .parity import fp32_parity, int8_parity, integer_parity, integer_step_fn, onnx_vs_kernel_lsb, ort_session
from .quantize import quantize_encoder
from .readout_eval import accuracy_drop
from .run_limits import MAX_CALIB_STREAMS, MAX_EVAL_EPISODES, MAX_TICKS, MIN_STREAM_TICKS
from .state_width import choose_state_bits


def load_encoder(checkpoint, config: EncoderConfig | None, seed: int) -> tuple[TacMambaEncoder, dict, str]:
    """(encoder in eval mode, checkpoint extra, source description). Without a checkpoint: a fresh encoder of
    `config` (default EncoderConfig) with torch seed `seed`. A config given with a checkpoint must match it."""
    if checkpoint is not None:
        try:
            enc, extra = load_checkpoint(checkpoint, expected_config=config)
        except CheckpointError as exc:
            raise ExportError(str(exc)) from exc
        return enc.eval(), extra, f"checkpoint {checkpoint}"
    torch.manual_seed(seed)
    cfg = config or EncoderConfig()
    return TacMambaEncoder(cfg).eval(), {}, f"freshly initialised encoder (torch seed {seed})"


COMMAND = "encoder_export"
FP32_MAX_REL_STATE_ERR = 1e-5   # target of the fp32 ONNX vs torch check (reported as fp32_within_target)
# The pass/fail bound of the same check: float32 rounding between onnxruntime and torch over a 5000-tick rollout
# reaches ~1e-5 (1.3e-5 measured on a trained checkpoint), while a wrong export differs by orders of magnitude.
FP32_FAIL_REL_STATE_ERR = 1e-4


def check_run_sizes(ticks: int, calib_streams: int, calib_ticks: int, eval_episodes: int, eval_ticks: int) -> None:
    """Raise ExportError naming the argument if a run size is outside its documented limit (before any work)."""
    checks = (("ticks", ticks, 1, MAX_TICKS), ("calib_streams", calib_streams, 1, MAX_CALIB_STREAMS),
              ("calib_ticks", calib_ticks, MIN_STREAM_TICKS, MAX_TICKS),
              ("eval_episodes", eval_episodes, 1, MAX_EVAL_EPISODES),
              ("eval_ticks", eval_ticks, MIN_STREAM_TICKS, MAX_TICKS))
    for name, v, lo, hi in checks:
        if not (isinstance(v, int) and lo <= v <= hi):
            raise ExportError(f"{name} = {v!r} is outside [{lo}, {hi}] (encoder_export.run_limits)")


def verification(report: dict) -> dict:
    """The export's checks: the integer ONNX graph bit-exact with the integer kernel, and the fp32 ONNX within
    FP32_FAIL_REL_STATE_ERR of the torch step (fp32_within_target: within the 1e-5 target, informational). `ok`
    False (either check failed) makes the CLI exit 1."""
    lsb = report["onnx"]["int8"]["vs_integer_kernel_lsb"]
    exact = lsb["feature_lsb"]["max"] == 0 and lsb["state_lsb"]["max"] == 0
    err = report["onnx"]["fp32"]["max_rel_state_err_5000"]
    fp32_ok = err <= FP32_FAIL_REL_STATE_ERR
    return {"integer_onnx_bit_exact": bool(exact), "fp32_parity": bool(fp32_ok),
            "fp32_within_target": bool(err <= FP32_MAX_REL_STATE_ERR), "ok": bool(exact and fp32_ok)}


def run_export(out_dir, checkpoint=None, config: EncoderConfig | None = None, ticks: int = 5000,
               calib_streams: int = 6, calib_ticks: int = 10000, seed: int = 0, eval_episodes: int = 4,
               eval_ticks: int = 5000, ssm_state_bits: int | str = "auto",
               profile: FirmwareProfile | None = None, progress: bool = True, log=print, overwrite: bool = False,
               inputs=()) -> dict:
    """Write step_fp32.onnx, step_int8.onnx (the integer graph, bit-exact with the firmware kernel),
    step_qdq_float.onnx (float QDQ variant for converters), tacmamba.fwimg, tacmamba_weights.h,
    export_report.json (+ .md, state_error.png) to out_dir, staged and moved into place whole.

    out_dir must be new, empty, or an earlier export (then `overwrite` is needed); it must not be, or
    contain, the checkpoint or any of `inputs`. ticks: parity rollout length in 100 Hz ticks. ssm_state_bits:
    16, 32 or "auto" (state_width.choose_state_bits: int32 when the int16 state drifts on a calibration stream)."""
    check_run_sizes(ticks, calib_streams, calib_ticks, eval_episodes, eval_ticks)
    with staged_output_dir(out_dir, COMMAND, overwrite=overwrite, inputs=[checkpoint, *inputs]) as stage:
        return _export_into(Path(stage), checkpoint, config, ticks, calib_streams, calib_ticks, seed, eval_episodes,
                            eval_ticks, ssm_state_bits, profile, progress, log)


def _export_into(out: Path, checkpoint, config, ticks, calib_streams, calib_ticks, seed, eval_episodes, eval_ticks,
                 ssm_state_bits, profile, progress, log) -> dict:
    t0 = time.time()
    encoder, extra, source = load_encoder(checkpoint, config, seed)
    cfg = encoder.config
    check_config(cfg, profile)                    # before any work: a config the firmware cannot hold

    log(f"[1/6] calibrating on {calib_streams} generated tactile streams x {calib_ticks} ticks ({source})")
    # activations are calibrated on the press process the checkpoint was trained on: ranges from another one
    # saturate or waste bits where the trained readout looks (a diverse-trained checkpoint calibrated on narrow
    # presses lost 0.91 accuracy points, 0.19 on its own process; 32 test episodes)
    presses = trained_presses(extra)
    cal = tactile_streams(calib_streams, calib_ticks, cfg.n_channels, seed=1000 + seed, button_presses=presses)
    ranges = calibration_ranges(encoder, cal, batch=2)
    cal_info = {"source": "tactile_data task generators (button, fries, cloth)", "streams": calib_streams,
                "ticks": calib_ticks, "seed": 1000 + seed, "button_presses": presses}

    def quantize(bits: int):
        return quantize_encoder(encoder, ranges, profile=profile, calibration_info=cal_info, ssm_state_bits=bits)

    ssm_state_bits, width_choice = choose_state_bits(encoder, ranges, ssm_state_bits, cal[0], quantize)
    log(f"      SSM state: int{ssm_state_bits} ({width_choice['reason']})")
    image = quantize(ssm_state_bits)

    log("[2/6] writing firmware image and C header")
    img_path, hdr_path = out / "tacmamba.fwimg", out / "tacmamba_weights.h"
    blob = write_image(img_path, image)
    write_c_header(hdr_path, image, blob)

    log("[3/6] exporting fp32 ONNX (torch.onnx.export), the integer int16x8 ONNX and the float-QDQ variant")
    fp32_path, int8_path, qdq_path = out / "step_fp32.onnx", out / "step_int8.onnx", out / "step_qdq_float.onnx"
    m32 = export_fp32(encoder, fp32_path)
    m8 = export_integer(image, int8_path)
    mq = export_qdq(image, qdq_path)

    test = tactile_streams(1, ticks, cfg.n_channels, seed=5000 + seed, button_presses=presses)[0]
    log(f"[4/6] fp32 parity: onnxruntime vs torch step over {ticks} ticks")
    p32, float_roll = fp32_parity(ort_session(fp32_path), encoder, test, progress)
    log(f"      max relative state error {p32['max_rel_state_err']:.3g}")
    log(f"[5/6] int8 parity: integer ONNX, float-QDQ ONNX and integer kernel vs float; ONNX vs kernel in LSB "
        f"({ticks} ticks)")
    kernel = IntegerStep(image)
    sess8 = ort_session(int8_path)
    p8, f_int8 = int8_parity(sess8, encoder, test, float_roll, progress, kernel=kernel)
    pq, _ = int8_parity(ort_session(qdq_path), encoder, test, float_roll, progress)
    pint = integer_parity(kernel, encoder, test, float_roll, f_int8, progress)
    lsb = onnx_vs_kernel_lsb(sess8, integer_step_fn(kernel), test, kernel.feat_scale, progress)
    log(f"      int8 ONNX: state rel err {p8['state_rel_err']:.4f}, cosine {p8['state_cosine']:.6f}; "
        f"integer kernel: {pint['state_rel_err']:.4f}; ONNX vs kernel max |diff| feature "
        f"{lsb['feature_lsb']['max']} LSB, state {lsb['state_lsb']['max']} LSB; float-QDQ variant "
        f"{pq['state_rel_err']:.4f}")

    acc = None
    if checkpoint is not None:
        log(f"[6/6] readout accuracy, float vs int8 ONNX ({eval_episodes} test episodes)")
        acc = accuracy_drop(encoder, sess8, kernel, extra, n_test=eval_episodes, seed=seed,
                            length=eval_ticks, progress=progress)
        log(f"      accuracy float {acc['accuracy_float']:.4f}, int8 {acc['accuracy_int8_onnx']:.4f}, "
            f"drop {acc['accuracy_drop_points']:.2f} points")
    else:
        log("[6/6] no checkpoint: accuracy drop not evaluated (null)")

    cost = step_cost(cfg)
    weight_bytes = int(sum(np.asarray(v).nbytes for k, v in image.sections.items() if k.endswith(".w")))
    report = {
        "config": cfg.to_dict(),
        "source": source,
        "onnx": {
            "fp32": {"file": fp32_path.name, "bytes": fp32_path.stat().st_size, "ops": op_types(m32),
                     "max_rel_state_err_5000": p32["max_rel_state_err"], "details": p32,
                     "inputs": [i.name for i in m32.graph.input], "outputs": [o.name for o in m32.graph.output]},
            "int8": {"file": int8_path.name, "bytes": int8_path.stat().st_size, "ops": op_types(m8),
                     "state_rel_err_5000": p8["state_rel_err"], "state_cosine_5000": p8["state_cosine"],
                     "details": p8, "ssm_state_bits": ssm_state_bits, "ssm_state_bits_choice": width_choice,
                     "scheme": "int8 per-output-channel weights, int16 activations, integer arithmetic of "
                               "QUANTIZATION.md (own graph, onnx_integer.py); Q/DQ at the boundaries",
                     "vs_integer_kernel_lsb": lsb,
                     "inputs": [i.name for i in m8.graph.input], "outputs": [o.name for o in m8.graph.output]},
            "qdq_float": {"file": qdq_path.name, "bytes": qdq_path.stat().st_size, "ops": op_types(mq),
                          "state_rel_err_5000": pq["state_rel_err"], "state_cosine_5000": pq["state_cosine"],
                          "details": pq,
                          "scheme": "float QDQ variant (QuantizeLinear/DequantizeLinear around float ops, float "
                                    "states) for converters that pattern-match QDQ; not bit-exact with the "
                                    "firmware (onnx_qdq.py)"},
        },
        "integer_kernel": pint,
        "firmware_image": {"file": img_path.name, "bytes": len(blob), "crc32": f"{image_crc32(blob):08x}",
                           "format_version": FORMAT_VERSION, "sections": len(image.sections),
                           "c_header": hdr_path.name},
        "macs_per_tick": cost.macs,
        "state_bytes_int16": cost.state_bytes_int16,
        "firmware_state_bytes": state_bytes(cfg, ssm_state_bits),
        "weight_bytes_int8": weight_bytes,
        "accuracy_drop_points": None if acc is None else acc["accuracy_drop_points"],
        "accuracy": acc,
        "targets": {"fp32_max_rel_state_err": 1e-5, "int8_state_rel_err": 0.02, "accuracy_drop_points": 1.0},
        "calibration": cal_info,
        "ticks": ticks,
        "seconds": round(time.time() - t0, 1),
    }
    traj = {"step_int8.onnx (integer graph)": p8.pop("_trajectory"),
            "integer kernel (firmware reference)": pint.pop("_trajectory"),
            "step_qdq_float.onnx (float QDQ variant)": pq.pop("_trajectory")}
    plot_state_error(out / "state_error.png", traj, cfg)
    report["plot"] = "state_error.png"
    report["verification"] = verification(report)
    atomic_write_json(out / "export_report.json", report)
    atomic_write_text(out / "export_report.md", report_markdown(report))
    return report


def plot_state_error(path: Path, traj: dict, cfg: EncoderConfig) -> None:
    """Relative SSM-state error of the quantized rollouts vs the float step, per tick."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.2), dpi=120)
    # the first two curves are identical (bit-exact); wide translucent + dashed keeps both visible
    styles = [{"lw": 3, "alpha": 0.45}, {"lw": 1, "ls": "--"}, {"lw": 0.8, "alpha": 0.8}]
    for (name, tr), st in zip(traj.items(), styles + [{"lw": 1}] * len(traj)):
        ax.plot(np.arange(1, len(tr) + 1), 100 * np.asarray(tr), label=name, **st)
    ax.axhline(2.0, color="r", ls="--", lw=0.8, label="target 2 %")
    ax.set_xlabel(f"tick ({cfg.sample_rate_hz:g} Hz)")
    ax.set_ylabel("SSM state rel. error [%]")
    ax.set_title(f"quantized vs float step (d_model={cfg.d_model}, n_layers={cfg.n_layers}, d_state={cfg.d_state})",
                 fontsize=9)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def report_markdown(r: dict) -> str:
    """The export report as markdown: the parity table, the ONNX-vs-kernel LSB line, sizes, accuracy."""
    fp, i8, ik = r["onnx"]["fp32"], r["onnx"]["int8"], r["integer_kernel"]
    acc = r["accuracy"]
    rows = [
        f"| model | file | bytes | state rel. err (tick {r['ticks']}) | state cosine | max over ticks |",
        "|---|---|---|---|---|---|",
        f"| fp32 ONNX vs torch step | {fp['file']} | {fp['bytes']} | max {fp['max_rel_state_err_5000']:.2e} | - | "
        f"{fp['max_rel_state_err_5000']:.2e} |",
        f"| int8/int16 integer ONNX vs float | {i8['file']} | {i8['bytes']} | {i8['state_rel_err_5000']:.4f} | "
        f"{i8['state_cosine_5000']:.6f} | {i8['details']['state_rel_err_max_over_ticks']:.4f} |",
        f"| integer kernel (numpy) vs float | {r['firmware_image']['file']} | {r['firmware_image']['bytes']} | "
        f"{ik['state_rel_err']:.4f} | {ik['state_cosine']:.6f} | {ik['state_rel_err_max_over_ticks']:.4f} |",
    ]
    qf = r["onnx"].get("qdq_float")
    if qf:
        rows.append(f"| float-QDQ variant vs float | {qf['file']} | {qf['bytes']} | {qf['state_rel_err_5000']:.4f} | "
                    f"{qf['state_cosine_5000']:.6f} | {qf['details']['state_rel_err_max_over_ticks']:.4f} |")
    lsb = i8["vs_integer_kernel_lsb"]
    lines = [f"# Export report ({r['source']})", "", *rows, "",
             f"{i8['file']} vs the integer kernel over {lsb['ticks']} free-running ticks: feature |diff| max "
             f"{lsb['feature_lsb']['max']} LSB (median {lsb['feature_lsb']['median']:g}), state |diff| max "
             f"{lsb['state_lsb']['max']} LSB.", "",
             f"MACs/tick {r['macs_per_tick']}, state {r['state_bytes_int16']} B (int16; firmware RAM incl. int64 "
             f"RevIN {r['firmware_state_bytes']} B), int8 weights {r['weight_bytes_int8']} B, image CRC-32 "
             f"{r['firmware_image']['crc32']}.", ""]
    if acc:
        lines.append(f"Accuracy ({acc['task']}, {acc['readout']}): float {acc['accuracy_float']:.4f}, int8 ONNX "
                     f"{acc['accuracy_int8_onnx']:.4f}, integer kernel {acc['accuracy_integer_kernel']:.4f}; drop "
                     f"{acc['accuracy_drop_points']:.2f} points.")
    else:
        lines.append("Accuracy drop: not evaluated (no checkpoint given).")
    return "\n".join(lines) + "\n"
