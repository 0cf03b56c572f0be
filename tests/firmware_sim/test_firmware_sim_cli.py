"""CLI contract (timing.json keys, outputs), the budget targets (default fits <= 1 ms on M4F; an over-budget
config is reported), and clear errors on bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from encoder_export.calibration import calibration_ranges, tactile_streams
from encoder_export.firmware_image import write_image
from encoder_export.quantize import quantize_encoder
from firmware_sim.arm_emulator import have_unicorn
from firmware_sim.cli import main
from firmware_sim.cross_build import have_arm_gcc
from tacmamba import EncoderConfig, TacMambaEncoder
from tacwire import FrameDecoder

needs_arm = pytest.mark.skipif(not have_arm_gcc() or not have_unicorn(),
                               reason="emulated Cortex-M test skipped: arm-none-eabi-gcc missing "
                                      "(apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi) or unicorn missing")

CONTRACT = {"profile", "ticks", "tick_period_us", "cycles_per_tick", "us_per_tick", "budget_utilization_max",
            "overruns", "ram_state_bytes", "flash_weight_bytes", "link_bytes_per_s", "instruction_source", "emulator"}


@pytest.fixture(scope="module")
def image_path(tmp_path_factory):
    torch.manual_seed(0)
    enc = TacMambaEncoder(EncoderConfig()).eval()
    img = quantize_encoder(enc, calibration_ranges(enc, tactile_streams(2, 600, 1, seed=0)))
    p = tmp_path_factory.mktemp("img") / "tacmamba.fwimg"
    write_image(p, img)
    return p


def _check_contract(t: dict):
    assert CONTRACT <= set(t)
    assert set(t["profile"]) >= {"name", "clock_hz", "cpi", "source"}
    assert set(t["cycles_per_tick"]) == {"max", "p99", "mean"} and set(t["us_per_tick"]) == {"max", "p99", "mean"}
    assert t["tick_period_us"] == 10000
    assert isinstance(t["cycles_per_tick"]["max"], int) and isinstance(t["profile"]["clock_hz"], int)
    assert t["instruction_source"] in ("emulator", "model")


@needs_arm
def test_run_default_encoder_on_m4f_emulated(image_path, tmp_path):
    out = tmp_path / "run"
    rc = main(["run", "--image", str(image_path), "--profile", "cortex-m4f-168", "--out", str(out),
               "--ticks", "120", "--quiet"])
    assert rc == 0
    t = json.loads((out / "timing.json").read_text())
    _check_contract(t)
    assert t["instruction_source"] == "emulator"
    assert set(t["emulator"]) >= {"name", "instructions_per_tick_max", "bit_exact_vs_reference"}
    assert t["emulator"]["bit_exact_vs_reference"] is True
    assert t["emulator"]["fp_instructions"] == 0
    assert t["overruns"] == 0
    # Target: the encoder step itself within 1 ms (10 % of the tick) on the M4F @168 MHz.
    assert t["kernel_cycles_per_tick"]["max"] / 168e6 <= 1.0e-3
    assert t["ticks"] == 120 and 1.0 < t["profile"]["cpi"] < 2.0
    assert (out / "timeline.png").stat().st_size > 10_000
    st = np.load(out / "states.npz")
    assert st["features_q"].shape == (120, 16) and st["features_q"].dtype == np.int16
    frames = FrameDecoder(synced_at_start=True).feed((out / "states.tacwire").read_bytes())
    assert len(frames) == 120
    # The wire carries the feature on tacwire's power-of-two grid: the host's values() equal the kernel's
    # feature (features_q * feat_scale) to within one wire LSB.
    real = st["features_q"][-1] * float(st["feat_scale"])
    assert np.abs(frames[-1].values() - real).max() <= 2.0 ** -int(st["wire_frac_bits"]) + 1e-6
    assert frames[-1].frac_bits == int(st["wire_frac_bits"])
    assert t["link_bytes_per_s"] == pytest.approx(100 * len((out / "states.tacwire").read_bytes()) / 120)


def test_run_model_only_and_recording_input(image_path, tmp_path):
    rec = tmp_path / "rec.npz"
    t_s = np.arange(300) / 100.0
    np.savez(rec, t_s=t_s, force_N=np.where((t_s > 1) & (t_s < 2), 3.0, 0.0))
    out = tmp_path / "m0"
    rc = main(["run", "--image", str(image_path), "--profile", "cortex-m0plus-64", "--input", str(rec),
               "--out", str(out), "--no-emulator", "--quiet", "--policy", "hold"])
    assert rc == 0
    t = json.loads((out / "timing.json").read_text())
    _check_contract(t)
    assert t["instruction_source"] == "model" and t["emulator"] is None and t["ticks"] == 300


def test_bad_inputs_give_clear_errors(image_path, tmp_path, capsys):
    assert main(["run", "--image", str(tmp_path / "missing.fwimg"), "--out", str(tmp_path / "o")]) == 2
    assert "cannot read firmware image" in capsys.readouterr().err
    bad = tmp_path / "bad.fwimg"
    blob = bytearray(image_path.read_bytes())
    blob[-1] ^= 0xFF
    bad.write_bytes(bytes(blob))
    assert main(["run", "--image", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "CRC-32 mismatch" in capsys.readouterr().err
    assert main(["run", "--image", str(image_path), "--profile", "z80-4", "--out", str(tmp_path / "o")]) == 2
    assert "unknown MCU profile" in capsys.readouterr().err
    assert main(["run", "--image", str(image_path), "--out", str(tmp_path / "o"), "--input",
                 str(tmp_path / "nope.npz")]) == 2
    assert "nope.npz" in capsys.readouterr().err
    assert main(["budget", "--d-models", "8,x"]) == 2
    assert "--d-models" in capsys.readouterr().err


@needs_arm
def test_budget_reports_an_over_budget_config(tmp_path):
    from firmware_sim.budget import build_image, measure_kernel, probe_stream, rows_for_image, table_markdown

    xq = probe_stream(2)
    big = build_image(128, 4, calib_ticks=300)
    rows = rows_for_image(big, {"cortex-m4": measure_kernel(big, "cortex-m4", xq, check_reference=False)})
    m4 = next(r for r in rows if r.profile == "cortex-m4f-168")
    assert m4.source == "emulator"
    assert not m4.fits and m4.margin_ms < 0 and m4.utilization > 1.0
    assert "**NO**" in table_markdown([m4])
    small = build_image(8, 1, calib_ticks=300)
    rows = rows_for_image(small, {"cortex-m4": measure_kernel(small, "cortex-m4", xq)})
    m4 = next(r for r in rows if r.profile == "cortex-m4f-168")
    assert m4.fits and m4.fits_high and m4.extra["bit_exact"] is True
    # Profiles without a measurement of their core fall back to the MAC model, labelled as such.
    assert next(r for r in rows if r.profile == "cortex-m0plus-64").source == "model"


def test_budget_cli_model_fallback_writes_report(tmp_path, capsys):
    report = tmp_path / "budget.md"
    rc = main(["budget", "--d-models", "8", "--n-layers", "1", "--no-emulator", "--quiet", "--report", str(report)])
    assert rc == 0
    text = report.read_text()
    assert "cortex-m4f-168" in text and "| model |" in text
    data = json.loads(report.with_suffix(".json").read_text())
    assert len(data["rows"]) == 4 and all(r["source"] == "model" for r in data["rows"])
    assert "profile" in capsys.readouterr().out
