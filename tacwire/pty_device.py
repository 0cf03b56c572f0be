"""Device end of a pseudo-terminal serial link: where a (simulated) fingertip writes its frames.

The host opens ``PtyDevice.port`` with pyserial exactly as it would open /dev/ttyACM0. ``unplug()``
closes the device end (the host's next read fails as on a USB unplug) and ``replug()`` opens a new
pty; with ``link_path`` set, a symlink at that path is re-pointed to the new pty, like udev's
stable /dev/serial/by-id/... names, so the host can reconnect to the same path.

The writer never waits: the master fd is non-blocking and bytes the kernel does not take yet are
kept in a bounded pending buffer; when that is full, new frames are dropped and counted, the way a
firmware's TX ring drops rather than stalls its 100 Hz control loop.
"""

from __future__ import annotations

import errno
import os
import time
import tty
from dataclasses import dataclass
from pathlib import Path

from tacwire.frame import StateFrame, encode_frame


@dataclass
class DeviceCounters:
    """Counts since the device was made: frames handed to the pty, frames dropped, bytes the kernel took, replugs."""

    frames_written: int = 0   # frames fully or partly handed to the kernel
    frames_dropped: int = 0   # frames refused because the pending buffer was full or the device unplugged
    bytes_written: int = 0
    replugs: int = 0


class PtyDevice:
    """Device end of a pty link. ``port`` is the path the host opens (the symlink if ``link_path``).

    ``max_pending_bytes`` bounds what is held back when the reader is slow (default 64 KiB, i.e.
    ~700 frames of a 32-element state).
    """

    def __init__(self, link_path: str | os.PathLike | None = None, max_pending_bytes: int = 65536) -> None:
        if max_pending_bytes <= 0:
            raise ValueError(f"max_pending_bytes must be > 0, got {max_pending_bytes}")
        self.link_path = Path(link_path) if link_path is not None else None
        self.max_pending_bytes = max_pending_bytes
        self.counters = DeviceCounters()
        self._master: int | None = None
        self._slave: int | None = None
        self._slave_path: str | None = None
        self._pending = bytearray()
        self._open_pty()

    # -- lifecycle -------------------------------------------------------------------------------
    def _open_pty(self) -> None:
        master, slave = os.openpty()
        # Raw mode before any byte is written: the default line discipline would echo, translate
        # CR/LF and buffer lines, corrupting binary frames before pyserial sets its own termios.
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self._slave_path = os.ttyname(slave)
        self._pending.clear()
        if self.link_path is not None:
            tmp = self.link_path.with_name(self.link_path.name + ".tmp")
            if tmp.is_symlink() or tmp.exists():
                tmp.unlink()
            os.symlink(self._slave_path, tmp)
            os.replace(tmp, self.link_path)

    @property
    def port(self) -> str:
        """Path to open on the host side."""
        if self.link_path is not None:
            return str(self.link_path)
        if self._slave_path is None:
            raise RuntimeError("PtyDevice is closed")
        return self._slave_path

    @property
    def slave_path(self) -> str | None:
        """The pty's own /dev/pts/N path (None while unplugged)."""
        return self._slave_path

    @property
    def plugged(self) -> bool:
        """True while the device end is open."""
        return self._master is not None

    def unplug(self) -> None:
        """Close the device end; the host's open port then reads EIO (a disconnect)."""
        for fd in (self._master, self._slave):
            if fd is not None:
                os.close(fd)
        self._master = self._slave = None
        self._slave_path = None
        self._pending.clear()
        if self.link_path is not None and self.link_path.is_symlink():
            self.link_path.unlink()

    def replug(self) -> None:
        """Unplug if needed, then appear as a fresh pty (same ``port`` when ``link_path`` is set)."""
        if self.plugged:
            self.unplug()
        self._open_pty()
        self.counters.replugs += 1

    def close(self) -> None:
        """Unplug for good (the symlink, if any, is removed)."""
        self.unplug()

    def __enter__(self) -> PtyDevice:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- writing ---------------------------------------------------------------------------------
    def write_frame(self, frame: StateFrame) -> bool:
        """Queue one frame without waiting; False (and counted) if it was dropped."""
        return self.write_bytes(encode_frame(frame))

    def write_bytes(self, data: bytes) -> bool:
        """Queue raw bytes (tests use it to inject noise) without waiting; False if dropped."""
        if self._master is None or len(self._pending) + len(data) > self.max_pending_bytes:
            self.counters.frames_dropped += 1
            self._flush()
            return False
        self._pending += data
        self.counters.frames_written += 1
        self._flush()
        return True

    def _flush(self) -> None:
        if self._master is None or not self._pending:
            return
        try:
            n = os.write(self._master, self._pending)
        except BlockingIOError:
            return
        except OSError as err:
            if err.errno in (errno.EIO, errno.EAGAIN):
                return
            raise
        self.counters.bytes_written += n
        del self._pending[:n]


def split_frames(wire: bytes) -> list[bytes]:
    """The frames of a recorded byte stream, each with its 0x00 delimiter (a trailing partial frame is dropped)."""
    parts = bytes(wire).split(b"\x00")
    return [p + b"\x00" for p in parts[:-1]]


def stream_frames(dev: PtyDevice, wire: bytes, period_s: float | None = None) -> int:
    """Write the frames of `wire` to `dev` one at a time, `period_s` seconds apart (the device's frame period;
    None: back to back). Returns how many the device took (a full pending buffer drops frames, counted)."""
    frames = split_frames(wire)
    t0 = time.monotonic()
    taken = 0
    for i, f in enumerate(frames):
        taken += dev.write_bytes(f)
        if period_s is not None:
            # pacing a real-time replay, as the firmware's timer does; not a wait for an event
            time.sleep(max(0.0, t0 + (i + 1) * period_s - time.monotonic()))
    return taken
