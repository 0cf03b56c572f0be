"""`python -m encoder_export`: export a checkpoint (or a fresh encoder) to ONNX, a firmware image and a C header,
with a parity report; or `--verify-image F` to check a firmware image.

Exit codes (tacbase.cli_runner): 0 ok; 1 a check failed (the integer ONNX graph not bit-exact with the integer
kernel, the fp32 ONNX more than 1e-4 off the torch step, or `--verify-image` rejected the image); 2 usage;
3 bad input (the checkpoint, the config, an --out that is not an earlier export); 130 interrupted (earlier
outputs intact).
"""

from __future__ import annotations

import argparse
import sys

from integer_step import ImageFormatError, read_image
from integer_step.image_format import FORMAT_VERSION, image_crc32
from tacbase.cli_runner import add_quiet, bounded_int, run

from .run_limits import MAX_CALIB_STREAMS, MAX_EVAL_EPISODES, MAX_TICKS, MIN_STREAM_TICKS


def build_parser() -> argparse.ArgumentParser:
    """The parser of `python -m encoder_export` (one command; --verify-image switches to verification)."""
    ap = argparse.ArgumentParser(prog="python -m encoder_export",
                                 description="Export the TacMamba step: fp32 ONNX, int16x8 integer ONNX (+ float-QDQ "
                                             "variant), firmware image, C header and a parity report.")
    ap.add_argument("--checkpoint", help="encoder checkpoint (tacmamba.checkpoint); default: a fresh encoder")
    ap.add_argument("--config", help="EncoderConfig JSON (without --checkpoint: the fresh encoder's config; with "
                                     "it: the expected config, a mismatch is an error)")
    ap.add_argument("--out", metavar="DIR", help="output directory (required unless --verify-image); written whole "
                                                 "or not at all")
    ap.add_argument("--overwrite", action="store_true", help="replace an earlier export in --out")
    ap.add_argument("--verify-image", metavar="FWIMG", help="only verify a firmware image and print its summary "
                                                           "(exit 1 if it is invalid)")
    ap.add_argument("--ticks", type=bounded_int(1, MAX_TICKS, "--ticks"), default=5000,
                    help="parity rollout length in 100 Hz ticks (default 5000)")
    ap.add_argument("--calib-streams", type=bounded_int(1, MAX_CALIB_STREAMS, "--calib-streams"), default=6)
    ap.add_argument("--calib-ticks", type=bounded_int(MIN_STREAM_TICKS, MAX_TICKS, "--calib-ticks"), default=10000,
                    help="calibration stream length in ticks; >= the deployed history so slow SSM modes are covered")
    ap.add_argument("--eval-episodes", type=bounded_int(1, MAX_EVAL_EPISODES, "--eval-episodes"), default=4,
                    help="test episodes of the accuracy check")
    ap.add_argument("--eval-ticks", type=bounded_int(MIN_STREAM_TICKS, MAX_TICKS, "--eval-ticks"), default=5000,
                    help="history length of the accuracy check in ticks")
    ap.add_argument("--ssm-state-bits", type=_state_bits, default="auto", metavar="{auto,16,32}",
                    help="SSM state width: auto (default: int32 when the int16 state drifts by more than 1 %% on a "
                         "calibration stream; export_report.json says which and why), 16, or 32 "
                         "(integer_step/QUANTIZATION.md 5.5)")
    ap.add_argument("--seed", type=int, default=0)
    add_quiet(ap)
    ap.set_defaults(func=cmd)
    return ap


def _state_bits(text: str):
    if text == "auto":
        return "auto"
    if text in ("16", "32"):
        return int(text)
    raise argparse.ArgumentTypeError(f"--ssm-state-bits: {text!r} is not one of auto, 16, 32")


def main(argv=None) -> int:
    """Run the CLI on `argv` and return its exit code (module docstring)."""
    return run(build_parser, argv)


def cmd(args) -> int:
    if args.verify_image:
        return verify_image(args.verify_image)
    if not args.out:
        print("error: --out DIR is required (or use --verify-image FWIMG)", file=sys.stderr)
        return 2
    return export(args)


def export(args) -> int:
    """Run the export; 0 when every check passed, 1 when one failed (the outputs are written either way)."""
    from tacmamba.config import EncoderConfig

    from .export import run_export

    cfg = EncoderConfig.load(args.config) if args.config else None
    log = (lambda *a, **k: None) if args.quiet else (lambda *a, **k: print(*a, **k, file=sys.stderr))
    rep = run_export(args.out, checkpoint=args.checkpoint, config=cfg, ticks=args.ticks,
                     calib_streams=args.calib_streams, calib_ticks=args.calib_ticks, seed=args.seed,
                     eval_episodes=args.eval_episodes, eval_ticks=args.eval_ticks,
                     ssm_state_bits=args.ssm_state_bits, progress=not args.quiet, log=log,
                     overwrite=args.overwrite, inputs=[args.config])
    fp, i8 = rep["onnx"]["fp32"], rep["onnx"]["int8"]
    print(f"wrote {args.out}: step_fp32.onnx ({fp['bytes']} B, max rel state err {fp['max_rel_state_err_5000']:.2e}), "
          f"step_int8.onnx ({i8['bytes']} B, state rel err {i8['state_rel_err_5000']:.4f}, cosine "
          f"{i8['state_cosine_5000']:.6f}), tacmamba.fwimg ({rep['firmware_image']['bytes']} B, crc32 "
          f"{rep['firmware_image']['crc32']}), tacmamba_weights.h, export_report.json")
    ver = rep["verification"]
    if not ver["ok"]:
        failed = [k for k in ("integer_onnx_bit_exact", "fp32_parity") if not ver[k]]
        print(f"check failed: {', '.join(failed)} (see export_report.json)", file=sys.stderr)
        return 1
    return 0


def verify_image(path) -> int:
    """Read and validate a firmware image (the same reader every command uses); 0 valid, 1 invalid, and an
    unreadable file is bad input (OSError: exit 3)."""
    with open(path, "rb"):
        pass
    try:
        img = read_image(path)
    except ImageFormatError as exc:
        print(f"FAILED: {' '.join(str(exc).split())}", file=sys.stderr)
        return 1
    with open(path, "rb") as fh:
        crc = image_crc32(fh.read(16))
    n_bytes = sum(int(v.nbytes) for v in img.sections.values())
    print(f"{path}: TacMamba firmware image v{FORMAT_VERSION}, CRC-32 {crc:08x} ok, {len(img.sections)} sections, "
          f"{n_bytes} data bytes, header config consistent with every section")
    print("config: " + ", ".join(f"{k}={v}" for k, v in img.config.items()))
    return 0
