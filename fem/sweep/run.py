"""``python -m fem sweep``: validate the grid and ``--out`` first, then run the unfinished points, write the tables.

Writes ``DIR/sweep.parquet``, ``DIR/sweep.csv``, ``DIR/sweep.md``, ``DIR/pareto.png``, ``DIR/sensitivity.png``,
``DIR/verification.json`` (once, on the first feasible point), ``DIR/points/<point_id>.json`` (one per finished
point: the resume state) and, with ``--top K``, the CAD of the K best designs under ``DIR/top/``.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from tacbase.atomic_output import atomic_write_json, refuse_output_onto_inputs, staged_output_dir
from tacbase.progress import progress

from . import store, summary
from .engines import run_dask, run_local
from .grid import check_size, geometry_key, load_grid, point_hash, split_point
from .point import RESULT_COLUMNS

# the study every point runs; part of the point hash, so changing it re-runs every point. The sweep mesh (3 mm,
# 1 mm at the sensor: fem.sweep.grid.DEFAULT_FEM) keeps the report's 1e-3 fTetWild envelope: the surface fidelity,
# not the edge length, set the error -- on the default design a 3e-3 envelope was up to 5.4 % off the report mesh's
# gains and 2e-3 up to 3.6 % (worst of 5 mesher seeds), 1e-3 within 3 % for every seed at about twice the mesher
# time (benchmarks/fem_sweep.py -> reports/fem_sweep/benchmark.json). Seed 0 makes every mesh reproducible.
SETTINGS = {"n_steps": 11, "max_load_n": 10.0, "envelope_rel": 1e-3, "mesh_timeout_s": 120.0, "mesh_seed": 0}


def _tasks(todo: list[tuple[str, dict]], verify: bool) -> list[dict]:
    """Group points sharing a geometry and mesh size into one task (one CAD build, one mesh)."""
    groups: dict[str, list] = {}
    for pid, p in todo:
        groups.setdefault(geometry_key(p), []).append([pid, p])
    tasks = [{"points": pts, "settings": SETTINGS, "verify": False} for pts in groups.values()]
    if tasks and verify:
        tasks[0]["verify"] = True
    return tasks


def _verify_first_feasible(rows: list[dict], path: Path) -> None:
    """The once-per-sweep verification, when the task that carried it had no feasible point: solve the first
    ``ok`` point again here (its row is kept) and store the verification."""
    from .point import evaluate_task

    first = next((r for r in rows if r["status"] == "ok"), None)
    if first is None:
        return
    point = {c: v for c, v in first.items() if c.startswith(("fem.",)) or c.split(".", 1)[0] in _cad_sections()}
    result = evaluate_task({"points": [[first["point_id"], point]], "settings": SETTINGS, "verify": True})
    if result.get("verification"):
        atomic_write_json(path, result["verification"])


def _cad_sections() -> set[str]:
    from fingertip_cad.params import SECTIONS

    return set(SECTIONS)


def _write_top(out: Path, best: list[dict], k: int) -> list[str]:
    """The CAD build of each of the `k` best designs into ``out/top/<rank>_<point_id>`` (a ``fem report --cad``
    input)."""
    from fingertip_cad import FingertipDesign, build
    from fingertip_cad.build_outputs import BUILD_COMMAND, write_build
    from fingertip_cad.config_io import save_design

    written = []
    for rank, row in enumerate(best[:k], start=1):
        cad, _ = split_point({c: v for c, v in row.items() if c.split(".", 1)[0] in _cad_sections()})
        design = FingertipDesign.from_dict(cad, origin=f"point {row['point_id']}")
        dest = out / "top" / f"{rank:02d}_{row['point_id']}"
        with staged_output_dir(dest, BUILD_COMMAND, overwrite=True) as stage:
            write_build(build(design), stage, preview=False)
            save_design(design, stage / "design.toml")
        written.append(str(dest))
    return written


def run_sweep(grid_path: str | Path, out: str | Path, *, workers: int | None = None, samples: int | None = None,
              seed: int = 0, dask: str | None = None, yes: bool = False, objective: str = summary.DEFAULT_OBJECTIVE,
              top: int = 0, quiet: bool = False) -> dict:
    """Run (or resume) a sweep; returns ``{"rows": [...], "ran": n_run_now, "seconds": wall_s}``.

    Every check -- grid file, size, objective, ``--out`` -- happens before the first point is solved.
    """
    t0 = time.perf_counter()
    out = Path(out)
    grid = load_grid(grid_path)
    n = check_size(grid, samples, yes)
    obj = summary.Objective.parse(objective)
    points = grid.points(samples, seed)
    refuse_output_onto_inputs([out], [grid_path])
    ids = [point_hash(p, SETTINGS) for p in points]
    meta_extra = {"grid": str(grid_path), "points": n, "samples": samples, "seed": seed}
    store.prepare_dir(out, meta_extra)

    done = {pid: r for pid, r in store.read_rows(out).items() if r.get("status") in store.DONE_STATUSES}
    todo, seen = [], set()
    for pid, p in zip(ids, points):
        if pid not in done and pid not in seen:
            todo.append((pid, p))
            seen.add(pid)
    verification_path = out / "verification.json"
    tasks = _tasks(todo, verify=not verification_path.exists())
    workers = workers or os.cpu_count() or 1
    bar = progress(total=len(todo), desc="sweep points", unit="pt", quiet=quiet)

    def on_result(result: dict) -> None:
        for row in result["rows"]:
            store.write_row(out, row)
        if result.get("verification") and not verification_path.exists():
            atomic_write_json(verification_path, result["verification"])
        bar.update(len(result["rows"]))

    try:
        if dask:
            run_dask(tasks, dask, workers, on_result)
        else:
            run_local(tasks, workers, on_result)
    finally:
        bar.close()

    stored = store.read_rows(out)
    rows = [stored[pid] for pid in ids if pid in stored]
    if not verification_path.exists():
        _verify_first_feasible(rows, verification_path)
    params = grid.columns
    columns = ["point_id", "status", "error", *params, *[c for c in RESULT_COLUMNS if c not in params]]
    store.write_tables(out, rows, columns)
    verification = json.loads(verification_path.read_text()) if verification_path.exists() else None
    meta = {"grid": str(grid_path), "engine": f"dask ({dask})" if dask else f"local process pool ({workers} workers)",
            "mesh": f"{SETTINGS['envelope_rel']:g} envelope, mesher seed {SETTINGS['mesh_seed']}, default 3 mm edge / "
                    "1 mm at the sensor unless swept",
            "max_load_n": SETTINGS["max_load_n"], "verification": verification}
    best = summary.ranked(rows, obj)
    summary.write_markdown(out, summary.render_markdown(rows, params, obj, max(top, 10), meta))
    summary.write_plots(out, rows, params)
    if top:
        _write_top(out, best, top)
    store.finish_dir(out, meta_extra)
    return {"rows": rows, "ran": len(todo), "seconds": time.perf_counter() - t0, "best": best}

