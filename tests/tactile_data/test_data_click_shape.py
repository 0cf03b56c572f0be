"""The generator's clicks keep the real switch curves' shape statistics (ThereminGoat's data)."""

import numpy as np
import pytest

from tactile_data.click_model import PHASE_LOADING, press_profile
from tactile_data.switch_curves import (
    bump_statistics,
    click_curves,
    load_switch_curves,
    load_switch_meta,
)
from tactile_data.task_generators import GeneratorConfig, generate_episode

GF = 0.00980665


def test_curve_extraction_matches_meta():
    # our resampled F(d) reproduces the README's class rule and bump statistics on all 44 switches
    for c, m in zip(load_switch_curves(), load_switch_meta()):
        assert c.detected_class == m["detected_class"]
        assert abs(c.bump_drop_frac - m["bump_drop_frac"]) < 0.01, c.slug
        assert c.disp_mm[0] == 0.0 and c.travel_mm > 3.0


def test_generated_clicks_have_real_drop_and_bump_position():
    rng = np.random.default_rng(0)
    real_drop, gen_drop, real_pos, gen_pos = [], [], [], []
    for c in click_curves():
        drops, pos = [], []
        for _ in range(15):
            scale = rng.uniform(1.0, 2.5)
            p = press_profile(c, c.travel_mm + 0.02, rng.uniform(15, 35), 30.0, 0.1, force_scale=scale,
                              phase_offset=rng.uniform())
            load = p.phase == PHASE_LOADING
            frac, ip, _ = bump_statistics(p.force_N[load], min_running_max=10 * GF * scale)
            drops.append(frac)
            pos.append(p.disp_mm[ip] / c.travel_mm)
            assert p.click_tick is not None
        real_drop.append(c.bump_drop_frac)
        gen_drop.append(np.median(drops))
        real_pos.append(c.bump_peak_disp_mm / c.travel_mm)
        gen_pos.append(np.median(pos))
    real_drop, gen_drop = np.array(real_drop), np.array(gen_drop)
    real_pos, gen_pos = np.array(real_pos), np.array(gen_pos)
    # 100 Hz sampling can only miss part of a narrow bump: never deeper than the real one
    assert np.all(gen_drop <= real_drop + 0.01)
    assert np.all(gen_drop >= 0.55 * real_drop)
    assert abs(gen_drop.mean() - real_drop.mean()) / real_drop.mean() < 0.15
    assert np.corrcoef(real_drop, gen_drop)[0, 1] > 0.85
    assert np.max(np.abs(gen_pos - real_pos)) < 0.05
    assert abs(gen_pos.mean() - real_pos.mean()) < 0.02


@pytest.mark.parametrize("kind", ["failed"])
def test_failed_press_has_no_click(kind):
    c = click_curves()[0]
    p = press_profile(c, 0.6 * c.bump_peak_disp_mm, 20.0, 30.0, 0.1)
    frac, _, _ = bump_statistics(p.force_N[p.phase == PHASE_LOADING], min_running_max=10 * GF)
    assert p.click_tick is None and frac < 0.10


def test_episode_clicks_count_at_the_drop():
    rng = np.random.default_rng(3)
    n_checked = 0
    for _ in range(20):
        ep = generate_episode(GeneratorConfig(task="button"), rng)
        inc = np.flatnonzero(np.diff(ep.labels["label_count"]) > 0) + 1
        for t in inc:
            # the tick of the click sits in a loading phase, past a local force maximum
            assert ep.labels["label_phase"][t] == PHASE_LOADING
            f = ep.true_force_N[t - 6: t + 1]
            assert f.max() > ep.true_force_N[t]
            n_checked += 1
    assert n_checked > 20
