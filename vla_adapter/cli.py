"""The host adapter's commands: the closed-loop demo, LeRobot export of simulated demos, tactile augmentation.

``python -m vla_adapter demo --out DIR`` (device -> pty -> host -> projector -> policy stand-in, with latencies),
``python -m vla_adapter lerobot-export --task button --episodes N --out DIR [--format v3.0|v2.1]`` and
``python -m vla_adapter lerobot-augment --dataset DS --recordings DIR --checkpoint CK --out DS2``.
"""

from __future__ import annotations

import argparse
import shlex
import sys

from sim_tasks import MAX_DEMOS, TASKS
from tacbase.cli_runner import add_quiet, bounded_float, bounded_int, run
from tacbase.errors import EXIT_USAGE
from vla_adapter.demo_config import DEVICES, MAX_POLICY_STEPS, DemoConfig
from vla_adapter.errors import VlaAdapterError
from vla_adapter.monitor.cli_command import add_parser as add_monitor_parser

DEVICE_RATE_HZ = 100.0


def _add_demo(sub) -> None:
    d = DemoConfig()
    p = sub.add_parser("demo", help="device -> pty -> host -> projector -> policy stand-in, with latencies")
    p.add_argument("--out", required=True, metavar="DIR", help="directory for closed_loop.json")
    length = p.add_mutually_exclusive_group()
    length.add_argument("--policy-steps", type=bounded_int(1, MAX_POLICY_STEPS, "--policy-steps"), default=None,
                        help=f"policy (consumer) steps, one per --period (default {d.n_policy_steps})")
    length.add_argument("--ticks", type=bounded_int(1, MAX_POLICY_STEPS * 1000, "--ticks"), default=None,
                        help="run length in 100 Hz device ticks, a multiple of the ticks per policy step "
                             "(default 500 = 5 policy steps at 1 Hz)")
    p.add_argument("--period", type=bounded_float(0.05, 10.0, "--period"), default=d.consumer_period_s,
                   help=f"policy (consumer) period [s] (default {d.consumer_period_s:g})")
    p.add_argument("--width", type=bounded_int(1, 1 << 15, "--width"), default=d.embed_width,
                   help=f"soft-prompt token width (default {d.embed_width})")
    p.add_argument("--checkpoint", default=None, help="trained TacMamba checkpoint (default: seeded random init)")
    p.add_argument("--device", choices=DEVICES, default=None,
                   help="standin: the encoder stepped in this process (default); wire: replay --wire FILE "
                        "(default when --wire is given); qemu: the firmware of --image on the emulated STM32F405 "
                        "board (needs qemu-system-arm and arm-none-eabi-gcc)")
    p.add_argument("--wire", default=None,
                   help="replay a firmware_sim recording (DIR/states.tacwire) as the device (instead of the encoder)")
    p.add_argument("--image", default=None, metavar="X.fwimg",
                   help="firmware image (python -m encoder_export) the qemu device builds and boots")
    p.add_argument("--policy-compute-ms", type=bounded_float(0.0, 10_000.0, "--policy-compute-ms"),
                   default=d.policy_compute_ms,
                   help=f"work the policy stand-in does per call, like a VLA forward pass (default "
                        f"{d.policy_compute_ms:g})")
    p.add_argument("--replug-before-step", "--replug-before-tick", dest="replug_before_step",
                   type=bounded_int(-1, MAX_POLICY_STEPS, "--replug-before-step"), default=d.replug_before_step,
                   help=f"simulate unplug/replug before this policy step (-1: never; default {d.replug_before_step})")
    add_quiet(p)
    p.set_defaults(func=_run_demo)


def _policy_steps(args) -> int:
    if args.ticks is None:
        return args.policy_steps if args.policy_steps is not None else DemoConfig().n_policy_steps
    per_step = int(round(args.period * DEVICE_RATE_HZ))
    if args.ticks % per_step:
        raise VlaAdapterError(f"--ticks {args.ticks}: expected a multiple of the {per_step} device ticks in one "
                              f"policy step (--period {args.period:g} s at {DEVICE_RATE_HZ:g} Hz)")
    return args.ticks // per_step


def _run_demo(args) -> int:
    from vla_adapter.closed_loop_demo import run_demo

    # the device stays unplugged for at most half a policy period, so the step after the replug sees it back
    replug_off_s = min(DemoConfig().replug_off_s, 0.5 * args.period)
    cfg = DemoConfig(n_policy_steps=_policy_steps(args), consumer_period_s=args.period, replug_off_s=replug_off_s,
                     device_rate_hz=DEVICE_RATE_HZ, embed_width=args.width, checkpoint=args.checkpoint,
                     replug_before_step=args.replug_before_step, policy_compute_ms=args.policy_compute_ms,
                     wire_file=args.wire, device=args.device, image_file=args.image)
    run_demo(cfg, args.out, verbose=not args.quiet)
    return 0


def _add_lerobot(sub) -> None:
    p = sub.add_parser("lerobot-export",
                       help="simulated expert demos -> LeRobot v3.0 (or --format v2.1) dataset, read back with pyarrow")
    p.add_argument("--task", choices=TASKS, default="button")
    p.add_argument("--episodes", type=bounded_int(1, MAX_DEMOS, "--episodes"), default=20,
                   help="expert demonstrations to record (default 20)")
    p.add_argument("--out", required=True, metavar="DIR", help="dataset directory (new, empty, or an earlier export)")
    p.add_argument("--checkpoint", default=None, help="trained TacMamba checkpoint (default: seeded random init)")
    p.add_argument("--seed", type=bounded_int(0, 2**31 - 1, "--seed"), default=0)
    p.add_argument("--overwrite", action="store_true",
                   help="replace DIR if it holds an earlier lerobot-export dataset (never anything else)")
    p.add_argument("--format", choices=("v3.0", "v2.1"), default="v3.0", dest="dataset_format",
                   help="dataset layout: v3.0 (default, current LeRobot) or v2.1 (the LeRobot openpi's training pins)")
    p.add_argument("--action-format", choices=("vector", "id"), default="vector",
                   help="action column: a float32 one-hot vector over the task's actions (default, what pi0-family "
                        "policies regress) or the int64 action id")
    add_quiet(p)
    p.set_defaults(func=_run_lerobot)


def _run_lerobot(args) -> int:
    from vla_adapter.demo_export import export_demos

    s = export_demos(args.task, args.episodes, args.out, args.checkpoint, seed=args.seed, overwrite=args.overwrite,
                     action_format=args.action_format, dataset_format=args.dataset_format)
    print(f"wrote LeRobot {args.dataset_format} dataset {s['root']}: {s['episodes']} episodes, {s['frames']} "
          f"frames at {s['fps']} Hz; "
          f"read back with pyarrow OK; features {', '.join(s['features'])}")
    return 0


def _add_lerobot_augment(sub) -> None:
    p = sub.add_parser("lerobot-augment", help="add the tactile state of recordings to a LeRobot v3.0 dataset (a copy)",
                       description="Copy a LeRobot v3.0 dataset, adding observation.tactile_state (the encoder state "
                                   "h of each episode's recording at tick floor(t * 100 + 1e-6), the latest at or "
                                   "before the frame) and observation.force, with their stats (quantiles "
                                   "included); every other file is copied byte for byte. The clock offset is 0 or "
                                   "given per episode in --index; estimating it from a contact event is not "
                                   "implemented.")
    p.add_argument("--dataset", required=True, metavar="DS", help="LeRobot v3.0 dataset directory (read only)")
    p.add_argument("--recordings", required=True, metavar="DIR",
                   help="folder of recordings at 100 Hz, episode_<episode_index as 6 digits>.npz|csv per episode")
    p.add_argument("--checkpoint", required=True, help="trained TacMamba checkpoint (python -m tacmamba train)")
    p.add_argument("--out", required=True, metavar="DS2", help="the augmented copy (new, empty, or an earlier "
                                                               "lerobot-augment output with --overwrite)")
    p.add_argument("--index", default=None, metavar="FILE",
                   help="JSON or CSV with episode_index, recording (a file in DIR), offset_s (the recording's time "
                        "[s] at the episode's timestamp 0): overrides the name match and offset 0 per episode")
    p.add_argument("--replace", action="store_true",
                   help="replace observation.tactile_state / observation.force if DS has them (default: refuse)")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier lerobot-augment output at --out")
    add_quiet(p)
    p.set_defaults(func=_run_lerobot_augment)


def _run_lerobot_augment(args) -> int:
    from vla_adapter.lerobot_augment import augment_dataset

    s = augment_dataset(args.dataset, args.recordings, args.checkpoint, args.out, index=args.index,
                        replace=args.replace, overwrite=args.overwrite,
                        say=(lambda *a: None) if args.quiet else print)
    print(f"wrote {s['root']}: {s['episodes']} episodes, {s['frames']} frames with observation.tactile_state "
          f"({s['state_dim']}) and observation.force; {s['copied_files']} files copied unchanged")
    return 0


def _add_policy_server(sub) -> None:
    p = sub.add_parser("policy-server", help="the openpi policy-server stand-in (echo policy), until Ctrl-C",
                       description="Serve the openpi websocket protocol with an echo policy: metadata declaring "
                                   "the tactile token, server_timing, GET /healthz, close 1011 on a policy error.")
    p.add_argument("--port", type=bounded_int(0, 65535, "--port"), required=True, help="TCP port (0: any free one)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1; anything else exposes the unauthenticated stand-in)")
    p.add_argument("--action-horizon", type=bounded_int(1, 1000, "--action-horizon"), default=10,
                   help="actions per chunk (default 10)")
    p.add_argument("--action-dim", type=bounded_int(1, 1000, "--action-dim"), default=8, help="(default 8)")
    p.add_argument("--compute-ms", type=bounded_float(0.0, 10_000.0, "--compute-ms"), default=0.0,
                   help="work per call, a stand-in for a VLA forward pass [ms] (default 0)")
    p.add_argument("--state-dim", type=bounded_int(1, 1 << 16, "--state-dim"), default=16,
                   help="tactile state length D it declares (default 16)")
    p.add_argument("--token-width", type=bounded_int(1, 1 << 15, "--token-width"), default=2048,
                   help="tactile token width W it declares (default 2048)")
    p.add_argument("--no-tactile", action="store_true",
                   help="declare no tactile input, like a stock openpi server")
    add_quiet(p)
    p.set_defaults(func=_run_policy_server)


def _run_policy_server(args) -> int:
    import threading

    from vla_adapter.policy_server_standin import LOOPBACK_HOSTS, PolicyServerStandIn, TactileEchoPolicy

    tactile = {} if args.no_tactile else {"state_dim": args.state_dim, "token_width": args.token_width}
    policy = TactileEchoPolicy(action_horizon=args.action_horizon, action_dim=args.action_dim,
                               compute_ms=args.compute_ms, **tactile)
    server = PolicyServerStandIn(policy, host=args.host, port=args.port,
                                 allow_remote=args.host not in LOOPBACK_HOSTS).start()
    try:
        print(f"serving {server.uri} (health: GET /healthz); "
              + ("no tactile input declared" if args.no_tactile else
                 f"tactile state {args.state_dim}, token 1 x {args.token_width}") + "; Ctrl-C stops", flush=True)
        stop = threading.Event()
        while not stop.wait(1.0):  # Ctrl-C interrupts the wait: the runner reports it (exit 130)
            pass
    finally:
        server.stop()
        if not args.quiet:
            print(f"served {server.requests} requests, {server.policy_errors} policy errors", flush=True)
    return 0


def _add_serve(sub) -> None:
    p = sub.add_parser("serve", help="a real fingertip: serial link -> mailbox -> projector -> openpi server, "
                                     "printing link health at the policy rate")
    p.add_argument("--port", required=True, metavar="DEVICE",
                   help="serial device, e.g. /dev/serial/by-id/usb-...-if00 (stable across replugs)")
    p.add_argument("--baud", type=bounded_int(1, 20_000_000, "--baud"), default=921_600,
                   help="bit rate of a real UART (USB CDC ignores it; default 921600)")
    p.add_argument("--policy-host", required=True, help="openpi policy server host (or a ws:// URI)")
    p.add_argument("--policy-port", type=bounded_int(1, 65535, "--policy-port"), required=True)
    p.add_argument("--policy-hz", type=bounded_float(0.01, 100.0, "--policy-hz"), default=1.0,
                   help="policy queries per second (default 1)")
    p.add_argument("--steps", type=bounded_int(0, 10_000_000, "--steps"), default=0,
                   help="policy queries before stopping (default 0: until Ctrl-C)")
    p.add_argument("--projector", default=None, help="saved TactileProjector state dict (default: seeded random)")
    p.add_argument("--embed-width", type=bounded_int(1, 1 << 15, "--embed-width"), default=2048,
                   help="token width of the random projector (default 2048)")
    p.add_argument("--api-key", default=None, help="sent as 'Authorization: Api-Key ...'")
    p.add_argument("--allow-untactile-server", action="store_true",
                   help="only warn when the server does not declare this tactile token (default: refuse)")
    p.add_argument("--connect-timeout", type=bounded_float(0.1, 600.0, "--connect-timeout"), default=10.0,
                   help="seconds to wait for the port and the first state frame (default 10)")
    add_quiet(p)
    p.set_defaults(func=_run_serve)


def _run_serve(args) -> int:
    from vla_adapter.host_serve import ServeConfig, run_serve

    cfg = ServeConfig(port=args.port, policy_host=args.policy_host, policy_port=args.policy_port,
                      baudrate=args.baud, policy_hz=args.policy_hz, steps=args.steps, embed_width=args.embed_width,
                      projector=args.projector, api_key=args.api_key,
                      require_tactile=not args.allow_untactile_server, connect_timeout_s=args.connect_timeout)
    s = run_serve(cfg, say=(lambda *a, **k: None) if args.quiet else print)
    c = s["link_counters"]
    print(f"{s['steps']} policy steps; link: {c['connects']} connects, {c['crc_errors']} CRC errors, "
          f"{c['seq_gaps']} sequence gaps, {c['reconnects']} reconnects, {c['disconnects']} disconnects"
          + (f"; WARNING: {s['steps_without_state']} step(s) sent without a valid tactile state (mask False)"
             if s["steps_without_state"] else "")
          + ("; WARNING: the server does not declare this tactile token, so it had no effect"
             if s["metadata_warnings"] else ""))
    return 0


def _add_stage2_moved(sub) -> None:
    # Stage 2 sits above the host adapter and has its own entry; the old spelling only says where it went.
    # prefix_chars without "-" lets every old flag through as a plain word, so any old command line gets here.
    p = sub.add_parser("stage2-bench", add_help=False, prefix_chars="+",
                       help="moved: python -m stage2 bench ...")
    p.add_argument("forwarded", nargs="*")
    p.set_defaults(func=_stage2_moved)


def _stage2_moved(args) -> int:
    rest = list(args.forwarded)
    if "--out" not in rest and not any(a.startswith("--out=") for a in rest):
        rest += ["--out", "reports"]  # the directory the old command wrote into by default
    print(f"error: stage2-bench moved to the Stage-2 package; run: python -m stage2 bench {shlex.join(rest)}",
          file=sys.stderr)
    return EXIT_USAGE


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m vla_adapter", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    _add_demo(sub)
    _add_lerobot(sub)
    _add_lerobot_augment(sub)
    _add_policy_server(sub)
    _add_serve(sub)
    _add_stage2_moved(sub)
    add_monitor_parser(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    return run(build_parser, argv)
