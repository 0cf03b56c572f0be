"""``python -m tacmamba eval``: a trained checkpoint's per-tick count predictions (and accuracy) on a recording.

The recording (CSV/NPZ, validated by :func:`tactile_data.recordings.load_ticks`) is brought onto the encoder's
tick grid. With ``label_count`` in it the last line is ``accuracy=<float>``: the fraction of valid ticks whose
predicted count is right. ``--predictions OUT.npz`` writes ``pred_count``, ``pred_phase`` (ticks,) int64,
``t_s`` (ticks,) s and ``valid`` (ticks,) bool; it may not be one of the inputs.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from tacbase.atomic_output import atomic_write_with, refuse_output_onto_inputs
from tactile_data.recordings import NAN_POLICIES, TIMING_POLICIES, load_ticks


def add_parser(subparsers) -> None:
    e = subparsers.add_parser("eval", help="per-tick count predictions / accuracy of a trained checkpoint")
    e.add_argument("--checkpoint", required=True)
    e.add_argument("--data", required=True, help="recording (.csv or .npz)")
    e.add_argument("--predictions", help="write per-tick predictions (pred_count, pred_phase) to this .npz")
    add_recording_policies(e)
    e.set_defaults(func=run_eval)


def add_recording_policies(parser) -> None:
    """``--nan-policy`` and ``--timing-policy``, as every command that reads recordings spells them."""
    parser.add_argument("--nan-policy", choices=NAN_POLICIES, default="reject",
                        help="reject (default) or mask non-finite force samples")
    parser.add_argument("--timing-policy", choices=TIMING_POLICIES, default="reject",
                        help="reject (default) timestamps with gaps or jitter, or mask: resample onto the tick "
                             "grid and mark the ticks inside gaps invalid")


def run_eval(args) -> int:
    from .recording_inference import run_on_recording
    from .training_checkpoint import load_training

    refuse_output_onto_inputs([args.predictions], [args.data, args.checkpoint])
    enc, head, extra = load_training(args.checkpoint)
    rec = load_ticks(args.data, enc.config.sample_rate_hz, enc.config.n_channels, nan_policy=args.nan_policy,
                     timing_policy=args.timing_policy,
                     on_resample=lambda msg: print(f"[eval] {msg}", file=sys.stderr))
    out = run_on_recording(enc, rec.force_N, head, keep_features=False)
    pred_count, pred_phase = out.pred_count, out.pred_phase
    if args.predictions:
        p = Path(args.predictions)
        atomic_write_with(p, lambda fh: np.savez(fh, pred_count=pred_count, pred_phase=pred_phase,
                                                  t_s=rec.t_s, valid=rec.valid))
        print(f"[eval] wrote {p} ({pred_count.size} ticks)")
    print(f"[eval] {rec.n_samples} ticks, predicted final count {int(pred_count[-1])}")
    if "label_count" in rec.labels:
        target = np.minimum(rec.labels["label_count"], int(extra["n_count"]) - 1)
        ok = rec.valid
        acc = float(np.mean(pred_count[ok] == target[ok]))
        print(f"accuracy={acc:.6f}")
    else:
        print("[eval] no label_count in the recording: predictions only")
    return 0
