"""The board project (a flashable STM32F405 tree) and the hardware-in-the-loop replay in QEMU."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from firmware_sim.cli import main
from tacwire import CountersFrame, FrameDecoder, StateFrame


@pytest.fixture(scope="module")
def tiny_path(tiny_image, tmp_path_factory):
    from integer_step.image_format import write_image

    p = tmp_path_factory.mktemp("img") / "tiny.fwimg"
    write_image(p, tiny_image)
    return p


def _recording(path, ticks: int, channels: int = 1):
    t = np.arange(ticks) / 100.0
    press = np.where((t > 0.3) & (t < 1.0), 5.0 * np.sin((t - 0.3) / 0.7 * np.pi), 0.0)
    np.savez(path, t_s=t, force_N=np.repeat(press[:, None], channels, axis=1).squeeze(),
             sample_rate_hz=np.float64(100.0))
    return path


@pytest.mark.needs_arm
def test_project_tree_builds_with_make_alone(tiny_path, tmp_path, capsys):
    out = tmp_path / "fw"
    assert main(["project", "--image", str(tiny_path), "--board", "stm32f405", "--out", str(out), "--quiet"]) == 0
    for name in ("Makefile", "stm32f405.ld", "README.md", "project.json", "src/main.c", "src/startup.c",
                 "include/stm32f405_regs.h", "include/board_config.h", "kernel/fw_kernel.h", "tacwire/tacwire.c"):
        assert (out / name).is_file(), name
    readme = (out / "README.md").read_text()
    assert "PA9" in readme and "st-flash" in readme and "dfu-util" in readme and "openocd" in readme
    proc = subprocess.run(["make", "-s", "-C", str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert (out / "build" / "firmware.elf").stat().st_size > 0 and (out / "build" / "firmware.bin").stat().st_size > 0
    # the ADC build (a real fingertip) compiles too
    proc = subprocess.run(["make", "-s", "-C", str(out), "clean", "all", "INPUT=adc", "OVERRUN=hold"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr


def test_project_refuses_an_unknown_board(tiny_path, tmp_path, capsys):
    assert main(["project", "--image", str(tiny_path), "--board", "stm32f999", "--out", str(tmp_path / "p")]) == 3
    assert "unknown board" in capsys.readouterr().err and not (tmp_path / "p").exists()


def test_hil_refuses_bad_input_before_starting_qemu(tiny_path, tmp_path, capsys, monkeypatch):
    two = _recording(tmp_path / "two.npz", 50, channels=2)
    assert main(["hil", "--image", str(tiny_path), "--recording", str(two), "--out", str(tmp_path / "h")]) in (3,)
    err = capsys.readouterr().err
    assert ("2 force channel(s)" in err) or ("qemu-system-arm" in err)
    import firmware_sim.hil_replay as hil

    monkeypatch.setattr(hil, "QEMU", "qemu-system-arm-not-installed")
    one = _recording(tmp_path / "one.npz", 50)
    assert main(["hil", "--image", str(tiny_path), "--recording", str(one), "--out", str(tmp_path / "h")]) == 3
    assert "apt-get install qemu-system-arm" in capsys.readouterr().err
    assert not (tmp_path / "h").exists()


@pytest.mark.needs_arm
@pytest.mark.needs_qemu
def test_hil_replay_is_bit_exact_on_every_tick(tiny_path, tmp_path):
    rec = _recording(tmp_path / "press.npz", 150)
    out = tmp_path / "hil"
    assert main(["hil", "--image", str(tiny_path), "--recording", str(rec), "--out", str(out), "--quiet",
                 "--time-limit", "50"]) == 0
    report = json.loads((out / "hil_report.json").read_text())
    assert {"ticks", "frames_received", "frames_lost", "bit_exact_ticks", "mismatched_ticks", "crc_errors", "board",
            "qemu_machine"} <= set(report)
    assert report["ticks"] == 150 and report["bit_exact_ticks"] == 150 and report["frames_lost"] == 0
    assert report["mismatched_ticks"] == 0 and report["crc_errors"] == 0 and report["qemu_machine"] == "netduinoplus2"
    dev = report["device_counters"]
    assert dev["state_frames_sent"] == 150 and dev["rx_crc_errors"] == 0 and dev["samples_dropped"] == 0
    assert report["firmware_sizes_bytes"]["text"] > 0
    # uart_tx.bin holds every byte the board sent: the state frames (and the counters answers), readable as tacwire
    frames = FrameDecoder(accept=(StateFrame, CountersFrame)).feed((out / "uart_tx.bin").read_bytes())
    states = [f for f in frames if isinstance(f, StateFrame)]
    assert [f.seq for f in states] == list(range(150))
    assert [f.device_time_us for f in states] == [10_000 * k for k in range(150)]
