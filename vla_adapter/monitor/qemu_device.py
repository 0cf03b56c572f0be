"""``--device qemu``: the real board firmware (firmware_sim's board project for a firmware image), booted in QEMU.

The project is written and built (arm-none-eabi-gcc) in a temporary directory with the ``replay`` input source:
the emulated board has no force sensor, so the host streams ADC codes of a generated button episode into its UART as
raw-sample frames, at most ``WINDOW`` samples ahead of the newest state the board sent back (as
``firmware_sim hil`` does), and asks for the board's counters once a second. The board's state frames and counters
frames reach the page through the same serial link as a real fingertip's.
"""

from __future__ import annotations

import shutil
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from tactile_data.task_generators import GeneratorConfig, generate_batch
from tacwire import Command, CommandFrame, RawSampleFrame, encode_frame
from vla_adapter.serial_link import LinkConfig

from .monitor_state import MonitorState
from .stream_source import STANDIN_SEED, SerialSource

DEFAULT_BOARD = "stm32f405"
COUNTERS_EVERY_S = 1.0
BOOT_POLL_S = 0.25   # REPORT_COUNTERS again this often until the booting board answers
STALL_S = 1.0        # no new state for this long with samples outstanding: send them again


class QemuSource(SerialSource):
    """The firmware for ``image_path`` on the emulated ``board``; ``stop()`` always ends QEMU."""

    def __init__(self, image_path: str | Path, board: str = DEFAULT_BOARD) -> None:
        from firmware_sim.board_project import ProjectConfig, build_project, get_board, write_project
        from firmware_sim.hil_replay import TICK_US, WINDOW, QemuBoard, require_qemu
        from integer_step.image_format import read_image

        spec = get_board(board)
        require_qemu()
        image = read_image(image_path)
        n_ch = int(image.config["n_channels"])
        cfg = ProjectConfig()
        force, _ = generate_batch(GeneratorConfig(task="button", length_ticks=6000), n_ch, STANDIN_SEED)
        self.codes = np.stack([cfg.adc.sample(force[c, :, 0]) for c in range(n_ch)], axis=1).astype(np.int32)
        self.tick_us, self.window = TICK_US, WINDOW
        self._dir = Path(tempfile.mkdtemp(prefix="tacmamba-monitor-qemu-"))
        try:
            write_project(image, spec, self._dir / "project", cfg, image_name=Path(image_path).name)
            build_project(self._dir / "project", input_source="replay")
            self.board = QemuBoard(self._dir / "project" / "build" / "firmware.elf", spec.qemu_machine).__enter__()
        except BaseException:
            shutil.rmtree(self._dir, ignore_errors=True)
            raise
        super().__init__(self.board.pty, cfg.baud)
        # the feeder writes to the same pty the link reads: the link must not lock it
        self.config = LinkConfig(port=self.board.pty, baudrate=cfg.baud, exclusive=False)
        self.description = (f"firmware for {Path(image_path).name} on QEMU {spec.qemu_machine} ({spec.name}), fed a "
                            "generated button episode as ADC codes")
        self._stop_feed = threading.Event()
        self._feeder: threading.Thread | None = None
        self.samples_sent = 0

    def attach(self, state: MonitorState) -> None:
        super().attach(state)
        state.device_counters = lambda: {"samples_sent": self.samples_sent, "qemu_running": int(self.board.alive())}

    def start(self) -> QemuSource:
        super().start()
        self._feeder = threading.Thread(target=self._feed, name="monitor-qemu-feed", daemon=True)
        self._feeder.start()
        return self

    def _feed(self) -> None:
        import serial

        port = serial.Serial(self.board.pty, self.config.baudrate, timeout=0.05)
        mailbox = self.link.mailbox
        n, seq = len(self.codes), 0
        try:
            # A booting board drops what arrives before its UART is on: ask for its counters until it answers.
            while mailbox.counters_frames == 0 and self.board.alive():
                seq += 1
                port.write(encode_frame(CommandFrame(seq, Command.REPORT_COUNTERS)))
                if self._stop_feed.wait(BOOT_POLL_S):
                    return
            next_counters = time.monotonic() + COUNTERS_EVERY_S
            acked_at, last_acked = time.monotonic(), -1
            while not self._stop_feed.wait(0.005) and self.board.alive():
                newest = mailbox.newest_device_time_us
                acked = -1 if newest is None else newest // self.tick_us
                now = time.monotonic()
                if acked != last_acked:
                    acked_at, last_acked = now, acked
                elif now - acked_at > STALL_S and self.samples_sent > acked + 1:
                    self.samples_sent, acked_at = acked + 1, now   # samples or states lost: send the window again
                # the board queues a few samples: stay WINDOW ahead of the last state it sent back
                while self.samples_sent - (acked + 1) < self.window:
                    k = self.samples_sent
                    port.write(encode_frame(RawSampleFrame(k % (1 << 32), k * self.tick_us, self.codes[k % n])))
                    self.samples_sent += 1
                if now >= next_counters:
                    seq += 1
                    port.write(encode_frame(CommandFrame(seq, Command.REPORT_COUNTERS)))
                    next_counters = now + COUNTERS_EVERY_S
        except (serial.SerialException, OSError):
            pass   # QEMU went away: the link reports the lost device
        finally:
            port.close()

    def stop(self) -> None:
        self._stop_feed.set()
        try:
            if self._feeder is not None:
                self._feeder.join(5.0)
            super().stop()
        finally:
            self.board.close()
            shutil.rmtree(self._dir, ignore_errors=True)

