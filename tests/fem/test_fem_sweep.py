"""The design sweep: grid validation before any work, a small run end to end, resume, a hung mesher or a dying
worker failing only its point, Ctrl-C keeping finished rows, and the Dask LocalCluster giving the same rows as the
process pool."""

import functools
import json
import os

import pytest

from fem.cli import main
from fem.sweep import engines, store
from fem.sweep.grid import CONFIRM_POINTS, MAX_POINTS, GridError, check_size, parse_grid, point_hash
from fem.sweep.run import SETTINGS

# one feasible coarse point (uniform 6 mm mesh, a loose fTetWild envelope: fast) and one the CAD refuses
SMALL_GRID = """
[cad.body]
pad_thickness_mm = [6.0, 1.0]
[fem]
material = ["tpu_95a"]
edge_length_mm = [6.0]
sensor_edge_length_mm = [0.0]
envelope_rel = [3e-3]
"""
CONTRACT_COLUMNS = {"point_id", "status", "error", "body.pad_thickness_mm", "fem.material",
                    "gain_fingertip_kpa_per_n", "gain_fingerpad_kpa_per_n", "r2_min", "max_displacement_mm",
                    "seconds"}


@pytest.mark.parametrize("grid, match", [
    ({}, "the grid is empty"),
    ({"cad": {}}, "names no parameter"),
    ({"cad": {"bodyy": {"width_mm": [16.0]}}}, r"unknown CAD section \[cad.bodyy\]"),
    ({"cad": {"body": {"width": [16.0]}}}, "unknown parameter cad.body.width"),
    ({"cad": {"body": {"tip_segments": [2.5]}}}, r"body.tip_segments\[0\] = 2.5: expected an integer"),
    ({"cad": {"body": {"pad_thickness_mm": ["4 mm"]}}}, "expected a number"),
    ({"cad": {"body": {"pad_thickness_mm": []}}}, "at least one value"),
    ({"cad": {"body": {"pad_thickness_mm": {"min": 8.0, "max": 4.0}}}}, "min < max"),
    ({"cad": {"body": {"pad_thickness_mm": {"lo": 4.0}}}}, "range table"),
    ({"cad": {"body": {"process": {"min": 1, "max": 2}}}}, "range needs a numeric field"),
    ({"cad": {"gripper": {"preset": ["nope"]}}}, "preset names from"),
    ({"fem": {"material": ["steel"]}}, "expected one of"),
    ({"fem": {"edge_length_mm": [0.01]}}, r"a value in \[0.5, 20.0\]"),
    ({"fem": {"solver": ["x"]}}, "unknown FEM option fem.solver"),
    ({"fem": {"envelope_rel": [0.5]}}, r"fem.envelope_rel\[0\] = 0.5: expected a value in"),
    ({"sweep": {}}, "unknown table"),
])
def test_bad_grids_are_named_errors(grid, match):
    with pytest.raises(GridError, match=match):
        parse_grid(grid, "g.toml")


def test_grid_size_limits_and_samples():
    big = parse_grid({"cad": {"body": {"pad_thickness_mm": [4.0 + 0.01 * i for i in range(100)],
                                       "width_mm": [14.0 + 0.01 * i for i in range(100)]}},
                      "fem": {"material": ["tpu_95a", "pla"]}}, "g.toml")
    with pytest.raises(GridError, match=f"more than {CONFIRM_POINTS:,}.*--yes"):
        check_size(big, None, yes=False)
    assert check_size(big, None, yes=True) == 20_000
    huge = parse_grid({"cad": {"body": {"pad_thickness_mm": [4.0 + 0.001 * i for i in range(1000)],
                                        "width_mm": [14.0 + 0.001 * i for i in range(1000)]}}}, "g.toml")
    with pytest.raises(GridError, match=f"limit of {MAX_POINTS:,}"):
        check_size(huge, None, yes=True)
    ranged = parse_grid({"cad": {"body": {"pad_thickness_mm": {"min": 4.0, "max": 8.0}, "tip_segments": [4, 8]}}},
                        "g.toml")
    with pytest.raises(GridError, match="ranges need --samples"):
        check_size(ranged, None, yes=False)
    pts = ranged.points(samples=8, seed=1)
    assert len(pts) == 8 and all(4.0 <= p["body.pad_thickness_mm"] <= 8.0 for p in pts)
    assert sorted({p["body.tip_segments"] for p in pts}) == [4, 8]  # stratified over the list
    assert pts == ranged.points(samples=8, seed=1)


def test_cli_bad_grid_or_out_exits_3_before_any_work(tmp_path, capsys):
    grid = tmp_path / "g.toml"
    grid.write_text("[cad.body]\nwidth = [16.0]\n")
    assert main(["sweep", "--grid", str(grid), "--out", str(tmp_path / "o")]) == 3
    assert "unknown parameter cad.body.width" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    grid.write_text(SMALL_GRID)
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("x\n")
    assert main(["sweep", "--grid", str(grid), "--out", str(mine)]) == 3
    assert "no toolkit command wrote" in capsys.readouterr().err
    assert main(["sweep", "--grid", str(grid), "--out", "/proc/fem_sweep_out"]) == 3
    assert main(["sweep", "--grid", str(grid), "--out", str(tmp_path / "o"), "--ray", "auto"]) == 3
    assert "Dask" in capsys.readouterr().err
    assert main(["sweep", "--grid", str(grid), "--out", str(tmp_path / "o"), "--objective", "max:nope"]) == 3
    assert main(["sweep", "--grid", str(grid), "--out", str(tmp_path / "o"), "--samples", "2", "--seed", "-5"]) == 3
    assert "--seed -5: expected a non-negative integer" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


@pytest.fixture(scope="module")
def small_sweep(tmp_path_factory):
    base = tmp_path_factory.mktemp("sweep")
    grid = base / "grid.toml"
    grid.write_text(SMALL_GRID)
    out = base / "out"
    assert main(["sweep", "--grid", str(grid), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    return grid, out


def test_sweep_writes_the_contract_files_and_rows(small_sweep):
    import pyarrow.parquet as pq

    _, out = small_sweep
    for name in ("sweep.parquet", "sweep.csv", "sweep.md", "pareto.png", "sensitivity.png", "verification.json"):
        assert (out / name).stat().st_size > 0, name
    table = pq.read_table(out / "sweep.parquet").to_pylist()
    assert CONTRACT_COLUMNS <= set(table[0])
    by_status = {r["status"]: r for r in table}
    assert set(by_status) == {"ok", "infeasible"}
    ok, bad = by_status["ok"], by_status["infeasible"]
    assert ok["gain_fingerpad_kpa_per_n"] > ok["gain_fingertip_kpa_per_n"] > 0
    assert ok["r2_min"] >= 0.99 and ok["error"] is None and ok["seconds"] > 0
    assert "body.pad_thickness_mm = 1.0" in bad["error"] and bad["gain_fingertip_kpa_per_n"] is None
    v = json.loads((out / "verification.json").read_text())
    assert v["patch_test_displacement_error"] < 1e-9 and abs(v["cantilever_ratio_to_timoshenko"] - 1) < 0.02
    assert "within a factor 2" in (out / "sweep.md").read_text()
    assert (out / "sweep.csv").read_text().splitlines()[0].startswith("point_id,status,error,")


def test_top_writes_the_cad_of_the_ranked_designs(small_sweep, tmp_path):
    from fem.sweep.run import _write_top

    _, out = small_sweep
    ok = [r for r in store.read_rows(out).values() if r["status"] == "ok"]
    (dest,) = _write_top(tmp_path, ok, 1)
    assert dest.endswith(f"top/01_{ok[0]['point_id']}")
    design = (tmp_path / "top" / f"01_{ok[0]['point_id']}" / "design.toml").read_text()
    assert "pad_thickness_mm = 6.0" in design
    assert (tmp_path / "top" / f"01_{ok[0]['point_id']}" / "contact_body.stl").stat().st_size > 0


def test_rerun_skips_finished_points(small_sweep, capsys):
    grid, out = small_sweep
    before = {p.name: p.stat().st_mtime_ns for p in (out / "points").iterdir()}
    assert main(["sweep", "--grid", str(grid), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    assert "0 solved now" in capsys.readouterr().out
    assert {p.name: p.stat().st_mtime_ns for p in (out / "points").iterdir()} == before


def test_hung_mesher_fails_only_its_point():
    hang = {"body.pad_thickness_mm": 6.0, "fem.material": "tpu_95a", "fem.edge_length_mm": 6.0,
            "fem.sensor_edge_length_mm": 0.0}
    bad = {"body.pad_thickness_mm": 1.0, "fem.material": "tpu_95a"}
    tasks = [{"points": [["hang", hang]], "settings": {**SETTINGS, "mesh_timeout_s": 1e-3}, "verify": False},
             {"points": [["bad", bad]], "settings": SETTINGS, "verify": False}]
    rows = []
    engines.run_local(tasks, 2, lambda r: rows.extend(r["rows"]))
    status = {r["point_id"]: (r["status"], r["error"]) for r in rows}
    assert status["hang"][0] == "failed" and "hard limit" in status["hang"][1]
    assert status["bad"][0] == "infeasible"


# three points the CAD refuses (fast: no mesh, no solve), one task each
REFUSED_GRID = "[cad.body]\npad_thickness_mm = [1.0, 1.5, 2.0]\n[fem]\nmaterial = [\"tpu_95a\"]\n"


def _evaluate_or_die(task):
    """A worker's task function whose process dies outright (no exception, no cleanup) on the 1.5 mm pad."""
    if any(p.get("body.pad_thickness_mm") == 1.5 for _, p in task["points"]):
        os._exit(7)
    return engines.evaluate_task(task)


def _rows_by_pad(out):
    return {r["body.pad_thickness_mm"]: r for r in store.read_rows(out).values()}


def test_dying_worker_fails_only_its_point_and_a_rerun_resumes(tmp_path, monkeypatch, capsys):
    grid = tmp_path / "grid.toml"
    grid.write_text(REFUSED_GRID)
    out = tmp_path / "out"
    # the parent's engine runs the dying task function in its spawned workers (imported there by name)
    monkeypatch.setattr("fem.sweep.run.run_local", functools.partial(engines.run_local, task_fn=_evaluate_or_die))
    assert main(["sweep", "--grid", str(grid), "--out", str(out), "--workers", "2", "--quiet"]) == 0
    rows = _rows_by_pad(out)
    assert rows[1.5]["status"] == "failed" and "worker process died" in rows[1.5]["error"]
    # the other points -- one of them in flight beside the dying one -- finished normally
    assert rows[1.0]["status"] == rows[2.0]["status"] == "infeasible"
    before = {p.name: p.stat().st_mtime_ns for p in (out / "points").iterdir()}
    monkeypatch.undo()
    capsys.readouterr()
    assert main(["sweep", "--grid", str(grid), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    assert "1 solved now" in capsys.readouterr().out  # only the failed point ran again
    rows = _rows_by_pad(out)
    assert rows[1.5]["status"] == "infeasible"
    after = {p.name: p.stat().st_mtime_ns for p in (out / "points").iterdir()}
    assert {k: v for k, v in after.items() if k in before and rows[1.5]["point_id"] not in k} == {
        k: v for k, v in before.items() if rows[1.5]["point_id"] not in k}


def test_ctrl_c_keeps_finished_rows_and_the_rerun_completes(tmp_path, monkeypatch, capsys):
    grid = tmp_path / "grid.toml"
    grid.write_text(REFUSED_GRID)
    out = tmp_path / "out"
    real_write = store.write_row

    def write_then_interrupt(o, row):
        real_write(o, row)
        raise KeyboardInterrupt  # as Ctrl-C arriving right after the first row was stored

    monkeypatch.setattr(store, "write_row", write_then_interrupt)
    assert main(["sweep", "--grid", str(grid), "--out", str(out), "--workers", "1", "--quiet"]) == 130
    kept = store.read_rows(out)
    assert len(kept) == 1 and next(iter(kept.values()))["status"] == "infeasible"
    assert not (out / "sweep.parquet").exists()  # no tables from a half-run sweep
    monkeypatch.undo()
    capsys.readouterr()
    assert main(["sweep", "--grid", str(grid), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    assert "2 solved now" in capsys.readouterr().out
    assert len(store.read_rows(out)) == 3 and (out / "sweep.parquet").exists()


def test_dask_local_cluster_gives_the_same_rows(small_sweep, tmp_path):
    distributed = pytest.importorskip("distributed")
    grid, out = small_sweep
    dask_out = tmp_path / "dask"
    # an in-process LocalCluster (threads) reached by its scheduler address, as a remote cluster would be;
    # `--dask local` starts the same cluster with worker processes
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        assert main(["sweep", "--grid", str(grid), "--out", str(dask_out), "--dask", cluster.scheduler_address,
                     "--quiet"]) == 0
    pool = {r["point_id"]: r for r in store.read_rows(out).values()}
    dask = {r["point_id"]: r for r in store.read_rows(dask_out).values()}
    assert set(pool) == set(dask)
    for pid, a in pool.items():
        b = dask[pid]
        assert (a["status"], a["error"], a["body.pad_thickness_mm"]) == (b["status"], b["error"],
                                                                          b["body.pad_thickness_mm"])
        if a["status"] == "ok":
            # a seeded mesh is the same mesh in any engine, so the numbers agree to round-off; unseeded (no C
            # compiler for the seed shim) two fTetWild meshes of one point differ by a few percent
            rel = 1e-9 if a["mesh_seeded"] and b["mesh_seeded"] else 0.15
            for key in ("gain_fingertip_kpa_per_n", "gain_fingerpad_kpa_per_n", "mesh_tets"):
                assert b[key] == pytest.approx(a[key], rel=rel), key
    assert point_hash({"body.pad_thickness_mm": 6.0}, SETTINGS) != point_hash({"body.pad_thickness_mm": 6.0},
                                                                              {**SETTINGS, "n_steps": 12})
