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
    whole period); link_bytes_per_s is wire bytes over device time; the RAM/flash sizes are bytes, and
    flash_weight_bytes counts the image's weight bytes the tick reads from flash (those charged flash wait
    states): 0 when the build placed the weights in SRAM (see weight_placement_fields for where they are).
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



def weight_placement_fields(kernel, profile) -> dict:
    """timing.json's placement keys for a kernel with a `placement` (weight_placement.Placement): weights_in
    ("sram" | "flash"), sram_weight_bytes (tables copied to SRAM at reset), weight_placement (the rule's inputs,
    limit and reason; estimate True when sized without a build) and boot_copy (the reset routine of an emulated
    build: instructions and modelled cycles / us, a one-off not charged per tick; null without the emulator)."""
    p = getattr(kernel, "placement", None)
    if p is None:
        return {}
    boot = getattr(kernel, "boot_cycles", None)
    return {"weights_in": p.weights_in, "sram_weight_bytes": p.sram_weight_bytes,
            "weight_placement": p.as_dict(),
            "boot_copy": None if boot is None else {
                "bytes": p.sram_weight_bytes, "instructions": int(kernel.boot_instructions),
                "cycles": float(boot), "us": float(boot / profile.clock_hz * 1e6),
                "note": "fw_reset (weight tables to SRAM, .data, .bss) on the emulator, cycles from the profile's "
                        "table with the flash wait states of reading each table byte once"}}
