import numpy as np
import pytest

from tactile_data import (
    TASKS,
    GeneratorConfig,
    SensorConfig,
    TactileDataError,
    generate_batch,
    generate_episode,
)
from tactile_data.augmentation import AugmentConfig, augment, time_warp
from tactile_data.click_model import PHASE_FREE


@pytest.mark.parametrize("task", TASKS)
def test_episode_labels_and_sparsity(task):
    rng = np.random.default_rng(1)
    eps = [generate_episode(GeneratorConfig(task=task), rng) for _ in range(30)]
    for ep in eps:
        L = 5000
        assert ep.force_N.shape == (L,) and ep.force_N.dtype == np.float32
        assert np.all(np.isfinite(ep.force_N))
        for k in ("label_phase", "label_count", "label_state"):
            assert ep.labels[k].shape == (L,)
        c = ep.labels["label_count"]
        assert c[0] == 0 and np.all(np.diff(c) >= 0) and np.all(np.diff(c) <= 1)
        # no contact force outside contact phases
        assert np.all(ep.true_force_N[ep.labels["label_phase"] == PHASE_FREE] == 0)
    # contact events are sparse (the paper: critical events occupy a tiny fraction of the timeline)
    assert np.mean([e.transient_fraction for e in eps]) < 0.05
    assert max(e.transient_fraction for e in eps) < 0.07
    # the counts vary between episodes, so elapsed time alone does not give the count
    assert len({int(e.labels["label_count"][-1]) for e in eps}) >= 3


def test_button_failure_modes_present():
    rng = np.random.default_rng(2)
    kinds = {e.kind for _ in range(30) for _, e in generate_episode(GeneratorConfig(), rng).events}
    assert {"normal", "failed", "overshoot", "double"} <= kinds


def test_longer_episodes_and_batch():
    x, lab = generate_batch(GeneratorConfig(task="fries", length_ticks=8000), 2, seed=0)
    assert x.shape == (2, 8000, 1) and lab["label_count"].shape == (2, 8000)
    x2, _ = generate_batch(GeneratorConfig(task="fries", length_ticks=8000), 2, seed=0)
    np.testing.assert_array_equal(x, x2)


def test_sensor_model_noise_and_quantisation():
    cfg = SensorConfig()
    ep = generate_episode(GeneratorConfig(task="cloth", sensor=cfg), np.random.default_rng(0))
    free = ep.labels["label_phase"] == 0
    resid = ep.force_N[free] - np.median(ep.force_N[free])
    assert 0.003 < resid.std() < 0.05
    q = ep.force_N / cfg.lsb_N
    assert np.allclose(q, np.round(q), atol=1e-3)
    quiet = generate_episode(GeneratorConfig(task="cloth", sensor=cfg.with_noise_scale(0.0)),
                             np.random.default_rng(0))
    assert np.std(quiet.force_N[quiet.labels["label_phase"] == 0]) < np.std(ep.force_N[free])


def test_config_errors_name_parameter():
    with pytest.raises(TactileDataError, match="task"):
        GeneratorConfig(task="juggling")
    with pytest.raises(TactileDataError, match="white_noise_N"):
        SensorConfig(white_noise_N=-1.0)
    with pytest.raises(TactileDataError, match="length_ticks"):
        GeneratorConfig(length_ticks=10)


def test_augmentation_keeps_labels_aligned():
    rng = np.random.default_rng(0)
    ep = generate_episode(GeneratorConfig(task="button"), rng)
    f, lab = augment(ep.force_N, ep.labels, rng, AugmentConfig())
    assert f.shape == ep.force_N.shape and np.all(np.isfinite(f))
    c = lab["label_count"]
    assert np.all(np.diff(c) >= 0) and c[-1] == ep.labels["label_count"][-1]
    # warping moves events but keeps each label sequence's order
    f2, lab2 = time_warp(ep.true_force_N, ep.labels, rng, strength=0.3)
    assert lab2["label_count"][-1] == ep.labels["label_count"][-1]
    assert abs(f2.max() - ep.true_force_N.max()) < 0.35 * ep.true_force_N.max()


def test_pinned_button_episode():
    """Regression pin: the narrow-process button episode of generator seed 0, 1000 ticks (measured values).

    It changes with the switch-curve data, the click or sensor model, the event layout or the order in which the
    generator draws random numbers; numpy's PCG64 stream itself is stable across versions.
    """
    ep = generate_episode(GeneratorConfig(task="button", length_ticks=1000, button_presses="narrow"),
                          np.random.default_rng(0))
    assert [s for s, _ in ep.events] == [609]
    assert np.flatnonzero(np.diff(ep.labels["label_count"])).tolist() == [614]
    assert ep.target_count == 2
    assert float(ep.force_N.sum()) == pytest.approx(86.5498046875, rel=1e-6)
    assert float(ep.true_force_N.sum()) == pytest.approx(52.69055938720703, rel=1e-6)


def test_pinned_diverse_button_episode():
    """Regression pin: the diverse-process button episode of generator seed 0, 1000 ticks (measured values)."""
    ep = generate_episode(GeneratorConfig(task="button", length_ticks=1000, button_presses="diverse"),
                          np.random.default_rng(0))
    assert [(s, e.kind) for s, e in ep.events] == [(475, "linear")]
    assert int(ep.labels["label_count"][-1]) == 0
    assert float(ep.force_N.sum()) == pytest.approx(414.55450439453125, rel=1e-6)
    assert float(ep.true_force_N.sum()) == pytest.approx(398.8701477050781, rel=1e-6)


def test_diverse_button_linear_and_release_never_count():
    rng = np.random.default_rng(5)
    kinds, ranges = set(), set()
    for _ in range(40):
        ep = generate_episode(GeneratorConfig(button_presses="diverse"), rng)
        rise = np.flatnonzero(np.diff(ep.labels["label_count"])) + 1
        # a click completes on the press stroke (loading) or at bottom-out, never on the release
        assert np.all(np.isin(ep.labels["label_phase"][rise], (1, 2)))
        for _, e in ep.events:
            kinds.add(e.kind)
            if e.kind == "linear":
                assert e.event_ticks == [] and e.info["linear"]
            elif e.kind == "failed":
                assert e.event_ticks == []
            elif e.kind == "double":
                assert len(e.event_ticks) in (1, 2)
            else:
                assert len(e.event_ticks) == 1
        ranges.add(round(float(ep.force_N.max()), 1))
    assert {"normal", "linear", "failed", "double", "overshoot"} <= kinds


def test_augmentation_stretch_and_low_pass():
    from tactile_data.augmentation import TRAINING_AUGMENT, low_pass
    rng = np.random.default_rng(3)
    ep = generate_episode(GeneratorConfig(task="button", button_presses="diverse"), rng)
    for _ in range(5):
        f, lab = augment(ep.force_N, ep.labels, rng, TRAINING_AUGMENT)
        c = lab["label_count"]
        assert f.shape == ep.force_N.shape and np.all(np.isfinite(f))
        assert c[0] == 0 and np.all(np.diff(c) >= 0) and c[-1] <= ep.labels["label_count"][-1]
    # a stretch below 1 plays the stream slower: a press lasts longer
    _, slow = time_warp(ep.true_force_N, ep.labels, rng, 0.0, stretch=0.8)
    n_contact = int(np.sum(ep.labels["label_phase"] != 0))
    assert np.sum(slow["label_phase"] != 0) >= 1.15 * n_contact
    # the fingertip low-pass keeps a constant and smooths a step
    step = np.r_[np.zeros(50), np.ones(50)]
    y = low_pass(step + 2.0, 20.0)
    assert y[0] == pytest.approx(2.0) and 2.0 < y[51] < 3.0 and y[-1] == pytest.approx(3.0, abs=1e-3)
    with pytest.raises(TactileDataError, match="lowpass_hz"):
        AugmentConfig(lowpass_hz=(10.0, 60.0))
