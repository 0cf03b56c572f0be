"""Integration with the real CAD output: the report on a coarse mesh, contract keys, physics checks, the
staged output directory, and one pinned number."""

import json

import pytest

from fem.load_study import StudyConfig
from fem.report import REPORT_COMMAND, build_default_cad, run_report
from tacbase.atomic_output import OutputError, read_manifest, verify_manifest

MODE_KEYS = {"loads_N", "sensor_force_N", "sensor_pressure_mean_kPa", "sensor_pressure_peak_kPa",
             "sensor_pressure_p95_kPa", "sensor_tension_fraction", "max_displacement_mm", "von_mises_max_kPa",
             "gain_kPa_per_N", "r2", "max_equilibrium_error"}
# the coarse test mesh: 3 mm (1 mm at the sensor face) with the wider 3e-3 envelope, the sweep's default mesh
TEST_CONFIG = StudyConfig(edge_length_mm=3.0, sensor_edge_length_mm=1.0, mesh_envelope_rel=3e-3)


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    base = tmp_path_factory.mktemp("fem")
    cad = build_default_cad(base / "cad")
    out = base / "report"
    summary = run_report(cad, out, TEST_CONFIG, progress=False)
    return out, summary, cad


def test_report_files_and_contract_keys(report):
    out, summary, _ = report
    for name in ("pressure_load.png", "deformation.png", "von_mises.png", "sensor_pressure.png", "results.vtu",
                 "summary.json", "report.md"):
        assert (out / name).stat().st_size > 0, name
    s = json.loads((out / "summary.json").read_text())
    assert s == json.loads(json.dumps(summary))
    assert {"material", "mesh", "sensor_contact", "modes", "verification", "timings_s"} <= set(s)
    assert {"name", "E_MPa", "nu"} <= set(s["material"])
    assert {"nodes", "elements", "order", "formulation", "min_quality"} <= set(s["mesh"])
    assert s["mesh"]["order"] == 2 and s["mesh"]["formulation"] in ("P2", "P2P1")
    assert s["sensor_contact"] in ("bonded", "unilateral")
    assert set(s["modes"]) == {"fingertip", "fingerpad"}
    for d in s["modes"].values():
        assert MODE_KEYS <= set(d)
        assert len(d["loads_N"]) >= 11 and d["loads_N"][0] == 0.0 and d["loads_N"][-1] == 10.0
    assert {"patch_test_error", "cantilever_ratio_to_timoshenko", "convergence"} <= set(s["verification"])
    assert len(s["verification"]["convergence"]) == 3
    assert "## Verification" in (out / "report.md").read_text()


def test_report_directory_is_whole_and_owned(report):
    out, _, cad = report
    assert read_manifest(out)["command"] == REPORT_COMMAND
    assert verify_manifest(out) == []
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]  # no staging directory left
    with pytest.raises(OutputError, match="is also an input"):
        run_report(cad, cad, TEST_CONFIG, progress=False)  # a report never lands on its CAD input


def test_report_physics(report):
    _, s, _ = report
    for contact, modes in s["modes_by_contact"].items():
        for lm, d in modes.items():
            assert d["max_equilibrium_error"] <= 1e-6, (contact, lm)
            assert d["r2"] >= 0.99, (contact, lm)
            assert 0 < d["load_fraction_to_sensor"][-1] <= 1.0 + 1e-9
        assert s["fingerpad_gain_exceeds_fingertip"][contact]
    assert s["modes_by_contact"]["unilateral"]["fingertip"]["sensor_tension_fraction"][-1] == 0.0
    assert s["modes_by_contact"]["bonded"]["fingertip"]["sensor_tension_fraction"][-1] > 0.0
    v = s["verification"]
    assert v["patch_test_error"] < 1e-9
    assert abs(v["cantilever_ratio_to_timoshenko"] - 1) < 0.02
    assert v["volume_conservation"]["n_inverted"] == 0
