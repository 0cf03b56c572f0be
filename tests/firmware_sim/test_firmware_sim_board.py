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


@pytest.fixture(scope="module")
def tiny_project(tiny_path, tmp_path_factory):
    """`firmware_sim project --build` of the tiny image (replay input): the tree and its build."""
    out = tmp_path_factory.mktemp("proj") / "fw"
    assert main(["project", "--image", str(tiny_path), "--board", "stm32f405", "--out", str(out), "--build",
                 "--quiet"]) == 0
    return out


@pytest.fixture(scope="module")
def tiny_board_elf(tiny_project):
    return tiny_project / "build" / "firmware.elf"


@pytest.mark.needs_arm
def test_project_tree_builds_with_make_alone(tiny_project, tmp_path):
    import shutil

    out = tiny_project
    for name in ("Makefile", "stm32f405.ld", "README.md", "project.json", "src/main.c", "src/startup.c",
                 "include/stm32f405_regs.h", "include/board_config.h", "kernel/fw_kernel.h", "tacwire/tacwire.c"):
        assert (out / name).is_file(), name
    readme = (out / "README.md").read_text()
    assert "PA9" in readme and "st-flash" in readme and "dfu-util" in readme and "openocd" in readme
    info = json.loads((out / "project.json").read_text())
    assert info["sizes_bytes"]["text"] > 0 and info["qemu_machine"] == "netduinoplus2"
    # the weight tables fit the F405's SRAM: the generator's default and the measured build agree
    assert info["weights_in"] == "sram" and info["sizes_bytes"]["weights_in"] == "sram"
    assert info["sizes_bytes"]["weight_table_bytes"] > 0 and "WEIGHTS ?= sram" in (out / "board.mk").read_text()
    assert (out / "build" / "firmware.elf").stat().st_size > 0 and (out / "build" / "firmware.bin").stat().st_size > 0
    # `make -C DIR` on a fresh copy of the tree, in the ADC input and hold policy variant a real fingertip uses
    copy = tmp_path / "fw"
    shutil.copytree(out, copy, ignore=shutil.ignore_patterns("build"))
    proc = subprocess.run(["make", "-s", "-C", str(copy), "INPUT=adc", "OVERRUN=hold"], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert (copy / "build" / "firmware.elf").is_file() and (copy / "build" / "firmware.bin").is_file()
    assert (copy / "build" / "weights.sram").is_file()
    # WEIGHTS=flash relinks with the tables in flash
    proc = subprocess.run(["make", "-s", "-C", str(copy), "WEIGHTS=flash"], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert (copy / "build" / "weights.flash").is_file() and not (copy / "build" / "weights.sram").exists()
    assert "FLASH" in (copy / "build" / "weights_placement.ld").read_text()


def test_project_refuses_an_unknown_board_and_a_truncated_image(tiny_path, tmp_path, capsys):
    assert main(["project", "--image", str(tiny_path), "--board", "stm32f999", "--out", str(tmp_path / "p")]) == 3
    assert "unknown board" in capsys.readouterr().err and not (tmp_path / "p").exists()
    cut = tmp_path / "cut.fwimg"
    cut.write_bytes(tiny_path.read_bytes()[:100])
    assert main(["project", "--image", str(cut), "--out", str(tmp_path / "p")]) == 3
    err = capsys.readouterr().err
    assert err.startswith("error:") and "cut.fwimg" in err and not (tmp_path / "p").exists()


def test_hil_refuses_bad_input_before_starting_qemu(tiny_path, tmp_path, capsys, monkeypatch):
    two = _recording(tmp_path / "two.npz", 50, channels=2)
    assert main(["hil", "--image", str(tiny_path), "--recording", str(two), "--out", str(tmp_path / "h")]) == 3
    assert "2 force channel(s)" in capsys.readouterr().err
    t = np.arange(50) / 50.0
    slow = tmp_path / "rate50.npz"
    np.savez(slow, t_s=t, force_N=np.zeros(50), sample_rate_hz=np.float64(50.0))
    assert main(["hil", "--image", str(tiny_path), "--recording", str(slow), "--out", str(tmp_path / "h")]) == 3
    assert "recorded at 50 Hz" in capsys.readouterr().err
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
    assert 0 < dev["stack_used_bytes"] < 16 * 1024
    assert report["firmware_sizes_bytes"]["text"] > 0
    uni = report["unicorn_on_same_binary"]
    assert uni["bit_exact_vs_reference"] is True and uni["instructions_per_tick_max"] > 0
    # uart_tx.bin holds every byte the board sent: the state frames (and the counters answers), readable as tacwire
    frames = FrameDecoder(accept=(StateFrame, CountersFrame)).feed((out / "uart_tx.bin").read_bytes())
    states = [f for f in frames if isinstance(f, StateFrame)]
    assert [f.seq for f in states] == list(range(150))
    assert [f.device_time_us for f in states] == [10_000 * k for k in range(150)]


def _until(port, dec, want, resend=None, max_reads=600):
    """Read frames until want(frames) holds; `resend` bytes go out again every 20 reads (a board still booting
    drops what arrives before its UART is on). The bound only ends a broken run."""
    frames = []
    for i in range(max_reads):
        if resend is not None and i % 20 == 0:
            port.write(resend)
        frames += dec.feed(port.read(4096))
        if want(frames):
            return frames
    raise AssertionError(f"board did not answer: got {frames}")


@pytest.mark.needs_arm
@pytest.mark.needs_qemu
def test_board_commands_choose_the_stream_and_reset_the_encoder(tiny_board_elf):
    import serial

    from firmware_sim.hil_replay import QemuBoard
    from tacwire import Command, CommandFrame, RawSampleFrame, Stream, encode_frame

    def counters(seq):
        return lambda fs: any(isinstance(f, CountersFrame) and f.seq == seq for f in fs)

    with QemuBoard(tiny_board_elf, "netduinoplus2") as board:
        port = serial.Serial(board.pty, 921600, timeout=0.05)
        dec = FrameDecoder(accept=(StateFrame, RawSampleFrame, CountersFrame))
        try:
            _until(port, dec, counters(1), resend=encode_frame(CommandFrame(1, Command.REPORT_COUNTERS)))
            fs = _until(port, dec, counters(2), resend=encode_frame(CommandFrame(2, Command.SET_STREAM, Stream.BOTH)))
            assert fs[-1].stream is Stream.BOTH
            port.write(encode_frame(RawSampleFrame(0, 0, np.array([[2500]], np.int32))))
            fs = _until(port, dec, lambda fs: any(isinstance(f, StateFrame) for f in fs)
                        and any(isinstance(f, RawSampleFrame) for f in fs))
            first = next(f for f in fs if isinstance(f, StateFrame))
            echo = next(f for f in fs if isinstance(f, RawSampleFrame))
            assert first.encoder_generation == 0 and echo.samples.tolist() == [[2500]]
            fs = _until(port, dec, counters(3), resend=encode_frame(CommandFrame(3, Command.RESET_ENCODER)))
            assert next(f for f in fs if isinstance(f, CountersFrame)).encoder_generation == 1
            port.write(encode_frame(RawSampleFrame(1, 10_000, np.array([[2500]], np.int32))))
            fs = _until(port, dec, lambda fs: any(isinstance(f, StateFrame) for f in fs))
            again = next(f for f in fs if isinstance(f, StateFrame))
            # a fresh encoder state on the same input gives the same output, under the new generation
            assert again.encoder_generation == 1 and again.seq == 0
            assert again.payload.tobytes() == first.payload.tobytes()
        finally:
            port.close()
    assert board.proc is None                         # QEMU is gone once the context ends


@pytest.mark.needs_arm
@pytest.mark.needs_qemu
def test_a_board_that_never_answers_is_a_named_error_and_qemu_is_stopped(tmp_path):
    from firmware_sim.cross_build import build_target
    from firmware_sim.errors import FirmwareSimError
    from firmware_sim.hil_replay import QemuBoard, replay

    # a harness image starts with an entry table, not a vector table: on the board it never boots
    (tmp_path / "fw_kernel.h").write_text("#include <stdint.h>\n#define FW_N_OUT 1\n#define FW_N_IN 1\n"
                                          "#define FW_STATE_BYTES 0\nextern int16_t fw_out[1];\n"
                                          "extern int32_t fw_in[1];\nvoid fw_init(void);\nint32_t fw_tick(void);\n")
    (tmp_path / "k.c").write_text('#include "fw_kernel.h"\nint16_t fw_out[1];\nint32_t fw_in[1];\n'
                                  "void fw_init(void) {}\nint32_t fw_tick(void) { return 0; }\n")
    build = build_target([tmp_path / "k.c"], tmp_path, tmp_path / "build", "cortex-m4")
    with QemuBoard(build.elf, "netduinoplus2") as board:
        with pytest.raises(FirmwareSimError, match="did not answer REPORT_COUNTERS|the firmware crashed"):
            replay(board, np.zeros((5, 1), np.int32), 921600, time_limit_s=3.0)
    assert board.proc is None


@pytest.mark.needs_arm
def test_the_board_binary_is_the_one_unicorn_counts(tiny_image, tiny_board_elf):
    from firmware_sim.board_project import count_instructions
    from firmware_sim.mcu_profiles import get_profile
    from firmware_sim.tick_kernels import EmulatedTickKernel

    xq = (np.arange(6) * 3000)[:, None]
    board = count_instructions(tiny_board_elf.with_suffix(".bin"), xq)
    harness = EmulatedTickKernel(tiny_image, get_profile("cortex-m4f-168"))
    harness.reset()
    counts = [harness.tick(int(x)).instructions for x in xq[:, 0]]
    # the same kernel code and flags: the same instructions per tick as the harness image firmware_sim run counts
    assert board["instructions_per_tick_max"] == max(counts) and harness.bit_exact is True


@pytest.mark.needs_arm
@pytest.mark.needs_qemu
def test_board_device_feeds_force_and_a_host_reads_the_states(tiny_image, tiny_board_elf):
    import serial

    from firmware_sim.adc_model import ADCConfig
    from firmware_sim.hil_replay import BoardDevice, expected_wire_states

    adc = ADCConfig(noise_lsb_rms=0.0)
    force = np.linspace(0.0, 6.0, 20)
    with BoardDevice(tiny_board_elf, "netduinoplus2", adc) as dev:
        host = serial.Serial(dev.port, 921600, timeout=0.05)
        try:
            for f in force:
                dev.feed([f])
            dec = FrameDecoder()
            frames = []
            for _ in range(400):                     # until all 20 arrived; the bound only ends a broken run
                frames += dec.feed(host.read(4096))
                if len(frames) >= 20:
                    break
        finally:
            host.close()
    expected = expected_wire_states(tiny_image, adc.to_q12(adc.sample(force))[:, None])
    assert [f.device_time_us for f in frames] == [10_000 * k for k in range(20)]
    assert all(f.payload.tobytes() == expected[k].tobytes() for k, f in enumerate(frames))
