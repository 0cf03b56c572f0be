"""Per-step breakdown of the emulated tick (firmware_sim.step_breakdown): the step markers of a marked build split
every instruction of the tick, every numbered step is present, and `firmware_sim run` reports them."""

from __future__ import annotations

import json

import numpy as np
import pytest

from firmware_sim.step_breakdown import N_SLOTS, step_macs
from integer_step import ReferenceStep, Stream, TickStep


def test_step_macs_split_the_model_cost(default_image):
    from integer_step import image_meta
    from tacmamba.config import EncoderConfig
    from tacmamba.model_cost import step_cost

    macs = step_macs(default_image.config)
    assert set(macs) == set(TickStep)
    assert sum(macs.values()) == step_cost(EncoderConfig.from_dict(image_meta(default_image)["encoder_config"])).macs


@pytest.mark.needs_arm
def test_marked_build_splits_every_tick_exactly_and_stays_bit_exact(default_image, tmp_path):
    from firmware_sim.arm_emulator import CortexMEmulator
    from firmware_sim.c_codegen import generate
    from firmware_sim.cross_build import build_target
    from firmware_sim.step_breakdown import read_step_marks

    gen = generate(default_image, tmp_path / "src", step_marks=True)
    build = build_target(gen.sources, gen.out_dir, tmp_path / "build", "cortex-m4")
    marks = read_step_marks(build.elf)
    # fw_tick: revin + final norm; per layer: norm, in_proj, conv, x_proj/delta twice (x_proj, then per e), scan
    # twice (Bc / Cy once per tick, then per e), gate, out_proj
    assert len(marks) == 2 + 9 * int(default_image.config["n_layers"])
    assert set(marks.values()) == {int(s) for s in TickStep}
    emu = CortexMEmulator(build.binary, "cortex-m4", step_marks=marks)
    ref = Stream(ReferenceStep(default_image))
    for x in np.arange(6) * 4096:
        _, out, cnt = emu.tick(int(x))
        assert np.array_equal(out, ref.step(np.array([x])))
        assert cnt.steps.shape == (N_SLOTS,) and cnt.steps[0] == 0
        assert int(cnt.steps.sum()) == cnt.instructions            # nothing outside the steps
        assert all(cnt.steps[int(s)] > 0 for s in TickStep)
        assert cnt.steps[TickStep.SCAN] > cnt.steps[TickStep.IN_PROJ] > 1000


@pytest.mark.needs_arm
def test_run_reports_steps_that_sum_to_the_worst_tick(default_image, tmp_path):
    from firmware_sim.cli import main
    from integer_step.image_format import write_image

    img = tmp_path / "tacmamba.fwimg"
    write_image(img, default_image)
    out = tmp_path / "run"
    assert main(["run", "--image", str(img), "--profile", "cortex-m4f-168", "--out", str(out), "--ticks", "60",
                 "--quiet"]) == 0
    t = json.loads((out / "timing.json").read_text())
    steps = t["steps"]
    assert [s["name"] for s in steps] == [s.label for s in TickStep]
    assert all({"name", "instructions", "cycles", "macs"} <= set(s) for s in steps)
    assert sum(s["instructions"] for s in steps) == t["emulator"]["instructions_per_tick_max"]
    assert sum(s["cycles"] for s in steps) == pytest.approx(t["kernel_cycles_per_tick"]["max"], abs=1.0)
    assert t["emulator"]["bit_exact_vs_reference"] is True
    table = (out / "steps.md").read_text()
    assert "| scan |" in table and "MAC floor" in table
    assert (out / "steps.png").read_bytes()[:4] == b"\x89PNG"
