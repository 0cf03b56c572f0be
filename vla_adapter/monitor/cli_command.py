"""``python -m vla_adapter monitor``: the live fingertip monitor in the browser (see :mod:`vla_adapter.monitor`)."""

from __future__ import annotations

import argparse
import threading
from pathlib import Path

from tacbase.cli_runner import add_quiet, bounded_float, bounded_int

from .errors import MonitorError

CAPTURE_SUFFIX = ".tacwire"


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("monitor", help="live web page: force, encoder state, predicted count and phase, link health",
                       description="Serve a live monitor page (loopback by default) for one stream: a replayed "
                                   "recording (.csv/.npz force: the host runs the encoder) or firmware capture "
                                   "(.tacwire states), a serial port, the Python stand-in device, or the board "
                                   "firmware in QEMU.")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--replay", metavar="RECORDING",
                     help="replay a recording (.csv/.npz, newtons) or a firmware_sim capture "
                          "(DIR or DIR/states.tacwire)")
    src.add_argument("--port", metavar="PORT",
                     help="serial device of a fingertip streaming tacwire frames (states, raw samples)")
    src.add_argument("--device", choices=("standin", "qemu"),
                     help="the Python stand-in device over a pty, or the board firmware for --image booted in QEMU")
    p.add_argument("--image", default=None, help="firmware image (tacmamba.fwimg) for --device qemu")
    p.add_argument("--device-stream", choices=("states", "raw"), default="states",
                   help="what the stand-in device sends: its encoder's states (default, as the firmware) or its raw "
                        "force samples (the host then runs the encoder)")
    p.add_argument("--baud", type=bounded_int(1, 20_000_000, "--baud"), default=921_600,
                   help="serial bit rate (ignored by USB CDC; default 921600)")
    p.add_argument("--checkpoint", default=None,
                   help="TacMamba checkpoint: its encoder runs on force samples, its readout (if trained) gives the "
                        "count (default: a fresh default encoder, no count)")
    p.add_argument("--http-port", type=bounded_int(0, 65535, "--http-port"), default=8765,
                   help="HTTP port of the page (default 8765; 0 = any free port)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1; 0.0.0.0 exposes the page to the network)")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="directory the record button writes recordings into (without it the button is off)")
    p.add_argument("--record-s", type=bounded_float(10.0, 3600.0, "--record-s"), default=600.0,
                   help="most of the stream one recording holds [s] (default 600)")
    p.add_argument("--push-hz", type=bounded_float(20.0, 100.0, "--push-hz"), default=25.0,
                   help="websocket updates per second (default 25)")
    p.add_argument("--duration-s", type=bounded_float(0.0, 1e7, "--duration-s", lo_open=True), default=None,
                   help="stop after this long [s] (default: run until Ctrl-C)")
    add_quiet(p)
    p.set_defaults(func=run_monitor)
    return p


def open_source(args, host):
    """The stream source the arguments name (not yet started); ``host`` is the HostEncoder (the stand-in device
    runs its encoder)."""
    from .stream_source import CaptureReplay, RecordingReplay, SerialSource, StandinSource

    if args.replay is not None:
        path = Path(args.replay)
        if path.is_dir() or path.suffix.lower() == CAPTURE_SUFFIX:
            return CaptureReplay(path)
        return RecordingReplay.from_file(path)
    if args.port is not None:
        return SerialSource(args.port, args.baud)
    if args.device == "qemu":
        from .qemu_device import QemuSource

        if args.image is None:
            raise MonitorError("--device qemu needs --image FWIMG (a tacmamba.fwimg from encoder_export)")
        return QemuSource(args.image)
    return StandinSource(host.encoder, stream=args.device_stream)


def build_monitor(args):
    """(MonitorState, source, MonitorServer) wired together, nothing started."""
    # imported here: `python -m vla_adapter --help` and the other commands do not load torch or the web server
    from .host_encoder import HostEncoder
    from .monitor_state import MonitorConfig, MonitorState
    from .server import MonitorServer
    from .stream_source import RecordingReplay

    host = HostEncoder.from_checkpoint(args.checkpoint)
    source = open_source(args, host)
    if isinstance(source, RecordingReplay) and source.n_channels != host.n_channels:
        raise MonitorError(f"{args.replay}: {source.n_channels} force channel(s), the encoder "
                           f"({args.checkpoint or 'fresh default'}) expects {host.n_channels}")
    cfg = MonitorConfig(record_s=args.record_s)
    state = MonitorState(cfg, source.kind, host, source.description, record_dir=args.out)
    source.attach(state)
    return state, source, MonitorServer(state, args.host, args.http_port, args.push_hz)


def run_monitor(args) -> int:
    state, source, server = build_monitor(args)
    server.start()
    try:
        source.start()
        if not args.quiet:
            print(f"monitor: {server.url} ({source.description}; {state.host.description}); Ctrl-C stops it",
                  flush=True)
        threading.Event().wait(args.duration_s)
    finally:
        source.stop()
        server.stop()
    return 0
