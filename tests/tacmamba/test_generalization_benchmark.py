"""bench-generalization: the contract files, the failure kinds, checkpoint evaluation, refused inputs."""

import json
import math

import numpy as np
import pytest

from tacmamba.cli import main
from tacmamba.generalization_benchmark import FAILURE_KINDS, ScoredEpisode, score_split

TINY = ["--tiny", "--test-episodes", "2", "--ticks", "600", "--quiet"]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("gen") / "run"
    assert main(["bench-generalization", "--out", str(out), "--save-checkpoint", *TINY]) == 0
    return out


def test_writes_the_contract(tiny_run):
    rep = json.loads((tiny_run / "generalization.json").read_text())
    names = [s["name"] for s in rep["splits"]]
    for want in ("in_distribution", "leave_switches_out", "independent_all_switches", "out_of_range_slow"):
        assert want in names
    for s in rep["splits"]:
        assert s["model"] == "tacmamba"
        assert 0 <= s["count_accuracy"] <= 1 and 0 <= s["final_count_accuracy"] <= 1
        assert math.isfinite(s["count_accuracy"])
        assert set(FAILURE_KINDS) <= set(s["failures"])
    md = (tiny_run / "generalization.md").read_text()
    assert "| leave_switches_out | tacmamba |" in md and "python -m tacmamba bench-generalization" in md
    assert not set(rep["switch_split"]["test_tactile"]) & set(rep["switch_split"]["train_tactile"])
    assert "Wrong presses / presses, by the true count before the press" in md
    env = rep["environment"]
    assert env["torch"] and env["numpy"] and env["torch_cpu_capability"] and f"torch {env['torch']}" in md


def test_evaluates_a_checkpoint_without_training(tiny_run, tmp_path, capsys):
    out = tmp_path / "ck"
    assert main(["bench-generalization", "--out", str(out), "--checkpoint", str(tiny_run / "tacmamba.ckpt"),
                 *TINY]) == 0
    rep = json.loads((out / "generalization.json").read_text())
    first = json.loads((tiny_run / "generalization.json").read_text())
    assert rep["models"]["tacmamba"]["checkpoint"].endswith("tacmamba.ckpt")
    # the same trained model on the same test episodes scores the same
    assert [s["count_accuracy"] for s in rep["splits"]] == [s["count_accuracy"] for s in first["splits"]]


def test_refuses_an_earlier_run_and_a_non_causal_model(tiny_run, tmp_path, capsys):
    assert main(["bench-generalization", "--out", str(tiny_run), *TINY]) == 3
    assert "--overwrite" in capsys.readouterr().err
    assert main(["bench-generalization", "--out", str(tmp_path / "b"), "--models", "bilstm", *TINY]) == 3
    assert "bilstm" in capsys.readouterr().err and not (tmp_path / "b").exists()


def test_failure_kinds_per_press():
    count = np.zeros(100, np.int64)
    count[15:] = 1                         # a tactile click at tick 15; ticks 40-60 a linear press
    ep = ScoredEpisode(np.zeros(100, np.float32), count, [(10, 30, False, 1), (40, 60, True, 0), (70, 90, False, 1)])
    count[75:] = 2
    pred = np.zeros((1, 100), np.int64)
    pred[0, 16:] = 2                       # the click counted twice
    pred[0, 45:] = 3                       # the linear press counted
    # the third click is missed: the prediction stays at 3, the truth reaches 2
    s = score_split(pred, [ep], n_count=8)
    assert s["failures"] == {"linear_press_counted": 1, "double_count": 1, "missed_click": 1,
                             "unclicked_press_counted": 0}
    assert s["presses"] == 3 and s["linear_presses"] == 1 and s["clicks"] == 2 and s["clicked_presses"] == 2
    assert s["final_count_accuracy"] == 0.0 and 0 < s["count_accuracy"] < 1
    # keyed by the true count when the press starts: 0 before the first, 1 before the other two
    assert s["press_errors_by_count_before"] == {"0": {"presses": 1, "wrong": 1}, "1": {"presses": 2, "wrong": 2}}


def test_out_of_range_splits_lie_outside_the_training_ranges():
    from tacmamba.generalization_benchmark import OOD_FAST_HARD, OOD_SENSOR, OOD_SLOW, training_ranges
    r = training_ranges()
    assert r["press_speed_mm_s"][0] >= OOD_SLOW.press_speed_mm_s[1]
    assert r["press_speed_mm_s"][1] <= OOD_FAST_HARD.press_speed_mm_s[0]
    assert r["release_speed_mm_s"][0] >= OOD_SLOW.release_speed_mm_s[1]
    assert r["release_speed_mm_s"][1] <= OOD_FAST_HARD.release_speed_mm_s[0]
    assert r["dwell_s"][1] <= OOD_SLOW.dwell_s[0]
    assert r["peak_force_N"][1] <= OOD_FAST_HARD.peak_force_N[0]
    assert r["lowpass_hz_per_stage"][0] >= OOD_SENSOR.lowpass_hz[1]
    assert r["white_noise_N"][1] <= OOD_SENSOR.white_noise_N[0]
    assert r["drift_slope_N_per_s"][1] <= OOD_SENSOR.drift_N_per_s[0]


def test_visible_click_ceiling_drops_the_hidden_clicks_from_the_count():
    count = np.zeros(100, np.int64)
    count[15:] = 1                         # a visible click at tick 15
    count[75:] = 2                         # a click at tick 75 whose force shows no drop
    presses = [(10, 30, False, 1), (40, 60, True, 0), (70, 90, False, 1)]
    ep = ScoredEpisode(np.zeros(100, np.float32), count, presses, visible_clicks=1, hidden_presses=(2,))
    assert ep.visible_click_count().tolist() == [0] * 15 + [1] * 85
    s = score_split(count[None].copy(), [ep], n_count=8)
    assert s["count_accuracy"] == 1.0 and s["visible_click_ceiling"] == 0.75   # wrong from tick 75 on
