"""The ``data summary --plot`` figure: each recording's force trace with the phase boundaries Stage 1 detects."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tacbase.atomic_output import atomic_write_with
from tactile_data.phase_segmentation import boundaries, segment_phases
from tactile_data.recordings import Recording

MAX_PLOTTED = 24   # panels in one figure; more recordings are listed in the table, not drawn


def plot_recordings(recs: list[Recording], path: Path) -> int:
    """Draw up to MAX_PLOTTED recordings (force [N] vs time [s], every channel, detected boundaries as vertical
    lines) into the PNG `path`; returns how many were drawn."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = recs[:MAX_PLOTTED]
    fig, axs = plt.subplots(len(shown), 1, figsize=(10, 1.6 * len(shown) + 0.6), squeeze=False, sharex=False)
    for ax, rec in zip(axs[:, 0], shown):
        t = rec.t_s - rec.t_s[0]
        ax.plot(t, rec.force_N, lw=0.7)
        for b in boundaries(segment_phases(rec.force_N)):
            ax.axvline(t[b], color="C3", lw=0.5, alpha=0.6)
        masked = ~rec.valid
        if masked.any():
            ax.plot(t[masked], np.zeros(int(masked.sum())), "x", color="k", ms=3, label="masked")
        ax.set_ylabel("N", fontsize=8)
        ax.set_title(Path(rec.source).name, fontsize=8, loc="left")
        ax.tick_params(labelsize=7)
    axs[-1, 0].set_xlabel("time [s]")
    fig.suptitle("force traces; red: phase boundaries of the automatic segmentation", fontsize=9)
    fig.tight_layout()
    atomic_write_with(path, lambda fh: fig.savefig(fh, format="png", dpi=90))
    plt.close(fig)
    return len(shown)
