"""The files of one `firmware_sim run`, written into a (staging) directory.

==================  ================================================================================================
timing.json         per-tick CPU time against the 10 ms budget, overruns, link load, emulator counts (timing_report)
timeline.png        CPU time per tick, kernel share, overruns, and the force input (timeline_plot)
states.npz          features_q (T, F) int16, feat_scale (N per LSB of features_q), wire_frac_bits,
                    device_time_us (T,) int64 us, action (T,) int8 (0 on time, 1 late, 2 skipped, 3 dropped),
                    adc_codes (T, C) int32, input_q12 (T, C) int32 Q12 N, busy_cycles (T,) int64 cycles
states.tacwire      the exact bytes the UART carried: tacwire frames, one per sent state
steps.png, steps.md emulated runs: the worst tick's cycles by numbered tick step beside the MAC floor (step_breakdown);
                    timing.json's `steps` holds the same numbers
==================  ================================================================================================
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tacbase.atomic_output import atomic_write_bytes, atomic_write_json, atomic_write_text, atomic_write_with

from .firmware_run import FirmwareRun
from .timing_report import timing_dict, weight_placement_fields

OUTPUT_FILES = ("timing.json", "timeline.png", "states.npz", "states.tacwire")
STEP_FILES = ("steps.png", "steps.md")        # beside OUTPUT_FILES when the emulator ran


def write_run_outputs(out_dir: Path, run: FirmwareRun, *, image, force_N: np.ndarray, adc_codes: np.ndarray,
                      input_q12: np.ndarray, extra: dict) -> dict:
    """Write OUTPUT_FILES (and STEP_FILES after an emulated run) into `out_dir` and return the timing dict.

    force_N (T, C) newtons (channel 0 is plotted); adc_codes and input_q12 (T, C) as the ISR read and scaled
    them; `extra` is merged into timing.json.
    """
    from integer_step import act_scale

    from .timeline_plot import plot_timeline

    out_dir = Path(out_dir)
    res, kernel = run.result, run.kernel
    timing = timing_dict(res, kernel.ram_state_bytes, kernel.flash_weight_bytes, run.emulator,
                         {**extra, **weight_placement_fields(kernel, res.profile), "wall_s": run.wall_s,
                          "kernel": kernel.name})
    if run.steps is not None:
        from .step_breakdown import plot_steps, steps_markdown

        timing["steps"] = run.steps
        timing["steps_note"] = ("the tick with the most emulated instructions, split at the TM_STEP_MARK markers "
                                "(instructions before the first marker count as revin); cycles are modelled: "
                                "instructions x that tick's CPI; instructions_mean is the mean over all ticks; "
                                "mac_floor_cycles = macs x 2.39; frame encoding is not emulated (modelled per "
                                "byte, outside the kernel); GCC schedules nothing across a marker, so this build may "
                                "run a few more instructions per tick than an unmarked one (+32 of 111549 on the "
                                "default image)")
        plot_steps(run.steps, out_dir / "steps.png", title=f"{res.profile.name}: cycles per tick by step")
        atomic_write_text(out_dir / "steps.md", steps_markdown(run.steps, res.profile.name))
    atomic_write_json(out_dir / "timing.json", timing)
    plot_timeline(res, force_N[:, 0], out_dir / "timeline.png")
    device_time_us = res.release * 1_000_000 // res.profile.clock_hz
    arrays = dict(features_q=res.outputs, feat_scale=np.float64(act_scale(image, "feat")),
                  wire_frac_bits=np.int64(kernel.frac_bits), device_time_us=device_time_us, action=res.action,
                  adc_codes=adc_codes, input_q12=input_q12, busy_cycles=res.busy_cycles)
    atomic_write_with(out_dir / "states.npz", lambda fh: np.savez_compressed(fh, **arrays))
    atomic_write_bytes(out_dir / "states.tacwire", bytes(res.link.wire))
    return timing
