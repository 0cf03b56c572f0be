"""`python -m firmware_sim run|budget`: the timing.json contract, the budget check, exit codes, bounded inputs and
outputs that never destroy inputs or earlier runs. Driven in-process through main([...]) except one smoke test."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from firmware_sim.cli import main
from firmware_sim.force_input import MAX_TICKS
from tacbase.atomic_output import MANIFEST_NAME
from tacwire import FrameDecoder

CONTRACT = {"profile", "ticks", "tick_period_us", "cycles_per_tick", "us_per_tick", "budget_utilization_max",
            "overruns", "ram_state_bytes", "flash_weight_bytes", "link_bytes_per_s", "instruction_source", "emulator"}


@pytest.fixture(scope="module")
def image_path(default_image, tmp_path_factory):
    from integer_step.image_format import write_image

    p = tmp_path_factory.mktemp("img") / "tacmamba.fwimg"
    write_image(p, default_image)
    return p


def _check_contract(t: dict):
    assert CONTRACT <= set(t)
    assert set(t["profile"]) >= {"name", "clock_hz", "cpi", "source"}
    assert set(t["cycles_per_tick"]) == {"max", "p99", "mean"} and set(t["us_per_tick"]) == {"max", "p99", "mean"}
    assert t["tick_period_us"] == 10000
    assert isinstance(t["cycles_per_tick"]["max"], int) and isinstance(t["profile"]["clock_hz"], int)
    assert t["instruction_source"] in ("emulator", "model")


def _recording(path, force, rate_hz=100.0):
    force = np.asarray(force, dtype=np.float64)
    np.savez(path, t_s=np.arange(force.shape[0]) / rate_hz, force_N=force, sample_rate_hz=np.float64(rate_hz))
    return path


@pytest.mark.needs_arm
def test_run_default_encoder_on_m4f_emulated(image_path, tmp_path):
    out = tmp_path / "run"
    rc = main(["run", "--image", str(image_path), "--profile", "cortex-m4f-168", "--out", str(out),
               "--ticks", "120", "--quiet"])
    assert rc == 0
    t = json.loads((out / "timing.json").read_text())
    _check_contract(t)
    assert t["instruction_source"] == "emulator"
    assert set(t["emulator"]) >= {"name", "instructions_per_tick_max", "bit_exact_vs_reference"}
    assert t["emulator"]["bit_exact_vs_reference"] is True and t["emulator"]["ticks_compared"] == 120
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
    # the whole set carries a manifest naming the command, so a later --out knows what it would replace
    manifest = json.loads((out / MANIFEST_NAME).read_text())
    assert manifest["command"] == "firmware_sim run" and manifest["complete"] is True
    assert {"timing.json", "timeline.png", "states.npz", "states.tacwire"} <= set(manifest["files"])


def test_run_model_only_and_recording_input(image_path, tmp_path):
    t_s = np.arange(300) / 100.0
    rec = _recording(tmp_path / "rec.npz", np.where((t_s > 1) & (t_s < 2), 3.0, 0.0))
    out = tmp_path / "m0"
    rc = main(["run", "--image", str(image_path), "--profile", "cortex-m0plus-64", "--input", str(rec),
               "--out", str(out), "--no-emulator", "--quiet", "--policy", "hold"])
    assert rc == 0
    t = json.loads((out / "timing.json").read_text())
    _check_contract(t)
    assert t["instruction_source"] == "model" and t["emulator"] is None and t["ticks"] == 300


def test_a_recording_is_resampled_to_the_100hz_tick(image_path, tmp_path):
    rec = _recording(tmp_path / "rec50.npz", np.linspace(0.0, 5.0, 100), rate_hz=50.0)
    out = tmp_path / "r50"
    assert main(["run", "--image", str(image_path), "--input", str(rec), "--out", str(out), "--no-emulator",
                 "--quiet"]) == 0
    t = json.loads((out / "timing.json").read_text())
    assert t["ticks"] == 199 and "resampled from 50 Hz" in t["input"]


def test_two_channel_recording_on_a_one_channel_image_is_refused(image_path, tmp_path, capsys):
    rec = _recording(tmp_path / "two.npz", np.zeros((200, 2)))
    out = tmp_path / "o2"
    assert main(["run", "--image", str(image_path), "--input", str(rec), "--out", str(out), "--no-emulator"]) == 3
    err = capsys.readouterr().err
    assert "2 force channel(s)" in err and "takes 1" in err and str(rec) in err
    assert not out.exists()


def test_run_length_is_bounded_before_any_work(image_path, tmp_path, capsys):
    assert main(["run", "--image", str(image_path), "--out", str(tmp_path / "o"), "--ticks", "1000000000"]) == 2
    assert f"outside [1, {MAX_TICKS}]" in capsys.readouterr().err
    # a 1 Hz recording whose timestamps span more than MAX_TICKS ticks at 100 Hz is refused before resampling
    rec = _recording(tmp_path / "long.npz", np.zeros(MAX_TICKS // 100 + 2), rate_hz=1.0)
    assert main(["run", "--image", str(image_path), "--input", str(rec), "--out", str(tmp_path / "o"),
                 "--no-emulator"]) == 3
    err = capsys.readouterr().err
    assert err.startswith("error:") and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_out_never_replaces_a_file_a_foreign_directory_or_an_input(image_path, tmp_path, capsys):
    args = ["run", "--image", str(image_path), "--no-emulator", "--quiet", "--ticks", "20"]
    a_file = tmp_path / "notes.txt"
    a_file.write_text("keep me")
    assert main([*args, "--out", str(a_file)]) == 3
    assert "is not a directory" in capsys.readouterr().err and a_file.read_text() == "keep me"
    foreign = tmp_path / "dataset"
    foreign.mkdir()
    (foreign / "episode.npz").write_bytes(b"data")
    assert main([*args, "--out", str(foreign)]) == 3
    assert "no toolkit command wrote" in capsys.readouterr().err
    assert (foreign / "episode.npz").read_bytes() == b"data"
    assert main([*args, "--out", str(image_path.parent)]) == 3
    assert "input" in capsys.readouterr().err and image_path.exists()


def test_a_second_run_into_the_same_out_needs_overwrite(image_path, tmp_path, capsys):
    out = tmp_path / "again"
    args = ["run", "--image", str(image_path), "--no-emulator", "--quiet", "--out", str(out)]
    assert main([*args, "--ticks", "20"]) == 0
    assert main([*args, "--ticks", "30"]) == 3
    assert "--overwrite" in capsys.readouterr().err
    assert json.loads((out / "timing.json").read_text())["ticks"] == 20
    assert main([*args, "--ticks", "30", "--overwrite"]) == 0
    assert json.loads((out / "timing.json").read_text())["ticks"] == 30


def test_bad_inputs_give_one_line_errors_and_exit_3(image_path, tmp_path, capsys):
    assert main(["run", "--image", str(tmp_path / "missing.fwimg"), "--out", str(tmp_path / "o")]) == 3
    assert "missing.fwimg" in capsys.readouterr().err
    bad = tmp_path / "bad.fwimg"
    blob = bytearray(image_path.read_bytes())
    blob[-1] ^= 0xFF
    bad.write_bytes(bytes(blob))
    assert main(["run", "--image", str(bad), "--out", str(tmp_path / "o")]) == 3
    assert "CRC-32" in capsys.readouterr().err
    assert main(["run", "--image", str(image_path), "--profile", "z80-4", "--out", str(tmp_path / "o")]) == 3
    assert "unknown MCU profile" in capsys.readouterr().err
    assert main(["run", "--image", str(image_path), "--out", str(tmp_path / "o"), "--input",
                 str(tmp_path / "nope.npz")]) == 3
    assert "nope.npz" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    assert main(["budget", "--d-models", "8,x", "--out", str(tmp_path / "b")]) == 2
    assert "--d-models" in capsys.readouterr().err
    assert main(["budget", "--d-models", "100000", "--out", str(tmp_path / "b")]) == 2
    assert "[1, 511]" in capsys.readouterr().err
    assert main(["budget", "--d-models", "8", "--n-layers", "1", "--no-emulator"]) == 3
    assert "--out DIR" in capsys.readouterr().err


def test_cli_smoke_subprocess_exit_code_and_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "firmware_sim", "run", "--image", str(tmp_path / "none.fwimg"),
                           "--out", str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 3
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and "none.fwimg" in lines[0]


@pytest.mark.needs_arm
def test_budget_exits_1_when_the_image_does_not_fit_a_required_profile(image_path, tmp_path, capsys):
    import torch

    from encoder_export.calibration import calibration_ranges, tactile_streams
    from encoder_export.quantize import quantize_encoder
    from integer_step.image_format import write_image
    from tacmamba import EncoderConfig, TacMambaEncoder

    # d_model 32 x 2 layers takes ~14 ms on the Cortex-M0+ @64 MHz (reports/firmware_budget.md): over the 10 ms tick;
    # the default image (d_model 16 x 2, ~6.8 ms) fits there
    torch.manual_seed(0)
    enc = TacMambaEncoder(EncoderConfig(d_model=32, n_layers=2)).eval()
    big = tmp_path / "big.fwimg"
    write_image(big, quantize_encoder(enc, calibration_ranges(enc, tactile_streams(2, 600, 1, seed=0))))
    must = ["--must-fit", "cortex-m4f-168,cortex-m0plus-64"]
    common = ["--d-models", "8", "--n-layers", "1", "--ticks", "2", "--quiet"]
    out = tmp_path / "budget"
    assert main(["budget", "--image", str(big), *common, "--out", str(out), *must]) == 1
    assert "cortex-m0plus-64" in capsys.readouterr().err
    data = json.loads((out / "firmware_budget.json").read_text())
    img = [r for r in data["rows"] if r["d_model"] == 32 and r["n_layers"] == 2]
    m0 = next(r for r in img if r["profile"] == "cortex-m0plus-64")
    m4 = next(r for r in img if r["profile"] == "cortex-m4f-168")
    assert m0["source"] == "emulator" and not m0["fits"] and m0["margin_ms"] < 0 and m0["utilization"] > 1.0
    assert m4["fits"] and m4["extra"]["bit_exact"] is True
    assert "**NO**" in (out / "firmware_budget.md").read_text()
    out2 = tmp_path / "budget_default"
    assert main(["budget", "--image", str(image_path), *common, "--out", str(out2), *must]) == 0
    rows = json.loads((out2 / "firmware_budget.json").read_text())["rows"]
    m0 = next(r for r in rows if r["d_model"] == 16 and r["n_layers"] == 2 and r["profile"] == "cortex-m0plus-64")
    assert m0["fits"] and m0["extra"]["bit_exact"] is True


def test_budget_model_fallback_writes_report_with_out_and_report_alias(tmp_path, capsys):
    out = tmp_path / "b"
    assert main(["budget", "--d-models", "8", "--n-layers", "1", "--no-emulator", "--quiet", "--out", str(out)]) == 0
    from firmware_sim.mcu_profiles import PROFILES

    text = (out / "firmware_budget.md").read_text()
    assert all(f"| {p} | 8 | 1 |" in text for p in PROFILES)
    data = json.loads((out / "firmware_budget.json").read_text())
    assert len(data["rows"]) == 4 and all(r["source"] == "model" for r in data["rows"])
    again = ["budget", "--d-models", "8", "--n-layers", "1", "--no-emulator", "--quiet", "--out", str(out)]
    assert main(again) == 3                       # an earlier budget output is replaced only with --overwrite
    assert main([*again, "--overwrite"]) == 0
    report = tmp_path / "old" / "budget.md"
    assert main(["budget", "--d-models", "8", "--n-layers", "1", "--no-emulator", "--report", str(report)]) == 0
    assert report.is_file() and report.with_suffix(".json").is_file()
    assert "profile" in capsys.readouterr().out


def test_run_streams_raw_samples_beside_the_states(image_path, tmp_path):
    from tacwire import RawSampleFrame, StateFrame

    out = tmp_path / "both"
    assert main(["run", "--image", str(image_path), "--no-emulator", "--quiet", "--ticks", "30", "--stream", "both",
                 "--out", str(out)]) == 0
    wire = (out / "states.tacwire").read_bytes()
    frames = FrameDecoder(synced_at_start=True, accept=(StateFrame, RawSampleFrame)).feed(wire)
    raw = [f for f in frames if isinstance(f, RawSampleFrame)]
    codes = np.load(out / "states.npz")["adc_codes"]
    assert len(raw) == 30 and np.array_equal(np.concatenate([f.samples for f in raw]), codes)
    assert [f.device_time_us for f in raw] == [10_000 * k for k in range(30)]
    # a host that reads states only (revision 1 behaviour) still gets every state and ignores the samples
    states_only = FrameDecoder(synced_at_start=True)
    assert len(states_only.feed(wire)) == 30 and states_only.counters.ignored_frames == 30


@pytest.mark.needs_arm
def test_run_weights_flash_is_slower_and_bit_identical_to_auto(image_path, tmp_path):
    runs = {}
    for w in ("auto", "flash"):
        out = tmp_path / w
        assert main(["run", "--image", str(image_path), "--profile", "cortex-m4f-168", "--out", str(out),
                     "--ticks", "40", "--quiet", "--weights", w]) == 0
        runs[w] = (json.loads((out / "timing.json").read_text()), np.load(out / "states.npz")["features_q"])
    (auto, f_auto), (flash, f_flash) = runs["auto"], runs["flash"]
    # the default image fits the F405's SRAM, so auto places the tables there and copies them at reset
    assert auto["weights_in"] == "sram" and auto["sram_weight_bytes"] > 0 and auto["boot_copy"]
    assert flash["weights_in"] == "flash" and flash["sram_weight_bytes"] == 0
    assert flash["weight_placement"]["requested"] == "flash"
    assert flash["emulator"]["memory"]["weights_in"] == "flash"
    # same kernel, same integers: only the wait states of the weight reads differ
    assert flash["emulator"]["bit_exact_vs_reference"] is True and auto["emulator"]["bit_exact_vs_reference"] is True
    assert np.array_equal(f_auto, f_flash)
    assert flash["kernel_cycles_per_tick"]["max"] > auto["kernel_cycles_per_tick"]["max"]
    assert flash["us_per_tick"]["max"] > auto["us_per_tick"]["max"]
    assert flash["flash_weight_bytes"] > 0 and auto["flash_weight_bytes"] == 0


def test_run_weights_flag_reaches_the_estimate_and_the_project(image_path, tmp_path, capsys):
    t = {}
    for w in ("sram", "flash"):
        out = tmp_path / w
        assert main(["run", "--image", str(image_path), "--profile", "cortex-m4f-168", "--no-emulator", "--quiet",
                     "--ticks", "10", "--weights", w, "--out", str(out)]) == 0
        t[w] = json.loads((out / "timing.json").read_text())
        assert t[w]["weights_in"] == w and t[w]["instruction_source"] == "model"
    assert t["flash"]["cycles_per_tick"]["max"] > t["sram"]["cycles_per_tick"]["max"]
    proj = tmp_path / "proj"
    assert main(["project", "--image", str(image_path), "--weights", "flash", "--quiet", "--out", str(proj)]) == 0
    assert "WEIGHTS ?= flash" in (proj / "board.mk").read_text()
    assert json.loads((proj / "project.json").read_text())["weights_in"] == "flash"
    assert main(["run", "--image", str(image_path), "--weights", "rom", "--out", str(tmp_path / "x")]) == 2
    assert "--weights" in capsys.readouterr().err
