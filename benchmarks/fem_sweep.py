"""Benchmark of the design sweep: seconds per point on one core, the sweep mesh against the report mesh, and
points per minute with 1 and 2 local workers and on a Dask LocalCluster.

Writes reports/fem_sweep/benchmark.json (or --out). Run: ``.venv/bin/python benchmarks/fem_sweep.py``.
fTetWild is not bit-reproducible, so each mesh is made `--repeats` times and the gains are given as mean and
spread; the report mesh's own run-to-run spread is the yardstick for the sweep mesh's error. Wall times on a
shared machine depend on its load, recorded beside them.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _default_point(edge_mm: float, sensor_mm: float) -> dict:
    return {"fem.material": "tpu_95a", "fem.edge_length_mm": edge_mm, "fem.sensor_edge_length_mm": sensor_mm}


def _gains(settings: dict, point: dict, repeats: int) -> dict:
    from fem.sweep.point import evaluate_task

    rows = []
    for i in range(repeats):
        rows += evaluate_task({"points": [[f"r{i}", point]], "settings": settings, "verify": False})["rows"]
    out = {"seconds_per_point": [r["seconds"] for r in rows], "mesh_tets": [r["mesh_tets"] for r in rows]}
    for key in ("gain_fingertip_kpa_per_n", "gain_fingerpad_kpa_per_n"):
        v = [r[key] for r in rows]
        out[key] = {"mean": statistics.fmean(v), "min": min(v), "max": max(v), "values": v}
    out["seconds_per_point_median"] = statistics.median(out["seconds_per_point"])
    return out


def _scaling(n_points: int, workers: int, dask: str | None) -> dict:
    from fem.sweep.run import run_sweep

    grid_text = ("[cad.body]\npad_thickness_mm = [" + ", ".join(f"{5.0 + 0.25 * i:g}" for i in range(n_points))
                 + "]\n[fem]\nmaterial = [\"tpu_95a\"]\n")
    with tempfile.TemporaryDirectory() as tmp:
        grid = Path(tmp) / "grid.toml"
        grid.write_text(grid_text)
        t0 = time.perf_counter()
        r = run_sweep(grid, Path(tmp) / "out", workers=workers, dask=dask, quiet=True)
        wall = time.perf_counter() - t0
    ok = sum(x["status"] == "ok" for x in r["rows"])
    return {"points": len(r["rows"]), "ok": ok, "workers": workers, "engine": dask or "process pool",
            "wall_s": wall, "points_per_minute": 60.0 * len(r["rows"]) / wall}


def main() -> int:
    from fem.sweep.run import SETTINGS
    from tacbase.atomic_output import atomic_write_json

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default=str(ROOT / "reports" / "fem_sweep" / "benchmark.json"))
    ap.add_argument("--repeats", type=int, default=3, help="meshes per setting (fTetWild scatter)")
    ap.add_argument("--scaling-points", type=int, default=6, help="points of the scaling grid")
    ap.add_argument("--no-dask", action="store_true", help="skip the Dask LocalCluster run")
    args = ap.parse_args()
    load0 = os.getloadavg()
    sweep = _gains(SETTINGS, _default_point(3.0, 1.0), args.repeats)
    report = _gains({**SETTINGS, "envelope_rel": 1e-3}, _default_point(1.5, 0.5), args.repeats)
    err = {k: abs(sweep[k]["mean"] - report[k]["mean"]) / report[k]["mean"]
           for k in ("gain_fingertip_kpa_per_n", "gain_fingerpad_kpa_per_n")}
    spread = {k: (report[k]["max"] - report[k]["min"]) / report[k]["mean"]
              for k in ("gain_fingertip_kpa_per_n", "gain_fingerpad_kpa_per_n")}
    scaling = [_scaling(args.scaling_points, 1, None), _scaling(args.scaling_points, 2, None)]
    if not args.no_dask:
        scaling.append(_scaling(args.scaling_points, 2, "local"))
    out = {
        "command": "benchmarks/fem_sweep.py",
        "default_design": "FingertipDesign() with tpu_95a, unilateral contact, 11 loads 0-10 N",
        "sweep_mesh": {"edge_length_mm": 3.0, "sensor_edge_length_mm": 1.0, "envelope_rel": SETTINGS["envelope_rel"],
                       **sweep},
        "report_mesh": {"edge_length_mm": 1.5, "sensor_edge_length_mm": 0.5, "envelope_rel": 1e-3, **report},
        "gain_rel_error_sweep_vs_report_mesh": err,
        "report_mesh_run_to_run_spread": spread,
        "meets_3_percent": all(v <= 0.03 for v in err.values()),
        "scaling": scaling,
        "load_average_before": load0, "load_average_after": os.getloadavg(), "cpus": os.cpu_count(),
        "note": "seconds per point = CAD build + mesh (one child process, single-threaded) + both load cases, "
                "in one process, i.e. one core's work; wall times on a shared machine",
    }
    atomic_write_json(args.out, out)
    print({"sweep_s_per_point": sweep["seconds_per_point_median"], "report_mesh_s": report["seconds_per_point_median"],
           "gain_error": err, "report_spread": spread,
           "points_per_minute": [(s["engine"], s["workers"], round(s["points_per_minute"], 2)) for s in scaling]})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
