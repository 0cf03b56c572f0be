"""Mesh-convergence study of the report: the largest-load sensor pressures over three mesh sizes."""

from __future__ import annotations

import dataclasses
import math

from .load_study import LOAD_MODES, StudyConfig, StudyResult, run_study
from .surface_model import SurfaceModel
from .tet_mesher import TetMesh

CONVERGENCE_FACTORS = (2.0, math.sqrt(2.0), 1.0)  # edge length = factor x the study's


def scaled_config(cfg: StudyConfig, factor: float) -> StudyConfig:
    """`cfg` with its edge lengths (global and around the sensor, mm) multiplied by `factor`."""
    hs = None if cfg.sensor_edge_length_mm is None else cfg.sensor_edge_length_mm * factor
    return dataclasses.replace(cfg, edge_length_mm=cfg.edge_length_mm * factor, sensor_edge_length_mm=hs)


def _row(res: StudyResult, cfg: StudyConfig, load_N: float) -> dict:
    row = {"edge_length_mm": res.config.edge_length_mm, "sensor_edge_length_mm": res.config.sensor_edge_length_mm,
           "nodes": int(res.patched.tet.points_mm.shape[0]),
           "elements": int(res.patched.tet.tets.shape[0]), "dofs": int(res.model.n_u + res.model.n_p),
           "load_N": load_N, "contact": cfg.report_contact}
    for lm in LOAD_MODES:
        s = res.series[(lm, cfg.report_contact)]
        row[lm] = {"sensor_pressure_mean_kPa": s.sensor_pressure_mean_kPa[-1],
                   "sensor_pressure_p95_kPa": s.sensor_pressure_p95_kPa[-1],
                   "sensor_pressure_peak_kPa": s.sensor_pressure_peak_kPa[-1],
                   "max_displacement_mm": s.max_displacement_mm[-1]}
    return row


def convergence_study(surface: SurfaceModel, cfg: StudyConfig, finest: StudyResult,
                      tets: dict[float, TetMesh] | None = None) -> tuple[list[dict], StudyResult]:
    """Mean, p95 and peak sensor pressure (kPa) and max displacement (mm) at the largest load over the mesh
    sizes :data:`CONVERGENCE_FACTORS` (the finest, factor 1, is `finest`, the study itself).

    ``tets`` maps size factor -> pre-made mesh. Returns the table rows (coarse to fine, each with the relative
    difference to the finest) and the coarsest study (re-used for the patch and E tests).
    """
    rows = []
    coarsest = None
    F = float(cfg.loads_N[-1])
    for factor in CONVERGENCE_FACTORS:
        if factor == 1.0:
            res = finest
        else:
            res = run_study(surface, scaled_config(cfg, factor), progress=False, keep_fields=False,
                            contact_modes=(cfg.report_contact,), loads_N=[F], tet=(tets or {}).get(factor))
            coarsest = coarsest or res
        rows.append(_row(res, cfg, F))
    for lm in LOAD_MODES:  # relative change of each quantity against the finest mesh
        ref = rows[-1][lm]
        for row in rows:
            row[lm]["rel_diff_to_finest"] = {k: abs(v - ref[k]) / abs(ref[k]) if ref[k] else 0.0
                                            for k, v in list(row[lm].items()) if k != "rel_diff_to_finest"}
    return rows, coarsest
