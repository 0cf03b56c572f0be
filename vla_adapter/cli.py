"""``python -m vla_adapter <command>``: ``demo`` (closed loop with latency print-out) and
``stage2-bench`` (simulated Stage-2 tasks)."""

from __future__ import annotations

import argparse
import sys

from vla_adapter.lerobot_export import LeRobotExportError


def _add_demo(sub) -> None:
    p = sub.add_parser("demo", help="device -> pty -> host -> projector -> policy stand-in, with latencies")
    p.add_argument("--out", default="build/demo/host", help="directory for closed_loop.json")
    p.add_argument("--ticks", type=int, default=5, help="1 Hz consumer ticks (default 5)")
    p.add_argument("--period", type=float, default=1.0, help="consumer period [s] (default 1.0)")
    p.add_argument("--width", type=int, default=2048, help="soft-prompt token width (default 2048)")
    p.add_argument("--checkpoint", default=None, help="trained TacMamba checkpoint (default: random init)")
    p.add_argument("--wire", default=None,
                   help="replay a firmware_sim recording (DIR/states.tacwire) as the device (instead of the encoder)")
    p.add_argument("--policy-compute-ms", type=float, default=100.0,
                   help="work the policy stand-in does per call, like a VLA forward pass (default 100)")
    p.add_argument("--replug-before-tick", type=int, default=3, help="simulate unplug/replug (-1: never)")
    p.set_defaults(func=_run_demo)


def _run_demo(args) -> int:
    from vla_adapter.closed_loop_demo import DemoConfig, run_demo

    cfg = DemoConfig(n_ticks=args.ticks, consumer_period_s=args.period, embed_width=args.width,
                     checkpoint=args.checkpoint, replug_before_tick=args.replug_before_tick,
                     policy_compute_ms=args.policy_compute_ms, wire_file=args.wire)
    run_demo(cfg, args.out)
    return 0


def _add_lerobot(sub) -> None:
    p = sub.add_parser("lerobot-export", help="Stage-2 expert demos -> LeRobot v3.0 dataset (read back with pyarrow)")
    p.add_argument("--task", choices=("button", "fries"), default="button")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--out", default="build/demo/lerobot_button")
    p.add_argument("--checkpoint", default=None, help="trained TacMamba checkpoint (default: random init)")
    p.add_argument("--overwrite", action="store_true")
    p.set_defaults(func=_run_lerobot)


def _run_lerobot(args) -> int:
    from stage2.demo_export import export_demos

    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    s = export_demos(args.task, args.episodes, args.out, args.checkpoint, overwrite=args.overwrite)
    print(f"wrote LeRobot v3.0 dataset {s['root']}: {s['episodes']} episodes, {s['frames']} frames at {s['fps']} Hz; "
          f"read back with pyarrow OK; features {', '.join(s['features'])}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m vla_adapter", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    _add_demo(sub)
    _add_lerobot(sub)
    try:
        from stage2 import bench as stage2_bench
    except ImportError:
        stage2_bench = None
    if stage2_bench is not None:
        stage2_bench.add_parser(sub)
    args = ap.parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, LeRobotExportError, RuntimeError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
