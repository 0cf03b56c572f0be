"""``python -m tacmamba eval``: a trained checkpoint's per-tick count predictions (and accuracy) on a recording
or a folder of recordings.

Each recording (CSV/NPZ, validated by :func:`tactile_data.recordings.load_ticks`) is brought onto the encoder's
tick grid. With ``label_count`` in it the last line is ``accuracy=<float>``: the fraction of valid ticks whose
predicted count is right (for a folder: one line per recording, then the overall fraction over every labelled
recording's valid ticks). ``--predictions OUT.npz`` writes ``pred_count``, ``pred_phase`` (ticks,) int64,
``t_s`` (ticks,) s and ``valid`` (ticks,) bool; it may not be one of the inputs.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from tacbase.atomic_output import OutputError, atomic_write_with, refuse_output_onto_inputs
from tacbase.cli_runner import add_quiet
from tactile_data.recording_folder import recording_files
from tactile_data.recordings import NAN_POLICIES, TIMING_POLICIES, load_ticks


def add_parser(subparsers) -> None:
    e = subparsers.add_parser("eval", help="per-tick count predictions / accuracy of a trained checkpoint")
    e.add_argument("--checkpoint", required=True)
    e.add_argument("--data", required=True, help="a recording (.csv or .npz), or a folder of them")
    e.add_argument("--predictions", help="write per-tick predictions (pred_count, pred_phase) to this .npz")
    add_recording_policies(e)
    add_quiet(e)
    e.set_defaults(func=run_eval)


def add_recording_policies(parser) -> None:
    """``--nan-policy`` and ``--timing-policy``, as every command that reads recordings spells them."""
    parser.add_argument("--nan-policy", choices=NAN_POLICIES, default="reject",
                        help="reject (default) or mask non-finite force samples")
    parser.add_argument("--timing-policy", choices=TIMING_POLICIES, default="reject",
                        help="reject (default) timestamps with gaps or jitter, or mask: resample onto the tick "
                             "grid and mark the ticks inside gaps invalid")


def run_eval(args) -> int:
    from .training_checkpoint import load_training

    data = Path(args.data)
    if data.is_dir() and args.predictions:
        raise OutputError("--predictions writes one recording's predictions; for a folder use "
                          "`python -m tacmamba embed --checkpoint CK --data DIR --out OUT`")
    refuse_output_onto_inputs([args.predictions], [args.data, args.checkpoint])
    enc, head, extra = load_training(args.checkpoint)
    n_count = int(extra["n_count"])
    files = recording_files(data) if data.is_dir() else [data]
    correct = scored = 0
    for path in files:
        c, n = _eval_one(args, path, enc, head, n_count, prefix=f"[eval] {path.name}: " if data.is_dir() else "[eval] ")
        correct, scored = correct + c, scored + n
    if scored:
        print(f"accuracy={correct / scored:.6f}")
    else:
        print(f"[eval] no label_count in {'any recording' if data.is_dir() else 'the recording'}: predictions only")
    return 0


def _eval_one(args, path: Path, enc, head, n_count: int, prefix: str) -> tuple[int, int]:
    """Predict one recording; print its line; return (correct, scored) valid labelled ticks (0, 0 without labels)."""
    from .recording_inference import run_on_recording

    cfg = enc.config
    def note(msg: str) -> None:
        if not args.quiet:
            print(f"[eval] {msg}", file=sys.stderr)

    rec = load_ticks(path, cfg.sample_rate_hz, cfg.n_channels, nan_policy=args.nan_policy,
                     timing_policy=args.timing_policy, on_resample=note)
    out = run_on_recording(enc, rec.force_N, head, keep_features=False)
    pred_count, pred_phase = out.pred_count, out.pred_phase
    if args.predictions:
        p = Path(args.predictions)
        atomic_write_with(p, lambda fh: np.savez(fh, pred_count=pred_count, pred_phase=pred_phase,
                                                  t_s=rec.t_s, valid=rec.valid))
        print(f"[eval] wrote {p} ({pred_count.size} ticks)")
    line = f"{prefix}{rec.n_samples} ticks, predicted final count {int(pred_count[-1])}"
    if "label_count" not in rec.labels or not rec.valid.any():
        print(line)
        return 0, 0
    target = np.minimum(rec.labels["label_count"], n_count - 1)
    ok = rec.valid
    correct = int(np.sum(pred_count[ok] == target[ok]))
    print(f"{line}, accuracy {correct / int(ok.sum()):.4f}")
    return correct, int(ok.sum())
