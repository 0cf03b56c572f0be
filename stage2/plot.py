"""``stage2_success.png``: global and atomic success [%] against training steps with 95 % intervals, one row of
panels per (task, policy rate); the scripted expert as a dashed line."""

from __future__ import annotations

from pathlib import Path

from sim_tasks import TASKS
from stage2.config import TRAINED_VARIANTS
from stage2.report import row_hz
from tacbase.atomic_output import atomic_write_with

COLORS = {"true_state": "tab:green", "vision_only": "tab:blue", "tactile_uniform": "tab:orange",
          "tactile_phase_uniform": "tab:red"}


def plot_report(report: dict, png: Path) -> None:
    """Draw `report` (the ``stage2.json`` dict) and write it atomically to `png`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    res = report["results"]
    panels = sorted({(r["task"], row_hz(r)) for r in res}, key=lambda k: (TASKS.index(k[0]), k[1]))
    fig, axes = plt.subplots(max(1, len(panels)), 2, figsize=(10, 3.6 * max(1, len(panels))), squeeze=False)
    for i, (t, hz) in enumerate(panels):
        mine = [r for r in res if r["task"] == t and row_hz(r) == hz]
        steps = sorted({r["train_steps"] for r in mine if r["train_steps"] > 0})
        for j, key in enumerate(("global_success", "atomic_success")):
            ax = axes[i, j]
            ci_key = "ci95_" + key.split("_")[0]
            for r in mine:
                if r["variant"] == "expert":
                    ax.axhline(100 * r[key], color="k", ls="--", lw=1, label="scripted expert")
            for v in TRAINED_VARIANTS:
                rows = [r for r in mine if r["variant"] == v]
                if not rows:
                    continue
                xs = [r["train_steps"] for r in rows]
                ax.plot(xs, [100 * r[key] for r in rows], "o-", color=COLORS[v], label=v.replace("_", " "))
                if all(ci_key in r for r in rows):
                    ax.fill_between(xs, [100 * r[ci_key][0] for r in rows], [100 * r[ci_key][1] for r in rows],
                                    color=COLORS[v], alpha=0.15, lw=0)
            ax.set_xscale("log")
            if steps:
                ax.set_xticks(steps)
                ax.set_xticklabels([str(s) for s in steps])
            ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
            ax.set_ylim(-3, 103)
            ax.set_xlabel("training steps")
            ax.set_ylabel(f"{key.replace('_', ' ')} [%]")
            ax.set_title(f"{t} @ {hz} Hz: {key.replace('_', ' ')} (mean, 95 % interval)", fontsize=9)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    try:
        atomic_write_with(png, lambda fh: fig.savefig(fh, format="png", dpi=110))
    finally:
        plt.close(fig)
