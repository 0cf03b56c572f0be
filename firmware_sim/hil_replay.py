"""Hardware-in-the-loop replay on an emulated board: the board firmware in QEMU, fed a recording over its UART.

The firmware built by board_project (replay input) boots in ``qemu-system-arm -M <machine>`` with USART1 on a
pseudo-terminal. The host opens that pty with pyserial, as it would open /dev/ttyACM0, and:

1. sends REPORT_COUNTERS command frames until the board answers with a counters frame (it has booted);
2. streams the recording as tacwire raw-sample frames (ADC counts, sample k stamped k * 10 ms), keeping at most
   :data:`WINDOW` samples ahead of the state frames that came back, so the board's sample queue never overflows;
3. reads the state frames back and compares each, bit for bit, with the numpy integer kernel run on the same
   samples (the state frame's device_time_us names the sample behind it);
4. asks for the counters once more (CRC errors, overruns, held frames, dropped samples, as the board counted).

QEMU runs in a child process with a hard time limit and is always terminated, also on errors and Ctrl-C.

QEMU's virtual clock follows the host's, so the board's ``overruns`` counter also counts host scheduling stalls
(a descheduled QEMU catches up several SysTick edges at once); the firmware's own cost per tick is what
``firmware_sim run`` measures. Replayed samples wait in the board's queue, so such stalls lose no sample.
"""

from __future__ import annotations

import os
import re
import select
import shutil
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tacbase.errors import MissingDependencyError

from .errors import FirmwareSimError

QEMU = "qemu-system-arm"
QEMU_HINT = "apt-get install qemu-system-arm"
TICK_US = 10_000
WINDOW = 8                  # samples sent ahead of the last state frame received (the board queues 256)
BOOT_TIMEOUT_S = 30.0       # from QEMU start to the first counters frame
SILENCE_TIMEOUT_S = 5.0     # no byte from the board for this long while samples are outstanding: it stopped
MAX_HIL_TICKS = 100_000     # 1000 s of replay at the board's 100 Hz tick


def require_qemu() -> str:
    """Path of qemu-system-arm, or MissingDependencyError naming the package."""
    path = shutil.which(QEMU)
    if path is None:
        raise MissingDependencyError(QEMU, QEMU_HINT)
    return path


def expected_wire_states(image, input_q12: np.ndarray) -> np.ndarray:
    """The numpy integer kernel on `input_q12` (T, C) int32 Q12 newtons: the (T, n_out) int16 wire payloads."""
    from .tick_kernels import ReferenceTickKernel

    kernel = ReferenceTickKernel(image)
    kernel.reset()
    out = np.zeros((input_q12.shape[0], kernel.n_out), np.int16)
    for k, row in enumerate(input_q12):
        res = kernel.tick(int(row[0]) if row.size == 1 else row)
        out[k] = kernel.to_wire(res.out)
    return out


class QemuBoard:
    """`qemu-system-arm -M machine -kernel elf` with serial0 on a pty; a context manager that always kills it."""

    def __init__(self, elf: Path, machine: str, boot_timeout_s: float = BOOT_TIMEOUT_S):
        self.cmd = [require_qemu(), "-M", machine, "-kernel", str(elf), "-display", "none", "-monitor", "none",
                    "-serial", "pty"]
        self.machine = machine
        self.boot_timeout_s = boot_timeout_s
        self.proc: subprocess.Popen | None = None
        self.pty: str | None = None

    def __enter__(self) -> QemuBoard:
        self.proc = subprocess.Popen(self.cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT)
        try:
            self.pty = self._read_pty_path()
        except BaseException:
            self.close()
            raise
        return self

    def _read_pty_path(self) -> str:
        # QEMU announces "char device redirected to /dev/pts/N (label serial0)" before the guest runs.
        deadline = time.monotonic() + self.boot_timeout_s
        text = b""
        fd = self.proc.stdout.fileno()
        while time.monotonic() < deadline:
            ready, _, _ = select.select([fd], [], [], max(0.0, deadline - time.monotonic()))
            if not ready:
                break
            chunk = os.read(fd, 4096)
            if not chunk:
                break
            text += chunk
            m = re.search(rb"(/dev/pts/\d+)", text)
            if m:
                return m.group(1).decode()
        raise FirmwareSimError(f"{QEMU} -M {self.machine} did not open its serial pty within "
                               f"{self.boot_timeout_s:g} s (exit {self.proc.poll()}): "
                               f"{text.decode(errors='replace').strip()[-300:] or 'no output'}")

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def close(self) -> None:
        if self.proc is None:
            return
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self.proc.stdout is not None:
            self.proc.stdout.close()
        self.proc = None

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass
class HilRun:
    """What one replay observed: the state payloads by tick (None: never arrived), duplicates, the counters the
    board reported at the end, the host decoder's counters, every byte the board sent, and the host seconds."""

    states: list
    duplicates: int
    device_counters: dict
    decoder_counters: dict
    uart_tx: bytes
    wall_s: float


def replay(board: QemuBoard, codes: np.ndarray, baud: int, time_limit_s: float) -> HilRun:
    """Stream ADC `codes` (T, C) int32 into the booted `board` and collect its state frames (see module doc)."""
    import serial

    from tacwire import Command, CommandFrame, CountersFrame, FrameDecoder, RawSampleFrame, StateFrame, encode_frame

    t0 = time.monotonic()
    deadline = t0 + time_limit_s
    n = int(codes.shape[0])
    states: list = [None] * n
    duplicates = 0
    capture = bytearray()
    dec = FrameDecoder(accept=(StateFrame, CountersFrame))
    counters_by_seq: dict[int, CountersFrame] = {}
    port = serial.Serial(board.pty, baud, timeout=0.02)
    last_byte = time.monotonic()

    newest = -1                                   # the latest tick whose state frame came back

    def pump() -> None:
        nonlocal duplicates, last_byte, newest
        if not board.alive():
            raise FirmwareSimError(f"{QEMU} exited (code {board.proc.poll() if board.proc else '?'}) mid-run")
        if time.monotonic() > deadline:
            raise FirmwareSimError(f"hil: the run exceeded its time limit of {time_limit_s:g} s")
        try:
            data = port.read(4096)
        except serial.SerialException as exc:
            # the pty vanishes when QEMU exits (a guest lockup ends the emulation)
            try:
                code = board.proc.wait(timeout=5) if board.proc is not None else None
            except subprocess.TimeoutExpired:
                code = "none (still running)"
            raise FirmwareSimError(f"the board's serial port {board.pty} closed ({exc}); {QEMU} exit code {code}: "
                                   "the firmware crashed or QEMU died") from None
        if data:
            last_byte = time.monotonic()
            capture.extend(data)
        for f in dec.feed(data):
            if isinstance(f, CountersFrame):
                counters_by_seq[f.seq] = f
                continue
            k = f.device_time_us // TICK_US
            if f.device_time_us % TICK_US or not 0 <= k < n:
                continue                                     # not a sample we sent: counted as lost below
            if states[k] is None:
                states[k] = np.asarray(f.payload)
                newest = max(newest, k)
            else:
                duplicates += 1

    def ask_counters(seq: int, timeout_s: float) -> CountersFrame:
        end = time.monotonic() + timeout_s
        next_send = 0.0
        while seq not in counters_by_seq:
            if time.monotonic() > end:
                raise FirmwareSimError(f"the board did not answer REPORT_COUNTERS within {timeout_s:g} s "
                                       "(it did not boot, or it stopped)")
            if time.monotonic() >= next_send:
                port.write(encode_frame(CommandFrame(seq, Command.REPORT_COUNTERS)))
                next_send = time.monotonic() + 0.25
            pump()
        return counters_by_seq[seq]

    try:
        ask_counters(1, min(BOOT_TIMEOUT_S, time_limit_s))
        sent = 0
        while newest < n - 1:
            while sent < n and sent - (newest + 1) < WINDOW:
                port.write(encode_frame(RawSampleFrame(sent, sent * TICK_US, codes[sent].astype(np.int32))))
                sent += 1
            pump()
            if time.monotonic() - last_byte > SILENCE_TIMEOUT_S:
                if sent == n:
                    break                                    # the last frames were lost; the report counts them
                raise FirmwareSimError(f"the board stopped sending: no byte for {SILENCE_TIMEOUT_S:g} s after "
                                       f"{sum(s is not None for s in states)} of {n} state frames")
        final = ask_counters(2, 5.0)
    finally:
        port.close()
    return HilRun(states=states, duplicates=duplicates, device_counters=final.counters,
                  decoder_counters=dec.counters.as_dict(), uart_tx=bytes(capture), wall_s=time.monotonic() - t0)


def compare(run: HilRun, expected: np.ndarray) -> dict:
    """Tick-by-tick comparison of the received payloads with `expected` (T, n_out) int16."""
    n = expected.shape[0]
    got = [k for k in range(n) if run.states[k] is not None]
    exact = [k for k in got if np.array_equal(run.states[k], expected[k])]
    bad = sorted(set(got) - set(exact))
    return {"ticks": n, "frames_received": len(got), "frames_lost": n - len(got), "duplicate_frames": run.duplicates,
            "bit_exact_ticks": len(exact), "mismatched_ticks": len(bad),
            "first_mismatched_tick": bad[0] if bad else None,
            "crc_errors": int(run.decoder_counters.get("crc_errors", 0))}


class BoardDevice:
    """The emulated board as a live device for a host program (the closed-loop demo's `--device qemu`).

    Boots `elf` (a replay-input build of board_project) in QEMU and waits until it answers. `port` is then the pty
    the host opens with pyserial, as it would open /dev/ttyACM0, to read the board's state frames; `feed(force_N)`
    sends one 100 Hz sample, (C,) newtons converted by `adc` without noise, as a raw-sample frame through a
    write-only handle, so the feeder never takes bytes the host should read. QEMU stops when the context ends.
    """

    def __init__(self, elf: Path, machine: str, adc, baud: int = 921_600):
        self.board = QemuBoard(elf, machine)
        self.adc = adc
        self.baud = baud
        self.port: str | None = None
        self.samples_sent = 0
        self._w: int | None = None

    def __enter__(self) -> BoardDevice:
        import tty

        import serial

        from tacwire import Command, CommandFrame, CountersFrame, FrameDecoder, encode_frame

        self.board.__enter__()
        try:
            port = serial.Serial(self.board.pty, self.baud, timeout=0.05)
            try:
                dec = FrameDecoder(accept=(CountersFrame,))
                for i in range(int(BOOT_TIMEOUT_S / 0.05)):
                    if i % 5 == 0:
                        port.write(encode_frame(CommandFrame(0, Command.REPORT_COUNTERS)))
                    if dec.feed(port.read(4096)):
                        break
                else:
                    raise FirmwareSimError(f"the board did not answer REPORT_COUNTERS within {BOOT_TIMEOUT_S:g} s")
            finally:
                port.close()
            self._w = os.open(self.board.pty, os.O_WRONLY | os.O_NOCTTY)
            tty.setraw(self._w)       # no newline translation of the frames we write
            self.port = self.board.pty
        except BaseException:
            self.close()
            raise
        return self

    def feed(self, force_N) -> None:
        """Send one tick's force, (C,) newtons, stamped samples_sent x 10 ms."""
        from tacwire import RawSampleFrame, encode_frame

        f = np.atleast_1d(np.asarray(force_N, dtype=np.float64))
        codes = np.clip(np.rint((f - self.adc.min_N) / self.adc.lsb_N), 0, self.adc.full_scale_code).astype(np.int32)
        k = self.samples_sent
        os.write(self._w, encode_frame(RawSampleFrame(k % (1 << 32), k * TICK_US, codes)))
        self.samples_sent += 1

    def close(self) -> None:
        if self._w is not None:
            os.close(self._w)
            self._w = None
        self.board.close()

    def __exit__(self, *exc) -> None:
        self.close()
