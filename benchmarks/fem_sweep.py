"""Benchmark of the design sweep: where one point's time goes, the sweep mesh against the report mesh, what sharing a
mesh across materials saves, and points per minute with 1 and 2 local workers and on a Dask LocalCluster.

Writes reports/fem_sweep/benchmark.json (or --out). Run: ``.venv/bin/python benchmarks/fem_sweep.py``.
The mesher is seeded (``mesh_seed``), so each (mesh setting, seed) is one reproducible mesh; several seeds sample
fTetWild's mesh-to-mesh scatter on purpose. The report mesh's mean over its seeds is the reference, and the sweep
mesh's error is taken per seed (every sweep point is one seed), so ``meets_3_percent`` holds for the worst seed.
"Seconds per point on one core" is CPU time (this process plus the mesher child), which the machine's load does
not inflate; wall times on this shared machine are given beside it with the load average.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

GAINS = ("gain_fingertip_kpa_per_n", "gain_fingerpad_kpa_per_n")
REPORT_MESH = {"edge_length_mm": 1.5, "sensor_edge_length_mm": 0.5, "envelope_rel": 1e-3}  # fem report defaults
OLD_SWEEP_MESH = {"edge_length_mm": 3.0, "sensor_edge_length_mm": 1.0, "envelope_rel": 3e-3}  # the earlier default
MID_SWEEP_MESH = {"edge_length_mm": 3.0, "sensor_edge_length_mm": 1.0, "envelope_rel": 2e-3}  # tried: cheaper mesher


def _cpu_s() -> float:
    """CPU seconds of this process and its finished children (the mesher child)."""
    return time.process_time() + resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime + \
        resource.getrusage(resource.RUSAGE_CHILDREN).ru_stime


def _point(mesh: dict, material: str = "tpu_95a") -> dict:
    return {"fem.material": material, "fem.edge_length_mm": mesh["edge_length_mm"],
            "fem.sensor_edge_length_mm": mesh["sensor_edge_length_mm"]}


def _gains(settings: dict, mesh: dict, seeds: list[int]) -> dict:
    """The default design on `mesh` once per mesher seed: gains, tets, CPU and wall seconds per point."""
    from fem.sweep.point import evaluate_task

    rows, cpu = [], []
    for seed in seeds:
        c0 = _cpu_s()
        task_settings = {**settings, "envelope_rel": mesh["envelope_rel"], "mesh_seed": seed}
        rows += evaluate_task({"points": [[f"seed{seed}", _point(mesh)]], "verify": False,
                               "settings": task_settings})["rows"]
        cpu.append(_cpu_s() - c0)
    bad = [r["error"] for r in rows if r["status"] != "ok"]
    if bad:
        raise RuntimeError(f"default design failed on {mesh}: {bad}")
    out = {**mesh, "seeds": seeds, "mesh_seeded": [r["mesh_seeded"] for r in rows],
           "mesh_tets": [r["mesh_tets"] for r in rows], "cpu_s_per_point": cpu,
           "cpu_s_per_point_median": statistics.median(cpu),
           "wall_s_per_point": [r["seconds"] for r in rows],
           "wall_split_s": {k: [round(r[k], 3) for r in rows] for k in ("cad_s", "mesh_s", "solve_s")}}
    for key in GAINS:
        v = [r[key] for r in rows]
        out[key] = {"mean": statistics.fmean(v), "min": min(v), "max": max(v), "values": v}
    out["seconds_per_point"] = out["wall_s_per_point"]  # key of the earlier benchmark (wall s)
    out["seconds_per_point_median"] = statistics.median(out["wall_s_per_point"])
    return out


def _errors(candidate: dict, reference: dict) -> dict:
    """Relative gain error of each seed of `candidate` against the mean of `reference`: per seed, mean, worst."""
    out = {}
    for key in GAINS:
        ref = reference[key]["mean"]
        per_seed = [abs(v - ref) / ref for v in candidate[key]["values"]]
        out[key] = {"per_seed": per_seed, "worst": max(per_seed),
                    "of_mean": abs(candidate[key]["mean"] - ref) / ref}
    return out


def _profile(settings: dict, mesh: dict) -> dict:
    """One point taken apart (CPU s): CAD build and checks, contract files, mesher child, patch transfer, assembly,
    factorisation, solves, and the rest of the study (contact set-up, pressure recovery, post-processing)."""
    from fem.load_study import StudyConfig, mesh_settings, run_study
    from fem.surface_model import load_cad_directory
    from fem.tet_mesher import tetrahedralize
    from fingertip_cad import FingertipDesign, build
    from fingertip_cad.build_outputs import write_build

    t = {}
    c = _cpu_s()
    b = build(FingertipDesign())
    t["cad_build_and_checks"] = _cpu_s() - c
    c = _cpu_s()
    with tempfile.TemporaryDirectory() as tmp:
        write_build(b, Path(tmp), preview=False)
        surface = load_cad_directory(tmp)
    t["contract_files_write_and_read"] = _cpu_s() - c
    cfg = StudyConfig(edge_length_mm=mesh["edge_length_mm"], sensor_edge_length_mm=mesh["sensor_edge_length_mm"],
                      mesh_envelope_rel=mesh["envelope_rel"], mesh_seed=settings["mesh_seed"])
    c, w = _cpu_s(), time.perf_counter()
    tet = tetrahedralize(surface.vertices_mm, surface.faces, mesh_settings(surface, cfg))
    t["mesher_child_incl_start"], mesh_wall = _cpu_s() - c, time.perf_counter() - w
    c, w = _cpu_s(), time.perf_counter()
    res = run_study(surface, cfg, progress=False, keep_fields=False, contact_modes=("unilateral",), tet=tet)
    t["study"], study_wall = _cpu_s() - c, time.perf_counter() - w
    ts = res.timings_s
    # the study's own split is wall time of this single-threaded process; scaled to its CPU total
    scale = t["study"] / study_wall if study_wall > 0 else 1.0
    split = {"patch_transfer": ts["mesh"] - tet.mesh_time_s, "assembly": ts["assembly"],
             "factorisation": ts["factorisation"],
             "solves": ts["solve"]}
    split["contact_setup_recovery_postprocessing"] = max(study_wall - sum(split.values()), 0.0)
    out = {k: round(v, 3) for k, v in t.items() if k != "study"}
    out.update({f"study.{k}": round(v * scale, 3) for k, v in split.items()})
    out["total_cpu_s"] = round(sum(t.values()), 3)
    out["n_factorisations"], out["n_solves"] = ts["n_factorisations"], ts["n_solves"]
    out["active_set_iterations"] = {lm: res.series[(lm, "unilateral")].active_set_iterations
                                    for lm in ("fingertip", "fingerpad")}
    out["mesh_tets"], out["dofs"] = int(tet.tets.shape[0]), int(res.model.K.shape[0])
    out["mesher_wall_s"] = round(mesh_wall, 3)
    return out


def _reuse(settings: dict, materials: list[str]) -> dict:
    """CPU s of the default geometry in several materials: one task (one CAD build, one mesh, shared patch transfer
    and unit matrices) against one task per material (each its own build and mesh)."""
    from fem.sweep.point import evaluate_task

    points = [[f"m{i}", {"fem.material": m}] for i, m in enumerate(materials)]
    c = _cpu_s()
    shared = evaluate_task({"points": points, "settings": settings, "verify": False})["rows"]
    shared_cpu = _cpu_s() - c
    c = _cpu_s()
    alone = [evaluate_task({"points": [p], "settings": settings, "verify": False})["rows"][0] for p in points]
    alone_cpu = _cpu_s() - c
    return {"materials": materials, "one_task_cpu_s": shared_cpu, "one_task_per_material_cpu_s": alone_cpu,
            "saving": 1.0 - shared_cpu / alone_cpu,
            "solve_wall_s_in_one_task": [r["solve_s"] for r in shared],
            "solve_wall_s_alone": [r["solve_s"] for r in alone],
            "same_gains": all(abs(a[k] - b[k]) <= 1e-9 * abs(b[k]) for a, b in zip(shared, alone) for k in GAINS)}


def _symbolic_reuse(settings: dict, mesh: dict) -> dict:
    """SuperLU with its fill-reducing ordering computed again (as now, per material) against reusing the first
    factorisation's column ordering on a second matrix of the same pattern (another material): what reusing the
    symbolic analysis could save with scipy's SuperLU, which exposes only the ordering."""
    import numpy as np
    import scipy.sparse as sp
    from scipy.sparse.linalg import splu

    from fem.boundary_patches import transfer_patches
    from fem.elastic_model import ElasticModel
    from fem.load_study import StudyConfig, mesh_settings
    from fem.materials import material_preset
    from fem.report import build_default_cad
    from fem.surface_model import load_cad_directory
    from fem.tet_mesher import tetrahedralize
    from fingertip_cad.fem_contract import SUPPORT_PATCHES

    with tempfile.TemporaryDirectory() as tmp:
        surface = load_cad_directory(build_default_cad(Path(tmp)))
    cfg = StudyConfig(edge_length_mm=mesh["edge_length_mm"], sensor_edge_length_mm=mesh["sensor_edge_length_mm"],
                      mesh_envelope_rel=mesh["envelope_rel"], mesh_seed=settings["mesh_seed"])
    patched = transfer_patches(surface, tetrahedralize(surface.vertices_mm, surface.faces, mesh_settings(surface, cfg)))
    first = ElasticModel(patched, material_preset("tpu_95a"))
    second = ElasticModel(patched, material_preset("pla"), forms=first.forms)
    free = np.setdiff1d(np.arange(first.K.shape[0]), first.patch_dofs(list(SUPPORT_PATCHES)))
    A1, A2 = (sp.csc_matrix(m.K[free][:, free]) for m in (first, second))
    opts = {"SymmetricMode": True}
    lu1 = splu(A1, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options=opts)
    c = time.process_time()
    splu(A2, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options=opts)
    fresh = time.process_time() - c
    perm = np.argsort(lu1.perm_c)  # Pr A Pc = L U with A Pc = A[:, argsort(perm_c)]
    c = time.process_time()
    A2p = A2[perm][:, perm].tocsc()
    lu2 = splu(A2p, permc_spec="NATURAL", diag_pivot_thresh=0.0, options=opts)
    reused = time.process_time() - c
    b = np.ones(A2.shape[0])
    x = np.empty_like(b)
    x[perm] = lu2.solve(b[perm])
    ref = splu(A2, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options=opts).solve(b)
    return {"dofs": int(A2.shape[0]), "superlu_fresh_ordering_cpu_s": fresh, "superlu_reused_ordering_cpu_s": reused,
            "saving": 1.0 - reused / fresh, "solution_rel_diff": float(np.abs(x - ref).max() / np.abs(ref).max())}


def _scaling(n_points: int, workers: int, dask: str | None) -> dict:
    from fem.sweep.run import run_sweep

    grid_text = ("[cad.body]\npad_thickness_mm = [" + ", ".join(f"{5.0 + 0.25 * i:g}" for i in range(n_points))
                 + "]\n[fem]\nmaterial = [\"tpu_95a\"]\n")
    with tempfile.TemporaryDirectory() as tmp:
        grid = Path(tmp) / "grid.toml"
        grid.write_text(grid_text)
        load0 = os.getloadavg()
        t0 = time.perf_counter()
        r = run_sweep(grid, Path(tmp) / "out", workers=workers, dask=dask, quiet=True)
        wall = time.perf_counter() - t0
    ok = sum(x["status"] == "ok" for x in r["rows"])
    engine = f"dask {dask}" if dask else "process pool"
    return {"points": len(r["rows"]), "ok": ok, "workers": workers, "engine": engine,
            "wall_s": wall, "points_per_minute": 60.0 * len(r["rows"]) / wall, "load_average_before": load0,
            "load_average_after": os.getloadavg()}


def render_markdown(b: dict) -> str:
    """``benchmark.md``: the benchmark's answers in a page (every number from the JSON beside it)."""
    from tacbase.markdown_table import markdown_table

    def pct(x: float) -> str:
        return f"{100 * x:.1f} %"

    sm, rm, om, mm = b["sweep_mesh"], b["report_mesh"], b["old_sweep_mesh"], b["envelope_2e-3_mesh"]
    err, old = b["gain_rel_error_detail"], b["old_sweep_mesh_gain_rel_error"]
    prof = b["profile_one_point_cpu_s"]
    reuse, sym = b["materials_sharing_one_mesh"], b["symbolic_factorisation_reuse"]

    def mesh_row(name, m, e):
        return [name, f"{m['edge_length_mm']:g} / {m['sensor_edge_length_mm']:g}", f"{m['envelope_rel']:g}",
                len(m["seeds"]), f"{min(m['mesh_tets'])}-{max(m['mesh_tets'])}",
                f"{m['gain_fingertip_kpa_per_n']['mean']:.2f}", f"{m['gain_fingerpad_kpa_per_n']['mean']:.2f}",
                "-" if e is None else pct(e["gain_fingertip_kpa_per_n"]),
                "-" if e is None else pct(e["gain_fingerpad_kpa_per_n"]), f"{m['cpu_s_per_point_median']:.1f}"]

    lines = [
        "# Design sweep benchmark", "",
        f"`{b['command']}` on {b['cpus']} cores of a shared machine (load average {b['load_average_before'][0]:.1f} "
        f"before, {b['load_average_after'][0]:.1f} after). Default design: {b['default_design']}. Seconds per point "
        "on one core are CPU seconds (worker + mesher child), which the load does not inflate; wall times are given "
        "with the load beside them.", "",
        "## Sweep mesh against the report mesh", "",
        "The mesher is seeded, so every (setting, seed) is one reproducible mesh; several seeds sample fTetWild's "
        "mesh-to-mesh scatter. Error = worst seed against the mean of the report mesh's seeds.", "",
        markdown_table(["mesh", "edge / at sensor (mm)", "envelope", "seeds", "tets", "fingertip kPa/N",
                        "fingerpad kPa/N", "worst error tip", "worst error pad", "CPU s per point"],
                       [mesh_row("sweep (default)", sm, {k: err[k]["worst"] for k in err}),
                        mesh_row("envelope 2e-3 (tried)", mm, b["envelope_2e-3_mesh_gain_rel_error"]),
                        mesh_row("earlier sweep mesh", om, old), mesh_row("report", rm, None)]), "",
        f"**Within 3 % of the report mesh on both gains, every seed: {'yes' if b['meets_3_percent'] else 'no'}** "
        f"(worst {pct(max(b['gain_rel_error_sweep_vs_report_mesh'].values()))}; the report mesh's own seed-to-seed "
        f"spread is {pct(b['report_mesh_run_to_run_spread']['gain_fingertip_kpa_per_n'])} on the fingertip gain). "
        f"Seconds per point on one core (median): **{b['seconds_per_point_one_core']:.1f} s**.", "",
        "## Where one point's time goes (CPU s)", "",
        markdown_table(["stage", "CPU s"], [[k, f"{v:.2f}"] for k, v in prof.items()
                                            if isinstance(v, float) and k != "mesher_wall_s"]), "",
        f"{prof['n_factorisations']} factorisation, {prof['n_solves']} triangular solves "
        f"({prof['dofs']} dofs, {prof['mesh_tets']} tets); active-set iterations per load "
        f"{prof['active_set_iterations']}.", "",
        "## Reuse", "",
        f"- Materials sharing one mesh ({', '.join(reuse['materials'])}): one task (one CAD build, one mesh, shared "
        f"patch transfer and material-free matrices) {reuse['one_task_cpu_s']:.1f} CPU s against "
        f"{reuse['one_task_per_material_cpu_s']:.1f} s for one task per material: **{pct(reuse['saving'])} saved**, "
        f"same gains: {reuse['same_gains']}.",
        f"- Symbolic factorisation reuse with SuperLU (the column ordering of one material reused for another on the "
        f"same mesh, {sym['dofs']} dofs): {sym['superlu_fresh_ordering_cpu_s']:.2f} s fresh, "
        f"{sym['superlu_reused_ordering_cpu_s']:.2f} s reused ({pct(sym['saving'])} saved): the numeric "
        "factorisation dominates, so it is not used.", "",
        "## Points per minute", "",
        markdown_table(["engine", "workers", "points", "ok", "wall s", "points / min", "load before", "load after"],
                       [[s["engine"], s["workers"], s["points"], s["ok"], f"{s['wall_s']:.0f}",
                         f"{s['points_per_minute']:.2f}", f"{s['load_average_before'][0]:.1f}",
                         f"{s['load_average_after'][0]:.1f}"] for s in b["scaling"]]), "",
    ]
    return "\n".join(lines)


def main() -> int:
    from fem.sweep.grid import DEFAULT_FEM
    from fem.sweep.run import SETTINGS
    from tacbase.atomic_output import atomic_write_json

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default=str(ROOT / "reports" / "fem_sweep" / "benchmark.json"))
    ap.add_argument("--seeds", type=int, default=5, help="mesher seeds of the sweep mesh")
    ap.add_argument("--report-seeds", type=int, default=3, help="mesher seeds of the (slow) report mesh")
    ap.add_argument("--scaling-points", type=int, default=6, help="points of the scaling grid")
    ap.add_argument("--no-dask", action="store_true", help="skip the Dask LocalCluster run")
    ap.add_argument("--markdown-only", action="store_true", help="only re-render benchmark.md from the JSON at --out")
    args = ap.parse_args()
    md_path = Path(args.out).with_suffix(".md")
    if args.markdown_only:
        import json

        from tacbase.atomic_output import atomic_write_text

        atomic_write_text(md_path, render_markdown(json.loads(Path(args.out).read_text())))
        return 0
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    load0 = os.getloadavg()
    sweep_mesh = {"edge_length_mm": DEFAULT_FEM["edge_length_mm"],
                  "sensor_edge_length_mm": DEFAULT_FEM["sensor_edge_length_mm"],
                  "envelope_rel": SETTINGS["envelope_rel"]}
    profile = _profile(SETTINGS, sweep_mesh)
    sweep = _gains(SETTINGS, sweep_mesh, list(range(args.seeds)))
    old = _gains(SETTINGS, OLD_SWEEP_MESH, list(range(3)))
    mid = _gains(SETTINGS, MID_SWEEP_MESH, list(range(args.seeds)))
    report = _gains(SETTINGS, REPORT_MESH, list(range(args.report_seeds)))
    err, old_err, mid_err = _errors(sweep, report), _errors(old, report), _errors(mid, report)
    reuse = _reuse(SETTINGS, ["tpu_95a", "pla", "dragon_skin_30"])
    symbolic = _symbolic_reuse(SETTINGS, sweep_mesh)
    scaling = [_scaling(args.scaling_points, 1, None), _scaling(args.scaling_points, 2, None)]
    if not args.no_dask:
        scaling.append(_scaling(args.scaling_points, 2, "local"))
    spread = {k: (report[k]["max"] - report[k]["min"]) / report[k]["mean"] for k in GAINS}
    out = {
        "command": "benchmarks/fem_sweep.py",
        "default_design": "FingertipDesign() with tpu_95a, unilateral contact, 11 loads 0-10 N",
        "profile_one_point_cpu_s": profile,
        "sweep_mesh": sweep,
        "report_mesh": report,
        "old_sweep_mesh": old,
        "envelope_2e-3_mesh": mid,
        "gain_rel_error_sweep_vs_report_mesh": {k: err[k]["worst"] for k in GAINS},
        "gain_rel_error_detail": err,
        "old_sweep_mesh_gain_rel_error": {k: old_err[k]["worst"] for k in GAINS},
        "envelope_2e-3_mesh_gain_rel_error": {k: mid_err[k]["worst"] for k in GAINS},
        "report_mesh_run_to_run_spread": spread,
        "meets_3_percent": all(err[k]["worst"] <= 0.03 for k in GAINS),
        "seconds_per_point_one_core": sweep["cpu_s_per_point_median"],
        "materials_sharing_one_mesh": reuse,
        "symbolic_factorisation_reuse": symbolic,
        "scaling": scaling,
        "load_average_before": load0, "load_average_after": os.getloadavg(), "cpus": os.cpu_count(),
        "note": "shared machine (2 cores, several engineers' jobs): wall times depend on the load recorded beside "
                "them; seconds per point on one core are CPU seconds (this process + the mesher child). Errors are "
                "per mesher seed against the report mesh's mean over its seeds.",
    }
    atomic_write_json(args.out, out)
    from tacbase.atomic_output import atomic_write_text

    atomic_write_text(md_path, render_markdown(out))
    print({"cpu_s_per_point": round(sweep["cpu_s_per_point_median"], 2), "worst_gain_error": out[
        "gain_rel_error_sweep_vs_report_mesh"], "old_worst": out["old_sweep_mesh_gain_rel_error"],
        "reuse_saving": round(reuse["saving"], 3), "symbolic_saving": round(symbolic["saving"], 3),
        "points_per_minute": [(s["engine"], s["workers"], round(s["points_per_minute"], 2)) for s in scaling]})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
