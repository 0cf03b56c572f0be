"""Per-tick latency and peak memory of the TacMamba step vs the baselines and mambapy, at growing history.

    python benchmarks/step_latency.py [--histories 100 1000 5000 20000] [--out reports]

Writes reports/encoder_latency.json (contract: config, threads, results[model, history, median_us, p99_us,
peak_mem_mb]) and reports/encoder_latency.png. Every (model, history) cell runs in a fresh worker process
with one thread, so peak_mem_mb is that cell's own peak RSS growth (resource.ru_maxrss) over the worker's
baseline after imports: weights, the history the model must keep, and the step's temporaries.

Each timed call steps from the *same* state at exactly `history` ticks (the new state is discarded), so
history-buffer models (Bi-LSTM, Transformer) are measured at that length and not at a drifting one.
The history is loaded with the models' parallel forms where they have one (TacMamba: in 256-tick chunks,
carrying the state, so the load does not dominate the memory peak).

Also measured in the same run: one training step (forward + backward + Adam) at L = 5000, batch 8, the
size the encoder must train at, with its wall time and peak memory (key "training").
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CONTRACT_MODELS = ["tacmamba", "mambapy", "lstm", "bilstm", "transformer", "transformer_kv", "cnn1d"]
VARIANTS = ["tacmamba_reference", "tacmamba_compiled"]


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _worker(model_name: str, history: int, budget_s: float, seed: int) -> dict:
    import torch

    torch.set_num_threads(1)
    torch.manual_seed(seed)
    from tacmamba import EncoderConfig, TacMambaEncoder
    from tacmamba.baselines import build_baseline
    from tacmamba.packed_step import PackedStep

    base_mb = _rss_mb()
    cfg = EncoderConfig()
    x_hist = (0.3 + 0.05 * torch.randn(1, history, 1))
    x_t = torch.full((1, 1), 0.4)
    extra = {}
    with torch.no_grad():
        if model_name.startswith("tacmamba") or model_name == "mambapy":
            enc = TacMambaEncoder(cfg).eval()
            # Fold the history in with the parallel scan, 256 ticks at a time so that loading it does not
            # set the memory peak: a deployed encoder only ever holds the constant-size state.
            state = None
            for chunk in x_hist.split(256, dim=1):
                _, state = enc(chunk, state=state, return_state=True)
            if model_name == "tacmamba":
                step = PackedStep(enc)
            elif model_name == "tacmamba_reference":
                step = enc.step
            elif model_name == "tacmamba_compiled":
                packed = PackedStep(enc)
                t0 = time.perf_counter()
                compiled = torch.compile(packed.step, dynamic=False)
                compiled(x_t, state)
                extra["compile_s"] = time.perf_counter() - t0

                def step(x, s):
                    return compiled(x, s)
            else:
                from mambapy.mamba import Mamba, MambaConfig

                peer = Mamba(MambaConfig(d_model=cfg.d_model, n_layers=cfg.n_layers, d_state=cfg.d_state,
                                         expand_factor=cfg.expand, d_conv=cfg.d_conv)).eval()
                # Same weights: mambapy's layer keys equal ours (layers.{i}.mixer.*, layers.{i}.norm.weight).
                peer.load_state_dict({k: v for k, v in enc.state_dict().items() if k.startswith("layers.")})
                caches = [(s, c) for c, s in zip(state.conv, state.ssm)]

                # Same front end and final norm as ours; only the Mamba layers are mambapy's.
                def step(x, s):
                    revin_state, layer_caches = s
                    xn, revin_state = enc.revin.step(x, revin_state)
                    h, layer_caches = peer.step(enc.embed(xn.reshape(-1, 1)), list(layer_caches))
                    return enc.norm_f(h), (revin_state, layer_caches)

                state = (state.revin, caches)
        else:
            model = build_baseline(model_name).eval()
            state = model.init_state(1)
            if model_name in ("bilstm", "transformer"):
                state = (state[0], model.front(x_hist))                # the window the model re-reads
            elif model_name == "transformer_kv":
                # Load the cache by stepping through the history (there is no parallel cache fill here).
                for t in range(history):
                    _, state = model.step(x_hist[:, t], state)
            else:
                for t in range(history):                                  # LSTM/CNN state after the history
                    _, state = model.step(x_hist[:, t], state)
            step = model.step

        times = []
        deadline = time.perf_counter() + budget_s
        for i in range(2000):
            t0 = time.perf_counter()
            step(x_t, state)
            times.append(time.perf_counter() - t0)
            if i >= 4 and time.perf_counter() > deadline:
                break
    times_us = sorted(t * 1e6 for t in times[min(10, len(times) // 4):])
    p99 = times_us[min(len(times_us) - 1, int(round(0.99 * (len(times_us) - 1))))]
    return {"model": model_name, "history": history, "median_us": statistics.median(times_us), "p99_us": p99,
            "peak_mem_mb": max(0.0, _rss_mb() - base_mb), "repeats": len(times_us), **extra}


def _training(seed: int) -> dict:
    import torch

    torch.set_num_threads(int(os.environ.get("TACMAMBA_TRAIN_THREADS", "2")))
    torch.manual_seed(seed)
    from tacmamba import EncoderConfig, TacMambaEncoder

    base_mb = _rss_mb()
    enc = TacMambaEncoder(EncoderConfig())
    head = torch.nn.Linear(enc.feature_dim, 1)
    opt = torch.optim.Adam(list(enc.parameters()) + list(head.parameters()), lr=1e-3)
    x = 0.3 + 0.05 * torch.randn(8, 5000, 1)
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        loss = head(enc(x)).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        times.append(time.perf_counter() - t0)
    return {"batch": 8, "length": 5000, "threads": torch.get_num_threads(), "step_s_median": statistics.median(times),
            "samples_per_s": 8 / statistics.median(times), "ticks_per_s": 8 * 5000 / statistics.median(times),
            "peak_mem_mb": _rss_mb() - base_mb}


def _run_worker(args_list: list[str]) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, __file__, *args_list], capture_output=True, text=True, env=env)
    if out.returncode != 0:
        raise RuntimeError(f"worker {args_list} failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def _plot(results: list[dict], variants: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.5))
    for name in CONTRACT_MODELS + VARIANTS:
        rows = sorted((r for r in results + variants if r["model"] == name), key=lambda r: r["history"])
        if not rows:
            continue
        hs = [r["history"] for r in rows]
        style = dict(lw=2.5) if name == "tacmamba" else dict(lw=1.2, ls="--" if name in VARIANTS else "-")
        ax1.errorbar(hs, [r["median_us"] for r in rows],
                     yerr=[[0] * len(rows), [r["p99_us"] - r["median_us"] for r in rows]],
                     marker="o", capsize=2, label=name, **style)
        ax2.plot(hs, [max(r["peak_mem_mb"], 0.05) for r in rows], marker="o", label=name, **style)
    ax1.axhline(10000, color="red", lw=0.8, ls=":")
    ax1.text(110, 11500, "10 ms tick", color="red", fontsize=8)
    for ax, ylabel in ((ax1, "per-tick latency [us] (median, bar to p99)"), (ax2, "peak memory growth [MB]")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("history length [ticks at 100 Hz]")
        ax.set_ylabel(ylabel)
        ax.grid(True, which="both", alpha=0.3)
    ax1.legend(fontsize=7, ncol=2)
    ax1.set_title("Step latency vs history (1 thread)")
    ax2.set_title("Peak memory vs history")
    fig.tight_layout()
    from tacbase.atomic_output import atomic_write_with
    atomic_write_with(path, lambda fh: fig.savefig(fh, format="png", dpi=120))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--histories", type=int, nargs="+", default=[100, 1000, 5000, 20000])
    p.add_argument("--models", nargs="+", default=CONTRACT_MODELS + VARIANTS)
    p.add_argument("--budget-s", type=float, default=4.0, help="timing budget per cell, seconds")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=str(ROOT / "reports"))
    p.add_argument("--worker", nargs=2, metavar=("MODEL", "HISTORY"), help=argparse.SUPPRESS)
    p.add_argument("--training-worker", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    args = p.parse_args()
    if args.worker:
        print(json.dumps(_worker(args.worker[0], int(args.worker[1]), args.budget_s, args.seed)))
        return 0
    if args.training_worker:
        print(json.dumps(_training(args.seed)))
        return 0

    from tacbase.progress import progress
    from tacmamba import EncoderConfig

    cells = [(m, h) for m in args.models for h in args.histories]
    results, variants = [], []
    for model, history in progress(cells, desc="latency cells", unit="cell", quiet=args.quiet):
        row = _run_worker(["--worker", model, str(history), "--budget-s", str(args.budget_s),
                           "--seed", str(args.seed)])
        (variants if model in VARIANTS else results).append(row)
    training = _run_worker(["--training-worker", "--seed", str(args.seed)])

    def med(model, history):
        for r in results + variants:
            if r["model"] == model and r["history"] == history:
                return r["median_us"]
        return None

    ratios = {}
    hs = sorted(args.histories)
    if med("tacmamba", hs[0]) and med("tacmamba", hs[-1]):
        ratios[f"tacmamba_L{hs[-1]}_over_L{hs[0]}"] = med("tacmamba", hs[-1]) / med("tacmamba", hs[0])
    for other in ("transformer", "bilstm", "mambapy", "lstm", "transformer_kv", "cnn1d", "tacmamba_compiled"):
        if 5000 in hs and med(other, 5000) and med("tacmamba", 5000):
            ratios[f"{other}_over_tacmamba_L5000"] = med(other, 5000) / med("tacmamba", 5000)
    targets = {
        "flat_in_history (L_max/L_min <= 1.2)": ratios.get(f"tacmamba_L{hs[-1]}_over_L{hs[0]}", 99) <= 1.2,
        "transformer/ours >= 25 at L=5000": ratios.get("transformer_over_tacmamba_L5000", 0) >= 25,
        "bilstm/ours >= 20 at L=5000": ratios.get("bilstm_over_tacmamba_L5000", 0) >= 20,
        "mambapy/ours >= 3": ratios.get("mambapy_over_tacmamba_L5000", 0) >= 3,
    }
    report = {
        "config": EncoderConfig().to_dict(),
        "threads": 1,
        "results": results,
        "variants": variants,
        "ratios": ratios,
        "targets_met": targets,
        "training": training,
        "notes": ("tacmamba = the packed eager step (tacmamba/packed_step.py); tacmamba_reference = "
                  "TacMambaEncoder.step; tacmamba_compiled = torch.compile of the packed step; mambapy = the "
                  "same weights in mambapy's Mamba layers with our RevIN/embedding/final norm around them. "
                  "peak_mem_mb = peak RSS growth of a fresh one-thread worker process over its post-import "
                  "baseline. Machine: 2 shared cores; latencies include scheduler noise."),
        "command": "python benchmarks/step_latency.py",
    }
    from tacbase.atomic_output import atomic_write_json
    out = Path(args.out)
    atomic_write_json(out / "encoder_latency.json", report)
    _plot(results, variants, out / "encoder_latency.png")
    print(json.dumps({"ratios": ratios, "targets_met": targets, "training": training}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
