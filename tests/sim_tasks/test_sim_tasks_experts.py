"""The simulated tasks: the scripted experts solve them, failure modes are scored, progress is invisible to the
camera, and expert demonstrations are recorded without an encoder."""

import numpy as np
import pytest

from sim_tasks import MAX_DEMOS, SimTaskError, make_task, record_expert_demos
from sim_tasks.button_task import DONE, GOTO0, PRESS, RETRACT, ButtonTask, ButtonTaskConfig, click_disp_mm
from sim_tasks.fries_task import FriesTask, FriesTaskConfig


def _run(task, policy, n=20):
    init = np.arange(n)
    task.reset(init, init + 100)
    while not task.done.all():
        task.step(policy(task))
    return task.metrics()


@pytest.mark.parametrize("name", ["button", "fries", "cloth"])
@pytest.mark.parametrize("hz", [1, 10])
def test_expert_solves_task(name, hz):
    task = make_task(name, policy_hz=hz)
    glob, atomic = _run(task, lambda t: t.expert_action())
    assert glob.all()
    if task.name != "fries":   # fries: grasp misses and slips are physics, even for the expert
        assert atomic == pytest.approx(1.0)
    assert task.cfg.ticks_per_step == 100 // hz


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
    with pytest.raises(SimTaskError, match="task 'rope'"):
        make_task("rope")
    with pytest.raises(SimTaskError, match="policy_hz 5"):
        make_task("button", policy_hz=5)
    with pytest.raises(SimTaskError, match="max_steps"):
        ButtonTaskConfig(max_steps=5)
    with pytest.raises(SimTaskError, match="max_steps"):
        FriesTaskConfig(max_steps=100_000)
    with pytest.raises(SimTaskError, match="click_drop_frac"):
        ButtonTaskConfig(click_drop_frac=0.0)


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
    with pytest.raises(SimTaskError, match="no camera for task 'rope'"):
        render_frames("rope", vis)


def test_one_hz_press_chunk_needs_the_tactile_memory_and_overshoot_is_scored():
    """At 1 Hz a press chunk descends 1 mm in 100 ticks; the click falls inside a chunk, and pressing again after
    it (what a policy that did not feel it does) is an overshoot: no clean attempt."""
    task = make_task("button", policy_hz=1)

    def press_once_more(t):
        a = t.expert_action()
        a[(a == RETRACT) & (t.click_step == t.t - 1)] = PRESS
        return a

    glob, atomic = _run(task, press_once_more)
    assert np.all(atomic == 0) and task.outcomes()["episodes_with_overshoot"] == 1.0
    # the click is somewhere inside the chunk, not at its end: the count label steps mid-chunk
    task.reset(np.array([3]), np.array([4]))
    inside = []
    while not task.done.all():
        before = task.clicks.copy()
        task.step(task.expert_action())
        if task.clicks[0] > before[0]:
            inside.append(int(np.argmax(task.tick_count[0] > before[0])))
    assert len(inside) == 3 and any(0 < k < 99 for k in inside)


def test_over_button_cue_and_weak_led_cue():
    task = make_task("button", policy_hz=10)
    init = np.arange(30)
    vis, _ = task.reset(init, init + 1)
    leds = []
    while not task.done.all():
        over = task.over_slot()
        assert np.all((vis[:, 12] > 0.5) == over)       # the camera shows the arm over a button
        leds.append((vis[:, 13:], task.lit.copy()))
        _, vis, _ = task.step(task.expert_action())
    glow = np.concatenate([v[lit] for v, lit in leds])
    dark = np.concatenate([v[~lit] for v, lit in leds])
    # a weak cue: the means differ by the glow, single frames overlap heavily
    assert glow.mean() - dark.mean() == pytest.approx(task.cfg.led_cue, abs=0.05)
    assert np.mean(dark > glow.mean()) > 0.1   # one sigma of camera noise: ~16 % of dark frames look lit


def test_true_state_and_subtasks_follow_the_expert():
    for name in ("button", "fries", "cloth"):
        task = make_task(name, policy_hz=1)
        d = record_expert_demos(task, 4, seed=1)
        assert d.true_state.shape == (int(d.steps.sum()), task.state_dim)
        n_onehot = task.state_dim - (2 if name == "cloth" else 1)
        assert np.allclose(d.true_state[:, :n_onehot].sum(1), 1)   # the count / fold one-hot
        for sub in d.subtasks:
            assert sub[0] == 0 and np.all(np.diff(sub) >= 0)
        assert d.tick_count.shape == d.force.shape and d.tick_count.max() >= 3


def test_cloth_atomic_failures():
    task = make_task("cloth", policy_hz=1)

    def pinch_early(t):     # pinch at once: the fingers close on the table
        a = t.expert_action()
        a[a == 0] = 1
        return a

    glob, atomic = _run(task, pinch_early, n=10)
    assert task.outcomes()["pinches_failed_to_grasp"] > 0.3 and atomic.mean() < 1

    def slide_on(t):        # one chunk more past the edge than the window allows
        a = t.expert_action()
        past = t.s - t._edge()
        a[(a == 1) & (past < t.cfg.grasp_window)] = 0
        return a

    glob, atomic = _run(task, slide_on, n=10)
    assert glob.all() and task.outcomes()["pinches_crumpled"] == 1.0 and np.all(atomic == 0)


def test_segmentations_are_scored_against_the_ground_truth():
    from sim_tasks.expert_demos import merge_short_runs, segmentation_f1

    assert merge_short_runs(np.array([0, 0, 0, 1, 2, 2, 2, 3, 3]), 2).tolist() == [0, 0, 0, 0, 1, 1, 1, 2, 2]
    assert merge_short_runs(np.array([5, 6, 6, 6]), 2).tolist() == [0, 0, 0, 0]
    d = record_expert_demos(make_task("button", policy_hz=1), 6, seed=0)
    perfect = segmentation_f1(d, "subtask")
    assert perfect["f1"] == 1.0
    for kind in ("force", "events"):
        r = segmentation_f1(d, kind)
        assert 0 <= r["f1"] <= 1 and r["true_boundaries"] == perfect["true_boundaries"]


def test_click_sits_in_the_snap_through_of_every_curve():
    task = ButtonTask()
    for c, mm in zip(task.curves, task.click_mm):
        assert c.bump_peak_disp_mm < mm <= c.bump_valley_disp_mm   # a clicky jade drops in one grid step
        assert click_disp_mm(c, 1.0) == c.bump_valley_disp_mm
        # the chunk that clicks cannot reach the pad's bottom-out (the press_mm_per_step bound)
        assert c.travel_mm + 0.8 - mm > 1.5


def test_click_label_is_causal_at_half_the_drop():
    """Noise-free 1 Hz expert episodes: the count rises after the press's force peak, once the force has fallen
    45 % of the peak-to-valley drop below its running maximum (never before the fall is visible) and at most two
    ticks (the curve's 0.01 mm grid) after it has fallen half."""
    task = make_task("button", policy_hz=1)
    init = np.arange(12)
    task.reset(init, init + 100)
    task.noise[:] = 0.0
    force, count = [], []
    while not task.done.all():
        f, _, _ = task.step(task.expert_action())
        force.append(f)
        count.append(task.tick_count.copy())
    force, count = np.concatenate(force, 1), np.concatenate(count, 1)
    n_clicks = 0
    for b in range(task.B):
        c = task.curves[task.curve_idx[b]]
        ip = int(np.argmin(np.abs(c.disp_mm - c.bump_peak_disp_mm)))
        iv = int(np.argmin(np.abs(c.disp_mm - c.bump_valley_disp_mm)))
        half = 0.5 * task.gain[b] * task.force_scale[b] * (c.press_force_N[ip] - c.press_force_N[iv])
        for k in np.flatnonzero(np.diff(count[b]) > 0) + 1:
            st = k - 1
            while st > 0 and force[b, st - 1] > 0:   # back to the first contact tick of this press
                st -= 1
            runmax = np.maximum.accumulate(force[b, st:k + 1])
            fall = runmax - force[b, st:k + 1]
            assert fall[-1] >= 0.9 * half and np.argmax(fall >= half) + 2 >= k - st, (b, k)
            assert int(np.argmax(force[b, st:k + 1])) < k - st   # after the peak
            n_clicks += 1
    assert n_clicks == 3 * task.B


def test_make_task_passes_config_fields_and_names_unknown_ones():
    assert make_task("button", policy_hz=1, click_drop_frac=1.0).cfg.click_drop_frac == 1.0
    with pytest.raises(SimTaskError, match="unknown config field.*click_drop_frac"):
        make_task("fries", policy_hz=1, click_drop_frac=0.5)
