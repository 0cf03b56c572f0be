"""`python -m encoder_export [--checkpoint C] [--config cfg.json] --out DIR` (see export.run_export), and
`python -m encoder_export --verify-image F` (check magic, version, CRC-32 of a firmware image; print its summary)."""

from __future__ import annotations

import argparse
import sys

from tacmamba.config import ConfigError, EncoderConfig

from .errors import ExportError


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m encoder_export",
                                 description="Export the TacMamba step: fp32 ONNX, int16x8 integer ONNX (+ float-QDQ "
                                             "variant), firmware image, C header and a parity report.")
    ap.add_argument("--checkpoint", help="encoder checkpoint (tacmamba.checkpoint); default: a fresh encoder")
    ap.add_argument("--config", help="EncoderConfig JSON (without --checkpoint: the fresh encoder's config; with "
                                     "it: the expected config, a mismatch is an error)")
    ap.add_argument("--out", help="output directory (required unless --verify-image)")
    ap.add_argument("--verify-image", metavar="FWIMG", help="only verify a firmware image and print its summary")
    ap.add_argument("--ticks", type=int, default=5000, help="parity rollout length (default 5000)")
    ap.add_argument("--calib-streams", type=int, default=6)
    ap.add_argument("--calib-ticks", type=int, default=10000,
                    help="calibration stream length; >= the deployed history so slow SSM modes are covered")
    ap.add_argument("--eval-episodes", type=int, default=4, help="test episodes of the accuracy check")
    ap.add_argument("--eval-ticks", type=int, default=5000, help="history length of the accuracy check")
    ap.add_argument("--ssm-state-bits", type=int, choices=(16, 32), default=16,
                    help="SSM state width: 16 (default, the issue's scheme) or 32 (QUANTIZATION.md 5.5)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    if args.verify_image:
        return verify_image(args.verify_image)
    if not args.out:
        ap.error("--out DIR is required (or use --verify-image FWIMG)")
    try:
        from .export import run_export

        cfg = EncoderConfig.load(args.config) if args.config else None
        log = (lambda *a, **k: None) if args.quiet else (lambda *a, **k: print(*a, **k, file=sys.stderr))
        rep = run_export(args.out, checkpoint=args.checkpoint, config=cfg, ticks=args.ticks,
                         calib_streams=args.calib_streams, calib_ticks=args.calib_ticks, seed=args.seed,
                         eval_episodes=args.eval_episodes, eval_ticks=args.eval_ticks,
                         ssm_state_bits=args.ssm_state_bits,
                         progress=not args.quiet, log=log)
    except (ExportError, ConfigError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    fp, i8 = rep["onnx"]["fp32"], rep["onnx"]["int8"]
    print(f"wrote {args.out}: step_fp32.onnx ({fp['bytes']} B, max rel state err {fp['max_rel_state_err_5000']:.2e}), "
          f"step_int8.onnx ({i8['bytes']} B, state rel err {i8['state_rel_err_5000']:.4f}, cosine "
          f"{i8['state_cosine_5000']:.6f}), tacmamba.fwimg ({rep['firmware_image']['bytes']} B, crc32 "
          f"{rep['firmware_image']['crc32']}), tacmamba_weights.h, export_report.json")
    return 0


def verify_image(path) -> int:
    from .firmware_image import image_crc32, read_image

    try:
        img = read_image(path)
    except ExportError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    with open(path, "rb") as fh:
        crc = image_crc32(fh.read(16))
    n_bytes = sum(int(v.nbytes) for v in img.sections.values())
    print(f"{path}: TacMamba firmware image v1, CRC-32 {crc:08x} ok, {len(img.sections)} sections, "
          f"{n_bytes} data bytes")
    print("config: " + ", ".join(f"{k}={v}" for k, v in img.config.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
