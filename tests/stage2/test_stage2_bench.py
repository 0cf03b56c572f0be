"""The Stage-2 bench through its CLI: a tiny run pinned to its numbers, the report contract, and the earlier
report checked before any training."""

import json
import re

import pytest

from stage2 import bench
from stage2.cli import main
from stage2.errors import Stage2Error
from stage2.report import load_earlier_report, merge_rows

TINY = ["bench", "--task", "button", "--demos", "12", "--steps", "5,10", "--positions", "3", "--trials", "1",
        "--seeds", "2", "--width", "16", "--max-steps", "25", "--encoder", "random", "--quiet"]


def _strict_json(path):
    def refuse(name):
        raise AssertionError(f"{path}: {name} is not JSON")

    return json.loads(path.read_text(), parse_constant=refuse)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("stage2")
    assert main([*TINY, "--out", str(out)]) == 0
    return out


def test_tiny_run_pinned_numbers(tiny_run):
    """Regression pin: 12 expert demos at 1 Hz, a seeded random encoder, 5 and 10 behaviour-cloning steps, 2 seeds."""
    rep = _strict_json(tiny_run / "stage2.json")
    run = rep["runs"]["button"]
    assert run["demo_steps"] == 201 and run["ticks_per_decision"] == 100
    assert run["expert_on_eval_episodes"] == {"global_success": 1.0, "atomic_success": 1.0}
    loss = {(r["variant"], r["train_steps"]): r["train_loss_last100"] for r in rep["results"] if r["train_steps"]}
    assert loss == pytest.approx(PINNED_LOSS, rel=1e-5)


PINNED_LOSS = {  # mean over the two training seeds
    ("true_state", 5): 1.61237015, ("true_state", 10): 1.52148849,
    ("vision_only", 5): 1.72743443, ("vision_only", 10): 1.63385896,
    ("tactile_uniform", 5): 1.63817327, ("tactile_uniform", 10): 1.54365277,
    ("tactile_phase_uniform", 5): 1.69186951, ("tactile_phase_uniform", 10): 1.64873754}


def test_report_contract(tiny_run):
    rep = _strict_json(tiny_run / "stage2.json")
    assert rep["episodes"] == 3
    assert {r["variant"] for r in rep["results"]} == set(bench.VARIANTS)
    for r in rep["results"]:
        assert r["task"] == "button" and r["train_steps"] in ((0,) if r["variant"] == "expert" else (5, 10))
        assert 0 <= r["global_success"] <= 1 and 0 <= r["atomic_success"] <= 1
        assert r["policy_hz"] == 1 and r["seed"] == 0
        lo, hi = r["ci95_global"]
        assert isinstance(lo, float) and 0 <= lo <= r["global_success"] <= hi <= 1
        if r["variant"] != "expert":
            assert r["training_seeds"] == [0, 1] and len(r["per_seed_global"]) == 2 and r["episodes"] == 6
    run = rep["runs"]["button"]
    assert run["command"].startswith("python -m stage2 bench --task button --steps 5,10")
    assert set(run["segmentation_boundary_f1"]) == {"force", "events"}
    assert run["sample_efficiency"]["target_global"] == 0.8 and "loadavg_start" in run
    assert (tiny_run / "stage2_success.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "| button | 1 | tactile_uniform | 10 |" in (tiny_run / "stage2.md").read_text()
    assert sorted(p.name for p in tiny_run.iterdir()) == ["stage2.json", "stage2.md", "stage2_success.png"]


def _no_training(monkeypatch):
    def refuse(*a, **k):
        raise AssertionError("training started before the earlier report was checked")

    monkeypatch.setattr(bench, "record_expert_demos", refuse)


@pytest.mark.parametrize("text, named", [
    ("{not json", "not JSON"),
    ("[1, 2]", "the top level"),
    ('{"episodes": "2", "results": []}', "episodes"),
    ('{"episodes": 3, "results": [{"task": "rope", "variant": "vision_only", "train_steps": 5, '
     '"global_success": 0, "atomic_success": 0}]}', r"results\[0\]\.task"),
    ('{"episodes": 3, "results": [{"task": "button", "variant": "vision_only", "train_steps": 5, '
     '"global_success": 1.5, "atomic_success": 0}]}', r"results\[0\]\.global_success"),
    ('{"episodes": 3, "results": [{"task": "button", "variant": "expert", "train_steps": -1, '
     '"global_success": 1, "atomic_success": 1}]}', r"results\[0\]\.train_steps"),
    ('{"episodes": 50, "results": []}', "episodes is 50, this run evaluates 3"),
])
def test_malformed_earlier_report_is_a_named_error_before_training(tmp_path, monkeypatch, capsys, text, named):
    _no_training(monkeypatch)
    (tmp_path / "stage2.json").write_text(text)
    assert main([*TINY, "--out", str(tmp_path)]) == 3
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "stage2.json" in err
    assert re.search(named, err), err
    assert (tmp_path / "stage2.json").read_text() == text  # the earlier report is left as it was


def test_unwritable_out_is_refused_before_training(monkeypatch, capsys):
    _no_training(monkeypatch)
    assert main([*TINY, "--out", "/proc/no/such/dir"]) == 3
    assert capsys.readouterr().err.startswith("error: --out /proc/no/such/dir: cannot write in /proc")


def test_merge_replaces_only_the_tasks_rows(tmp_path):
    row = {"variant": "vision_only", "train_steps": 5, "global_success": 0.5, "atomic_success": 0.5, "policy_hz": 1}
    path = tmp_path / "stage2.json"
    path.write_text(json.dumps({"episodes": 2, "results": [{**row, "task": "fries"}, {**row, "task": "button"},
                                                           {**row, "task": "button", "policy_hz": 10}],
                                "runs": {"fries": {"n": 1}, "button": {"n": 1}, "button@10Hz": {"n": 1}}}))
    merged = merge_rows(load_earlier_report(path, 2), "button", [{**row, "task": "button", "global_success": 1.0}],
                        {"n": 2}, policy_hz=1)
    assert [(r["task"], r["policy_hz"], r["global_success"]) for r in merged["results"]] == [
        ("button", 1, 1.0), ("button", 10, 0.5), ("fries", 1, 0.5)]
    assert merged["runs"] == {"fries": {"n": 1}, "button": {"n": 2}, "button@10Hz": {"n": 1}}
    assert load_earlier_report(path, 50, overwrite=True) == {"episodes": 50, "results": [], "runs": {}}
    with pytest.raises(Stage2Error, match="--overwrite"):
        load_earlier_report(path, 50)


def test_usage_errors_exit_2(tmp_path, capsys):
    assert main(["bench", "--task", "button"]) == 2                       # --out is required
    assert main([*TINY, "--out", str(tmp_path), "--steps", "10,5"]) == 2  # not ascending
    assert main([*TINY, "--out", str(tmp_path), "--policy-hz", "5"]) == 2  # not a supported rate
    assert main([*TINY, "--out", str(tmp_path), "--demos", "5"]) == 2     # below 10
    assert "--demos: 5 is outside [10," in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_python_m_stage2_help_smoke():
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "stage2", "bench", "--help"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0 and "--out DIR" in r.stdout
