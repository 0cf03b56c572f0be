"""The loss-curve figure of a training run (``loss_curves.png``): Stage-1 and readout loss and train accuracy."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tacbase.atomic_output import atomic_write_with


def plot_curves(log: dict, path: Path, title: str) -> None:
    """Draw the per-step losses (cross entropy) and train accuracies of a training `log` into the PNG `path`."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axs = plt.subplots(1, 2, figsize=(10, 3.6))
    for ax, key_l, key_a, name in ((axs[0], "stage1_loss", "stage1_acc", "Stage 1: ternary discrimination (Eq. 3)"),
                                   (axs[1], "stage2_loss", "stage2_count_acc", "readout: count + phase")):
        loss = np.asarray(log.get(key_l, []))
        if loss.size:
            ax.plot(loss, lw=0.8, color="C0", label="loss")
            k = max(1, loss.size // 20)
            ax.plot(np.convolve(loss, np.ones(k) / k, mode="valid"), color="C0", lw=2)
            ax2 = ax.twinx()
            ax2.plot(log.get(key_a, []), color="C1", lw=0.8, alpha=0.7)
            ax2.set_ylabel("train accuracy", color="C1")
            ax2.set_ylim(0, 1)
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("step")
        ax.set_ylabel("cross entropy")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    atomic_write_with(path, lambda fh: fig.savefig(fh, format="png", dpi=100))
    plt.close(fig)
