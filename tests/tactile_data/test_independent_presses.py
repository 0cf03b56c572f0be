"""The independent press process and the leave-switches-out split: labels follow the physics of the press."""

import numpy as np
import pytest

from tactile_data.errors import TactileDataError
from tactile_data.independent_presses import PressProcessConfig, click_visible, generate_press_episodes
from tactile_data.switch_curves import load_switch_curves
from tactile_data.switch_splits import counts_as_click, leave_switches_out


@pytest.fixture(scope="module")
def episodes():
    return generate_press_episodes(PressProcessConfig(), 40, seed=3)


def test_count_rises_once_per_tactile_click_and_never_for_a_linear_press(episodes):
    for e in episodes:
        inc = np.diff(np.concatenate([[0], e.label_count]))
        assert set(np.unique(inc)) <= {0, 1}
        assert e.label_count[-1] == sum(p.clicks for p in e.presses)
        for p in e.presses:
            assert p.clicks in (0, 1)
            if not p.tactile:
                assert p.clicks == 0
            # the click completes on the press stroke; the release (the bump passed in reverse) adds nothing
            assert e.label_count[min(p.end_tick, e.label_count.size - 1)] - (
                e.label_count[p.start_tick - 1] if p.start_tick else 0) == p.clicks


def test_kinds_and_peak_forces_follow_the_config(episodes):
    presses = [p for e in episodes for p in e.presses]
    tactile = np.mean([p.tactile for p in presses])
    assert 0.6 < tactile < 0.8, tactile
    peaks = np.array([p.peak_force_N for p in presses])
    assert peaks.min() >= 0.95 and peaks.max() <= 8.6   # 1-8 N plus the dwell's tremor
    assert any(p.tactile and p.clicks for p in presses)
    # the fingertip's bandwidth leaves most snap-throughs visible as a force drop; linear presses show none
    visible = [click_visible(e.true_force_N, p.start_tick, p.end_tick) for e in episodes for p in e.presses
               if p.clicks]
    assert np.mean(visible) > 0.8
    flat = [click_visible(e.true_force_N, p.start_tick, p.end_tick) for e in episodes for p in e.presses
            if not p.tactile]
    assert np.mean(flat) < 0.2


def test_a_press_weaker_than_the_bump_does_not_click():
    cfg = PressProcessConfig(peak_force_N=(0.6, 0.6), force_scale=(3.0, 3.0), tactile_fraction=1.0)
    eps = generate_press_episodes(cfg, 4, seed=0)
    assert all(e.label_count[-1] == 0 for e in eps)
    assert sum(len(e.presses) for e in eps) > 0


def test_readings_are_12_bit_and_seeded():
    a = generate_press_episodes(PressProcessConfig(length_ticks=1000), 2, seed=5)
    b = generate_press_episodes(PressProcessConfig(length_ticks=1000), 2, seed=5)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.force_N, y.force_N)
        assert x.force_N.dtype == np.float32 and x.force_N.shape == (1000,)
        steps = np.diff(np.unique(x.force_N.astype(np.float64)))
        assert np.unique(x.force_N).size <= 4096 and steps.min() > 1e-3   # quantised: no finer than one LSB


@pytest.mark.parametrize("kw", [{"peak_force_N": (8.0, 1.0)}, {"tactile_fraction": 1.5}, {"length_ticks": 10},
                                {"lowpass_hz": (0.0, 10.0)}, {"presses_per_5000": (0, 3)}])
def test_bad_configs_name_the_field(kw):
    with pytest.raises(TactileDataError, match=next(iter(kw))):
        PressProcessConfig(**kw)


def test_leave_switches_out_is_disjoint_fixed_and_holds_both_kinds():
    s = leave_switches_out()
    assert s == leave_switches_out()
    train, test = {c.slug for c in s.train}, {c.slug for c in s.test}
    assert not train & test
    assert s.test_tactile and s.test_linear and s.train_tactile and s.train_linear
    assert all(counts_as_click(c) for c in s.train_tactile + s.test_tactile)
    assert not any(c.is_tactile for c in s.train_linear + s.test_linear)
    labelled = [c for c in load_switch_curves() if counts_as_click(c) or not c.is_tactile]
    assert len(train | test) == len(labelled) == 42
