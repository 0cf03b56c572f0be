"""``python -m tacmamba record``: record a live force sensor on a serial port, one 100 Hz NPZ per episode.

Each episode is ``OUT/episode_<6 digits>.npz`` (tactile_data's NPZ recording plus the recorder's metadata; see
:mod:`tacmamba.recorder.episode_writer`), numbered after the episodes already in OUT. ``--format tacwire`` reads
the firmware's raw-sample frames, ``--format lines`` text lines ``force`` or ``t,force``. Sensors at other rates
(``--rate-in``) are resampled to 100 Hz with an anti-aliasing polyphase filter.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tacbase.cli_runner import add_quiet, bounded_float, bounded_int

from .line_parser import TIME_UNITS_S
from .recorder import FORMATS, RecordConfig, Recorder


def add_parser(subparsers) -> None:
    r = subparsers.add_parser("record", help="record a force sensor on a serial port into a folder of episodes",
                              description="Record a force sensor on a serial port: one 100 Hz NPZ per episode "
                                          "in OUT (episode_<6 digits>.npz, numbered after those already there).")
    r.add_argument("--port", required=True, help="serial port, e.g. /dev/ttyACM0 or /dev/serial/by-id/...")
    r.add_argument("--out", required=True, metavar="DIR", help="folder of the recordings (created if missing)")
    r.add_argument("--format", dest="fmt", choices=FORMATS, default="tacwire",
                   help="tacwire raw-sample frames (default) or text lines 'force' / 't,force'")
    r.add_argument("--rate-in", type=bounded_float(1.0, 10_000.0, "--rate-in"), default=100.0, metavar="HZ",
                   help="the sensor's sample rate [Hz] (default 100); other rates are resampled to 100 Hz")
    r.add_argument("--seconds", type=bounded_float(0.0, 86_400.0, "--seconds", lo_open=True), default=None,
                   metavar="S", help="episode length [s of device time] (default: until Enter/idle/Ctrl-C)")
    r.add_argument("--idle-split", type=bounded_float(0.0, 3600.0, "--idle-split", lo_open=True), default=None,
                   metavar="S", help="end an episode after S seconds of idle force following contact")
    r.add_argument("--idle-threshold", type=bounded_float(0.0, 1e6, "--idle-threshold"), default=0.05,
                   metavar="N", help="|force| at or below this is idle (default 0.05, in the recorded unit)")
    r.add_argument("--episodes", type=bounded_int(1, 1_000_000, "--episodes"), default=None, metavar="N",
                   help="stop after N episodes (default: until Ctrl-C)")
    r.add_argument("--baud", type=bounded_int(50, 12_000_000, "--baud"), default=115200, metavar="B",
                   help="baud rate (default 115200; ignored by USB CDC devices)")
    r.add_argument("--time-unit", choices=sorted(TIME_UNITS_S), default="s",
                   help="unit of the t column of 't,force' lines (default s; Arduino millis(): ms)")
    r.add_argument("--newtons-per-count", type=bounded_float(0.0, 1e6, "--newtons-per-count", lo_open=True),
                   default=None, metavar="K", help="scale of ADC-count samples to newtons (default: keep counts)")
    r.add_argument("--reconnect-timeout", type=bounded_float(0.0, 86_400.0, "--reconnect-timeout"),
                   default=60.0, metavar="S", help="how long to wait for a vanished port (default 60 s)")
    add_quiet(r)
    r.set_defaults(func=run_record)


def run_record(args: argparse.Namespace) -> int:
    cfg = RecordConfig(port=args.port, out_dir=Path(args.out), fmt=args.fmt, rate_in_hz=args.rate_in,
                       seconds=args.seconds, idle_split_s=args.idle_split, idle_threshold=args.idle_threshold,
                       episodes=args.episodes, baud=args.baud, reconnect_timeout_s=args.reconnect_timeout,
                       time_unit=args.time_unit, newtons_per_count=args.newtons_per_count, quiet=args.quiet)
    rec = Recorder(cfg)
    try:
        rec.run()
    finally:
        if rec.started and not cfg.quiet:
            c = rec.counts()
            print(f"recorded {len(rec.written)} episode(s) into {cfg.out_dir}: {c['input_samples']} samples in, "
                  f"{c['missing_samples']} missing (gaps), {c['duplicate_samples']} duplicate, "
                  f"{c['bad_lines']} bad lines, {c['crc_errors']} CRC errors", file=sys.stderr)
    return 0
