"""``python -m fem report``: the full fingertip FEM study with verification, written to one directory.

Outputs: pressure_load.png, deformation.png, von_mises.png, sensor_pressure.png, results.vtu
(:mod:`fem.vtu_writer`), summary.json and report.md (:mod:`fem.report_markdown`). The directory is staged
and moved into place whole (:func:`tacbase.atomic_output.staged_output_dir`), so an interrupted run leaves the
earlier report as it was; ``--out`` must be new, empty, or an earlier ``fem report`` output.
"""

from __future__ import annotations

import json
import os
import platform
import tempfile
import time
from pathlib import Path

from tacbase.atomic_output import atomic_write_text, staged_output_dir

from . import figures
from .convergence import CONVERGENCE_FACTORS, convergence_study, scaled_config
from .linear_solver import available_solver
from .load_study import LOAD_MODES, StudyConfig, StudyResult, mesh_settings, run_study
from .report_markdown import render_markdown
from .sensor_contact import CONTACT_MODES
from .surface_model import SurfaceModel, check_cad_contract, load_cad_directory
from .tet_mesher import tetrahedralize_many
from .verification import cantilever_vs_timoshenko, modulus_independence, patch_test, volume_conservation
from .vtu_writer import write_vtu

REPORT_COMMAND = "fem report"  # the command name in the output directory's manifest
CANTILEVER_EDGE_MM = 1.33  # 3 P2 tets through the 4 mm depth

__all__ = ["REPORT_COMMAND", "build_default_cad", "run_report", "render_markdown", "write_vtu",
           "convergence_study", "CONVERGENCE_FACTORS"]


def build_default_cad(out_dir: Path) -> Path:
    """Build the default fingertip geometry with the ``fingertip_cad`` API into ``out_dir``; returns it."""
    from fingertip_cad import FingertipDesign, build
    from fingertip_cad.build_outputs import write_build

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_build(build(FingertipDesign()), out_dir, preview=False)
    return out_dir


def _load_surface(cad_dir: Path | None, timings: dict) -> tuple[SurfaceModel, str, float | None]:
    """The contact-body surface, where it came from, and the side-panel clearance gap (mm) of its design."""
    if cad_dir is None:
        from fingertip_cad import FingertipDesign

        tc = time.perf_counter()
        with tempfile.TemporaryDirectory(prefix="fem_cad_") as tmp:
            surface = load_cad_directory(build_default_cad(Path(tmp)))
        timings["cad_build"] = time.perf_counter() - tc
        return (surface, "default FingertipDesign() built by fem report via the fingertip_cad API",
                float(FingertipDesign().panels.clearance_gap_mm))
    surface = load_cad_directory(cad_dir)
    summary = check_cad_contract(cad_dir)
    try:
        gap = float(summary["parameters"]["panels"]["clearance_gap_mm"])
    except (KeyError, TypeError, ValueError):
        gap = None
    return surface, str(cad_dir), gap


def _series_dict(s) -> dict:
    """One load series as the summary's ``modes`` entry: the per-load lists plus the fitted gains (kPa/N)."""
    slope, _, r2 = s.fit("sensor_pressure_mean_kPa")
    peak_slope, _, peak_r2 = s.fit("sensor_pressure_peak_kPa")
    p95_slope, _, p95_r2 = s.fit("sensor_pressure_p95_kPa")
    d = dict(vars(s))
    d["load_fraction_to_sensor"] = [None if (isinstance(x, float) and x != x) else x
                                    for x in s.load_fraction_to_sensor]  # the zero-load entry is undefined (NaN)
    d.update({
        "gain_kPa_per_N": slope, "r2": r2,
        "gain_definition": "least-squares slope of sensor_pressure_mean_kPa vs loads_N",
        "gain_peak_kPa_per_N": peak_slope, "r2_peak": peak_r2,
        "gain_p95_kPa_per_N": p95_slope, "r2_p95": p95_r2,
        "max_equilibrium_error": float(max(s.equilibrium_error)),
    })
    return d


def _verify(surface: SurfaceModel, cfg: StudyConfig, result: StudyResult, coarse: StudyResult) -> dict:
    """Patch test and E-independence on the coarsest mesh, volume on the study mesh, the cantilever benchmark."""
    return {
        "patch_test": patch_test(coarse.model),
        "modulus_independence": {lm: modulus_independence(coarse.patched, result.material, lm, cfg.sensor_patch,
                                                          cfg.support_patches) for lm in LOAD_MODES},
        "volume_conservation": volume_conservation(result.patched, surface),
        "cantilever": cantilever_vs_timoshenko(edge_length_mm=CANTILEVER_EDGE_MM, formulation="P2"),
    }


def _mesh_block(cfg: StudyConfig, result: StudyResult) -> dict:
    model, tet = result.model, result.patched.tet
    return {"nodes": int(tet.points_mm.shape[0]), "elements": int(tet.tets.shape[0]), "order": 2,
            "formulation": model.formulation, "min_quality": tet.min_quality,
            "quality_measure": "radius ratio 3 r_in / R_circ (1 = regular tet)",
            "p2_nodes": int(model.basis_s.N), "dofs": int(model.n_u + model.n_p),
            "edge_length_mm": cfg.edge_length_mm, "sensor_edge_length_mm": cfg.sensor_edge_length_mm,
            "mesher": tet.settings.backend,
            "sensor_face_facets": int(len(model.patch_facets(cfg.sensor_patch))),
            "sensor_face_p2_nodes": int(len(result.sensor.nodes)),
            "patch_area_mm2": dict(result.patched.patch_area_mm2),
            "cad_patch_area_mm2": dict(result.patched.cad_patch_area_mm2),
            "patch_transfer_tolerance_mm": result.patched.tolerance_mm}


def _summary(cfg: StudyConfig, result: StudyResult, checks: dict, conv: list[dict], cad_source: str,
             panel_gap: float | None, vtu_bytes: int, timings: dict) -> dict:
    """The ``summary.json`` contract: material, mesh, modes (report contact) and both contacts, verification."""
    by_contact = {cm: {lm: _series_dict(result.series[(lm, cm)]) for lm in LOAD_MODES}
                  for cm in CONTACT_MODES if (LOAD_MODES[0], cm) in result.series}
    gains = {cm: {lm: by_contact[cm][lm]["gain_kPa_per_N"] for lm in LOAD_MODES} for cm in by_contact}
    pt, cant = checks["patch_test"], checks["cantilever"]
    return {
        "material": {"name": result.material.name, "E_MPa": result.material.E_MPa, "nu": result.material.nu,
                     "source": result.material.source},
        "mesh": _mesh_block(cfg, result),
        "sensor_contact": cfg.report_contact,
        "modes": by_contact[cfg.report_contact],
        "modes_by_contact": by_contact,
        "gain_kPa_per_N": gains,
        "fingerpad_gain_exceeds_fingertip": {cm: bool(g["fingerpad"] > g["fingertip"]) for cm, g in gains.items()},
        "supports": {"sensor": cfg.sensor_patch, "fixed": list(cfg.support_patches),
                     "unsupported_panel_faces": list(cfg.panel_patches)},
        "verification": {
            "patch_test_error": pt["displacement_error"],
            "patch_test": pt,
            "volume_conservation": checks["volume_conservation"],
            "cantilever_ratio_to_timoshenko": cant["ratio"],
            "cantilever": cant,
            "modulus_independence": checks["modulus_independence"],
            "convergence": conv,
            "linearity_r2": {cm: {lm: by_contact[cm][lm]["r2"] for lm in LOAD_MODES} for cm in by_contact},
        },
        "solver": {"linear": available_solver(cfg.solver), "factorisations": result.timings_s["n_factorisations"],
                   "strategy": "one factorisation per constrained-dof set, reused for every load; unilateral "
                               "contact by P1 mortar multipliers on a once-computed compliance matrix"},
        "cad_source": cad_source,
        "panel_clearance_gap_mm": panel_gap,
        "results_vtu_bytes": vtu_bytes,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
        "timings_s": timings,
    }


def run_report(cad_dir: Path | None, out_dir: Path, cfg: StudyConfig | None = None,
               progress: bool = True) -> dict:
    """Run the study, the convergence study and the verification; write every output into `out_dir` whole.

    `cad_dir` is a ``fingertip_cad build`` output (None: build the default design). `out_dir` must be new, empty
    or an earlier ``fem report`` output (replaced); anything else is refused before any work starts.
    Returns the summary dictionary written to ``summary.json``.
    """
    cfg = cfg or StudyConfig()
    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    inputs = [cad_dir] if cad_dir is not None else []
    # an earlier report in out_dir is derived data, so this same command may replace it; anything else is refused
    with staged_output_dir(out_dir, REPORT_COMMAND, overwrite=True, inputs=inputs) as stage:
        surface, cad_source, panel_gap = _load_surface(None if cad_dir is None else Path(cad_dir), timings)
        # the three convergence meshes are made concurrently, one mesher child process each
        tm0 = time.perf_counter()
        tets = dict(zip(CONVERGENCE_FACTORS, tetrahedralize_many(
            surface.vertices_mm, surface.faces,
            [mesh_settings(surface, scaled_config(cfg, f)) for f in CONVERGENCE_FACTORS])))
        timings["mesh_all_sizes_concurrently"] = time.perf_counter() - tm0
        result = run_study(surface, cfg, progress=progress, tet=tets[1.0])
        timings.update({f"study_{k}" if not k.startswith("study") else k: v for k, v in result.timings_s.items()})

        tv = time.perf_counter()
        conv, coarse = convergence_study(surface, cfg, result, tets)
        timings["convergence_extra_meshes"] = time.perf_counter() - tv
        tv = time.perf_counter()
        checks = _verify(surface, cfg, result, coarse)
        timings["verification"] = time.perf_counter() - tv

        tv = time.perf_counter()
        figures.pressure_load(result, stage / "pressure_load.png")
        figures.field_images(result, stage, cfg.report_contact)
        vtu_bytes = write_vtu(result, stage / "results.vtu")
        timings["figures_and_vtu"] = time.perf_counter() - tv
        timings["report_total"] = time.perf_counter() - t0
        summary = _summary(cfg, result, checks, conv, cad_source, panel_gap, vtu_bytes, timings)
        atomic_write_text(stage / "summary.json", json.dumps(summary, indent=1, allow_nan=False))
        atomic_write_text(stage / "report.md", render_markdown(summary, result))
    return summary
