"""Boundary F1 (+-50 ms) of the automatic phase segmentation vs the generator's true phases, over noise.

Writes reports/phase_segmentation_f1.json and reports/phase_segmentation_f1.png.
Usage: .venv/bin/python benchmarks/phase_segmentation_f1.py [--episodes N] [--out reports]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tacbase.atomic_output import atomic_write_json, atomic_write_with  # noqa: E402
from tacbase.cli_runner import add_quiet  # noqa: E402
from tacbase.progress import progress  # noqa: E402
from tactile_data import TASKS, GeneratorConfig, SensorConfig, generate_episode  # noqa: E402
from tactile_data.phase_segmentation import (  # noqa: E402
    SegmentationConfig,
    boundaries,
    boundary_f1,
    segment_phases,
)

NOISE_SCALES = (0.0, 0.5, 1.0, 2.0, 3.0, 4.0, 6.0, 8.0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=30, help="episodes per task and noise level")
    ap.add_argument("--out", default="reports")
    ap.add_argument("--seed", type=int, default=0)
    add_quiet(ap)
    args = ap.parse_args(argv)
    seg = SegmentationConfig()
    tol = int(round(0.05 * seg.sample_rate_hz))
    base = SensorConfig()
    results = {"tolerance_ms": 50, "tolerance_ticks": tol, "episodes_per_point": args.episodes,
               "default_noise": {"white_noise_N": base.white_noise_N, "pink_noise_N": base.pink_noise_N,
                                 "drift_N_per_sqrt_s": base.drift_N_per_sqrt_s},
               "noise_scales": list(NOISE_SCALES), "tasks": {}}
    bar = progress(total=len(TASKS) * len(NOISE_SCALES), desc="segmentation F1", quiet=args.quiet)
    for task in TASKS:
        rows = []
        for scale in NOISE_SCALES:
            rng = np.random.default_rng(args.seed)
            cfg = GeneratorConfig(task=task, sensor=base.with_noise_scale(scale))
            prf = []
            for _ in range(args.episodes):
                ep = generate_episode(cfg, rng)
                prf.append(boundary_f1(ep.boundaries, boundaries(segment_phases(ep.force_N, seg)), tol))
            p, r, f = np.mean(prf, axis=0)
            rows.append({"noise_scale": scale, "white_noise_N": base.white_noise_N * scale,
                         "precision": float(p), "recall": float(r), "f1": float(f),
                         "f1_std": float(np.std([x[2] for x in prf]))})
            bar.update()
        results["tasks"][task] = rows
    bar.close()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "phase_segmentation_f1.json", results)

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for task, rows in results["tasks"].items():
        ax.errorbar([r["white_noise_N"] * 1000 for r in rows], [r["f1"] for r in rows],
                    yerr=[r["f1_std"] for r in rows], marker="o", capsize=3, label=task)
    ax.axhline(0.9, color="gray", ls="--", lw=1, label="target 0.9")
    ax.axvline(base.white_noise_N * 1000, color="k", ls=":", lw=1, label="default noise")
    ax.set_xlabel("white noise std [mN] (pink and drift scaled alike)")
    ax.set_ylabel("boundary F1 (+-50 ms)")
    ax.set_title("Automatic phase segmentation vs generator phases")
    ax.set_ylim(0, 1.02)
    ax.legend(fontsize=8)
    fig.tight_layout()
    atomic_write_with(out / "phase_segmentation_f1.png", lambda fh: fig.savefig(fh, format="png", dpi=110))
    for task, rows in results["tasks"].items():
        print(task, " ".join(f"x{r['noise_scale']:g}:{r['f1']:.3f}" for r in rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
