"""Benchmark: end-to-end `fem report` time against the 120 s target, and factor-once vs re-factorising.

Writes reports/fem/benchmark.json (or --out). Run: `.venv/bin/python benchmarks/fem_report.py`.
Wall time on a shared machine depends on its load, so the load average and the process CPU time
(self + children, which includes the mesher child) are recorded beside it.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TARGET_S = 120.0


def _cpu_s() -> float:
    a = resource.getrusage(resource.RUSAGE_SELF)
    b = resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def main() -> int:
    from fem.report import run_report
    from tacbase.atomic_output import atomic_write_json

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default=str(ROOT / "reports" / "fem" / "benchmark.json"), help="JSON to write")
    args = ap.parse_args()

    load_before = os.getloadavg()
    cpu0, t0 = _cpu_s(), time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        s = run_report(None, Path(tmp) / "report", progress=True)
    wall, cpu = time.perf_counter() - t0, _cpu_s() - cpu0
    t = s["timings_s"]
    per_factor = t["study_factorisation"] / max(t["study_n_factorisations"], 1)
    per_solve = t["study_solve"] / max(t["study_n_solves"], 1)
    out = {
        "command": "python -m fem report (default geometry, default settings), via benchmarks/fem_report.py",
        "target_s": TARGET_S,
        "wall_s": wall,
        "cpu_s_self_and_children": cpu,
        "meets_target": wall <= TARGET_S,
        "load_average_before": load_before,
        "load_average_after": os.getloadavg(),
        "cpus": os.cpu_count(),
        "mesh": s["mesh"]["nodes"], "elements": s["mesh"]["elements"], "dofs": s["mesh"]["dofs"],
        "timings_s": t,
        "factorisation_s_each": per_factor,
        "solve_s_each": per_solve,
        "factor_to_solve_ratio": per_factor / per_solve if per_solve else None,
        "note": "every load case re-uses a cached factorisation; re-factorising per load would cost "
                "factor_to_solve_ratio times more per case",
    }
    atomic_write_json(args.out, out)
    print(json.dumps({k: out[k] for k in ("wall_s", "cpu_s_self_and_children", "meets_target",
                                          "factor_to_solve_ratio")}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
