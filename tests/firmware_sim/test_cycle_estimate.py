"""The budget's fallback without the Arm toolchain: an estimate calibrated on emulator measurements, labelled so,
and never "fits" when its high bound does not."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_sim.budget import rows_for_image, table_markdown
from firmware_sim.cycle_estimate import COEFFICIENTS, estimate_kernel_cycles
from firmware_sim.mcu_profiles import PROFILES
from integer_step.image_layout import flash_weight_bytes, ram_state_bytes


def _est(name, image, **kw):
    return estimate_kernel_cycles(name, image.config, flash_weight_bytes(image), ram_state_bytes(image), **kw)


def test_every_profile_has_an_estimate_with_an_ordered_band(default_image):
    assert set(COEFFICIENTS) == set(PROFILES)
    for name in PROFILES:
        est = _est(name, default_image)
        assert 0 < est["low"] < est["nominal"] < est["high"]


def test_fallback_rows_are_estimates_and_fit_only_on_their_high_bound(default_image):
    rows = rows_for_image(default_image, None)
    assert all(r.estimate and r.source == "model" and r.instructions is None for r in rows)
    for r in rows:
        assert r.fits == (r.cycles["high"] <= r.period_cycles)
    m0 = next(r for r in rows if r.profile == "cortex-m0plus-64")
    # the default image on the M0+: ~5.1 ms estimated (emulated: 5.1 ms), inside the tick even at the high bound
    assert m0.fits and m0.cycles["nominal"] < m0.cycles["high"] <= m0.period_cycles
    text = table_markdown(rows)
    assert "estimate" in text and "| yes |" not in text


@pytest.mark.needs_arm
def test_estimate_is_within_25_percent_of_the_emulator(tiny_image):
    """An image the calibration did not see (d_model 8, d_state 4): the estimate holds on every profile."""
    from firmware_sim.budget import measure_kernel, probe_stream

    xq = probe_stream(4)
    cpus = sorted({p.build_cpu for p in PROFILES.values()})
    measured = {r.profile: r.kernel_cycles
                for r in rows_for_image(tiny_image, {c: measure_kernel(tiny_image, c, xq, check_reference=False)
                                                     for c in cpus})}
    for name in PROFILES:
        est = _est(name, tiny_image)["nominal"]
        assert abs(est / measured[name] - 1) < 0.25, (name, est, measured[name])
        assert np.isfinite(est)


def test_estimate_follows_the_weight_placement(default_image):
    """The default image fits every part's SRAM: no flash wait states in the estimate; forced to flash it pays
    exactly the profile's wait states per image weight byte (scaled like the instruction mix)."""
    from firmware_sim.cycle_estimate import estimate_placement
    from firmware_sim.mcu_profiles import get_profile

    wb = flash_weight_bytes(default_image)
    for name in PROFILES:
        pl = estimate_placement(name, default_image.config, wb, ram_state_bytes(default_image))
        assert pl.weights_in == "sram" and pl.estimate and pl.fits_sram
        auto, flash = _est(name, default_image), _est(name, default_image, weights="flash")
        p = get_profile(name)
        for b in ("nominal", "low", "high"):
            ws = wb * p.flash_ws_per_weight_byte.at(b) * p.core_scale.at(b) * p.isa_factor.at(b)
            assert flash[b] - auto[b] == pytest.approx(ws)
    m4 = _est("cortex-m4f-168", default_image, weights="flash")["nominal"] - _est("cortex-m4f-168", default_image)[
        "nominal"]
    assert m4 == pytest.approx(wb * 5 / 16)


def test_a_fresh_calibration_is_checked_through_the_same_estimate(default_image):
    """benchmarks/cycle_estimate_calibration.py checks its fit with estimate_kernel_cycles(coefficients=...): given
    the module's own coefficients it is the module's estimate, and doubling every coefficient doubles the
    wait-state-free estimate."""
    from firmware_sim.cycle_estimate import MAX_RELATIVE_RESIDUAL

    for name in PROFILES:
        base = _est(name, default_image)
        same = _est(name, default_image, coefficients=COEFFICIENTS[name],
                    max_relative_residual=MAX_RELATIVE_RESIDUAL[name])
        assert same == pytest.approx(base)
        double = _est(name, default_image, weights="sram",
                      coefficients={b: [2 * v for v in c] for b, c in COEFFICIENTS[name].items()},
                      max_relative_residual=MAX_RELATIVE_RESIDUAL[name])
        assert double == pytest.approx({b: 2 * v for b, v in _est(name, default_image, weights="sram").items()})
