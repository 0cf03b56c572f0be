"""timing.json of a firmware run: the contract keys (see `timing_dict`) plus extra fields."""

from __future__ import annotations

import numpy as np

from .firmware_loop import LoopResult


def timing_dict(res: LoopResult, ram_state_bytes: int, flash_weight_bytes: int,
                emulator: dict | None, extra: dict | None = None) -> dict:
    """Contract: profile{name, clock_hz, cpi, source}, ticks, tick_period_us, cycles_per_tick{max,p99,mean},
    us_per_tick{max,p99,mean}, budget_utilization_max, overruns, ram_state_bytes, flash_weight_bytes,
    link_bytes_per_s, instruction_source, emulator{name, instructions_per_tick_max, bit_exact_vs_reference}|null.
    cycles_per_tick covers the samples that ran (ISR + ADC + kernel + frame), in cycles of the profile clock;
    us_per_tick the same in microseconds; budget_utilization_max is the worst tick over the 10 ms period (1.0 = the
    whole period); link_bytes_per_s is wire bytes over device time; the RAM/flash sizes are bytes.
    An emulated run adds (run_outputs) `steps`: [{"name", "instructions", "cycles", "macs", ...}] per numbered tick
    step of the worst tick (step_breakdown.steps_list); every run adds `kernel`, the kernel form that ran."""
    p = res.profile
    ran = res.busy_cycles[res.start >= 0]
    if ran.size == 0:
        ran = np.zeros(1, np.int64)
    clock = float(p.clock_hz)
    mean_cpi = float(np.nanmean(res.cpi)) if np.isfinite(res.cpi).any() else None
    duration_s = res.ticks * res.period_cycles / clock
    out = {
        "profile": {"name": p.name, "clock_hz": int(p.clock_hz),
                    "cpi": mean_cpi, "source": p.source},
        "ticks": res.ticks,
        "tick_period_us": int(round(res.period_cycles / clock * 1e6)),
        "cycles_per_tick": {"max": int(ran.max()), "p99": int(np.percentile(ran, 99, method="higher")),
                            "mean": float(ran.mean())},
        "us_per_tick": {"max": float(ran.max() / clock * 1e6),
                        "p99": float(np.percentile(ran, 99, method="higher") / clock * 1e6),
                        "mean": float(ran.mean() / clock * 1e6)},
        "budget_utilization_max": float(ran.max() / res.period_cycles),
        "overruns": res.overruns,
        "ram_state_bytes": int(ram_state_bytes),
        "flash_weight_bytes": int(flash_weight_bytes),
        "link_bytes_per_s": float(res.link.bytes_sent / duration_s),
        "instruction_source": res.instruction_source,
        "emulator": emulator,
    }
    kern = res.kernel_cycles[res.start >= 0]
    out["kernel_cycles_per_tick"] = {"max": int(kern.max()) if kern.size else 0,
                                     "mean": float(kern.mean()) if kern.size else 0.0}
    out["overrun_policy_counts"] = {"skipped_ticks": res.skipped_ticks, "held_frames": res.held_frames,
                                    "dropped_samples": res.dropped_samples,
                                    "late_ticks": int(np.count_nonzero(res.action == 1))}
    out["link"] = {"frames_sent": res.link.frames_sent, "frames_dropped": res.link.frames_dropped,
                   "bytes_sent": res.link.bytes_sent, "capacity_bytes_per_s": res.link.cfg.bytes_per_s_capacity,
                   "kind": res.link.cfg.kind, "baud": res.link.cfg.baud,
                   "every_n_ticks": res.link.cfg.every_n_ticks}
    if mean_cpi is None:
        out["profile"]["cpi"] = None
    out.update(extra or {})
    return out

