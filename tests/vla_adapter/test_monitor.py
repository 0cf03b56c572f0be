"""The live monitor: ring buffers and counters in-process, the stand-in device vanishing and coming back, bad input
through the CLI, and the page itself in headless Chromium (Debian's chromium driven by Playwright).

``MONITOR_SCREENSHOT=reports/monitor.png`` makes the browser test save its screenshot there (off by default: a
normal test run writes nothing into reports/).
"""

from __future__ import annotations

import argparse
import io
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest
import torch
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect as ws_connect

from integer_step.image_format import write_image
from tacbase.cli_runner import run
from tacmamba.checkpoint import save_checkpoint
from tacmamba.readout import Readout
from tactile_data.recordings import from_arrays, load_recording, save_recording
from tactile_data.task_generators import GeneratorConfig, generate_batch
from tacwire import COUNTER_NAMES, CountersFrame, RawSampleFrame, StateFrame, Stream, encode_frame
from tacwire.pty_device import PtyDevice
from vla_adapter.monitor.cli_command import add_parser, build_monitor
from vla_adapter.monitor.errors import MonitorError
from vla_adapter.monitor.host_encoder import HostEncoder
from vla_adapter.monitor.monitor_state import SAMPLES, STATES, MonitorConfig, MonitorState
from vla_adapter.monitor.server import MonitorServer
from vla_adapter.monitor.stream_source import CaptureReplay, RecordingReplay, SerialSource, StandinSource

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
N_COUNT = 8


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m vla_adapter")
    add_parser(ap.add_subparsers(dest="command", required=True))
    return ap


def _args(*argv: str) -> argparse.Namespace:
    return _parser().parse_args(["monitor", *argv])


def _wait(cond, timeout_s: float = 10.0, what: str = "condition"):
    """Poll `cond` until it holds (a condition wait with a deadline, not a timed guess)."""
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.01)


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    force, labels = generate_batch(GeneratorConfig(task="button", length_ticks=3000), 1, 3)
    path = tmp_path_factory.mktemp("monitor") / "press.npz"
    save_recording(path, from_arrays(force[0], {"label_count": labels["label_count"][0]}))
    return path


@pytest.fixture(scope="module")
def checkpoint(tiny_encoder, tmp_path_factory) -> Path:
    """The tiny encoder with an (untrained, seeded) readout, saved the way `tacmamba train` saves one."""
    torch.manual_seed(5)
    head = Readout(tiny_encoder.feature_dim, N_COUNT)
    path = tmp_path_factory.mktemp("monitor_ck") / "encoder.ckpt"
    save_checkpoint(path, tiny_encoder, extra={"kind": "tacmamba-stage1+readout", "train_config": {},
                                               "n_count": N_COUNT}, modules={"readout": head})
    return path


def _offline_counts(checkpoint: Path, force: np.ndarray) -> np.ndarray:
    """The readout's count per tick over the whole stream, from the encoder's full-sequence forward pass."""
    host = HostEncoder.from_checkpoint(checkpoint)
    with torch.no_grad():
        lc, _ = host.readout(host.encoder(torch.as_tensor(force[None])))
    return lc[0].argmax(-1).numpy()


def _status(url: str) -> dict:
    with urllib.request.urlopen(url + "api/status", timeout=5) as r:
        assert r.headers["Content-Type"] == "application/json"
        return json.loads(r.read())


# -- in-process: state, sources, server, CLI -------------------------------------------------------------------

def test_host_readout_matches_the_full_sequence_forward(recording, checkpoint, tmp_path):
    state, source, _ = build_monitor(_args("--replay", str(recording), "--checkpoint", str(checkpoint),
                                           "--out", str(tmp_path)))
    for _ in range(250):
        source.tick()
    offline = _offline_counts(checkpoint, source.wire_force()[:250])
    s = state.status()
    assert s["seq"] == 249 and s["frames"] == 250 and s["has_readout"]
    assert s["pred_count"] == int(offline[249])
    assert np.unique(offline).size > 1   # the count moves, so matching it tick by tick means something
    np.testing.assert_array_equal(state.delta(0)["count"], offline)
    # the record button writes exactly the force the host received
    saved = state.save()
    assert (saved["samples"], saved["missing"]) == (250, 0)
    rec = load_recording(saved["path"])
    np.testing.assert_allclose(rec.force_N, source.wire_force()[:250], atol=1e-6)


def test_ring_buffers_stay_bounded_and_a_corrupt_frame_is_counted(recording, tiny_encoder, tmp_path):
    host = HostEncoder(tiny_encoder, None, "tiny")
    source = RecordingReplay(load_recording(recording))
    state = MonitorState(MonitorConfig(window_s=1.0, record_s=2.0), source.kind, host, source.description,
                         record_dir=tmp_path)
    source.attach(state)
    for _ in range(400):
        source.tick()
    source.inject_corrupt_frame()
    source.tick()
    source.tick()
    d = state.delta(0)
    assert len(d["seq"]) == 100 and d["first"] == 401 - 100 and d["next"] == 401
    assert state.delta(d["next"])["seq"] == []
    s = state.status()
    assert (s["crc_errors"], s["drops"], s["seq_gaps"], s["frames"], s["seq"]) == (1, 1, 1, 401, 401)
    assert s["pred_count"] is None and s["phase_source"] == "segmentation"
    saved = state.save()   # the last record_s of the stream, the lost frame a gap in the device's time
    assert (saved["samples"], saved["missing"]) == (200, 1)
    t = np.load(saved["path"])["t_s"]
    assert t.size == 200 and np.count_nonzero(np.diff(t) > 0.015) == 1
    with pytest.raises(MonitorError, match="--out DIR"):
        MonitorState(MonitorConfig(), source.kind, host, "no --out").save()


def test_capture_replay_shows_states_as_received(tmp_path, tiny_encoder):
    frames = [StateFrame.from_float(k, 10_000 * k, 7, np.full(12, (k % 50) / 8.0), dtype="int16", frac_bits=8)
              for k in range(60)]
    cap = tmp_path / "states.tacwire"
    cap.write_bytes(b"".join(encode_frame(f) for f in frames))
    source = CaptureReplay(tmp_path)
    state = MonitorState(MonitorConfig(), STATES, HostEncoder(tiny_encoder, None, "tiny"), source.description)
    source.attach(state)
    for _ in range(75):   # loops back over the capture with fresh seq numbers: no gap
        source.tick()
    s = state.status()
    assert (s["frames"], s["seq"], s["drops"], s["state_width"], s["stream"]) == (75, 74, 0, 12, STATES)
    np.testing.assert_allclose(state.delta(74)["state"][0], frames[74 % 60].values(), atol=1e-4)
    state.record_dir = tmp_path
    with pytest.raises(MonitorError, match="no force samples"):
        state.save()


@pytest.mark.parametrize("stream", ["states", "raw"])
def test_standin_device_vanishes_and_the_monitor_recovers(stream, tiny_encoder):
    source = StandinSource(tiny_encoder, stream=stream)
    state = MonitorState(MonitorConfig(), source.kind, HostEncoder(tiny_encoder, None, "tiny"), source.description)
    source.attach(state)
    source.start()
    try:
        _wait(lambda: state.status()["frames"] > 5, what="the first frames")
        assert state.status()["link_state"] == "receiving"
        source.replug(off_s=0.3)
        _wait(lambda: state.status()["reconnects"] == 1, what="the reconnect")
        before = state.status()["frames"]
        _wait(lambda: state.status()["frames"] > before + 5, what="frames after the reconnect")
        s = state.status()
        assert s["link_state"] == "receiving" and s["device"]["replugs"] == 1 and s["last_error"] is None
        assert s["stream"] == (STATES if stream == "states" else SAMPLES) and s["state_width"] == 8
    finally:
        source.stop()


def test_status_endpoint_and_http_errors(recording, tiny_encoder, capsys):
    host = HostEncoder(tiny_encoder, None, "tiny")
    source = RecordingReplay(load_recording(recording))
    state = MonitorState(MonitorConfig(), source.kind, host, source.description)
    source.attach(state)
    for _ in range(20):
        source.tick()
    server = MonitorServer(state, port=0).start()
    try:
        s = _status(server.url)
        for key in ("frames", "crc_errors", "drops", "reconnects", "seq", "pred_count"):
            assert key in s
        assert s["frames"] == 20 and s["seq"] == 19
        with pytest.raises(urllib.error.HTTPError) as err:
            urllib.request.urlopen(server.url + "secret.txt", timeout=5)
        assert err.value.code == 404
        err.value.close()
        with pytest.raises(MonitorError, match=f"--http-port {server.port}: .* in use"):
            MonitorServer(state, port=server.port).start()
        ws_url = f"ws://127.0.0.1:{server.port}/ws"
        with ws_connect(ws_url, origin=f"http://127.0.0.1:{server.port}") as ws:
            assert json.loads(ws.recv(timeout=10))["status"]["seq"] == 19
        with pytest.raises(InvalidStatus, match="403"):
            ws_connect(ws_url, origin="http://elsewhere.example")
        assert run(_parser, ["monitor", "--replay", str(recording), "--http-port", str(server.port)]) == 3
        assert "in use" in capsys.readouterr().err
    finally:
        server.stop()


def test_no_device_is_a_visible_state(tmp_path, tiny_encoder):
    source = SerialSource(str(tmp_path / "ttyACM-missing"))
    state = MonitorState(MonitorConfig(), STATES, HostEncoder(tiny_encoder, None, "tiny"), source.description)
    source.attach(state)
    source.start()
    try:
        _wait(lambda: state.status()["last_error"] is not None, what="the failed open")
        s = state.status()
        assert s["link_state"] == "no device" and "ttyACM-missing" in s["last_error"] and s["frames"] == 0
    finally:
        source.stop()


def test_busy_port_is_a_visible_state(tiny_encoder):
    """A port another program holds (the link opens ports exclusively): the page says no device and why."""
    device = PtyDevice()
    holder = SerialSource(device.port)
    busy = SerialSource(device.port)
    states = [MonitorState(MonitorConfig(), STATES, HostEncoder(tiny_encoder, None, "tiny"), s.description)
              for s in (holder, busy)]
    holder.attach(states[0])
    busy.attach(states[1])
    holder.start()
    try:
        assert holder.link.wait_connected(5.0)
        busy.start()
        _wait(lambda: states[1].status()["last_error"] is not None, what="the refused open")
        s = states[1].status()
        assert s["link_state"] == "no device" and "lock" in s["last_error"] and device.port in s["last_error"]
    finally:
        busy.stop()
        holder.stop()
        device.close()


def test_serial_port_carrying_raw_samples_and_device_counters(tiny_encoder):
    """A device on a pty streaming raw samples in newtons (the host runs the encoder) and its counters frame."""
    device = PtyDevice()
    source = SerialSource(device.port)
    state = MonitorState(MonitorConfig(), STATES, HostEncoder(tiny_encoder, None, "tiny"), source.description)
    source.attach(state)
    source.start()
    try:
        assert source.link.wait_connected(5.0)
        force = np.linspace(0.0, 1.0, 30, dtype=np.float32)
        for k in range(30):
            device.write_frame(RawSampleFrame(k, 10_000 * k, force[k: k + 1], 10_000))
        device.write_frame(RawSampleFrame(30, 300_000, np.zeros(1, np.int32), 10_000))   # ADC counts: unused
        counters = {**dict.fromkeys(COUNTER_NAMES, 0), "ticks": 31, "raw_frames_sent": 31, "overruns": 2}
        device.write_frame(CountersFrame(0, 300_000, 0, Stream.RAW, counters))
        _wait(lambda: (state.status()["device"] or {}).get("overruns") == 2, what="the counters frame")
        s = state.status()
        assert (s["rows"], s["seq"], s["stream"], s["drops"]) == (30, 29, SAMPLES, 0)
        assert s["unused_frames"]["adc_count_frames"] == 1 and s["device"]["ticks"] == 31
        np.testing.assert_allclose(np.ravel(state.delta(0)["force"]), force, atol=1e-5)
    finally:
        source.stop()
        device.close()


@pytest.mark.needs_arm
@pytest.mark.needs_qemu
def test_qemu_board_streams_states_and_counters(tiny_image, tmp_path):
    """--device qemu: the board firmware for the image, fed ADC codes, answers with states and its counters."""
    image = tmp_path / "tiny.fwimg"
    write_image(image, tiny_image)
    state, source, _ = build_monitor(_args("--device", "qemu", "--image", str(image)))
    source.start()
    try:
        _wait(lambda: state.status()["rows"] >= 50 and "state_frames_sent" in (state.status()["device"] or {}),
              timeout_s=60.0, what="50 states and a counters frame from the board")
        s = state.status()
        assert (s["stream"], s["crc_errors"], s["drops"], s["link_state"]) == (STATES, 0, 0, "receiving")
        assert s["state_width"] == tiny_image.config["n_channels"] * tiny_image.config["d_model"]
        assert s["device"]["rx_crc_errors"] == 0 and s["device"]["samples_sent"] >= 50
    finally:
        source.stop()
    assert not source.board.alive()


def test_cli_serves_the_contract_until_interrupted(recording):
    """The one subprocess smoke test: `python -m vla_adapter monitor --replay ... --http-port 0`, Ctrl-C -> 130."""
    proc = subprocess.Popen([sys.executable, "-m", "vla_adapter", "monitor", "--replay", str(recording),
                             "--http-port", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=Path(__file__).resolve().parents[2])
    try:
        line = proc.stdout.readline()   # printed once the server listens and the stream runs
        url = re.match(r"monitor: (http://127\.0\.0\.1:\d+/) ", line)
        assert url, (line, proc.stderr.read() if proc.poll() is not None else "")
        _wait(lambda: _status(url.group(1))["frames"] > 0, what="the first frame")
        s = _status(url.group(1))
        assert {"frames", "crc_errors", "drops", "reconnects", "seq", "pred_count"} <= set(s)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(30) == 130
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.parametrize("argv, message", [
    (["--replay", "{tmp}/missing.npz"], "no such file"),
    (["--replay", "{tmp}/junk.tacwire"], "no valid tacwire frame"),
    (["--replay", "{rec}", "--http-port", "70000"], None),
])
def test_cli_bad_input_is_one_line(argv, message, tmp_path, recording, capsys):
    (tmp_path / "junk.tacwire").write_bytes(b"\x05\x01\x02\x03\x00" * 8)
    argv = [a.format(tmp=tmp_path, rec=recording) for a in argv]
    code = run(_parser, ["monitor", *argv])
    err = capsys.readouterr().err
    if message is None:
        assert code == 2 and "--http-port" in err
    else:
        assert code == 3 and err.startswith("error: ") and message in err and len(err.strip().splitlines()) == 1


# -- the page, in headless Chromium ----------------------------------------------------------------------------

def _browser():
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("needs Playwright for Python (pip install playwright; the browser is Debian's chromium)")
    if not Path(CHROMIUM).exists():
        pytest.skip("needs Debian's chromium (apt-get install --no-install-recommends chromium)")
    return sync_playwright


def _pixels(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


def test_page_in_headless_chromium(recording, checkpoint, tiny_encoder, tmp_path):
    sync_playwright = _browser()
    state, source, server = build_monitor(_args("--replay", str(recording), "--checkpoint", str(checkpoint),
                                                "--http-port", "0", "--out", str(tmp_path)))
    server.start()
    source.start()
    errors: list[str] = []
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1100, "height": 960})
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(server.url)
            page.wait_for_function("window.monitor.updates > 2 && window.monitor.predCount !== null")

            # the count shown is the host readout's count at the seq shown (stream held so both sides agree)
            source.pause()
            seq = state.status()["seq"]
            page.wait_for_function(f"window.monitor.seq === {seq} && window.monitor.draws > 0")
            shown = page.evaluate("[document.getElementById('seq').textContent, "
                                  "document.getElementById('pred-count').textContent]")
            offline = _offline_counts(checkpoint, source.wire_force()[: seq + 1])
            assert shown == [str(seq), str(int(offline[seq]))]

            # the link counters on the page are the link's own and those of /api/status
            api = _status(server.url)
            link = source.counters()
            ids = {"frames": "frames", "crc_errors": "crc-errors", "drops": "drops", "reconnects": "reconnects",
                   "cobs_errors": "cobs-errors", "seq_gaps": "seq-gaps"}
            page_vals = page.evaluate("(ids) => Object.fromEntries(Object.entries(ids).map(([k, id]) => "
                                      "[k, Number(document.getElementById(id).textContent)]))", ids)
            assert page_vals == {k: api[k] for k in ids}
            assert (page_vals["frames"], page_vals["crc_errors"], page_vals["drops"]) == \
                (link["frames_ok"], link["crc_errors"], link["frames_missing"] + link["raw_frames_missing"])
            assert api["seq"] == seq and api["pred_count"] == int(offline[seq])

            # the trace moves: two screenshots of it 100 ticks (1 s of stream) apart differ
            source.resume()
            trace = page.locator("#trace")
            draws = page.evaluate("window.monitor.draws")
            page.wait_for_function(f"window.monitor.draws > {draws}")
            first = _pixels(trace.screenshot())
            page.wait_for_function(f"window.monitor.seq >= {seq + 100} && window.monitor.draws > {draws + 1}")
            second = _pixels(trace.screenshot())
            changed = np.mean(np.any(first != second, axis=-1))
            assert changed > 0.002, f"only {changed:.4%} of the trace's pixels changed in 1 s of stream"

            # the record button writes the stream as a recording
            page.click("#record-btn")
            page.wait_for_function("document.getElementById('record-msg').textContent.startsWith('saved ')")
            saved = Path(page.text_content("#record-msg").removeprefix("saved ").split(" (")[0])
            rec = load_recording(saved)
            assert saved.parent == tmp_path and rec.n_samples > 100
            np.testing.assert_allclose(rec.force_N[:100], source.wire_force()[:100], atol=1e-6)

            # a corrupt frame on the wire shows up as one more CRC error (and one frame missing) on the page
            crc0 = int(page.text_content("#crc-errors"))
            drops0 = int(page.text_content("#drops"))
            source.inject_corrupt_frame()
            page.wait_for_function(f"document.getElementById('crc-errors').textContent === '{crc0 + 1}' && "
                                   f"document.getElementById('drops').textContent === '{drops0 + 1}'")

            shot = os.environ.get("MONITOR_SCREENSHOT")
            if shot:
                page.screenshot(path=shot, full_page=True)

            # the page says so when the monitor itself goes away (and keeps retrying)
            server.stop()
            page.wait_for_function("document.getElementById('link-state').textContent === 'monitor offline'")
            assert "retrying" in page.text_content("#ws-state")

            # a device that vanishes: the page says so, and shows it receiving again once the device is back
            standin = StandinSource(tiny_encoder)
            state2 = MonitorState(MonitorConfig(), standin.kind, HostEncoder(tiny_encoder, None, "tiny"),
                                  standin.description)
            standin.attach(state2)
            server2 = MonitorServer(state2, port=0).start()
            standin.start()
            try:
                page2 = browser.new_page()
                page2.on("pageerror", lambda e: errors.append(str(e)))
                page2.goto(server2.url)
                badge = "document.getElementById('link-state').textContent"
                page2.wait_for_function(f"{badge} === 'receiving'")
                standin.replug(off_s=1.0)
                page2.wait_for_function(f"{badge} === 'no device' || {badge} === 'stale'")
                page2.wait_for_function(f"{badge} === 'receiving' && "
                                        "document.getElementById('reconnects').textContent === '1'")
                assert "encoder states" in page2.text_content("#trace-note")
            finally:
                standin.stop()
                server2.stop()
            browser.close()
    finally:
        source.stop()
        server.stop()
    assert errors == []
