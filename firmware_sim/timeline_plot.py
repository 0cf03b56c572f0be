"""timeline.png: CPU time per tick against the 10 ms budget, with the kernel share and any overruns."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from tacbase.atomic_output import atomic_write_with  # noqa: E402

from .firmware_loop import LoopResult  # noqa: E402


def plot_timeline(res: LoopResult, force_N: np.ndarray, path: Path, title: str = "") -> None:
    """Write timeline.png to `path`: CPU time per tick [us] against the 10 ms deadline (log axis), the kernel's
    share, late and skipped ticks, and `force_N` (T,) newtons below, all over device time [s]."""
    clock = res.profile.clock_hz
    budget_us = res.period_cycles / clock * 1e6
    ran = res.start >= 0
    t_s = res.release / clock
    busy_us = np.where(ran, res.busy_cycles / clock * 1e6, np.nan)
    kern_us = np.where(ran, res.kernel_cycles / clock * 1e6, np.nan)

    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True,
                             gridspec_kw={"height_ratios": [2, 2, 1.2]})
    ax = axes[0]
    # Lines through the ticks that ran only: skipped samples are NaN and would break the lines.
    ax.plot(t_s[ran], busy_us[ran], lw=0.8, color="tab:blue", label="CPU busy per tick (ISR+ADC+step+frame)")
    ax.axhline(budget_us, color="tab:red", lw=1.5, label=f"deadline {budget_us / 1000:.0f} ms")
    ax.axhline(0.1 * budget_us, color="tab:orange", ls="--", lw=1, label="10 % of budget (target)")
    late = res.action == 1
    lost = res.action >= 2
    if late.any():
        ax.plot(t_s[late], busy_us[late], ".", color="tab:red", ms=3, label=f"late step ({int(late.sum())})")
    if lost.any():
        ax.plot(t_s[lost], np.full(lost.sum(), budget_us), "x", color="black", ms=3,
                label=f"sample skipped/dropped ({int(lost.sum())})")
    ax.set_yscale("log")
    ax.set_ylabel("time per tick [us] (log)")
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    ax.set_title(title or f"{res.profile.name}: {res.ticks} ticks, max utilisation "
                 f"{np.nanmax(busy_us) / budget_us * 100:.1f} %")

    ax = axes[1]
    other = busy_us - kern_us
    ax.plot(t_s[ran], kern_us[ran], lw=0.8, color="tab:green",
            label=f"encoder step (kernel): max {np.nanmax(kern_us):.1f} us")
    ax.plot(t_s[ran], other[ran], lw=0.8, color="tab:purple",
            label=f"ISR + ADC + frame: max {np.nanmax(other):.1f} us")
    ax.set_ylabel("time per tick [us]")
    lo = np.nanmin(np.minimum(kern_us, busy_us - kern_us))
    hi = np.nanmax(kern_us)
    ax.set_ylim(0, max(hi * 1.15, lo + 1))
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(True, alpha=0.3)

    ax = axes[2]
    ax.plot(t_s, force_N, lw=0.7, color="tab:gray")
    ax.set_ylabel("force [N]")
    ax.set_xlabel("device time [s]")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()

    try:
        atomic_write_with(path, lambda fh: fig.savefig(fh, format="png", dpi=110))
    finally:
        plt.close(fig)
