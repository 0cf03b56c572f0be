"""Command line of the firmware simulator.

run:     simulate the 100 Hz firmware loop of a firmware image on one MCU profile and write DIR/timing.json,
         DIR/timeline.png, DIR/states.npz and DIR/states.tacwire (the exact bytes the UART carried; see
         firmware_sim/run_outputs.py). With the Arm toolchain the step runs as generated C on the emulated core,
         checked tick by tick against the numpy integer kernel. Exit 1 when that check finds a mismatch.
budget:  per MCU profile, does the encoder fit the 10 ms tick, for a sweep of (d_model, n_layers); prints the
         table and writes DIR/firmware_budget.md and DIR/firmware_budget.json. Exit 1 when --image is given and
         does not fit the tick on a --must-fit profile.
project: write a flashable firmware source tree for a board (DIR/Makefile, startup, drivers, the generated
         kernel, the tacwire codec, README with pins and flashing); `make -C DIR` builds DIR/build/firmware.elf
         and .bin (--build runs it and records the section sizes in DIR/project.json).
hil:     hardware-in-the-loop replay: build the project, boot it in QEMU, stream a recording into its UART,
         compare every state frame with the numpy integer kernel; writes DIR/hil_report.json and DIR/uart_tx.bin.
         Exit 1 when a tick is not bit-exact or a frame was lost.

Exit codes: 0 ok, 1 a check failed, 2 usage, 3 bad input (one line `error: ...`), 130 interrupted.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from integer_step.limits import MAX_D_INNER, MAX_LAYERS
from tacbase.atomic_output import OutputError, refuse_output_onto_inputs, staged_output_dir
from tacbase.cli_runner import add_out, add_quiet, bounded_float, bounded_int, run

from .errors import FirmwareSimError
from .firmware_loop import POLICIES
from .force_input import MAX_TICKS
from .mcu_profiles import DEFAULT_PROFILE, PROFILES
from .state_link import LINKS, STREAMS

RUN_COMMAND = "firmware_sim run"
# Budget sweep bounds: the integer step's size limits (the encoder's d_inner is 2 d_model), and at most
# SWEEP_MAX_CONFIGS configs, each quantized and emulated on three cores (reports/ sweeps up to d_model 128, 4 layers).
SWEEP_MAX_D_MODEL = MAX_D_INNER // 2
SWEEP_MAX_LAYERS = MAX_LAYERS
SWEEP_MAX_CONFIGS = 64
SWEEP_MAX_TICKS = 1000


def _int_list(name: str, hi: int):
    """An argparse type: a comma-separated list of integers in [1, hi]."""

    def parse(text: str) -> list[int]:
        try:
            vals = [int(v) for v in text.split(",") if v.strip()]
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a comma-separated list of integers, got {text!r}") \
                from None
        if not vals or min(vals) < 1 or max(vals) > hi:
            raise argparse.ArgumentTypeError(f"{name} needs integers in [1, {hi}], got {text!r}")
        return vals

    parse.__name__ = name
    return parse


def _read_image(path: str):
    from integer_step.image_format import read_image

    return read_image(path)


def cmd_run(args) -> int:
    from .firmware_loop import LoopConfig
    from .firmware_run import choose_emulator, run_firmware
    from .force_input import load_force
    from .mcu_profiles import get_profile
    from .run_outputs import write_run_outputs
    from .state_link import LinkConfig

    profile = get_profile(args.profile)
    adc = _adc_config(args)
    loop = LoopConfig(overrun_policy=args.policy,
                      link=LinkConfig(kind=args.link, baud=args.baud, every_n_ticks=args.link_every,
                                      stream=args.stream))
    out = Path(args.out)
    inputs = [args.image] + ([args.input] if args.input else [])
    refuse_output_onto_inputs([out], inputs)
    image = _read_image(args.image)
    n_ch = int(image.config["n_channels"])
    force = load_force(args.input, n_ch, args.ticks, args.seed)
    codes = np.stack([adc.sample(force.force_N[:, c]) for c in range(n_ch)], axis=1)
    xq = adc.to_q12(codes)
    emulate = choose_emulator(not args.no_emulator)

    with staged_output_dir(out, RUN_COMMAND, overwrite=args.overwrite, inputs=inputs) as stage:
        fw = run_firmware(image, profile, xq, loop, emulate=emulate, check_reference=not args.no_check,
                          build_dir=(stage / "build") if args.keep_build else None, quiet=args.quiet,
                          adc_codes=codes, weights=args.weights)
        extra = {"input": force.description, "adc": {"bits": adc.bits, "min_N": adc.min_N, "max_N": adc.max_N,
                                                     "noise_lsb_rms": adc.noise_lsb_rms},
                 "overrun_policy": loop.overrun_policy, "image": str(args.image),
                 "profile_detail": {"core": profile.core, "emulated_isa": profile.emulated, "notes": profile.notes}}
        timing = write_run_outputs(stage, fw, image=image, force_N=force.force_N, adc_codes=codes, input_q12=xq,
                                   extra=extra)
    if args.pty:
        _stream_to_pty(bytes(fw.result.link.wire), args.pty, loop.link.every_n_ticks, realtime=not args.pty_fast)

    exact = fw.bit_exact
    if not args.quiet:
        # without the emulator the cycles come from the fitted model: the figures are estimates, and say so
        est = "" if timing["instruction_source"] == "emulator" else "estimate: "
        print(f"{profile.name}: {timing['ticks']} ticks, {est}cycles/tick max {timing['cycles_per_tick']['max']} "
              f"({est}{timing['us_per_tick']['max']:.1f} us, {100 * timing['budget_utilization_max']:.2f} % of 10 ms), "
              f"overruns {timing['overruns']}, link {timing['link_bytes_per_s']:.0f} B/s, "
              f"weights in {timing.get('weights_in', '?')}, source {timing['instruction_source']}"
              + (f", bit-exact vs numpy: {exact}" if exact is not None else ""))
        print(f"wrote {out / 'timing.json'}, {out / 'timeline.png'}, {out / 'states.npz'}, {out / 'states.tacwire'}")
    if exact is False:
        print(f"check failed: the emulated C differs from the numpy kernel on "
              f"{fw.emulator['mismatched_ticks']} of {fw.emulator['ticks_compared']} ticks", file=sys.stderr)
        return 1
    return 0


def _stream_to_pty(wire: bytes, link_path: str, every_n_ticks: int, realtime: bool) -> None:
    """Send the recorded frames through a tacwire PtyDevice (the host opens `link_path` with pyserial)."""
    from tacwire.pty_device import PtyDevice, split_frames, stream_frames

    with PtyDevice(link_path=link_path) as dev:
        print(f"streaming {len(split_frames(wire))} frames on {dev.port} (slave {dev.slave_path})", file=sys.stderr)
        stream_frames(dev, wire, period_s=every_n_ticks / 100.0 if realtime else None)


def _budget_paths(args) -> tuple[Path, bool]:
    """(markdown path, staged): --out DIR is a directory of this command; --report FILE a file pair beside FILE."""
    if args.out and args.report:
        raise FirmwareSimError("give --out DIR or --report FILE, not both")
    if not args.out and not args.report:
        raise FirmwareSimError("budget needs --out DIR (writes DIR/firmware_budget.md and .json)")
    if args.out:
        return Path(args.out), True
    md = Path(args.report)
    if md.is_dir():
        raise OutputError(f"--report {md}: is a directory; give a file name or use --out DIR")
    if md.suffix.lower() == ".json":
        raise OutputError(f"--report {md}: the markdown report needs a name not ending in .json (the JSON goes "
                          "beside it)")
    return md, False


def cmd_budget(args) -> int:
    from tacbase.progress import progress

    from .budget import check_finite, largest_fitting, sweep, table_markdown
    from .budget_report import REPORT_NAME, SweepSpec, write_budget_report
    from .cross_build import have_arm_gcc

    target, staged = _budget_paths(args)
    must_fit = [p.strip() for p in args.must_fit.split(",") if p.strip()]
    for name in must_fit:
        if name not in PROFILES:
            raise FirmwareSimError(f"--must-fit {name!r}: unknown MCU profile; expected one of {', '.join(PROFILES)}")
    n_configs = len(args.d_models) * len(args.n_layers)
    if n_configs > SWEEP_MAX_CONFIGS:
        raise FirmwareSimError(f"--d-models x --n-layers is {n_configs} configs, more than {SWEEP_MAX_CONFIGS}; "
                               "split the sweep")
    inputs = [args.image] if args.image else []
    refuse_output_onto_inputs([target], inputs)
    image = _read_image(args.image) if args.image else None
    use_emu = have_arm_gcc() and not args.no_emulator
    if not use_emu and not args.no_emulator:
        print("note: arm-none-eabi-gcc not found; budget rows are estimates from the cycle model fitted on "
              "emulator runs", file=sys.stderr)

    bar = progress(total=n_configs + (1 if image is not None else 0), desc="budget sweep", quiet=args.quiet)

    def step(desc):
        bar.set_postfix_str(desc)
        bar.update(1)

    try:
        rows = sweep(args.d_models, args.n_layers, n_ticks=args.ticks, use_emulator=use_emu, progress=step)
        image_rows = _image_rows(image, args.ticks, use_emu) if image is not None else []
        if image is not None:
            step("image")
    finally:
        bar.close()
    check_finite(rows + image_rows)
    if not args.quiet:
        print(table_markdown(rows))
        if image_rows:
            print(f"\nimage {args.image}:")
            print(table_markdown(image_rows))
    spec = SweepSpec(tuple(args.d_models), tuple(args.n_layers), args.ticks, args.image)
    best = largest_fitting(rows)
    if staged:
        with staged_output_dir(target, "firmware_sim budget", overwrite=args.overwrite, inputs=inputs) as stage:
            json_path = write_budget_report(stage / REPORT_NAME, spec, rows, image_rows, best)
        md, json_path = target / REPORT_NAME, target / json_path.name
    else:
        md = target
        json_path = write_budget_report(md, spec, rows, image_rows, best)
    if not args.quiet:
        print(f"\nwrote {md} and {json_path}")
    over = [r for r in image_rows if r.profile in must_fit and not r.fits]
    if over:
        print("check failed: the image does not fit the 10 ms tick on "
              + ", ".join(f"{r.profile} ({r.ms:.3f} ms)" for r in over), file=sys.stderr)
        return 1
    return 0


def _image_rows(image, ticks: int, use_emu: bool):
    from .budget import measure_kernel, probe_stream, rows_for_image

    xq = probe_stream(ticks)
    measures = ({cpu: measure_kernel(image, cpu, xq) for cpu in sorted({p.build_cpu for p in PROFILES.values()})}
                if use_emu else None)
    return rows_for_image(image, measures)


def cmd_project(args) -> int:
    from .board_project import ProjectConfig, build_project, get_board, write_project

    board = get_board(args.board)
    out = Path(args.out)
    refuse_output_onto_inputs([out], [args.image])
    image = _read_image(args.image)
    cfg = ProjectConfig(baud=args.baud, adc=_adc_config(args))
    with staged_output_dir(out, "firmware_sim project", overwrite=args.overwrite, inputs=[args.image]) as stage:
        info = write_project(image, board, stage, cfg, image_name=Path(args.image).name, weights=args.weights)
        if args.build:
            from tacbase.atomic_output import atomic_write_json

            info["sizes_bytes"] = build_project(stage, input_source=args.input_source, overrun=args.policy,
                                                weights=args.weights, board=board)
            info.update(input_source=args.input_source, overrun_policy=args.policy)
            atomic_write_json(stage / "project.json", info)
    if not args.quiet:
        sizes = info.get("sizes_bytes")
        print(f"wrote the {board.name} project to {out}" + (f"; build/firmware.elf text {sizes['text']} B, data "
                                                             f"{sizes['data']} B, bss {sizes['bss']} B" if sizes
                                                             else f"; build it with: make -C {out}"))
    return 0


def cmd_hil(args) -> int:
    from tacbase.atomic_output import atomic_write_bytes, atomic_write_json

    from .board_project import ProjectConfig, build_project, get_board, write_project
    from .force_input import recording_force
    from .hil_replay import MAX_HIL_TICKS, QemuBoard, compare, expected_wire_states, replay, require_qemu

    board = get_board(args.board)
    out = Path(args.out)
    inputs = [args.image, args.recording]
    refuse_output_onto_inputs([out], inputs)
    image = _read_image(args.image)
    n_ch = int(image.config["n_channels"])
    force = recording_force(args.recording, n_ch, args.ticks, resample_to_tick=False)
    if force.ticks > MAX_HIL_TICKS:
        raise FirmwareSimError(f"{args.recording}: {force.ticks} ticks, more than hil's limit of {MAX_HIL_TICKS} "
                               "(1000 s of replay); pass --ticks N")
    require_qemu()
    adc = _adc_config(args)
    codes = np.stack([adc.sample(force.force_N[:, c]) for c in range(n_ch)], axis=1)
    xq = adc.to_q12(codes)
    expected = expected_wire_states(image, xq)
    time_limit = args.time_limit if args.time_limit else 60.0 + 3.0 * force.ticks / 100.0
    cfg = ProjectConfig(baud=args.baud, adc=adc)
    with staged_output_dir(out, "firmware_sim hil", overwrite=args.overwrite, inputs=inputs) as stage:
        write_project(image, board, stage / "project", cfg, image_name=Path(args.image).name, weights=args.weights)
        sizes = build_project(stage / "project", input_source="replay", overrun=args.policy, weights=args.weights,
                              board=board)
        with QemuBoard(stage / "project" / "build" / "firmware.elf", board.qemu_machine) as qemu:
            hil = replay(qemu, codes, cfg.baud, time_limit)
        report = compare(hil, expected)
        report["unicorn_on_same_binary"] = _count_on_board_binary(stage / "project" / "build" / "firmware.bin",
                                                                  image, xq, expected)
        report.update(board=board.name, qemu_machine=board.qemu_machine, input=force.description,
                      image=str(args.image), overrun_policy=args.policy, wall_s=round(hil.wall_s, 3),
                      firmware_sizes_bytes=sizes, device_counters=hil.device_counters,
                      host_decoder_counters=hil.decoder_counters,
                      adc={"bits": adc.bits, "min_N": adc.min_N, "max_N": adc.max_N,
                           "noise_lsb_rms": adc.noise_lsb_rms, "seed": adc.seed})
        atomic_write_bytes(stage / "uart_tx.bin", hil.uart_tx)
        atomic_write_json(stage / "hil_report.json", report)
    ok = report["mismatched_ticks"] == 0 and report["frames_lost"] == 0
    if not args.quiet:
        print(f"{board.name} on qemu -M {board.qemu_machine}: {report['ticks']} ticks, {report['bit_exact_ticks']} "
              f"bit-exact, {report['mismatched_ticks']} mismatched, {report['frames_lost']} lost, "
              f"{report['crc_errors']} CRC errors, {hil.wall_s:.1f} s; wrote {out / 'hil_report.json'}")
    if not ok:
        print(f"check failed: {report['mismatched_ticks']} mismatched ticks (first {report['first_mismatched_tick']}), "
              f"{report['frames_lost']} frames lost", file=sys.stderr)
        return 1
    return 0


def _count_on_board_binary(binary: Path, image, xq, expected, ticks: int = 100) -> dict | None:
    """Instruction counts of the first `ticks` ticks of the very binary QEMU booted, on the emulated core."""
    from .arm_emulator import have_unicorn
    from .board_project import count_instructions
    from .tick_kernels import ReferenceTickKernel

    if not have_unicorn():
        return None
    n = min(ticks, len(xq))
    counts = count_instructions(binary, xq[:n], expected[:n], ReferenceTickKernel(image).to_wire)
    counts["binary"] = "project/build/firmware.bin"          # relative to --out (the staging path moves)
    return counts


def _adc_config(args):
    from .adc_model import ADCConfig

    return ADCConfig(bits=args.adc_bits, min_N=args.adc_min_n, max_N=args.adc_max_n,
                     noise_lsb_rms=args.adc_noise_lsb, seed=args.seed)


def _add_adc(p) -> None:
    p.add_argument("--adc-bits", type=bounded_int(6, 16, "--adc-bits"), default=12)
    p.add_argument("--adc-min-n", type=bounded_float(-1e4, 1e4, "--adc-min-n"), default=-2.0,
                   help="force at ADC code 0 [N]")
    p.add_argument("--adc-max-n", type=bounded_float(-1e4, 1e4, "--adc-max-n"), default=20.0,
                   help="force at ADC full scale [N]")
    p.add_argument("--adc-noise-lsb", type=bounded_float(0.0, 1e3, "--adc-noise-lsb"), default=0.5,
                   help="input-referred ADC noise [LSB rms]")
    p.add_argument("--seed", type=int, default=0)


def _add_weights(p, what: str) -> None:
    from .weight_placement import WEIGHTS_CHOICES

    p.add_argument("--weights", default="auto", choices=WEIGHTS_CHOICES,
                   help=f"where {what} keeps the weight tables: auto (SRAM, copied at reset, when tables + RAM + "
                        "stack reserve fit 90 %% of the part's SRAM, else flash; firmware_sim/weight_placement.py), "
                        "sram or flash (forced; flash pays the flash wait states every tick)")


def _add_project(sub) -> None:
    from .board_project import BOARDS

    p = sub.add_parser("project", help="write a flashable firmware source tree for a board",
                       description="Write a self-contained firmware project; `make -C DIR` builds "
                                   "DIR/build/firmware.elf and DIR/build/firmware.bin.")
    p.add_argument("--image", required=True, help="tacmamba.fwimg from encoder_export")
    p.add_argument("--board", default="stm32f405", help=f"one of: {', '.join(BOARDS)}")
    add_out(p, what="project directory (new, empty, or an earlier project of this command with --overwrite)")
    p.add_argument("--baud", type=bounded_int(9600, 4_000_000, "--baud"), default=921600)
    p.add_argument("--build", action="store_true", help="also run make and record the section sizes")
    p.add_argument("--input-source", choices=("replay", "adc"), default="replay",
                   help="input of the --build: samples over the UART (replay) or the ADC (a real fingertip)")
    p.add_argument("--policy", default="skip", choices=POLICIES, help="overrun policy of the --build")
    _add_weights(p, "the firmware (board.mk WEIGHTS)")
    _add_adc(p)
    add_quiet(p)
    p.set_defaults(func=cmd_project)


def _add_hil(sub) -> None:
    from .board_project import BOARDS
    from .hil_replay import MAX_HIL_TICKS

    h = sub.add_parser("hil", help="replay a recording through the board firmware booted in QEMU",
                       description="Hardware-in-the-loop replay; writes hil_report.json and uart_tx.bin into --out.")
    h.add_argument("--image", required=True, help="tacmamba.fwimg from encoder_export")
    h.add_argument("--recording", required=True, help="recording .npz/.csv (tactile_data format)")
    h.add_argument("--board", default="stm32f405", help=f"one of: {', '.join(BOARDS)}")
    add_out(h, what="output directory (new, empty, or an earlier hil run with --overwrite)")
    h.add_argument("--ticks", type=bounded_int(1, MAX_HIL_TICKS, "--ticks"), default=None,
                   help=f"replay the first N 100 Hz ticks (at most {MAX_HIL_TICKS}; default the whole recording)")
    h.add_argument("--time-limit", type=bounded_float(1.0, 86400.0, "--time-limit"), default=None,
                   help="hard limit on the QEMU run [s] (default 60 + 3 x the replay's real time)")
    h.add_argument("--baud", type=bounded_int(9600, 4_000_000, "--baud"), default=921600)
    h.add_argument("--policy", default="skip", choices=POLICIES, help="overrun policy built into the firmware")
    _add_weights(h, "the firmware")
    _add_adc(h)
    add_quiet(h)
    h.set_defaults(func=cmd_hil)


def _add_run(sub) -> None:
    r = sub.add_parser("run", help="simulate the firmware loop of an image on one MCU profile",
                       description="Simulate the 100 Hz firmware loop; writes timing.json, timeline.png, states.npz "
                                   "and states.tacwire into --out.")
    r.add_argument("--image", required=True, help="tacmamba.fwimg from encoder_export")
    r.add_argument("--profile", default=DEFAULT_PROFILE, help=f"one of: {', '.join(PROFILES)}")
    r.add_argument("--input", help="recording .npz/.csv (tactile_data format, as many force channels as the image "
                                   "takes; resampled to 100 Hz); default: a generated episode")
    add_out(r, what="output directory (new, empty, or an earlier run of this command with --overwrite)")
    r.add_argument("--ticks", type=bounded_int(1, MAX_TICKS, "--ticks"), default=None,
                   help=f"number of 100 Hz ticks, at most {MAX_TICKS} (default 5000 / the whole input)")
    r.add_argument("--policy", default="skip", choices=POLICIES, help="overrun policy")
    r.add_argument("--link", default="uart", choices=LINKS)
    r.add_argument("--baud", type=bounded_int(1200, 12_000_000, "--baud"), default=921600)
    r.add_argument("--link-every", type=bounded_int(1, 1000, "--link-every"), default=1,
                   help="one state frame every N ticks")
    r.add_argument("--stream", default="states", choices=STREAMS,
                   help="what the UART carries: state frames, raw-sample frames of the ADC counts, or both")
    _add_adc(r)
    r.add_argument("--no-emulator", action="store_true",
                   help="no emulator: the kernel runs on the host, timing is the fitted cycle estimate")
    r.add_argument("--no-check", action="store_true", help="skip the per-tick comparison with the numpy kernel")
    r.add_argument("--pty", help="also stream the frames through a tacwire pty at this link path")
    r.add_argument("--pty-fast", action="store_true", help="do not pace the pty stream at 100 Hz")
    r.add_argument("--keep-build", action="store_true", help="keep the generated C and binaries in DIR/build")
    _add_weights(r, "the build (or, with --no-emulator, the estimate)")
    add_quiet(r)
    r.set_defaults(func=cmd_run)


def _add_budget(sub) -> None:
    b = sub.add_parser("budget", help="fit / margin table per profile over a model-size sweep",
                       description="Budget sweep: writes firmware_budget.md and firmware_budget.json.")
    b.add_argument("--image", help="also report this firmware image")
    b.add_argument("--d-models", type=_int_list("--d-models", SWEEP_MAX_D_MODEL), default=[8, 16, 32, 64, 128],
                   help=f"comma-separated d_model values, each in [1, {SWEEP_MAX_D_MODEL}]")
    b.add_argument("--n-layers", type=_int_list("--n-layers", SWEEP_MAX_LAYERS), default=[1, 2, 4],
                   help=f"comma-separated layer counts, each in [1, {SWEEP_MAX_LAYERS}]")
    b.add_argument("--ticks", type=bounded_int(1, SWEEP_MAX_TICKS, "--ticks"), default=6,
                   help="emulated ticks per config (the max is reported)")
    b.add_argument("--out", metavar="DIR", help="output directory: DIR/firmware_budget.md and DIR/firmware_budget.json")
    b.add_argument("--overwrite", action="store_true", help="replace an earlier budget output in --out")
    b.add_argument("--report", metavar="FILE", help=argparse.SUPPRESS)  # older spelling: the markdown file itself
    b.add_argument("--must-fit", default=DEFAULT_PROFILE, metavar="PROFILES",
                   help=f"comma-separated profiles the --image must fit (exit 1 if not); default {DEFAULT_PROFILE}")
    b.add_argument("--no-emulator", action="store_true", help="fitted cycle estimate only (labelled estimate)")
    add_quiet(b)
    b.set_defaults(func=cmd_budget)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m firmware_sim", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    _add_run(sub)
    _add_budget(sub)
    _add_project(sub)
    _add_hil(sub)
    return ap


def main(argv=None) -> int:
    return run(build_parser, argv)

