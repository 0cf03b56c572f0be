"""The simulated tasks: the scripted experts solve them, failure modes are scored, progress is invisible to the
camera, and expert demonstrations are recorded without an encoder."""

import numpy as np
import pytest

from sim_tasks import MAX_DEMOS, SimTaskError, make_task, record_expert_demos
from sim_tasks.button_task import DONE, GOTO0, PRESS, RETRACT, ButtonTask, ButtonTaskConfig
from sim_tasks.fries_task import FriesTask, FriesTaskConfig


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


def test_recorded_demos_are_consistent():
    task = make_task("button", max_steps=40)
    d = record_expert_demos(task, 3, seed=0)
    n_rows = int(d.steps.sum())
    assert d.vis.shape == (n_rows, task.visual_dim) and d.prop.shape == (n_rows, task.proprio_dim)
    assert d.action.shape == (n_rows,) and d.action.dtype == np.int64
    assert d.force.shape == (3, 40 * task.cfg.ticks_per_step) and d.force.dtype == np.float32
    assert [s.size for s in d.segments] == d.steps.tolist()
    assert d.decision_ticks(1)[:3].tolist() == [-1, 9, 19]
    assert d.rows(1) == slice(int(d.steps[0]), int(d.steps[:2].sum()))
    # the expert's last action of every demonstration is "done"
    assert all(d.action[d.rows(i)][-1] == DONE for i in range(3))
    again = record_expert_demos(make_task("button", max_steps=40), 3, seed=0)
    np.testing.assert_array_equal(again.force, d.force)


def test_bad_parameters_are_named_errors():
    with pytest.raises(SimTaskError, match="demonstrations: 0 is outside"):
        record_expert_demos(make_task("fries"), 0, seed=0)
    with pytest.raises(SimTaskError, match=f"outside 1..{MAX_DEMOS}"):
        record_expert_demos(make_task("fries"), MAX_DEMOS + 1, seed=0)
    with pytest.raises(SimTaskError, match="task 'cloth'"):
        make_task("cloth")
    with pytest.raises(SimTaskError, match="max_steps"):
        ButtonTaskConfig(max_steps=5)
    with pytest.raises(SimTaskError, match="max_steps"):
        FriesTaskConfig(max_steps=100_000)


def test_camera_frames_show_the_arm_moving_and_pressing():
    from sim_tasks.render import render_frames

    task = ButtonTask()
    vis, _ = task.reset(np.array([0]), np.array([5]))
    frames = [render_frames("button", vis)[0]]
    while not task.done.all():
        _, vis, _ = task.step(task.expert_action())
        frames.append(render_frames("button", vis)[0])
    frames = np.stack(frames)
    assert frames.shape[1:] == (32, 32, 3) and frames.dtype == np.uint8
    assert len({f.tobytes() for f in frames}) > 3  # the arm moves and presses
    fries = render_frames("fries", np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 1.0]], np.float32))
    assert not np.array_equal(fries[0], fries[1])
    with pytest.raises(SimTaskError, match="no camera for task 'cloth'"):
        render_frames("cloth", vis)
