import json

from tacmamba.accuracy_benchmark import run_benchmark


def test_tiny_bench_accuracy_writes_contract(tmp_path):
    rep = run_benchmark("button", models=("lstm", "tacmamba"), seeds=1, history=600, eval_episodes=1,
                        latency_steps=3, out_dir=tmp_path, tiny=True, progress=False)
    data = json.loads((tmp_path / "encoder_accuracy.json").read_text())
    assert data["task"] == "button" and data["history"] == 600
    assert [r["model"] for r in data["results"]] == ["lstm", "tacmamba"]
    for r in data["results"]:
        for k, typ in (("model", str), ("accuracy", float), ("accuracy_std", float), ("seeds", int),
                       ("params", int), ("median_us", float), ("peak_mem_mb", float)):
            assert isinstance(r[k], typ), k
        assert 0 <= r["accuracy"] <= 1 and r["median_us"] > 0 and r["params"] > 1000
    md = (tmp_path / "encoder_table.md").read_text()
    assert "| TacMamba |" in md and "| Single-LSTM |" in md
    assert rep["results"][0]["seeds"] == 1


def test_tiny_bench_accuracy_leave_switches_out_column(tmp_path):
    from tacmamba.cli import main
    assert main(["bench-accuracy", "--models", "tacmamba", "--seeds", "1", "--history", "600", "--eval-episodes", "1",
                 "--latency-steps", "3", "--out", str(tmp_path), "--tiny", "--jobs", "1", "--leave-switches-out",
                 "--quiet"]) == 0
    data = json.loads((tmp_path / "encoder_accuracy.json").read_text())
    r = data["results"][0]
    assert 0 <= r["accuracy_leave_switches_out"] <= 1 and len(r["accuracy_leave_switches_out_per_seed"]) == 1
    assert "held-out switches" in data["protocol"]["switches"] and "--leave-switches-out" in data["command"]
    md = (tmp_path / "encoder_table.md").read_text()
    assert "Acc. held-out switches" in md and "| TacMamba |" in md
    assert main(["bench-accuracy", "--task", "fries", "--models", "tacmamba", "--out", str(tmp_path / "f"), "--tiny",
                 "--leave-switches-out", "--quiet"]) == 3
