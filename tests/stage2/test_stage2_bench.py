"""Stage 2: Eq. 2 sampling weights, task simulators (expert, failure modes, metrics), report contract."""

import json

import numpy as np
import pytest

from stage2.button_task import DONE, GOTO0, PRESS, RETRACT, ButtonTask
from stage2.fries_task import FriesTask
from stage2.phase_sampling import StepSampler, step_weights


def test_phase_uniform_weights_follow_eq2():
    seg = [np.array([0] * 90 + [1] * 2 + [2] * 8), np.array([0] * 10 + [1] * 10)]
    w = step_weights(seg, "phase_uniform")
    # trajectory 0: K=3, p(t in P_k) = 1/(K |P_k|), times 1/2 for the trajectory draw
    assert w[0] == pytest.approx(0.5 / (3 * 90)) and w[90] == pytest.approx(0.5 / (3 * 2))
    per_phase = [w[:90].sum(), w[90:92].sum(), w[92:100].sum()]
    assert per_phase == pytest.approx([0.5 / 3] * 3)
    u = step_weights(seg, "uniform")
    assert u[0] == pytest.approx(0.5 / 100) and u[100] == pytest.approx(0.5 / 20)
    assert w.sum() == pytest.approx(1) and u.sum() == pytest.approx(1)
    draws = StepSampler(seg, "phase_uniform", seed=0).sample(30_000)
    frac_short = np.mean((draws >= 90) & (draws < 92))
    assert frac_short == pytest.approx(1 / 6, abs=0.01)
    with pytest.raises(ValueError, match="scheme"):
        step_weights(seg, "balanced")


def _run(task, policy, n=20):
    init = np.arange(n)
    task.reset(init, init + 100)
    while not task.done.all():
        task.step(policy(task))
    return task.metrics()


@pytest.mark.parametrize("task", [ButtonTask(), FriesTask()], ids=["button", "fries"])
def test_expert_solves_task(task):
    glob, atomic = _run(task, lambda t: t.expert_action())
    assert glob.all()
    if task.name == "button":
        assert atomic == pytest.approx(1.0)


def test_button_failure_modes_are_scored():
    task = ButtonTask()

    def overshoot(t):  # one extra descent after every click
        a = t.expert_action()
        a[(a == RETRACT) & (t.click_step == t.t - 1)] = PRESS
        return a

    glob, atomic = _run(task, overshoot)
    assert glob.all() and np.all(atomic == 0)  # sequence done, but no press halted at the click

    def stop_after_one(t):  # aliasing failure: cannot tell that blue was already pressed
        a = t.expert_action()
        a[t.count >= 1] = DONE
        return a

    glob, _ = _run(task, stop_after_one)
    assert not glob.any()

    def wrong_button(t):  # keeps pressing slot 0: a phantom press once slot 0 is not next
        a = t.expert_action()
        a[(a >= GOTO0) & (a <= GOTO0 + 2)] = GOTO0
        a[(t.x == 0) & (t.z == 0)] = PRESS
        return a

    glob, _ = _run(task, wrong_button)
    assert not glob.any() and task.failed.any()


def test_button_click_only_in_force_not_in_vision():
    task = ButtonTask()
    init = np.arange(8)
    vis0, _ = task.reset(init, init + 5)
    seen = []
    while not task.done.all():
        a = task.expert_action()
        f, vis, prop = task.step(a)
        seen.append((task.clicked.copy(), vis[:, 10].round(), f.max(1)))
    clicked = np.concatenate([s[0] for s in seen])
    occluded = np.concatenate([s[1] for s in seen])
    # at every step that ends in a click the camera shows only "occluded"
    assert np.all(occluded[clicked] == 1)
    assert max(s[2].max() for s in seen) > 0.5  # clicks press with > 0.5 N


def test_fries_blind_counting():
    task = FriesTask()

    def never_stop(t):
        a = t.expert_action()
        a[a == 4] = 0  # instead of done: go back to the plate
        return a

    glob, _ = _run(task, never_stop)
    assert not glob.any()


def test_bench_smoke_writes_contract(tmp_path):
    from stage2.bench import BenchConfig, run_bench

    cfg = BenchConfig(task="button", n_demos=12, train_steps=(5, 10), n_positions=2, n_trials=1, width=16,
                      max_steps=40)
    run_bench(cfg, tmp_path)
    rep = json.loads((tmp_path / "stage2.json").read_text())
    assert rep["episodes"] == 2
    assert {r["variant"] for r in rep["results"]} == {"vision_only", "tactile_uniform", "tactile_phase_uniform"}
    for r in rep["results"]:
        assert r["task"] == "button" and r["train_steps"] in (5, 10)
        assert 0 <= r["global_success"] <= 1 and 0 <= r["atomic_success"] <= 1
    assert (tmp_path / "stage2_success.png").stat().st_size > 1000
    assert "| button |" in (tmp_path / "stage2.md").read_text()


def test_demo_export_to_lerobot(tmp_path):
    from stage2.demo_export import export_demos
    from vla_adapter.lerobot_export import read_lerobot_v3

    s = export_demos("button", 3, tmp_path / "ds")
    back = read_lerobot_v3(tmp_path / "ds")
    assert back.info["fps"] == 10 and back.info["total_episodes"] == 3 and s["frames"] == back.info["total_frames"]
    assert back.info["features"]["observation.tactile_state"]["shape"] == [16]
    assert not back.frames["observation.tactile_valid"][0]  # no force seen before the first decision
