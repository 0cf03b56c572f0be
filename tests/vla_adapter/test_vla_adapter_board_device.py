"""The closed-loop demo through the emulated STM32F405 board (``vla_adapter demo --device qemu``)."""

from __future__ import annotations

import json

import pytest

from vla_adapter.cli import main


@pytest.fixture(scope="module")
def tiny_fwimg(tiny_image, tmp_path_factory):
    from integer_step.image_format import write_image

    p = tmp_path_factory.mktemp("img") / "tiny.fwimg"
    write_image(p, tiny_image)
    return p


@pytest.mark.needs_arm
@pytest.mark.needs_qemu
def test_demo_runs_through_the_board_in_qemu(tiny_fwimg, tmp_path):
    from vla_adapter.closed_loop_demo import run_demo
    from vla_adapter.demo_config import DemoConfig

    cfg = DemoConfig(device="qemu", image_file=str(tiny_fwimg), n_policy_steps=4, consumer_period_s=0.4,
                     replug_before_step=2, replug_off_s=0.15, policy_compute_ms=10, embed_width=64, settle_s=0.1)
    summary = run_demo(cfg, tmp_path, verbose=False)
    data = json.loads((tmp_path / "closed_loop.json").read_text())
    assert data == json.loads(json.dumps(summary))
    assert data["config"]["device"] == "qemu" and data["device"]["kind"] == "qemu"
    assert data["device"]["qemu_machine"] == "netduinoplus2" and data["device"]["firmware_sizes_bytes"]["text"] > 0
    ticks = data["consumer_ticks"]
    # the replug (a pause in the samples, then the board's encoder reset) can leave the policy step after it without
    # a fresh state or not, depending on how soon the emulated board answers; the replug itself is counted below
    assert ticks[0]["valid"] and ticks[1]["valid"] and sum(not t["valid"] for t in ticks) <= 1
    assert ticks[0]["seq"] < ticks[1]["seq"]
    assert all(t["sample_to_token_ms"] > 0 for t in ticks if t["valid"])
    dev = data["device"]
    board = dev["board_counters"]
    # no input lost on the way in (else no host can say which samples the board's states are of)
    assert board["samples_dropped"] == 0 and board["rx_crc_errors"] == 0 and board["samples_missing"] == 0, board
    assert board["state_frames_sent"] > 100
    # every state a policy step read is the numpy integer kernel's on the samples the board was fed, bit for bit
    assert dev["policy_reads_checked"] >= 3, dev["policy_reads_checked"]
    assert dev["policy_reads_bit_exact"] == dev["policy_reads_checked"], json.dumps(
        {k: dev[k] for k in ("policy_reads_mismatched", "resets_before_sample", "samples_sent", "overruns")})
    assert dev["replugs"] == 1 and data["link_counters"]["generation_changes"] == 1
    assert data["link_counters"]["crc_errors"] == 0 and data["link_counters"]["seq_gaps"] == 0
    assert data["fast_path"]["frames"] > 100


def test_demo_device_flags_are_checked(tiny_fwimg, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["demo", "--device", "qemu", "--out", str(out)]) == 3
    assert "--image" in capsys.readouterr().err
    assert main(["demo", "--device", "wire", "--out", str(out)]) == 3
    assert "--wire" in capsys.readouterr().err
    assert main(["demo", "--device", "qemu", "--image", str(tiny_fwimg), "--checkpoint", "x.ckpt",
                 "--out", str(out)]) == 3
    assert "--checkpoint" in capsys.readouterr().err
    assert not (out / "closed_loop.json").exists()


def test_demo_qemu_without_the_tools_names_the_packages(tiny_fwimg, tmp_path, capsys, monkeypatch):
    import shutil

    real_which = shutil.which
    monkeypatch.setattr(shutil, "which", lambda name: None if name == "qemu-system-arm" else real_which(name))
    out = tmp_path / "out"
    assert main(["demo", "--device", "qemu", "--image", str(tiny_fwimg), "--out", str(out)]) == 3
    err = capsys.readouterr().err
    assert err.startswith("error:") and "qemu-system-arm" in err and "apt-get install" in err
    assert len(err.strip().splitlines()) == 1 and not (out / "closed_loop.json").exists()


@pytest.mark.needs_arm
@pytest.mark.needs_qemu
def test_a_board_that_dies_mid_run_is_a_named_error(tiny_fwimg, tmp_path):
    import numpy as np

    from vla_adapter.board_device import QemuBoardDevice
    from vla_adapter.errors import VlaAdapterError

    with QemuBoardDevice(tiny_fwimg, np.zeros(100), tmp_path) as dev:
        dev.start()
        dev._board.board.proc.kill()                 # QEMU dies under the running feeder
        assert dev.failed.wait(10.0)                 # the feeder's next write finds the pty gone
        with pytest.raises(VlaAdapterError, match="exited mid-run"):
            dev.check()
