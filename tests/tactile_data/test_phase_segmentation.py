import numpy as np
import pytest

from tactile_data import TASKS, GeneratorConfig, TactileDataError, generate_episode
from tactile_data.click_model import PHASE_FREE, PHASE_HOLD, PHASE_LOADING, PHASE_UNLOADING
from tactile_data.phase_segmentation import (
    SegmentationConfig,
    boundaries,
    boundary_f1,
    segment_index,
    segment_phases,
)


@pytest.mark.parametrize("task", TASKS)
def test_boundary_f1_at_default_noise(task):
    rng = np.random.default_rng(11)
    f1 = []
    for _ in range(12):
        ep = generate_episode(GeneratorConfig(task=task), rng)
        f1.append(boundary_f1(ep.boundaries, boundaries(segment_phases(ep.force_N)), tol_ticks=5)[2])
    assert np.mean(f1) >= 0.9


def test_boundary_f1_on_diverse_button_presses():
    # the default button process has presses without dwell (no hold phase to find), slow half-cosine onsets and
    # up to 2.5x the sensor noise: measured mean F1 0.83 (seed 11, 12 episodes)
    rng = np.random.default_rng(11)
    f1 = [boundary_f1(ep.boundaries, boundaries(segment_phases(ep.force_N)), tol_ticks=5)[2]
          for ep in (generate_episode(GeneratorConfig(task="button", button_presses="diverse"), rng)
                     for _ in range(12))]
    assert np.mean(f1) >= 0.8


def test_hysteresis_noise_does_not_split_idle():
    rng = np.random.default_rng(0)
    x = 0.02 * rng.standard_normal(3000) + 0.01 * np.cumsum(rng.standard_normal(3000)) / 30
    ph = segment_phases(x)
    assert np.all(ph == PHASE_FREE)


def test_click_dip_stays_loading():
    # ramp with a sharp 30 % dip in the middle (a snap-through), then hold and release
    f = np.concatenate([np.zeros(100), np.linspace(0, 1.0, 10), [0.7, 0.72], np.linspace(0.75, 2.0, 8),
                        np.full(40, 2.0), np.linspace(2.0, 0, 12), np.zeros(100)])
    ph = segment_phases(f)
    runs = [int(ph[0])] + [int(ph[b]) for b in boundaries(ph)]
    assert runs == [PHASE_FREE, PHASE_LOADING, PHASE_HOLD, PHASE_UNLOADING, PHASE_FREE]


def test_f1_matching_is_one_to_one():
    assert boundary_f1(np.array([10, 20]), np.array([11]), 5) == pytest.approx((1.0, 0.5, 2 / 3))
    assert boundary_f1(np.array([10]), np.array([9, 11]), 5)[2] == pytest.approx(2 / 3)
    assert boundary_f1(np.array([10]), np.array([30]), 5)[2] == 0.0
    np.testing.assert_array_equal(segment_index(np.array([0, 0, 1, 1, 2, 0])), [0, 0, 1, 1, 2, 3])


def test_bad_input_and_config():
    with pytest.raises(TactileDataError, match="NaN"):
        segment_phases(np.array([0.0] * 20 + [np.nan]))
    with pytest.raises(TactileDataError, match="grad_off_N_per_s"):
        SegmentationConfig(grad_on_N_per_s=0.1, grad_off_N_per_s=0.2)
