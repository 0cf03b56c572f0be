"""The Stage-2 bench through its CLI: a tiny run pinned to its numbers, the report contract, and the earlier
report checked before any training."""

import json
import re

import pytest

from stage2 import bench
from stage2.cli import main
from stage2.errors import Stage2Error
from stage2.report import load_earlier_report, merge_rows

TINY = ["bench", "--task", "button", "--demos", "12", "--steps", "5,10", "--positions", "2", "--trials", "1",
        "--width", "16", "--max-steps", "40", "--quiet"]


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
    """Regression pin: 12 expert demos (310 steps), a seeded random encoder, 5 and 10 behaviour-cloning steps."""
    rep = _strict_json(tiny_run / "stage2.json")
    run = rep["runs"]["button"]
    assert run["demo_steps"] == 310
    assert run["mean_phases_per_demo"] == pytest.approx(9.416666666666666, abs=1e-12)
    assert run["expert_on_eval_episodes"] == {"global_success": 1.0, "atomic_success": 1.0}
    loss = {(r["variant"], r["train_steps"]): r["train_loss_last100"] for r in rep["results"]}
    assert loss == pytest.approx({
        ("vision_only", 5): 1.72670572, ("vision_only", 10): 1.66870168,
        ("tactile_uniform", 5): 1.72649043, ("tactile_uniform", 10): 1.66327639,
        ("tactile_phase_uniform", 5): 1.73252735, ("tactile_phase_uniform", 10): 1.66384524}, rel=1e-5)


def test_report_contract(tiny_run):
    rep = _strict_json(tiny_run / "stage2.json")
    assert rep["episodes"] == 2
    assert {r["variant"] for r in rep["results"]} == set(bench.VARIANTS)
    for r in rep["results"]:
        assert r["task"] == "button" and r["train_steps"] in (5, 10)
        assert 0 <= r["global_success"] <= 1 and 0 <= r["atomic_success"] <= 1
    assert rep["runs"]["button"]["command"].startswith("python -m stage2 bench --task button --steps 5,10")
    assert (tiny_run / "stage2_success.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "| button | tactile_uniform | 10 |" in (tiny_run / "stage2.md").read_text()
    assert sorted(p.name for p in tiny_run.iterdir()) == ["stage2.json", "stage2.md", "stage2_success.png"]


def _no_training(monkeypatch):
    def refuse(*a, **k):
        raise AssertionError("training started before the earlier report was checked")

    monkeypatch.setattr(bench, "record_expert_demos", refuse)


@pytest.mark.parametrize("text, named", [
    ("{not json", "not JSON"),
    ("[1, 2]", "the top level"),
    ('{"episodes": "2", "results": []}', "episodes"),
    ('{"episodes": 2, "results": [{"task": "cloth", "variant": "vision_only", "train_steps": 5, '
     '"global_success": 0, "atomic_success": 0}]}', r"results\[0\]\.task"),
    ('{"episodes": 2, "results": [{"task": "button", "variant": "vision_only", "train_steps": 5, '
     '"global_success": 1.5, "atomic_success": 0}]}', r"results\[0\]\.global_success"),
    ('{"episodes": 50, "results": []}', "episodes is 50, this run evaluates 2"),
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
    row = {"variant": "vision_only", "train_steps": 5, "global_success": 0.5, "atomic_success": 0.5}
    path = tmp_path / "stage2.json"
    path.write_text(json.dumps({"episodes": 2, "results": [{**row, "task": "fries"}, {**row, "task": "button"}],
                                "runs": {"fries": {"n": 1}, "button": {"n": 1}}}))
    merged = merge_rows(load_earlier_report(path, 2), "button", [{**row, "task": "button", "global_success": 1.0}],
                        {"n": 2})
    assert [(r["task"], r["global_success"]) for r in merged["results"]] == [("button", 1.0), ("fries", 0.5)]
    assert merged["runs"] == {"fries": {"n": 1}, "button": {"n": 2}}
    assert load_earlier_report(path, 50, overwrite=True) == {"episodes": 50, "results": [], "runs": {}}
    with pytest.raises(Stage2Error, match="--overwrite"):
        load_earlier_report(path, 50)


def test_usage_errors_exit_2(tmp_path, capsys):
    assert main(["bench", "--task", "button"]) == 2                       # --out is required
    assert main([*TINY, "--out", str(tmp_path), "--steps", "10,5"]) == 2  # not ascending
    assert main([*TINY, "--out", str(tmp_path), "--demos", "5"]) == 2     # below 10
    assert "--demos: 5 is outside [10," in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_python_m_stage2_help_smoke():
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "stage2", "bench", "--help"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0 and "--out DIR" in r.stdout
