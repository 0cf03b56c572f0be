"""1e5 seeded fuzz cases against the tacwire decoder -> reports/wire_fuzz.json.

Usage: python benchmarks/wire_fuzz.py [--cases 100000] [--seed 0] [--out reports/wire_fuzz.json]
Each case: a clean stream of 4 random frames, one corruption (random bytes, truncation, bit flips,
insertions/deletions, spliced noise), random fragmentation into feed() calls. Fails (exit 1) if the
decoder ever raised or yielded a frame that was not byte-identical to a sent one.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tacbase.atomic_output import atomic_write_json  # noqa: E402
from tacbase.progress import progress  # noqa: E402
from tacwire.fuzz import CORRUPTIONS, run_case  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=100_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("reports/wire_fuzz.json"))
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    args = ap.parse_args()
    if args.cases <= 0:
        print(f"error: --cases must be > 0, got {args.cases}", file=sys.stderr)
        return 2
    rng = np.random.default_rng(args.seed)
    per_kind = {k: {"cases": 0, "frames_sent": 0, "frames_yielded": 0, "bad_frames_yielded": 0,
                    "exceptions": 0} for k in CORRUPTIONS}
    t0 = time.perf_counter()
    for i in progress(range(args.cases), desc="wire fuzz", unit="case", quiet=args.quiet, mininterval=1.0):
        kind = CORRUPTIONS[i % len(CORRUPTIONS)]
        row = per_kind[kind]
        row["cases"] += 1
        try:
            out = run_case(rng, kind)
        except Exception as err:  # the invariant under test: the decoder must never raise
            row["exceptions"] += 1
            print(f"case {i} ({kind}) raised {type(err).__name__}: {err}", file=sys.stderr)
            continue
        row["frames_sent"] += out.frames_sent
        row["frames_yielded"] += out.frames_yielded
        row["bad_frames_yielded"] += out.bad_frames_yielded
    wall = time.perf_counter() - t0
    failures = sum(r["exceptions"] + r["bad_frames_yielded"] for r in per_kind.values())
    report = {
        "cases": args.cases,
        "seed": args.seed,
        "wall_s": round(wall, 2),
        "cases_per_s": round(args.cases / wall, 1),
        "passed": failures == 0,
        "per_corruption": per_kind,
        "command": f"python benchmarks/wire_fuzz.py --cases {args.cases} --seed {args.seed}",
    }
    atomic_write_json(args.out, report)
    print(json.dumps({k: report[k] for k in ("cases", "wall_s", "passed")}))
    return 0 if failures == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
