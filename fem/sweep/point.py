"""One sweep task: a geometry (CAD fields + mesh size) and its materials -> one result row per point.

Runs in a worker process (local pool or Dask). The CAD is built and checked once, written through the
CAD->FEM contract files and read back, meshed once in a killable child (hard time limit, seeded so the mesh
is reproducible), and solved for the fingertip and fingerpad loads with unilateral sensor contact for every
material of the task: the patch transfer and the material-free matrices are made once per task and shared by its
materials (:class:`fem.elastic_model.ElasticForms`), and each material's stiffness is factorised once for both
load cases and every contact iteration. A design the CAD
refuses, or one whose load lifts the column off the sensor, is ``infeasible`` with its reason; a mesher or solver
problem is ``failed`` with its message; neither stops the sweep.
"""

from __future__ import annotations

import dataclasses
import os
import socket
import tempfile
import time
from pathlib import Path

import numpy as np

from fingertip_cad import FingertipDesign, build
from fingertip_cad.build_outputs import write_build
from fingertip_cad.errors import CadError

from ..errors import FemError, SensorLiftOffError
from ..load_study import LOAD_MODES, StudyConfig, mesh_settings, run_study
from ..surface_model import load_cad_directory
from ..tet_mesher import tetrahedralize
from .grid import split_point

# every row has these result columns (None when the point is not ``ok``), after point_id, status, error and
# the swept parameters
RESULT_COLUMNS = (
    "gain_fingertip_kpa_per_n", "gain_fingertip_p95_kpa_per_n", "gain_fingerpad_kpa_per_n",
    "gain_fingerpad_p95_kpa_per_n", "gain_ratio", "r2_min", "load_fraction_fingertip", "load_fraction_fingerpad",
    "max_displacement_mm", "strain_p95", "small_strain", "panel_lateral_mm", "clearance_gap_mm", "gap_open",
    "contact_body_volume_mm3", "contact_body_mass_g", "min_wall_mm", "mesh_tets", "mesh_nodes", "mesh_seeded",
    "cad_s", "mesh_s", "solve_s", "seconds", "worker",
)
SMALL_STRAIN_LIMIT = 0.1  # largest displacement / smallest body dimension, as the report's check


def _row(point_id: str, point: dict, status: str, error: str | None, **values) -> dict:
    row = {"point_id": point_id, "status": status, "error": error, **point}
    row.update({k: None for k in RESULT_COLUMNS})
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    row.update(values)
    return row


def _study_config(fem: dict, settings: dict) -> StudyConfig:
    hs = fem["sensor_edge_length_mm"] or None
    envelope = float(fem.get("envelope_rel", settings["envelope_rel"]))  # a grid may loosen it (tests, quick looks)
    return StudyConfig(material=fem["material"], edge_length_mm=float(fem["edge_length_mm"]),
                       sensor_edge_length_mm=hs, n_steps=int(settings["n_steps"]),
                       max_load_N=float(settings["max_load_n"]), mesh_envelope_rel=envelope,
                       mesh_timeout_s=float(settings["mesh_timeout_s"]), mesh_seed=settings.get("mesh_seed"))


def _results(res, design: FingertipDesign, body_report) -> dict:
    """The result columns of one solved point (units in the names; gains in kPa/N)."""
    s = {lm: res.series[(lm, "unilateral")] for lm in LOAD_MODES}
    fits = {lm: (s[lm].fit("sensor_pressure_mean_kPa"), s[lm].fit("sensor_pressure_p95_kPa")) for lm in LOAD_MODES}
    size = float(min(np.ptp(res.patched.mesh.p, axis=1)))
    umax = max(max(x.max_displacement_mm) for x in s.values())
    vm_p95_MPa = max(max(x.von_mises_p95_kPa) for x in s.values()) * 1e-3
    lateral = max(max(x.panel_lateral_displacement_mm) for x in s.values())
    gap = float(design.panels.clearance_gap_mm)
    density = res.material.density_g_cm3
    g_tip, g_pad = fits["fingertip"][0][0], fits["fingerpad"][0][0]
    return {
        "gain_fingertip_kpa_per_n": g_tip, "gain_fingertip_p95_kpa_per_n": fits["fingertip"][1][0],
        "gain_fingerpad_kpa_per_n": g_pad, "gain_fingerpad_p95_kpa_per_n": fits["fingerpad"][1][0],
        "gain_ratio": g_pad / g_tip if g_tip else None,
        "r2_min": min(f[0][2] for f in fits.values()),
        "load_fraction_fingertip": s["fingertip"].load_fraction_to_sensor[-1],
        "load_fraction_fingerpad": s["fingerpad"].load_fraction_to_sensor[-1],
        "max_displacement_mm": umax,
        "strain_p95": vm_p95_MPa / res.material.E_MPa,  # equivalent strain of the 95th-percentile von Mises
        "small_strain": bool(umax / size < SMALL_STRAIN_LIMIT),
        "panel_lateral_mm": lateral, "clearance_gap_mm": gap, "gap_open": bool(lateral < gap),
        "contact_body_volume_mm3": body_report.volume_mm3,
        "contact_body_mass_g": body_report.volume_mm3 * 1e-3 * density if density else None,
        "min_wall_mm": body_report.min_wall_mm,
        "mesh_tets": int(res.patched.tet.tets.shape[0]), "mesh_nodes": int(res.patched.tet.points_mm.shape[0]),
        "mesh_seeded": bool(res.patched.tet.seeded),
    }


def _verification(res) -> dict:
    """The once-per-sweep verification on the first feasible point: patch test and the cantilever benchmark."""
    from ..verification import cantilever_vs_timoshenko, patch_test

    pt = patch_test(res.model)
    cant = cantilever_vs_timoshenko(edge_length_mm=1.33, formulation="P2")
    return {"patch_test_displacement_error": pt["displacement_error"], "patch_test": pt,
            "cantilever_ratio_to_timoshenko": cant["ratio"], "cantilever": cant,
            "max_equilibrium_error": max(max(x.equilibrium_error) for x in res.series.values())}


def evaluate_task(task: dict) -> dict:
    """Solve one task: ``{"points": [[point_id, {column: value}], ...], "settings": {...}, "verify": bool}``.

    All points of a task share the CAD fields and mesh size (they differ in material). Returns
    ``{"rows": [row, ...], "verification": dict | None}``; never raises for a bad design or a failed mesh.
    """
    t0 = time.perf_counter()
    points = task["points"]
    settings = task["settings"]
    cad, fem0 = split_point(points[0][1])
    try:
        design = FingertipDesign.from_dict(cad, origin="grid point")
        b = build(design)
    except CadError as exc:
        return {"rows": [_row(pid, p, "infeasible", str(exc), seconds=time.perf_counter() - t0)
                         for pid, p in points], "verification": None}
    failed = [k for k, ok in b.checks.items() if not ok]
    body = b.reports["contact_body"]
    cad_s = time.perf_counter() - t0
    if failed:
        return {"rows": [_row(pid, p, "infeasible", f"CAD checks failed: {', '.join(failed)}",
                              min_wall_mm=body.min_wall_mm, contact_body_volume_mm3=body.volume_mm3, cad_s=cad_s,
                              seconds=cad_s) for pid, p in points], "verification": None}
    try:
        with tempfile.TemporaryDirectory(prefix="fem_sweep_cad_") as tmp:
            write_build(b, Path(tmp), preview=False)
            surface = load_cad_directory(tmp)
        cfg0 = _study_config(fem0, settings)
        tm = time.perf_counter()
        tet = tetrahedralize(surface.vertices_mm, surface.faces, mesh_settings(surface, cfg0))
        mesh_s = time.perf_counter() - tm
    except FemError as exc:
        return {"rows": [_row(pid, p, "failed", f"{type(exc).__name__}: {exc}", cad_s=cad_s,
                              seconds=time.perf_counter() - t0) for pid, p in points], "verification": None}
    rows, verification, forms = [], None, None
    for pid, p in points:
        ts = time.perf_counter()
        _, fem = split_point(p)
        try:
            cfg = dataclasses.replace(cfg0, material=fem["material"])
            res = run_study(surface, cfg, progress=False, keep_fields=False, contact_modes=("unilateral",), tet=tet,
                            forms=forms)
            forms = res.model.forms  # the next material on this mesh reuses the transfer and unit matrices
            values = _results(res, design, body)
            if task.get("verify") and verification is None:
                verification = _verification(res)
        except SensorLiftOffError as exc:  # the design's answer, not a numerical failure
            rows.append(_row(pid, p, "infeasible", f"{type(exc).__name__}: {exc}", cad_s=cad_s, mesh_s=mesh_s,
                             min_wall_mm=body.min_wall_mm, contact_body_volume_mm3=body.volume_mm3,
                             seconds=time.perf_counter() - ts + cad_s + mesh_s))
            continue
        except FemError as exc:
            rows.append(_row(pid, p, "failed", f"{type(exc).__name__}: {exc}", cad_s=cad_s, mesh_s=mesh_s,
                             seconds=time.perf_counter() - ts + cad_s + mesh_s))
            continue
        solve_s = time.perf_counter() - ts
        # a task's CAD and mesh time is shared by its points; each row carries it once, so seconds is the
        # cost of that point had it been alone
        rows.append(_row(pid, p, "ok", None, cad_s=cad_s, mesh_s=mesh_s, solve_s=solve_s,
                         seconds=cad_s + mesh_s + solve_s, **values))
    return {"rows": rows, "verification": verification}
