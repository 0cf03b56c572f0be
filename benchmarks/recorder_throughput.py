"""`tacmamba record` against a 1 kHz text stream on a pseudo-terminal: does it keep up without drops?

Usage: python benchmarks/recorder_throughput.py [--seconds 20] [--burst-lines 100000]
                                                [--out reports/recorder_throughput.json]
Paced run: a writer thread prints ``t_ms,force`` lines at 1 kHz (one line per millisecond, on an absolute
schedule, as a board's loop would) into a raw pty while the recorder (``--format lines --rate-in 1000``) records
one episode of --seconds; every line must arrive as a sample, none missing (the t column reveals gaps), none bad.
Burst run: --burst-lines lines written as fast as the pty takes them, to measure the recorder's ceiling [lines/s].
A pty never drops bytes (a full one blocks the writer), so the paced run also reports how long one write was
blocked (``writer_max_blocked_ms``) and how late the writer fell behind its schedule: a recorder that does not keep
up shows as a blocked, late writer. Exit 1 if the paced run lost or corrupted a line.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import threading
import time
import tty
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tacbase.atomic_output import atomic_write_json  # noqa: E402
from tacmamba.recorder.episode_writer import read_metadata  # noqa: E402
from tacmamba.recorder.recorder import RecordConfig, Recorder  # noqa: E402
from tacmamba.recorder.serial_link import open_port  # noqa: E402
from tactile_data.recordings import load_recording  # noqa: E402

RATE_HZ = 1000.0


def _lines(n: int) -> list[bytes]:
    t = np.arange(n)
    force = 1.0 + 0.5 * np.sin(2 * np.pi * 3.0 * t / RATE_HZ)
    return [f"{i},{f:.5f}\r\n".encode() for i, f in zip(t, force)]


def _session(lines: list[bytes], paced: bool) -> dict:
    master, slave = os.openpty()
    tty.setraw(slave)
    port = os.ttyname(slave)
    opened = threading.Event()
    late = {"max_s": 0.0, "write_max_s": 0.0}

    def opener(p, b):
        s = open_port(p, b)
        opened.set()
        return s

    def writer():
        opened.wait(30)
        t0 = time.perf_counter()
        for i, line in enumerate(lines):
            if paced:
                due = t0 + i / RATE_HZ
                now = time.perf_counter()
                if due > now:
                    # the stream's own 1 kHz clock: pacing, not waiting for an event
                    time.sleep(due - now)
                else:
                    late["max_s"] = max(late["max_s"], now - due)
            w0 = time.perf_counter()
            os.write(master, line)   # blocks when the pty is full: a slow recorder shows up here
            late["write_max_s"] = max(late["write_max_s"], time.perf_counter() - w0)

    with tempfile.TemporaryDirectory() as d:
        cfg = RecordConfig(port=port, out_dir=Path(d), fmt="lines", rate_in_hz=RATE_HZ, time_unit="ms",
                           seconds=len(lines) / RATE_HZ, episodes=1, quiet=True)
        rec = Recorder(cfg, opener=opener)
        w = threading.Thread(target=writer, daemon=True)
        w.start()
        wall0, cpu0 = time.perf_counter(), time.process_time()
        rec.run()
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        w.join(30)
        meta = read_metadata(rec.written[0])
        ticks = load_recording(rec.written[0]).n_samples
    os.close(master)
    os.close(slave)
    c = rec.counts()
    return {"lines_sent": len(lines), "samples_recorded": c["input_samples"], "missing_samples": c["missing_samples"],
            "duplicate_samples": c["duplicate_samples"], "bad_lines": c["bad_lines"], "ticks_written": ticks,
            "ticks_masked": meta["ticks_masked"], "wall_s": round(wall, 3), "process_cpu_s": round(cpu, 3),
            "lines_per_s": round(len(lines) / wall, 1), "writer_max_late_ms": round(1e3 * late["max_s"], 3),
            "writer_max_blocked_ms": round(1e3 * late["write_max_s"], 3)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="paced run length [s] (default 20)")
    ap.add_argument("--burst-lines", type=int, default=100_000, help="lines of the unpaced run (default 100000)")
    ap.add_argument("--out", default="reports/recorder_throughput.json", help="JSON report path")
    args = ap.parse_args(argv)
    paced = _session(_lines(int(args.seconds * RATE_HZ)), paced=True)
    burst = _session(_lines(args.burst_lines), paced=False)
    ok = (paced["samples_recorded"] == paced["lines_sent"] and paced["missing_samples"] == 0
          and paced["bad_lines"] == 0 and paced["ticks_masked"] == 0)
    report = {"rate_in_hz": RATE_HZ, "paced_1khz": paced, "burst": burst, "keeps_up_without_drops": ok,
              "cpu_count": os.cpu_count(), "load_avg_1min": round(os.getloadavg()[0], 2)}
    atomic_write_json(args.out, report)
    print(f"1 kHz paced: {paced['samples_recorded']}/{paced['lines_sent']} lines, {paced['missing_samples']} missing, "
          f"CPU {paced['process_cpu_s']} s over {paced['wall_s']} s; burst ceiling {burst['lines_per_s']:.0f} "
          f"lines/s -> {args.out}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
