"""Opening the sensor's serial port, naming why it failed, and waiting (bounded) for a vanished one to return."""

from __future__ import annotations

import os
import time
from collections.abc import Callable

from .errors import RecorderError

READ_TIMEOUT_S = 0.05      # one read's wait: the loop also watches the keyboard and the status line
POLL_PERIOD_S = 0.2        # how often a vanished port is tried again


def _serial():
    from tacbase.errors import require_module

    return require_module("serial", "pip install pyserial")


def open_port(port: str, baud: int):
    """An open, exclusively locked pyserial port; RecorderError naming the port and the reason otherwise."""
    serial = _serial()
    try:
        return serial.Serial(port, baudrate=baud, timeout=READ_TIMEOUT_S, exclusive=True)
    except (serial.SerialException, OSError) as exc:
        reason = " ".join(str(exc).split())
        hint = ("no such device: check the name (ls /dev/serial/by-id/)" if not os.path.exists(port)
                else "busy or not permitted: close other programs using it, check the dialout group")
        raise RecorderError(f"--port {port}: cannot open the serial port ({hint}; {reason})") from None


def read_errors() -> tuple[type[BaseException], ...]:
    """What a read raises when the device vanishes (USB unplug, pty closed)."""
    return (_serial().SerialException, OSError)


def device_id(port: str) -> str | None:
    """The USB serial number (or VID:PID) of `port` if the OS knows it, else None."""
    try:
        from serial.tools import list_ports
    except ImportError:
        return None
    real = os.path.realpath(port)
    for info in list_ports.comports():
        if os.path.realpath(info.device) == real:
            if info.serial_number:
                return str(info.serial_number)
            if info.vid is not None:
                return f"{info.vid:04x}:{info.pid:04x}"
    return None


def wait_for_port(port: str, baud: int, timeout_s: float, say: Callable[[str], None]):
    """Re-open `port` every POLL_PERIOD_S until it opens or `timeout_s` passes (then RecorderError)."""
    say(f"{port} vanished: waiting up to {timeout_s:g} s for the device to come back (Ctrl-C to stop)")
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return open_port(port, baud)
        except RecorderError:
            if time.monotonic() >= deadline:
                raise RecorderError(f"--port {port}: the device vanished and did not come back within "
                                    f"{timeout_s:g} s (--reconnect-timeout)") from None
        # a real device re-enumerates on its own schedule; there is no event to wait on
        time.sleep(POLL_PERIOD_S)
