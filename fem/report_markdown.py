"""``report.md`` of ``python -m fem report``: the summary dictionary rendered as named sections."""

from __future__ import annotations

import numpy as np

from tacbase.markdown_table import markdown_table

from .load_study import StudyResult

MESHER_NOTE = ("Mesher: fTetWild (MPL-2.0, through pytetwild), the default because its licence is file-level copyleft "
               "only and it meshes imperfect CAD surfaces robustly; TetGen (AGPL-3.0) and gmsh (GPL-2.0+) are "
               "optional backends. It runs in a child process that is killed at a hard time limit.")
MATERIAL_NOTE = ("Material choice: the CAD marks the body as cast silicone, but with the silicone presets (E = "
                 "0.07-0.6 MPa) a 10 N load moves this body by a sizeable fraction of its own size, far outside "
                 "small-strain elasticity, so the default report uses printed TPU 95A; `--material dragon_skin_30` "
                 "or `ecoflex_00_30` runs the Taylor-Hood P2/P1 path, and the small-strain check below says whether "
                 "the result is usable.")


def render_markdown(s: dict, result: StudyResult) -> str:
    """The report text from the ``summary.json`` dictionary `s` and the study `result` it was made from."""
    sections = [_setup(s, result), _results_table(s), _ordering(s, result), _lateral_gap(s),
                _small_strain(s, result), _fields(s), _verification(s), _convergence(s), _timings(s),
                f"Regenerate: `python -m fem report --out reports/fem` (CAD: {s['cad_source']}).\n"]
    return "\n".join(sections)


def _setup(s: dict, result: StudyResult) -> str:
    """Material, formulation, mesh, solver, supports and loads."""
    mat, mesh, cm = s["material"], s["mesh"], s["sensor_contact"]
    th = ", Taylor-Hood u-p" if mesh["formulation"] == "P2P1" else ""
    n_cases = 2 * 2 * len(result.config.loads_N)
    return "\n".join([
        "# Fingertip FEM: sensor pressure vs load",
        "",
        f"Material **{mat['name']}** (E = {mat['E_MPa']:g} MPa, nu = {mat['nu']:g}; {mat['source']}). "
        f"Formulation **{mesh['formulation']}** (quadratic tetrahedra{th}); "
        f"mesh from {mesh['mesher']} at {mesh['edge_length_mm']:g} mm ({mesh['sensor_edge_length_mm']} mm around "
        f"the sensor face, {mesh['sensor_face_facets']} facets on it): {mesh['nodes']} nodes, {mesh['elements']} tets, "
        f"{mesh['dofs']} dofs, minimum radius-ratio quality {mesh['min_quality']:.3f}. Linear solver: "
        f"{s['solver']['linear']} ({s['solver']['factorisations']} factorisations for all {n_cases} load cases).",
        "",
        MESHER_NOTE,
        "",
        f"Supports: `{s['supports']['sensor']}` on the load button; `{', '.join(s['supports']['fixed'])}` held "
        f"(root on the sensor seat); side-panel faces unsupported (clearance gap). Loads: uniform traction on the "
        f"`fingertip` or `fingerpad` patch along its inward mean normal, 0 to {result.config.max_load_N:g} N in "
        f"{len(result.config.loads_N)} steps. **The contract block `modes` uses `{cm}` sensor contact**; "
        "`modes_by_contact` has both.",
        "",
        "![pressure vs load](pressure_load.png)",
        "",
        MATERIAL_NOTE,
        "",
    ])


def _results_table(s: dict) -> str:
    """One row per (load patch, contact mode) at the largest load."""
    headers = ["load patch", "contact", "sensor force [N]", "load to sensor", "mean p [kPa]", "p95 [kPa]",
               "peak [kPa]", "tension area", "max |u| [mm]", "von Mises max / p95 [kPa]", "gain [kPa/N]", "R^2",
               "equilibrium err"]
    rows = [[lm, c, f"{d['sensor_force_N'][-1]:.3f}", f"{d['load_fraction_to_sensor'][-1]:.1%}",
             f"{d['sensor_pressure_mean_kPa'][-1]:.1f}", f"{d['sensor_pressure_p95_kPa'][-1]:.1f}",
             f"{d['sensor_pressure_peak_kPa'][-1]:.1f}", f"{d['sensor_tension_fraction'][-1]:.1%}",
             f"{d['max_displacement_mm'][-1]:.3f}",
             f"{d['von_mises_max_kPa'][-1]:.0f} / {d['von_mises_p95_kPa'][-1]:.0f}",
             f"{d['gain_kPa_per_N']:.2f}", f"{d['r2']:.6f}", f"{d['max_equilibrium_error']:.1e}"]
            for c, modes in s["modes_by_contact"].items() for lm, d in modes.items()]
    return "## Results at the largest load\n\n" + markdown_table(headers, rows)


def _ordering(s: dict, result: StudyResult) -> str:
    """Whether the fingerpad gain exceeds the fingertip gain (the paper's ordering), and why."""
    g = s["gain_kPa_per_N"]
    n_tip = result.model.patch_normal("fingertip")
    normal_txt = f"({n_tip[0]:+.2f}, {n_tip[1]:+.2f}, {n_tip[2]:+.2f})"
    verdicts = ", ".join(f"{c}: **{'yes' if s['fingerpad_gain_exceeds_fingertip'][c] else 'no'}** "
                         f"({g[c]['fingerpad']:.1f} vs {g[c]['fingertip']:.1f} kPa/N)" for c in g)
    if all(s["fingerpad_gain_exceeds_fingertip"].values()):
        why = ("This geometry reproduces the paper's ordering (fingerpad gain higher): the fingerpad load acts "
               "over the transmission column and along the sensor axis, while the fingertip load points mostly "
               f"along the finger (its patch normal is {normal_txt}) and is carried largely by the clamped "
               "root in bending.")
    else:
        why = ("**This geometry does NOT reproduce the paper's ordering in every contact mode**; the fingertip "
               "patch orientation (``fingertip_min_angle_deg``) and the column position under the pad "
               "(``fingerpad_center_mm``) set how much of each load is funnelled onto the sensor axis.")
    return ("\nGain = least-squares slope of the mean sensor pressure (sensor force / sensor-face area) against "
            f"load. Fingerpad gain > fingertip gain: {verdicts}. {why}\n")


def _lateral_gap(s: dict) -> str:
    """Largest lateral motion of the faces looking at the side panels against the CAD clearance gap (mm)."""
    gap = s.get("panel_clearance_gap_mm")
    lat = max(d["panel_lateral_displacement_mm"][-1] for m in s["modes_by_contact"].values() for d in m.values())
    gap_txt = (f" The CAD clearance gap is {gap:g} mm, so the gap {'stays open' if lat < gap else 'CLOSES'} "
               f"(largest lateral motion {lat:.3f} mm)." if gap else "")
    moves = ", ".join(f"{lm} {c} {d['panel_lateral_displacement_mm'][-1]:.3f} mm"
                      for c, m in s["modes_by_contact"].items() for lm, d in m.items())
    return (f"Largest lateral displacement of the faces that look at the side panels: {moves}. The panels are not "
            f"modelled as supports, which is valid only while the gap stays open.{gap_txt}\n")


def _small_strain(s: dict, result: StudyResult) -> str:
    """Largest displacement against the body's smallest dimension: is linear elasticity a fair model?"""
    size = float(min(np.ptp(result.patched.mesh.p, axis=1)))
    umax = max(max(d["max_displacement_mm"]) for m in s["modes_by_contact"].values() for d in m.values())
    verdict = ("; linear elasticity is a fair model at this load." if umax / size < 0.1 else
               "; **that is beyond the small-strain range, so treat the numbers as qualitative** (a "
               "hyperelastic, large-deformation model would be needed).")
    return (f"Small-strain check: the largest displacement is {umax:.3f} mm, {umax / size:.1%} of the body's "
            f"smallest dimension ({size:.1f} mm){verdict}\n")


def _fields(s: dict) -> str:
    """The three field images and what results.vtu holds."""
    return "\n".join([
        f"## Fields (largest load, {s['sensor_contact']} contact)", "",
        "![total deformation](deformation.png)", "",
        "![von Mises stress](von_mises.png)", "",
        "![sensor-face pressure](sensor_pressure.png)", "",
        "`results.vtu` (ParaView) holds displacement, sensor pressure (point data) and element-mean von Mises "
        "(cell data) for every load case, plus `patch_id`.", "",
    ])


def _verification(s: dict) -> str:
    """Patch test, volume, cantilever, E-independence and linearity with their criteria."""
    v = s["verification"]
    vc = v["volume_conservation"]
    rows = [
        ["patch test (linear field on all boundary nodes, coarse fingertip mesh)",
         f"max rel. displacement error {v['patch_test']['displacement_error']:.1e}, von Mises spread "
         f"{v['patch_test']['von_mises_spread']:.1e}", "round-off"],
        ["volume conservation", f"tet volume {vc['tet_volume_mm3']:.2f} mm^3 vs surface "
         f"{vc['surface_volume_mm3']:.2f} mm^3 (rel. {vc['relative_difference']:.1e}), {vc['n_inverted']} inverted "
         "tets", "within mesher envelope, 0 inverted"],
        [f"cantilever vs Timoshenko ({v['cantilever']['formulation']}, 40x4x4 mm, nu 0.3, "
         f"{v['cantilever']['elements']} tets)", f"ratio {v['cantilever']['ratio']:.4f}", "0.98-1.02"],
    ]
    rows += [[f"E x10, bonded, {lm}: pressure / von Mises / displacement x E",
              f"{e['pressure_rel_diff']:.1e} / {e['von_mises_rel_diff']:.1e} / {e['displacement_scaling_error']:.1e}",
              "round-off"] for lm, e in v["modulus_independence"].items()]
    rows += [[f"linearity R^2, {c}", ", ".join(f"{lm} {x:.6f}" for lm, x in r.items()), ">= 0.99"]
             for c, r in v["linearity_r2"].items()]
    return "## Verification\n\n" + markdown_table(["check", "result", "criterion"], rows)


def _convergence(s: dict) -> str:
    """Largest-load pressures over the three mesh sizes."""
    conv = s["verification"]["convergence"]
    rows = []
    for row in conv:
        ta, tb = (f"{q['sensor_pressure_mean_kPa']:.1f} / {q['sensor_pressure_p95_kPa']:.1f} / "
                  f"{q['sensor_pressure_peak_kPa']:.0f}" for q in (row["fingertip"], row["fingerpad"]))
        hs_txt = "-" if row["sensor_edge_length_mm"] is None else f"{row['sensor_edge_length_mm']:.2f}"
        rows.append([f"{row['edge_length_mm']:.2f} / {hs_txt}", row["nodes"], row["elements"], row["dofs"], ta, tb])
    headers = ["edge / at sensor [mm]", "nodes", "tets", "dofs", "fingertip mean / p95 / peak [kPa]",
               "fingerpad mean / p95 / peak [kPa]"]
    return (f"\nMesh convergence ({s['sensor_contact']} contact, {conv[0]['load_N']:g} N):\n\n"
            + markdown_table(headers, rows)
            + "\nThe peak sits at the edge of the sensor face, where the stress is singular; it is reported "
              "but does not converge, which is why the 95th percentile is given beside it.\n")


def _timings(s: dict) -> str:
    """Wall time of each step."""
    rows = [[k, f"{val:.2f}" if isinstance(val, float) else val] for k, val in s["timings_s"].items()]
    return ("## Timings (s)\n\nThe three mesh sizes are meshed concurrently (one fTetWild child each), so "
            "`study_mesh` is that shared wall time; `report_total` is the end-to-end wall time on this machine, "
            "which other jobs may have been sharing.\n\n" + markdown_table(["step", "s"], rows))
