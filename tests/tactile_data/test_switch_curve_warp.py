import numpy as np
import pytest

from tactile_data import GeneratorConfig, TactileDataError, generate_episode
from tactile_data.switch_curve_warp import SwitchWarp, warp_switch_curve
from tactile_data.switch_curves import CLASS_FLOOR_N, bump_statistics
from tactile_data.switch_splits import labelled_curves, leave_switches_out

ALWAYS = SwitchWarp(fraction=1.0)


def _drop_N(curve):
    """Largest drop of the press curve below its running maximum, newtons."""
    return float(np.max(np.maximum.accumulate(curve.press_force_N) - curve.press_force_N))


def test_warped_tactile_curves_are_new_switches_that_still_click():
    tactile, _ = labelled_curves(leave_switches_out().train)
    rng = np.random.default_rng(0)
    deeper = shallower = 0
    for curve in tactile:
        for _ in range(6):
            w = warp_switch_curve(curve, rng, ALWAYS)
            if w is curve:          # the warp would have flattened the bump: refused, the measured curve kept
                continue
            assert w.slug == curve.slug + "~warp" and w.is_tactile
            assert 0.8 * curve.travel_mm - 0.01 <= w.travel_mm <= 1.25 * curve.travel_mm + 0.01
            assert np.allclose(np.diff(w.disp_mm), 0.01)
            assert np.all(w.press_force_N >= 0) and np.all(w.release_force_N <= w.press_force_N + 1e-12)
            # the bump statistics are the class rule's on the warped curve, and the click lies inside the travel
            frac, ip, iv = bump_statistics(w.press_force_N, min_running_max=CLASS_FLOOR_N)
            assert w.bump_drop_frac == pytest.approx(frac) and w.bump_drop_frac >= ALWAYS.min_drop_frac
            assert 0 < w.bump_peak_disp_mm < w.bump_valley_disp_mm < w.travel_mm
            # only the drop below the running maximum is scaled: where the bottom-out is the curve's maximum,
            # the warped switch bottoms out at the measured force
            if curve.press_force_N[-1] >= curve.press_force_N.max():
                assert w.press_force_N[-1] == pytest.approx(curve.press_force_N[-1], rel=1e-6)
            deeper += _drop_N(w) > 1.1 * _drop_N(curve)
            shallower += _drop_N(w) < 0.9 * _drop_N(curve)
    assert deeper > 10 and shallower > 10


def test_warped_linear_curves_stay_linear():
    _, linear = labelled_curves(leave_switches_out().train)
    rng = np.random.default_rng(1)
    for curve in linear:
        w = warp_switch_curve(curve, rng, ALWAYS)
        assert not w.is_tactile
        assert w.bump_drop_frac == pytest.approx(curve.bump_drop_frac, abs=0.01)
        assert w.press_force_N.max() == pytest.approx(curve.press_force_N.max(), rel=1e-3)


def test_fraction_zero_keeps_the_measured_curve_and_bad_ranges_are_named():
    curve = leave_switches_out().train[0]
    assert warp_switch_curve(curve, np.random.default_rng(0), SwitchWarp(fraction=0.0)) is curve
    with pytest.raises(TactileDataError, match="SwitchWarp.fraction"):
        SwitchWarp(fraction=1.5)
    with pytest.raises(TactileDataError, match="SwitchWarp.bump_drop_scale"):
        SwitchWarp(bump_drop_scale=(1.5, 0.7))


def test_generator_warps_only_when_asked():
    curves = leave_switches_out().train
    plain = GeneratorConfig(button_presses="diverse")
    warped = GeneratorConfig(button_presses="diverse", switch_warp=ALWAYS)
    slugs = {e.info["switch"] for _ in range(4)
             for _, e in generate_episode(plain, np.random.default_rng(3), curves).events}
    assert not any(s.endswith("~warp") for s in slugs)
    rng = np.random.default_rng(3)
    eps = [generate_episode(warped, rng, curves) for _ in range(4)]
    assert any(e.info["switch"].endswith("~warp") for ep in eps for _, e in ep.events)
    for ep in eps:   # a warped linear press still never counts
        for _, e in ep.events:
            if e.info["linear"]:
                assert not e.event_ticks
