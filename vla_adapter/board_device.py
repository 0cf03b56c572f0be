"""The closed-loop demo's device on the emulated STM32F405 board (``vla_adapter demo --device qemu``).

The firmware image is turned into the board's firmware project (``firmware_sim.board_project``, replay input),
built with arm-none-eabi-gcc and booted in ``qemu-system-arm -M netduinoplus2`` (``firmware_sim.hil_replay.
BoardDevice``). A feeder thread here sends one force sample per 100 Hz tick into the board's USART as a tacwire
raw-sample frame (ADC counts, no noise); the firmware steps its integer kernel on it and streams a state frame back
over the same USART, whose pty the host's :class:`vla_adapter.serial_link.SerialLink` opens as it would open
/dev/ttyACM0. Each sample is stamped with the host's ``time.monotonic()`` in microseconds and the firmware copies
that stamp into the state frame it produced, so the demo's sample -> mailbox -> token latencies are measured on one
clock, as with the stand-in device, and include the UART, the board's sample queue and its 100 Hz tick.

A pty cannot be unplugged: the demo's replug is a pause in the sample stream followed by the RESET_ENCODER command
(the firmware resets its state and bumps the encoder generation, what a rebooted board shows the host).
"""

from __future__ import annotations

import os
import shutil
import threading
import time
from pathlib import Path

import numpy as np

from tacbase.errors import MissingDependencyError
from vla_adapter.errors import VlaAdapterError

BOARD = "stm32f405"
BOARD_TOOLS = ("qemu-system-arm", "arm-none-eabi-gcc", "arm-none-eabi-objcopy", "arm-none-eabi-size", "make")
BOARD_TOOLS_HINT = "apt-get install qemu-system-arm gcc-arm-none-eabi libnewlib-arm-none-eabi make"
COUNTERS_TIMEOUT_S = 5.0


def require_board_tools() -> None:
    """MissingDependencyError naming the packages when QEMU or the Arm toolchain is not on PATH."""
    missing = [t for t in BOARD_TOOLS if shutil.which(t) is None]
    if missing:
        raise MissingDependencyError(f"--device qemu needs {', '.join(missing)}", BOARD_TOOLS_HINT)


class QemuBoardDevice:
    """The board as the demo's device: ``open()`` builds and boots, ``start()``/``stop()`` the 100 Hz feeder,
    ``request_replug(off_s)``, ``close()``. ``port`` is the board's USART pty for the host link.

    image_path: a firmware image (``python -m encoder_export``) of a one-channel encoder; force_N: (T,) newtons,
    fed in order and wrapping; work_dir: where the project is written and built (the caller removes it).
    """

    kind = "qemu"

    def __init__(self, image_path: str | os.PathLike, force_N: np.ndarray, work_dir: str | os.PathLike,
                 rate_hz: float = 100.0) -> None:
        from firmware_sim.adc_model import ADCConfig
        from firmware_sim.board_project import get_board
        from firmware_sim.tick_kernels import wire_requant
        from integer_step.image_format import read_image

        require_board_tools()
        self.image_path = Path(image_path)
        self.image = read_image(self.image_path)
        n_in = int(self.image.config["n_channels"])
        if n_in != 1:
            raise VlaAdapterError(f"--image {self.image_path}: an encoder of {n_in} force channels; the demo feeds "
                                  "one (n_channels 1 expected)")
        self.board = get_board(BOARD)
        self.adc = ADCConfig(noise_lsb_rms=0.0)        # the host sends exact samples: the board's output is
        self.codes = self.adc.sample(np.asarray(force_N, np.float64))  # reproducible bit for bit
        self.frac_bits = wire_requant(self.image)[0]
        self.work_dir = Path(work_dir)
        self.period_s = 1.0 / rate_hz
        self.port: str | None = None
        self.port_desc: str | None = None
        self.sizes: dict | None = None
        self.samples_sent = 0
        self.overruns = 0
        self.replugs = 0
        self.final_counters: dict | None = None
        self._sent_k: dict[int, int] = {}              # device_time_us stamp -> index into the fed sequence
        self._fed: list[int] = []                      # sample index into self.codes, in the order fed
        self._resets_at: list[int] = []                # positions in _fed before which the encoder was reset
        self._board = None
        self._w: int | None = None
        self._stop = threading.Event()
        self._replug_off_s: float | None = None
        self._thread: threading.Thread | None = None
        self._feature_dim: int | None = None
        self.failed = threading.Event()
        self.failure: str | None = None

    @property
    def feature_dim(self) -> int:
        """Length D of the state the board streams (the kernel's output)."""
        from firmware_sim.tick_kernels import ReferenceTickKernel

        if self._feature_dim is None:
            self._feature_dim = int(ReferenceTickKernel(self.image).n_out)
        return self._feature_dim

    @property
    def description(self) -> str:
        sizes = f", firmware text {self.sizes['text']} B / bss {self.sizes['bss']} B" if self.sizes else ""
        return (f"{self.board.name} firmware of {self.image_path} on qemu -M {self.board.qemu_machine}, USART1 "
                f"{self.port}{sizes}; int16 payload frac_bits={self.frac_bits}")

    # -- lifecycle -----------------------------------------------------------------------------------
    def open(self) -> QemuBoardDevice:
        """Write and build the board project, boot it, wait until it answers; sets ``port``."""
        import tty

        from firmware_sim.board_project import ProjectConfig, build_project, write_project
        from firmware_sim.hil_replay import BoardDevice

        project = self.work_dir / "board_project"
        write_project(self.image, self.board, project, ProjectConfig(adc=self.adc),
                      image_name=self.image_path.name)
        self.sizes = build_project(project, input_source="replay")
        self._board = BoardDevice(project / "build" / "firmware.elf", self.board.qemu_machine, self.adc)
        self._board.__enter__()
        try:
            self.port = self._board.port
            self.port_desc = f"{self.port} (USART1 of qemu -M {self.board.qemu_machine})"
            # our own write-only handle: the feeder never takes bytes the host link should read
            self._w = os.open(self.port, os.O_WRONLY | os.O_NOCTTY)
            tty.setraw(self._w)
        except BaseException:
            self.close()
            raise
        return self

    def start(self) -> QemuBoardDevice:
        self._thread = threading.Thread(target=self._run, name="board-feeder", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None

    def drain(self, mailbox, timeout_s: float = 10.0) -> bool:
        """Stop feeding, then wait until the board's state of the last sample fed reaches `mailbox` (at most
        `timeout_s`): an emulated board runs late on a loaded machine, and the run's summary covers every sample.
        True when it arrived."""
        self.stop()
        if not self._sent_k:
            return True
        last_us = max(self._sent_k)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if mailbox.read().device_time_us == last_us:
                return True
            time.sleep(0.02)
        return False

    def request_replug(self, off_s: float = 0.2) -> None:
        """Pause the samples for `off_s` [s], then reset the board's encoder (new generation); the feeder does it."""
        self._replug_off_s = off_s

    def close(self) -> None:
        if self._w is not None:
            os.close(self._w)
            self._w = None
        if self._board is not None:
            self._board.close()
            self._board = None

    def __enter__(self) -> QemuBoardDevice:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.stop()
        self.close()

    # -- feeder thread -------------------------------------------------------------------------------
    def _run(self) -> None:
        from tacwire import Command, CommandFrame, RawSampleFrame, encode_frame

        next_t = time.monotonic()
        last_us = -1
        while not self._stop.is_set():
            if self._replug_off_s is not None:
                off, self._replug_off_s = self._replug_off_s, None
                self._stop.wait(off)       # the pause a replug makes; the board applies the reset in stream order
                try:
                    os.write(self._w, encode_frame(CommandFrame(self.replugs + 1, Command.RESET_ENCODER)))
                except OSError as exc:
                    self.failure = f"sending RESET_ENCODER to {self.port} failed ({exc.strerror or exc})"
                    self.failed.set()
                    return
                self._resets_at.append(len(self._fed))
                self.replugs += 1
                next_t = time.monotonic()
            k = len(self._fed)
            i = k % self.codes.size
            t_us = max(int(time.monotonic() * 1e6), last_us + 1)   # strictly increasing: it names the sample
            last_us = t_us
            try:
                os.write(self._w, encode_frame(RawSampleFrame(k % (1 << 32), t_us, self.codes[i:i + 1])))
            except OSError as exc:      # the pty is gone: QEMU exited
                self.failure = f"writing sample {k} to {self.port} failed ({exc.strerror or exc})"
                self.failed.set()
                return
            self._sent_k[t_us] = k
            self._fed.append(i)
            self.samples_sent += 1
            next_t += self.period_s
            delay = next_t - time.monotonic()
            if delay < 0:
                self.overruns += 1
                next_t = time.monotonic()
            else:
                self._stop.wait(delay)

    def check(self) -> None:
        """VlaAdapterError when QEMU exited or the feeder could not write to the board (a run that would only
        have been a record of stale reads)."""
        board = self._board.board if self._board is not None else None
        if board is not None and not board.alive():
            raise VlaAdapterError(f"qemu-system-arm -M {self.board.qemu_machine} exited mid-run (exit code "
                                  f"{board.proc.poll() if board.proc is not None else '?'}); "
                                  + (self.failure or "the board stopped"))
        if self.failed.is_set():
            raise VlaAdapterError(f"the board device failed mid-run: {self.failure}")

    # -- after the run -------------------------------------------------------------------------------
    def read_counters(self) -> dict:
        """The board's counters (REPORT_COUNTERS), asked once the host link has let go of the port."""
        import serial

        from tacwire import Command, CommandFrame, CountersFrame, FrameDecoder, encode_frame

        port = serial.Serial(self.port, 921_600, timeout=0.05)
        try:
            dec = FrameDecoder(accept=(CountersFrame,))
            deadline = time.monotonic() + COUNTERS_TIMEOUT_S
            next_send = 0.0
            while time.monotonic() < deadline:
                if time.monotonic() >= next_send:
                    os.write(self._w, encode_frame(CommandFrame(1000, Command.REPORT_COUNTERS)))
                    next_send = time.monotonic() + 0.25
                frames = [f for f in dec.feed(port.read(4096)) if f.seq == 1000]
                if frames:
                    self.final_counters = dict(frames[-1].counters)
                    return self.final_counters
        finally:
            port.close()
        raise VlaAdapterError(f"the board on {self.port} did not answer REPORT_COUNTERS within "
                              f"{COUNTERS_TIMEOUT_S:g} s after the run")

    def expected_states(self) -> np.ndarray:
        """(samples fed, n_out) float32: the numpy integer kernel on the fed samples, reset where the board was."""
        from firmware_sim.hil_replay import expected_wire_states

        xq = self.adc.to_q12(self.codes[np.asarray(self._fed, dtype=np.int64)])[:, None]
        bounds = [0, *self._resets_at, len(self._fed)]
        parts = [expected_wire_states(self.image, xq[a:b]) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
        wire = np.concatenate(parts) if parts else np.zeros((0, 0), np.int16)
        return wire.astype(np.float32) * np.float32(2.0 ** -self.frac_bits)

    def summary(self, reads: list) -> dict:
        """closed_loop.json's "device": what was fed, the board's counters, and the policy reads checked bit for
        bit against the numpy integer kernel on the same samples (a read's device_time_us names its sample)."""
        expected = self.expected_states()
        checked = exact = 0
        mismatched = []
        for r in reads:
            if r.state is None or r.device_time_us not in self._sent_k:
                continue
            checked += 1
            k = self._sent_k[r.device_time_us]
            if np.array_equal(r.state, expected[k]):
                exact += 1
            else:
                mismatched.append({"sample": k, "encoder_generation": r.encoder_generation,
                                   "max_abs_diff": float(np.max(np.abs(r.state - expected[k])))})
        return {"kind": self.kind, "board": self.board.name, "qemu_machine": self.board.qemu_machine,
                "image": str(self.image_path), "firmware_sizes_bytes": self.sizes,
                "frames_sent": (self.final_counters or {}).get("state_frames_sent"),
                "samples_sent": self.samples_sent, "overruns": self.overruns,
                "replugs": self.replugs, "encoder_step_ms_p50": None, "encoder_step_ms_max": None,
                "policy_reads_checked": checked, "policy_reads_bit_exact": exact,
                "policy_reads_mismatched": mismatched, "resets_before_sample": list(self._resets_at),
                "board_counters": self.final_counters}
