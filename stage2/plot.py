"""``stage2_success.png``: global and atomic success [%] against training steps, one row of panels per task."""

from __future__ import annotations

from pathlib import Path

from sim_tasks import TASKS
from stage2.config import VARIANTS
from tacbase.atomic_output import atomic_write_with

COLORS = {"vision_only": "tab:blue", "tactile_uniform": "tab:orange", "tactile_phase_uniform": "tab:red"}


def plot_report(report: dict, png: Path) -> None:
    """Draw `report` (the ``stage2.json`` dict) and write it atomically to `png`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    tasks = [t for t in TASKS if any(r["task"] == t for r in report["results"])]
    fig, axes = plt.subplots(len(tasks), 2, figsize=(10, 3.6 * len(tasks)), squeeze=False)
    for i, t in enumerate(tasks):
        steps = sorted({r["train_steps"] for r in report["results"] if r["task"] == t})
        for j, key in enumerate(("global_success", "atomic_success")):
            ax = axes[i, j]
            for v in VARIANTS:
                rows = [r for r in report["results"] if r["task"] == t and r["variant"] == v]
                if rows:
                    ax.plot([r["train_steps"] for r in rows], [100 * r[key] for r in rows], "o-", color=COLORS[v],
                            label=v.replace("_", " "))
            ax.set_xscale("log")
            ax.set_xticks(steps)
            ax.set_xticklabels([str(s) for s in steps])
            ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
            ax.set_ylim(-3, 103)
            ax.set_xlabel("training steps")
            ax.set_ylabel(f"{key.replace('_', ' ')} [%]")
            ax.set_title(f"{t}: {key.replace('_', ' ')} ({report['episodes']} episodes)")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    try:
        atomic_write_with(png, lambda fh: fig.savefig(fh, format="png", dpi=110))
    finally:
        plt.close(fig)
