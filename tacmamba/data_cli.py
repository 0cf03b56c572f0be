"""``python -m tacmamba data check FILE`` and ``data generate`` (wired into the CLI by tacmamba.cli).

``check`` validates a recording (see :mod:`tactile_data.recordings`) and prints its summary;
``generate`` writes a synthetic episode as a recording (NPZ with ``label_*`` arrays, or CSV).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from tactile_data.errors import TactileDataError
from tactile_data.recordings import from_arrays, load_recording, save_recording
from tactile_data.task_generators import TASKS, GeneratorConfig, generate_episode


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("data", help="validate recordings / generate synthetic tactile episodes")
    sub = p.add_subparsers(dest="data_cmd", required=True)
    c = sub.add_parser("check", help="validate a CSV/NPZ recording and print its summary")
    c.add_argument("file")
    c.add_argument("--nan-policy", choices=["reject", "mask"], default="reject",
                   help="reject (default) or mask non-finite force samples")
    g = sub.add_parser("generate", help="write a synthetic episode as a recording")
    g.add_argument("--task", choices=TASKS, default="button")
    g.add_argument("--ticks", type=int, default=5000, help="episode length at 100 Hz")
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--out", required=True, help=".npz or .csv")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    try:
        if args.data_cmd == "check":
            rec = load_recording(args.file, nan_policy=args.nan_policy)
            s = rec.summary()
            print(f"file: {s['file']}")
            print(f"samples: {s['samples']}  duration: {s['duration_s']:.3f} s")
            dec = "none" if s["declared_rate_hz"] is None else f"{s['declared_rate_hz']:.4g} Hz"
            print(f"rate: declared {dec}, measured {s['measured_rate_hz']:.4g} Hz")
            lo, hi = s["force_min_N"], s["force_max_N"]
            print(f"channels: {s['channels']}  force range: [{lo:.4g}, {hi:.4g}] N")
            print(f"masked samples: {s['masked_samples']}  labels: {', '.join(s['labels']) or '-'}")
            print("ok")
            return 0
        ep = generate_episode(GeneratorConfig(task=args.task, length_ticks=args.ticks),
                              np.random.default_rng(args.seed))
        save_recording(args.out, from_arrays(ep.force_N, ep.labels))
        n_ev = int(ep.labels["label_count"][-1])
        print(f"wrote {args.out}: task={args.task} ticks={args.ticks} events={n_ev}")
        return 0
    except (TactileDataError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
