"""`tacmamba record` on pseudo-terminals: resampling a 1 kHz text stream, gaps from a tacwire stream with a
dropped and a corrupted frame, Ctrl-C, a vanished and returning port, ports that cannot be opened.

Tests wait on events (the recorder's read hook, its messages, a file written), never on sleeps."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import threading
import tty

import numpy as np
import pytest

from tacmamba.cli import main
from tacmamba.recorder import serial_link
from tacmamba.recorder.episode_writer import read_metadata
from tacmamba.recorder.errors import RecorderError
from tacmamba.recorder.recorder import RecordConfig, Recorder
from tacmamba.recorder.resampling import polyphase_factors, resample_episode
from tactile_data.errors import TactileDataError
from tactile_data.recordings import load_recording, load_ticks
from tacwire.frame import RawSampleFrame, encode_frame
from tacwire.pty_device import PtyDevice

OPEN_PORT = serial_link.open_port
WAIT_S = 10.0   # upper bound on any event wait; a healthy run takes milliseconds


def record_main(argv):
    return main(["record", *argv])


class RawPty:
    """os.openpty in raw mode; a writer thread that starts once the recorder has opened the port."""

    def __init__(self):
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.port = os.ttyname(self.slave)
        self.opened = threading.Event()

    def opener(self, port, baud):
        p = OPEN_PORT(port, baud)
        self.opened.set()
        return p

    def write_when_open(self, data: bytes) -> threading.Thread:
        def go():
            assert self.opened.wait(WAIT_S)
            view = memoryview(data)
            while view:
                n = os.write(self.master, view[:4096])
                view = view[n:]
        t = threading.Thread(target=go, daemon=True)
        t.start()
        return t

    def close(self):
        os.close(self.master)
        os.close(self.slave)


@pytest.fixture
def raw_pty(monkeypatch):
    p = RawPty()
    monkeypatch.setattr(serial_link, "open_port", p.opener)
    yield p
    p.close()


def test_polyphase_factors_and_a_rate_that_is_not_a_ratio():
    assert polyphase_factors(1000.0) == (1, 10)
    assert polyphase_factors(80.0) == (5, 4)
    assert polyphase_factors(250.0) == (2, 5)
    with pytest.raises(RecorderError, match="--rate-in 123.457"):
        polyphase_factors(123.4567)
    f, ok = resample_episode(np.full((80, 2), 1.5), np.ones(80, bool), 80.0)   # 1 s of an 80 Hz HX711
    assert f.shape == (100, 2) and ok.all()
    np.testing.assert_allclose(f, 1.5, rtol=1e-3)   # the polyphase branches of a beta-5 Kaiser sinc: 0.07% ripple


def test_a_gap_masks_the_ticks_its_filter_touches():
    x = np.ones((1000, 1))
    valid = np.ones(1000, bool)
    valid[500:520] = False                           # 20 ms missing at 1 kHz
    f, ok = resample_episode(x, valid, 1000.0)
    assert f.shape == (100, 1) and ok.sum() < 100
    assert not ok[50] and not ok[51] and ok[:47].all() and ok[55:].all()


def test_lines_at_1khz_become_a_100hz_recording_with_the_sine_kept_and_the_alias_filtered(raw_pty, tmp_path):
    # 5 Hz, 1 N signal (kept) + 230 Hz, 0.5 N tone: above the 50 Hz output Nyquist, it would alias to 30 Hz at
    # 0.5 N without the anti-aliasing filter; the Kaiser-windowed filter attenuates it by more than 40 dB.
    k = np.arange(2000)
    t = k / 1000.0
    force = 2.0 + np.sin(2 * np.pi * 5 * t) + 0.5 * np.sin(2 * np.pi * 230 * t)
    lines = ["HX711 ready", "nan", "1,2,3"] + [f"{i},{f:.6f}" for i, f in zip(k, force)]
    writer = raw_pty.write_when_open(("\r\n".join(lines) + "\r\n").encode())
    out = tmp_path / "rec"
    code = record_main(["--port", raw_pty.port, "--out", str(out), "--format", "lines", "--rate-in", "1000",
                        "--time-unit", "ms", "--seconds", "2", "--episodes", "1", "--quiet"])
    writer.join(WAIT_S)
    assert code == 0
    rec = load_recording(out / "episode_000000.npz")
    assert rec.n_samples == 200 and rec.sample_rate_hz == 100.0
    np.testing.assert_allclose(rec.t_s, np.arange(200) / 100.0)
    want = 2.0 + np.sin(2 * np.pi * 5 * rec.t_s)
    err = np.abs(rec.force_N[:, 0] - want)
    # interior: filter passband ripple + residual alias; the ends see the edge padding of a moving sine
    assert err[10:-10].max() < 0.02, err[10:-10].max()
    meta = read_metadata(out / "episode_000000.npz")
    assert meta["rate_in_hz"] == 1000.0 and meta["rate_out_hz"] == 100.0 and meta["format"] == "lines"
    assert meta["input_samples"] == 2000 and meta["ticks_masked"] == 0 and not meta["incomplete"]
    assert meta["session_counts"]["bad_lines"] == 3 and meta["units"] == "N"
    assert meta["resampling"]["up"] == 1 and meta["resampling"]["down"] == 10


def test_tacwire_stream_with_a_dropped_and_a_corrupted_frame_records_a_masked_gap(raw_pty, tmp_path):
    wire = bytearray(b"\x00")                        # the decoder treats bytes before a first delimiter as a tail
    for seq in range(300):
        if 100 <= seq < 105:
            continue                                 # dropped by the link: seq and device time jump
        frame = encode_frame(RawSampleFrame(seq, 5_000_000 + seq * 10_000, np.array([[seq * 0.01]], np.float32)))
        if seq == 200:
            frame = frame[:10] + bytes([frame[10] ^ 0x40]) + frame[11:]   # CRC error: one more sample missing
        wire += frame
    writer = raw_pty.write_when_open(bytes(wire))
    out = tmp_path / "rec"
    code = record_main(["--port", raw_pty.port, "--out", str(out), "--format", "tacwire", "--seconds", "3",
                        "--episodes", "1", "--quiet"])
    writer.join(WAIT_S)
    assert code == 0
    path = out / "episode_000000.npz"
    with pytest.raises(TactileDataError, match="gap"):
        load_recording(path)                         # a gap is never silently filled
    ticks = load_ticks(path, timing_policy="mask")
    assert ticks.n_samples == 300 and (~ticks.valid).sum() == 6
    assert not ticks.valid[100:105].any() and not ticks.valid[200] and ticks.valid[:100].all()
    np.testing.assert_allclose(ticks.force_N[ticks.valid, 0], np.arange(300)[ticks.valid] * 0.01, atol=1e-6)
    meta = read_metadata(path)
    assert meta["input_samples_missing"] == 6 and meta["ticks_masked"] == 6
    assert meta["session_counts"]["crc_errors"] == 1 and meta["session_counts"]["raw_frames_missing"] == 6
    assert meta["device_time_start_s"] == pytest.approx(5.0) and meta["timestamps"] == "device"


class ChunkPort:
    """A port that returns given chunks, then raises KeyboardInterrupt as Ctrl-C does inside a read."""

    def __init__(self, chunks):
        self.chunks = list(chunks)
        self.in_waiting = 0

    def read(self, n):
        if not self.chunks:
            raise KeyboardInterrupt
        return self.chunks.pop(0)

    def write(self, data):
        return len(data)

    def close(self):
        pass


def test_ctrl_c_writes_the_current_episode_incomplete_and_leaves_earlier_ones(tmp_path, monkeypatch):
    out = tmp_path / "rec"
    out.mkdir()
    earlier = out / "episode_000000.npz"
    earlier.write_bytes(b"an earlier run's episode")
    lines = "".join(f"{0.5 + 0.001 * i:.4f}\n" for i in range(150)).encode()
    port = ChunkPort([lines[:700], lines[700:]])
    monkeypatch.setattr(serial_link, "open_port", lambda p, b: port)
    code = record_main(["--port", "fake", "--out", str(out), "--format", "lines", "--seconds", "1", "--quiet"])
    assert code == 130
    assert earlier.read_bytes() == b"an earlier run's episode"
    full, part = load_recording(out / "episode_000001.npz"), load_recording(out / "episode_000002.npz")
    assert full.n_samples == 100 and part.n_samples == 50
    assert not read_metadata(out / "episode_000001.npz")["incomplete"]
    m = read_metadata(out / "episode_000002.npz")
    assert m["incomplete"] and m["ended_by"] == "interrupt" and m["timestamps"] == "none"
    assert not [p for p in out.iterdir() if p.name.startswith(".")]   # no temp file left behind


def test_idle_split_cuts_after_idle_force_following_contact(tmp_path, monkeypatch):
    levels = [0.0] * 50 + [1.0] * 100 + [0.01] * 100 + [2.0] * 100 + [0.0] * 70
    lines = "".join(f"{x}\n" for x in levels).encode()
    monkeypatch.setattr(serial_link, "open_port", lambda p, b: ChunkPort([lines[i:i + 512]
                                                                          for i in range(0, len(lines), 512)]))
    out = tmp_path / "rec"
    assert record_main(["--port", "fake", "--out", str(out), "--format", "lines", "--idle-split", "0.5",
                        "--quiet"]) == 130
    # each episode: the last 0.5 s of idle before contact, the contact, 0.5 s of idle; the idle tail is not one
    assert sorted(p.name for p in out.iterdir()) == ["episode_000000.npz", "episode_000001.npz"]
    a, b = (load_recording(out / f"episode_00000{i}.npz").force_N[:, 0] for i in (0, 1))
    np.testing.assert_allclose(a, [0.0] * 50 + [1.0] * 100 + [0.01] * 50)
    np.testing.assert_allclose(b, [0.01] * 50 + [2.0] * 100 + [0.0] * 50, rtol=1e-6)
    assert read_metadata(out / "episode_000001.npz")["ended_by"] == "idle"


def test_a_vanished_port_ends_the_episode_and_the_recorder_waits_for_it(tmp_path):
    dev = PtyDevice(link_path=tmp_path / "ttyFINGER")
    events = {k: threading.Event() for k in ("open", "20", "vanished", "back")}

    def on_read(rec):
        events["open"].set()
        if rec.samples_in >= 20:
            events["20"].set()

    def say(msg):
        if "vanished" in msg:
            events["vanished"].set()
        if "is back" in msg:
            events["back"].set()

    def device():
        assert events["open"].wait(WAIT_S)
        dev.write_bytes("".join(f"{1.0 + i}\n" for i in range(20)).encode())
        assert events["20"].wait(WAIT_S)
        dev.unplug()
        assert events["vanished"].wait(WAIT_S)
        dev.replug()
        assert events["back"].wait(WAIT_S)
        dev.write_bytes("".join(f"{-1.0 - i}\n" for i in range(30)).encode())

    cfg = RecordConfig(port=dev.port, out_dir=tmp_path / "rec", fmt="lines", seconds=0.3, episodes=2,
                       reconnect_timeout_s=WAIT_S)
    t = threading.Thread(target=device, daemon=True)
    t.start()
    rec = Recorder(cfg, say=say, on_read=on_read)
    try:
        assert rec.run() == 0
    finally:
        t.join(WAIT_S)
        dev.close()
    first, second = rec.written
    m0, m1 = read_metadata(first), read_metadata(second)
    assert m0["ended_by"] == "port_vanished" and m0["incomplete"] and m0["input_samples"] == 20
    assert m1["ended_by"] == "seconds" and not m1["incomplete"]
    np.testing.assert_allclose(load_recording(first).force_N[:, 0], 1.0 + np.arange(20))
    np.testing.assert_allclose(load_recording(second).force_N[:, 0], -1.0 - np.arange(30))


def test_a_missing_or_busy_port_is_a_named_error_exit_3(tmp_path, capsys):
    assert record_main(["--port", str(tmp_path / "ttyNONE"), "--out", str(tmp_path / "r"), "--quiet"]) == 3
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "ttyNONE" in err and "no such device" in err
    dev = PtyDevice()
    holder = serial_link.open_port(dev.port, 115200)
    try:
        assert record_main(["--port", dev.port, "--out", str(tmp_path / "r"), "--quiet"]) == 3
        assert "busy" in capsys.readouterr().err
    finally:
        holder.close()
        dev.close()
    assert not (tmp_path / "r").exists()


def test_sigint_to_the_command_keeps_the_finished_episode_and_marks_the_current_one_incomplete(tmp_path):
    master, slave = os.openpty()
    tty.setraw(slave)
    out = tmp_path / "rec"
    stop = threading.Event()

    def board():   # prints lines for as long as the recorder takes them (a full pty blocks, as a USB CDC link)
        line, i = b"", 0
        while not stop.is_set():
            if select.select([], [master], [], 0.1)[1]:
                line = line or f"{0.25 + 0.001 * (i % 500):.4f}\n".encode()
                n = os.write(master, line)
                line, i = line[n:], i + (n == len(line))

    t = threading.Thread(target=board, daemon=True)
    t.start()
    proc = subprocess.Popen([sys.executable, "-m", "tacmamba", "record", "--port", os.ttyname(slave), "--out",
                             str(out), "--format", "lines", "--seconds", "1", "--quiet"],
                            stderr=subprocess.PIPE, text=True)
    try:
        first = out / "episode_000000.npz"
        # the event is a file appearing: poll its existence, bounded
        for _ in range(600):
            if first.exists() or proc.poll() is not None:
                break
            stop.wait(0.05)
        assert first.exists(), proc.stderr.read() if proc.poll() is not None else "no episode written"
        proc.send_signal(signal.SIGINT)
        err = proc.communicate(timeout=30)[1]
    finally:
        stop.set()
        t.join(5)
        os.close(master)
        os.close(slave)
    assert proc.returncode == 130 and "interrupted" in err
    files = sorted(out.glob("episode_*.npz"))
    *done, last = files
    for f in done:
        assert load_recording(f).n_samples == 100 and not read_metadata(f)["incomplete"]
    meta = read_metadata(last)   # the episode the signal cut, or (if it landed between two) a finished one
    assert meta["ended_by"] == "interrupt" and meta["incomplete"] or meta["ended_by"] == "seconds"
    assert not [p for p in out.iterdir() if p.name.startswith(".")]


def test_adc_count_frames_of_many_samples_scaled_to_newtons_and_a_device_restart_ends_the_episode(
        tmp_path, monkeypatch):
    def frames(seq0, t0_us, count0, n_frames):
        return b"".join(encode_frame(RawSampleFrame(seq0 + j, t0_us + j * 10_000,
                                                    (count0 + 10 * j + np.arange(10, dtype=np.int32))[:, None],
                                                    sample_period_us=1000)) for j in range(n_frames))

    wire = b"\x00" + frames(0, 9_000_000, 1000, 30) + frames(0, 0, 3000, 50)   # the device rebooted: clock at 0
    monkeypatch.setattr(serial_link, "open_port", lambda p, b: ChunkPort([wire]))
    out = tmp_path / "rec"
    assert record_main(["--port", "fake", "--out", str(out), "--rate-in", "1000", "--newtons-per-count", "0.001",
                        "--seconds", "0.5", "--episodes", "2", "--quiet"]) == 0
    a, b = out / "episode_000000.npz", out / "episode_000001.npz"
    ma, mb = read_metadata(a), read_metadata(b)
    assert (ma["ended_by"], ma["input_samples"], mb["ended_by"], mb["input_samples"]) == (
        "device_restart", 300, "seconds", 500)
    assert ma["units"] == mb["units"] == "N" and mb["device_time_start_s"] == 0.0
    rb = load_recording(b)
    assert rb.n_samples == 50
    # a ramp of 1 count (1 mN) per 1 kHz sample; tick j sits at input sample 10 j; the ends see the edge padding
    np.testing.assert_allclose(rb.force_N[5:-5, 0], 3.0 + 0.01 * np.arange(5, 45), atol=2e-4)


def test_a_device_period_that_contradicts_rate_in_is_a_named_error(tmp_path, monkeypatch, capsys):
    frame = RawSampleFrame(7, 0, np.zeros((10, 1), np.float32), sample_period_us=1000)   # 1 kHz samples
    monkeypatch.setattr(serial_link, "open_port", lambda p, b: ChunkPort([b"\x00" + encode_frame(frame)]))
    assert record_main(["--port", "fake", "--out", str(tmp_path / "r"), "--quiet"]) == 3
    assert "frame seq 7 declares a sample period of 1000 us" in capsys.readouterr().err


class KeyboardStdin:
    """A terminal's stdin stand-in: a pipe that select() watches and isatty() claims to be a terminal."""

    def __init__(self):
        r, self.w = os.pipe()
        self.r = os.fdopen(r)

    def fileno(self):
        return self.r.fileno()

    def isatty(self):
        return True

    def readline(self):
        return self.r.readline()

    def press_enter(self):
        os.write(self.w, b"\n")


def test_enter_on_a_terminal_ends_the_episode(tmp_path, monkeypatch):
    keys = KeyboardStdin()
    monkeypatch.setattr(sys, "stdin", keys)
    port = ChunkPort([b"".join(f"{1 + i}\n".encode() for i in range(30)), b"5\n" * 20])

    def on_read(rec):
        if rec.samples_in == 30 and not rec.written:
            keys.press_enter()

    rec = Recorder(RecordConfig(port="fake", out_dir=tmp_path / "rec", fmt="lines", quiet=True),
                   opener=lambda p, b: port, on_read=on_read)
    with pytest.raises(KeyboardInterrupt):
        rec.run()
    os.close(keys.w)
    keys.r.close()
    first, second = rec.written
    assert read_metadata(first)["ended_by"] == "enter" and load_recording(first).n_samples == 30
    assert read_metadata(second)["ended_by"] == "interrupt" and load_recording(second).n_samples == 20


def test_a_device_clock_one_percent_fast_is_neither_gaps_nor_duplicates(tmp_path, monkeypatch):
    # an "80 Hz" HX711 runs off an RC oscillator: its samples drift against the nominal grid
    lines = "".join(f"{k * 9.9:.1f},{k}\n" for k in range(1000)).encode()
    monkeypatch.setattr(serial_link, "open_port", lambda p, b: ChunkPort([lines]))
    out = tmp_path / "rec"
    assert record_main(["--port", "fake", "--out", str(out), "--format", "lines", "--time-unit", "ms",
                        "--seconds", "10", "--episodes", "1", "--quiet"]) == 0
    meta = read_metadata(out / "episode_000000.npz")
    assert meta["input_samples_missing"] == 0 and meta["session_counts"]["duplicate_samples"] == 0
    assert meta["ticks"] == 1000 and meta["rate_measured_hz"] == pytest.approx(100 / 0.99)
