"""Closed-loop host latency -> reports/closed_loop_latency.json.

Usage: python benchmarks/closed_loop_latency.py [--policy-steps 20 | --ticks 2000] [--policy-compute-ms 100]
[--out reports]
Runs ``vla_adapter.closed_loop_demo`` (device encoder step at 100 Hz -> pty -> pyserial -> mailbox ->
projector (2048 wide) -> openpi-client websocket -> policy stand-in on 127.0.0.1) for N one-second
policy steps without replug, and records force-sample -> mailbox latency over every frame,
force-sample -> token latency per policy step, and the fast path's frame gaps while the consumer
was busy. The machine's load average is recorded: these are wall-clock figures on shared cores.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tacbase.atomic_output import atomic_write_json  # noqa: E402
from tacbase.cli_runner import add_quiet, bounded_float, bounded_int, run  # noqa: E402
from vla_adapter.closed_loop_demo import run_demo  # noqa: E402
from vla_adapter.demo_config import MAX_POLICY_STEPS, DemoConfig  # noqa: E402
from vla_adapter.errors import VlaAdapterError  # noqa: E402

TICKS_PER_POLICY_STEP = 100  # one policy step per second at the 100 Hz device rate


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    length = ap.add_mutually_exclusive_group()
    length.add_argument("--policy-steps", type=bounded_int(1, MAX_POLICY_STEPS, "--policy-steps"), default=None,
                        help="1 Hz policy steps (default 20)")
    length.add_argument("--ticks", type=bounded_int(1, MAX_POLICY_STEPS * TICKS_PER_POLICY_STEP, "--ticks"),
                        default=None, help="run length in 100 Hz device ticks, a multiple of 100 (default 2000)")
    ap.add_argument("--policy-compute-ms", type=bounded_float(0.0, 10_000.0, "--policy-compute-ms"), default=100.0)
    ap.add_argument("--out", type=Path, default=Path("reports"), help="directory for closed_loop_latency.json")
    add_quiet(ap)
    ap.set_defaults(func=measure)
    return ap


def _policy_steps(args) -> int:
    if args.ticks is None:
        return args.policy_steps or 20
    if args.ticks % TICKS_PER_POLICY_STEP:
        raise VlaAdapterError(f"--ticks {args.ticks}: expected a multiple of {TICKS_PER_POLICY_STEP} "
                              "(one policy step per second at 100 Hz)")
    return args.ticks // TICKS_PER_POLICY_STEP


def measure(args) -> int:
    steps = _policy_steps(args)
    cfg = DemoConfig(n_policy_steps=steps, replug_before_step=-1, policy_compute_ms=args.policy_compute_ms)
    load_before = os.getloadavg()
    summary = run_demo(cfg, out_dir=None, verbose=not args.quiet)
    summary["loadavg_1_5_15_before"] = list(load_before)
    summary["loadavg_1_5_15_after"] = list(os.getloadavg())
    summary["cpu_count"] = os.cpu_count()
    summary["command"] = (f"python benchmarks/closed_loop_latency.py --policy-steps {steps} "
                          f"--policy-compute-ms {args.policy_compute_ms:g}")
    path = args.out / "closed_loop_latency.json"
    atomic_write_json(path, summary)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(run(build_parser))
