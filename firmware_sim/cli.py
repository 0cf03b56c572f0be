"""Command line: `python -m firmware_sim run ...` and `python -m firmware_sim budget ...`.

run:    simulate the 100 Hz firmware loop of a firmware image on one MCU profile and write
        DIR/timing.json, DIR/timeline.png, DIR/states.npz (int16 state stream + times + actions) and
        DIR/states.tacwire (the exact bytes the UART carried). With the Arm toolchain the step runs as
        generated C on the emulated core, checked tick by tick against the numpy integer kernel.
budget: per profile, does the encoder fit the 10 ms tick, for a sweep of (d_model, n_layers);
        prints the table and writes reports/firmware_budget.md (and .json).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from tacbase.atomic_output import atomic_write_with

from .adc_model import ADCConfig
from .errors import FirmwareSimError, ToolchainMissing
from .firmware_loop import POLICIES, LoopConfig, simulate
from .mcu_profiles import DEFAULT_PROFILE, PROFILES, get_profile
from .state_link import LINKS, LinkConfig
from .timing_report import timing_dict, write_json_atomic

DEFAULT_REPORT = Path("reports") / "firmware_budget.md"


def _int_list(text: str, name: str) -> list[int]:
    try:
        vals = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise FirmwareSimError(f"--{name} must be a comma-separated list of integers, got {text!r}") from None
    if not vals or min(vals) < 1:
        raise FirmwareSimError(f"--{name} needs positive integers, got {text!r}")
    return vals


def _load_force(path: str | None, n_channels: int, ticks: int | None, seed: int) -> tuple[np.ndarray, str]:
    """(force (T, C) newtons at 100 Hz, description). Default: a generated button-pressing episode."""
    if path is None:
        from tactile_data import GeneratorConfig
        from tactile_data.task_generators import generate_episode

        n = ticks or 5000
        rng = np.random.default_rng(seed)
        eps = [generate_episode(GeneratorConfig(task="button", length_ticks=max(n, 500)), rng)
               for _ in range(n_channels)]
        force = np.stack([e.true_force_N[:n] for e in eps], axis=1).astype(np.float64)
        return force, f"generated button episode (seed {seed}, true contact force before the ADC)"
    from tactile_data import TactileDataError
    from tactile_data.recordings import load_recording, resample

    try:
        rec = load_recording(path)
        if abs(rec.sample_rate_hz - 100.0) > 1e-6:
            rec = resample(rec, 100.0)
    except TactileDataError as exc:
        raise FirmwareSimError(str(exc)) from exc
    if rec.n_channels < n_channels:
        raise FirmwareSimError(f"{path}: {rec.n_channels} force channel(s), the image needs {n_channels}")
    force = np.asarray(rec.force_N[:, :n_channels], dtype=np.float64)
    if ticks:
        force = force[:ticks]
    return force, f"recording {path} ({rec.n_samples} samples at {rec.sample_rate_hz:g} Hz)"


def _atomic_npz(path: Path, **arrays) -> None:
    atomic_write_with(path, lambda fh: np.savez_compressed(fh, **arrays))


def cmd_run(args) -> int:
    from encoder_export.errors import ExportError
    from encoder_export.firmware_image import read_image
    from encoder_export.quantize import act_scale

    from .cross_build import have_arm_gcc
    from .tick_kernels import EmulatedTickKernel, ReferenceTickKernel
    from .timeline_plot import plot_timeline

    try:
        image = read_image(args.image)
    except ExportError as exc:
        raise FirmwareSimError(str(exc)) from exc
    profile = get_profile(args.profile)
    n_ch = int(image.config["n_channels"])
    force, what = _load_force(args.input, n_ch, args.ticks, args.seed)
    adc = ADCConfig(bits=args.adc_bits, min_N=args.adc_min_n, max_N=args.adc_max_n,
                    noise_lsb_rms=args.adc_noise_lsb, seed=args.seed)
    codes = np.stack([adc.sample(force[:, c]) for c in range(n_ch)], axis=1)
    xq = adc.to_q12(codes)
    link = LinkConfig(kind=args.link, baud=args.baud, every_n_ticks=args.link_every)
    loop = LoopConfig(overrun_policy=args.policy, link=link)

    use_emu = not args.no_emulator
    if use_emu and not have_arm_gcc():
        print("note: arm-none-eabi-gcc not found (apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi); "
              "falling back to the MAC cycle model", file=sys.stderr)
        use_emu = False
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if use_emu:
        # Generated sources and binaries go to a temporary directory unless --keep-build asks for DIR/build.
        kernel = EmulatedTickKernel(image, profile, work_dir=(out / "build") if args.keep_build else None,
                                    check_reference=not args.no_check)
    else:
        kernel = ReferenceTickKernel(image, profile)

    from tqdm import tqdm

    bar = tqdm(total=len(xq), desc=f"firmware loop on {profile.name}", unit="tick", disable=args.quiet)
    inner = kernel.tick

    def counted(code):
        bar.update(1)
        return inner(code)

    kernel.tick = counted
    t0 = time.perf_counter()
    res = simulate(kernel, xq if n_ch > 1 else xq[:, 0], profile, loop)
    wall = time.perf_counter() - t0
    bar.close()

    emulator = None
    if use_emu:
        emulator = {"name": kernel.name, "instructions_per_tick_max": int(kernel.max_instructions),
                    "bit_exact_vs_reference": kernel.bit_exact if kernel.bit_exact is not None else False,
                    "ticks_compared": kernel.ticks_run if kernel.reference is not None else 0,
                    "mismatched_ticks": kernel.mismatched_ticks, "cpu": profile.build_cpu,
                    "fp_instructions": int(kernel.fp_instructions), "stack_bytes": kernel.emu.stack_bytes_used(),
                    "text_bytes": kernel.build.text_bytes,
                    "instructions_per_tick_mean": float(res.instructions[res.instructions >= 0].mean())}
    extra = {"input": what, "adc": {"bits": adc.bits, "min_N": adc.min_N, "max_N": adc.max_N,
                                    "noise_lsb_rms": adc.noise_lsb_rms},
             "overrun_policy": loop.overrun_policy, "image": str(args.image), "wall_s": wall,
             "profile_detail": {"core": profile.core, "emulated_isa": profile.emulated, "notes": profile.notes}}
    timing = timing_dict(res, kernel.ram_state_bytes, kernel.flash_weight_bytes, emulator, extra)
    write_json_atomic(out / "timing.json", timing)
    plot_timeline(res, force[:, 0], out / "timeline.png")
    _atomic_npz(out / "states.npz", features_q=res.outputs, feat_scale=np.float64(act_scale(image, "feat")),
                wire_frac_bits=np.int64(kernel.frac_bits), device_time_us=res.release * 1_000_000 // profile.clock_hz,
                action=res.action, adc_codes=codes, input_q12=xq, busy_cycles=res.busy_cycles)
    wire = out / "states.tacwire"
    tmp = wire.with_name(wire.name + ".tmp")
    tmp.write_bytes(bytes(res.link.wire))
    tmp.replace(wire)
    if args.pty:
        _replay_pty(res.link.wire, args.pty, link, realtime=not args.pty_fast)

    print(f"{profile.name}: {res.ticks} ticks, cycles/tick max {timing['cycles_per_tick']['max']} "
          f"({timing['us_per_tick']['max']:.1f} us, {100 * timing['budget_utilization_max']:.2f} % of 10 ms), "
          f"overruns {timing['overruns']}, link {timing['link_bytes_per_s']:.0f} B/s, "
          f"source {timing['instruction_source']}"
          + (f", bit-exact vs numpy: {emulator['bit_exact_vs_reference']}" if emulator else ""))
    print(f"wrote {out / 'timing.json'}, {out / 'timeline.png'}, {out / 'states.npz'}, {wire}")
    return 0


def _replay_pty(wire: bytes, link_path: str, link: LinkConfig, realtime: bool) -> None:
    """Send the recorded frames through a tacwire PtyDevice (the host opens `link_path` with pyserial)."""
    from tacwire.pty_device import PtyDevice

    frames = bytes(wire).split(b"\x00")
    period = link.every_n_ticks / 100.0
    with PtyDevice(link_path=link_path) as dev:
        print(f"streaming {len(frames) - 1} frames on {dev.port} (slave {dev.slave_path})", file=sys.stderr)
        t0 = time.monotonic()
        for i, f in enumerate(frames[:-1]):
            dev.write_bytes(f + b"\x00")
            if realtime:
                time.sleep(max(0.0, t0 + (i + 1) * period - time.monotonic()))


def cmd_budget(args) -> int:
    from tqdm import tqdm

    from .budget import check_finite, largest_fitting, rows_for_image, sweep, table_markdown
    from .cross_build import have_arm_gcc

    d_models = _int_list(args.d_models, "d-models")
    n_layers = _int_list(args.n_layers, "n-layers")
    use_emu = have_arm_gcc() and not args.no_emulator
    if not use_emu and not args.no_emulator:
        print("note: arm-none-eabi-gcc not found; budget from the MAC cycle model", file=sys.stderr)
    bar = tqdm(total=len(d_models) * len(n_layers) + (1 if args.image else 0), desc="budget sweep",
               disable=args.quiet)

    def progress(desc):
        bar.set_postfix_str(desc)
        bar.update(1)

    rows = sweep(d_models, n_layers, n_ticks=args.ticks, use_emulator=use_emu, progress=progress)
    image_rows = []
    if args.image:
        from encoder_export.errors import ExportError
        from encoder_export.firmware_image import read_image

        from .budget import measure_kernel, probe_stream

        try:
            image = read_image(args.image)
        except ExportError as exc:
            raise FirmwareSimError(str(exc)) from exc
        xq = probe_stream(args.ticks)
        measures = ({cpu: measure_kernel(image, cpu, xq) for cpu in sorted({p.build_cpu for p in PROFILES.values()})}
                    if use_emu else None)
        image_rows = rows_for_image(image, measures)
        progress("image")
    bar.close()
    check_finite(rows + image_rows)
    text = table_markdown(rows)
    print(text)
    if image_rows:
        print(f"\nimage {args.image}:")
        print(table_markdown(image_rows))
    _write_report(Path(args.report), rows, image_rows, args, largest_fitting(rows))
    print(f"\nwrote {args.report} and {Path(args.report).with_suffix('.json')}")
    return 0


def _write_report(path: Path, rows, image_rows, args, best) -> None:
    from .budget import table_markdown
    from .mcu_profiles import PROFILES as P

    lines = ["# Firmware budget: does the TacMamba step fit the 10 ms tick?", "",
             "Generated by `python -m firmware_sim budget"
             + (f" --image {args.image}" if args.image else "") + f" --d-models {args.d_models} "
             f"--n-layers {args.n_layers} --ticks {args.ticks}`. Each row: a freshly initialised encoder (seed 0), "
             "calibrated and quantized by encoder_export, its generated C compiled with arm-none-eabi-gcc -O3 and "
             f"run for {args.ticks} ticks (after 4 warm-up ticks) of a button-press stream on the emulated core "
             "(unicorn); the max instruction mix of those ticks is converted to cycles with the profile's cycle "
             "table (firmware_sim/mcu_profiles.py, sources cited there). Tick time = ISR + ADC read + kernel + "
             "state frame encoding; low-high is the band of the cycle-table constants. ESP32-S3 is modelled "
             "from the ARMv7E-M count (no Xtensa emulator): source `model`.", "",
             "## Profiles", "", "| profile | core | clock | cycle model | notes |", "|---|---|---|---|---|"]
    for p in P.values():
        lines.append(f"| {p.name} | {p.core} | {p.clock_hz / 1e6:g} MHz | {p.reference} | {p.notes or '-'} |")
    lines += ["", "## Sweep", "", table_markdown(rows), ""]
    if image_rows:
        lines += [f"## Image `{args.image}`", "", table_markdown(image_rows), ""]
    lines += ["## Largest swept model that fits (nominal and high bound)", "",
              "| profile | d_model, n_layers |", "|---|---|"]
    for k, v in best.items():
        lines.append(f"| {k} | {v if v else 'none of the sweep'} |")
    lines += ["", "Reference points (MLPerf Tiny v1.0, anomaly detection FC autoencoder, CMSIS-NN int8): "
              "STM32L4R5 (M4 @120 MHz) 2.39 cycles/MAC, STM32H7A3 (M7 @280 MHz) 1.30, STM32G0B1 (M0+ @64 MHz) 9.9. "
              "Our kernel's cycles/MAC are higher: besides int8 x int16 MACs it runs int16 state updates, "
              "table interpolations (exp, softplus, SiLU) and 64-bit requantisation per element, which the MAC "
              "count of tacmamba.model_cost does not weigh.", ""]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("\n".join(lines), encoding="utf-8")
    tmp.replace(path)
    data = [dict(profile=r.profile, d_model=r.d_model, n_layers=r.n_layers, macs=r.macs, instructions=r.instructions,
                 cycles=r.cycles, kernel_cycles=r.kernel_cycles, ms=r.ms, utilization=r.utilization, fits=r.fits,
                 fits_high=r.fits_high, margin_ms=r.margin_ms, source=r.source, ram_state_bytes=r.ram_state_bytes,
                 flash_weight_bytes=r.flash_weight_bytes, extra=r.extra) for r in rows + image_rows]
    write_json_atomic(path.with_suffix(".json"), {"rows": data})


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m firmware_sim", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="simulate the firmware loop of an image on one MCU profile")
    r.add_argument("--image", required=True, help="tacmamba.fwimg from encoder_export")
    r.add_argument("--profile", default=DEFAULT_PROFILE, help=f"one of: {', '.join(PROFILES)}")
    r.add_argument("--input", help="recording .npz/.csv (tactile_data format); default: a generated episode")
    r.add_argument("--out", required=True, help="output directory")
    r.add_argument("--ticks", type=int, default=None, help="limit the number of ticks (default 5000 / whole input)")
    r.add_argument("--policy", default="skip", choices=POLICIES, help="overrun policy")
    r.add_argument("--link", default="uart", choices=LINKS)
    r.add_argument("--baud", type=int, default=921600)
    r.add_argument("--link-every", type=int, default=1, help="one state frame every N ticks")
    r.add_argument("--adc-bits", type=int, default=12)
    r.add_argument("--adc-min-n", type=float, default=-2.0)
    r.add_argument("--adc-max-n", type=float, default=20.0)
    r.add_argument("--adc-noise-lsb", type=float, default=0.5)
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--no-emulator", action="store_true", help="numpy kernel + MAC cycle model only")
    r.add_argument("--no-check", action="store_true", help="skip the per-tick comparison with the numpy kernel")
    r.add_argument("--pty", help="also stream the frames through a tacwire pty at this link path")
    r.add_argument("--pty-fast", action="store_true", help="do not pace the pty stream at 100 Hz")
    r.add_argument("--keep-build", action="store_true", help="keep the generated C and binaries in DIR/build")
    r.add_argument("--quiet", action="store_true")
    b = sub.add_parser("budget", help="fit / margin table per profile over a model-size sweep")
    b.add_argument("--image", help="also report this firmware image")
    b.add_argument("--d-models", default="8,16,32,64,128")
    b.add_argument("--n-layers", default="1,2,4")
    b.add_argument("--ticks", type=int, default=6, help="emulated ticks per config (max is reported)")
    b.add_argument("--report", default=str(DEFAULT_REPORT))
    b.add_argument("--no-emulator", action="store_true")
    b.add_argument("--quiet", action="store_true")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.cmd == "run":
            if args.ticks is not None and args.ticks < 1:
                raise FirmwareSimError(f"--ticks must be >= 1, got {args.ticks}")
            return cmd_run(args)
        return cmd_budget(args)
    except ToolchainMissing as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except FirmwareSimError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except (OSError, json.JSONDecodeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
