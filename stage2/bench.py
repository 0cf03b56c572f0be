"""``python -m vla_adapter stage2-bench --task button|fries``: Stage 2 re-measured on the simulated tasks.

Protocol (paper Sec. IV-C): demonstrations from a scripted expert; the TacMamba encoder is frozen
(a trained checkpoint via ``--checkpoint``, otherwise a seeded random initialisation, reported as
such); the stand-in VLA and its soft-prompt projector are trained by behaviour cloning for each
variant and evaluated closed loop at several training steps on 50 episodes = 10 initial positions x
5 trials, reporting global task success and atomic action success:

* ``vision_only``: z_tac masked out (the pi0.5 baseline's information), standard uniform sampling;
* ``tactile_uniform``: z_tac from the encoder state, standard uniform sampling p(t) = 1/T;
* ``tactile_phase_uniform``: z_tac, Phase-Uniform Sampling p(t in P_k) = 1/(K |P_k|) (Eq. 2) over
  the phases found by the Stage-1 automatic segmentation (``tactile_data.phase_segmentation``).

Outputs: ``reports/stage2.json`` (results of both tasks are merged: running one task replaces only
its rows), ``reports/stage2_success.png`` and ``reports/stage2.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from stage2.phase_sampling import StepSampler

VARIANTS = ("vision_only", "tactile_uniform", "tactile_phase_uniform")
TASKS = ("button", "fries")


@dataclass(frozen=True)
class BenchConfig:
    """n_demos: expert episodes for training. train_steps: checkpoints evaluated (ascending).
    batch_size, lr: behaviour cloning. width: stand-in VLA / z_tac width (the real pi0 uses 2048).
    n_positions x n_trials: evaluation episodes (paper: 10 x 5 = 50). seed: everything is seeded."""

    task: str = "button"
    n_demos: int = 200
    train_steps: tuple[int, ...] = (250, 500, 1000, 2000, 4000)
    batch_size: int = 64
    lr: float = 1e-3
    width: int = 64
    n_positions: int = 10
    n_trials: int = 5
    seed: int = 0
    checkpoint: str | None = None
    max_steps: int | None = None  # task time limit override [policy steps] (None: the task's default)

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise ValueError(f"task must be one of {TASKS}, got {self.task!r}")
        if self.n_demos < 10:
            raise ValueError(f"n_demos must be >= 10, got {self.n_demos}")
        steps = tuple(self.train_steps)
        if not steps or any(s <= 0 for s in steps) or list(steps) != sorted(set(steps)):
            raise ValueError(f"train_steps must be positive and strictly ascending, got {steps}")
        if self.batch_size < 1 or not self.lr > 0:
            raise ValueError(f"batch_size must be >= 1 and lr > 0, got {self.batch_size}, {self.lr}")
        if self.n_positions < 1 or self.n_trials < 1:
            raise ValueError(f"n_positions and n_trials must be >= 1, got {self.n_positions}, {self.n_trials}")


def make_task(name: str, max_steps: int | None = None):
    if name == "button":
        from stage2.button_task import ButtonTask, ButtonTaskConfig

        return ButtonTask(ButtonTaskConfig() if max_steps is None else ButtonTaskConfig(max_steps=max_steps))
    from stage2.fries_task import FriesTask, FriesTaskConfig

    return FriesTask(FriesTaskConfig() if max_steps is None else FriesTaskConfig(max_steps=max_steps))


def load_encoder(checkpoint: str | None, seed: int):
    if checkpoint:
        from tacmamba.checkpoint import load_checkpoint

        enc, _ = load_checkpoint(checkpoint)
        desc = f"checkpoint {checkpoint}"
    else:
        from tacmamba import EncoderConfig, TacMambaEncoder

        torch.manual_seed(seed)
        enc = TacMambaEncoder(EncoderConfig())
        desc = "random initialisation (seeded, no --checkpoint): frozen untrained TacMamba"
    enc.eval()
    for p in enc.parameters():
        p.requires_grad_(False)
    return enc, desc


# ----------------------------------------------------------------------------- demonstrations

@dataclass
class Demos:
    vis: np.ndarray        # (N, V) float32, one row per policy step over all demos
    prop: np.ndarray       # (N, P)
    h: np.ndarray          # (N, D) encoder feature at the last tick before the decision
    h_valid: np.ndarray    # (N,) bool (False at step 0: no force seen yet)
    action: np.ndarray     # (N,) int64
    segments: list[np.ndarray]  # per demo: phase-segment id of each step (Stage-1 segmentation)
    n_phases: list[int]


def record_demos(task, encoder, n: int, seed: int) -> Demos:
    from tactile_data.phase_segmentation import segment_index, segment_phases

    ticks = task.cfg.ticks_per_step
    init = np.arange(n) + 1_000_000 * (seed + 1)
    vis, prop = task.reset(init, init + 500_000)
    V, P, A, F = [vis], [prop], [], []
    alive = []
    # record to the time limit (arm at rest after ``done``) so a demo does not depend on its batch
    while task.t < task.cfg.max_steps:
        a = task.expert_action()
        alive.append(~task.done.copy())
        A.append(a)
        f, vis, prop = task.step(a)
        F.append(f)
        V.append(vis)
        P.append(prop)
    alive = np.stack(alive, 1)                      # (n, S)
    steps = alive.sum(1)
    V, P, A = np.stack(V[:-1], 1), np.stack(P[:-1], 1), np.stack(A, 1)
    force = np.concatenate(F, 1)                    # (n, S*ticks)
    feats = []
    with torch.no_grad():
        for i in range(0, n, 50):
            feats.append(encoder(torch.from_numpy(force[i:i + 50, :, None])).numpy())
    feats = np.concatenate(feats)                   # (n, S*ticks, D)
    rows_v, rows_p, rows_h, rows_ok, rows_a, segs, kph = [], [], [], [], [], [], []
    D = feats.shape[-1]
    for b in range(n):
        T = int(steps[b])
        dec_tick = np.arange(T) * ticks - 1         # last tick seen before decision s
        h = np.zeros((T, D), np.float32)
        h[1:] = feats[b, dec_tick[1:]]
        ok = np.arange(T) > 0
        # Segment the whole recording (the arm rests after ``done`` until the time limit): the Stage-1
        # segmentation estimates the noise floor from a mostly idle stream, which a contact-heavy
        # fries episode cut at ``done`` is not (it then finds no phase at all).
        phase = segment_phases(force[b])
        seg_tick = segment_index(phase)
        seg = seg_tick[np.maximum(dec_tick, 0)]
        rows_v.append(V[b, :T])
        rows_p.append(P[b, :T])
        rows_h.append(h)
        rows_ok.append(ok)
        rows_a.append(A[b, :T])
        segs.append(seg)
        kph.append(int(np.unique(seg).size))
    return Demos(np.concatenate(rows_v), np.concatenate(rows_p), np.concatenate(rows_h), np.concatenate(rows_ok),
                 np.concatenate(rows_a).astype(np.int64), segs, kph)


# ----------------------------------------------------------------------------- train / evaluate

def evaluate(task, encoder, policy, n_positions: int, n_trials: int, seed: int) -> tuple[float, float, dict]:
    """Closed-loop rollouts: the encoder steps once per force tick (O(1) per tick, as on the device)."""
    init = np.repeat(np.arange(n_positions), n_trials) + 10_000 * (seed + 7)
    trial = np.arange(n_positions * n_trials) + 20_000 * (seed + 7)
    vis, prop = task.reset(init, trial)
    B = init.size
    state = encoder.init_state(B)
    h = torch.zeros(B, encoder.feature_dim)
    valid = torch.zeros(B, dtype=torch.bool)
    policy.eval()
    with torch.no_grad():
        while not task.done.all():
            logits = policy(torch.from_numpy(vis), torch.from_numpy(prop), h, valid)
            a = logits.argmax(1).numpy()
            force, vis, prop = task.step(a)
            ft = torch.from_numpy(force)
            for k in range(ft.shape[1]):
                h, state = encoder.step(ft[:, k:k + 1], state)
            valid = torch.ones(B, dtype=torch.bool)
    glob, atomic = task.metrics()
    return float(glob.mean()), float(atomic.mean()), task.outcomes()


def expert_ceiling(task, n_positions: int, n_trials: int, seed: int) -> dict:
    """The scripted expert (true state) on the evaluation episodes: the best the metrics allow
    (fries: grasp misses and slips are physics, so atomic success stays below 1 even for it)."""
    init = np.repeat(np.arange(n_positions), n_trials) + 10_000 * (seed + 7)
    trial = np.arange(n_positions * n_trials) + 20_000 * (seed + 7)
    task.reset(init, trial)
    while not task.done.all():
        task.step(task.expert_action())
    glob, atomic = task.metrics()
    return {"global_success": float(glob.mean()), "atomic_success": float(atomic.mean())}


def train_and_eval(variant: str, demos: Demos, task, encoder, cfg: BenchConfig, progress) -> list[dict]:
    from stage2.policy import StandInVLA

    torch.manual_seed(cfg.seed + 101)
    policy = StandInVLA(task.visual_dim, task.proprio_dim, encoder.feature_dim, task.n_actions, width=cfg.width,
                        use_tactile=variant != "vision_only")
    scheme = "phase_uniform" if variant == "tactile_phase_uniform" else "uniform"
    sampler = StepSampler(demos.segments, scheme, seed=cfg.seed + 202)
    opt = torch.optim.AdamW(policy.parameters(), lr=cfg.lr, weight_decay=1e-4)
    data = [torch.from_numpy(x) for x in (demos.vis, demos.prop, demos.h, demos.h_valid, demos.action)]
    out, losses = [], []
    step = 0
    for target in cfg.train_steps:
        policy.train()
        while step < target:
            idx = torch.from_numpy(sampler.sample(cfg.batch_size))
            v, p, h, ok, a = (d[idx] for d in data)
            loss = torch.nn.functional.cross_entropy(policy(v, p, h, ok), a)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(loss.item())
            step += 1
            progress.update(1)
        g, at, outcomes = evaluate(task, encoder, policy, cfg.n_positions, cfg.n_trials, cfg.seed)
        out.append({"task": task.name, "variant": variant, "train_steps": int(target), "global_success": g,
                    "atomic_success": at, "train_loss_last100": float(np.mean(losses[-100:])),
                    "outcomes": outcomes})
        progress.set_postfix_str(f"{variant}@{target}: global {g:.2f} atomic {at:.2f}")
    return out


# ----------------------------------------------------------------------------- report

def _atomic_write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def merge_report(path: Path, task: str, rows: list[dict], meta: dict, episodes: int) -> dict:
    report = {"episodes": episodes, "results": [], "runs": {}}
    if path.is_file():
        try:
            old = json.loads(path.read_text())
            if old.get("episodes") == episodes:
                report["results"] = [r for r in old.get("results", []) if r.get("task") != task]
                report["runs"] = {k: v for k, v in old.get("runs", {}).items() if k != task}
        except json.JSONDecodeError:
            pass  # a corrupt old report is replaced, not merged
    report["results"] += rows
    report["results"].sort(key=lambda r: (TASKS.index(r["task"]), VARIANTS.index(r["variant"]), r["train_steps"]))
    report["runs"][task] = meta
    _atomic_write(path, json.dumps(report, indent=2) + "\n")
    return report


def plot_report(report: dict, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    tasks = [t for t in TASKS if any(r["task"] == t for r in report["results"])]
    fig, axes = plt.subplots(len(tasks), 2, figsize=(10, 3.6 * len(tasks)), squeeze=False)
    colors = {"vision_only": "tab:blue", "tactile_uniform": "tab:orange", "tactile_phase_uniform": "tab:red"}
    for i, t in enumerate(tasks):
        for j, key in enumerate(("global_success", "atomic_success")):
            ax = axes[i, j]
            for v in VARIANTS:
                rows = [r for r in report["results"] if r["task"] == t and r["variant"] == v]
                if rows:
                    ax.plot([r["train_steps"] for r in rows], [100 * r[key] for r in rows], "o-", color=colors[v],
                            label=v.replace("_", " "))
            ax.set_xscale("log")
            steps = sorted({r["train_steps"] for r in report["results"] if r["task"] == t})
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
    png.parent.mkdir(parents=True, exist_ok=True)
    tmp = png.with_name(f".{png.stem}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, png)


def markdown_table(report: dict) -> str:
    lines = ["# Stage 2 on simulated tasks", "",
             f"Closed-loop evaluation over {report['episodes']} episodes per point (10 initial positions x 5 trials).",
             "", "| task | variant | train steps | global success | atomic success |", "|---|---|---|---|---|"]
    for r in report["results"]:
        lines.append(f"| {r['task']} | {r['variant']} | {r['train_steps']} | {100 * r['global_success']:.0f} % | "
                     f"{100 * r['atomic_success']:.0f} % |")
    lines.append("")
    for t, meta in report.get("runs", {}).items():
        ceiling = meta.get("expert_on_eval_episodes")
        if ceiling:
            lines.append(f"- {t}: scripted expert on the same episodes: global "
                         f"{100 * ceiling['global_success']:.0f} %, atomic {100 * ceiling['atomic_success']:.0f} %")
        lines.append(f"- {t}: encoder = {meta.get('encoder')}; {meta.get('n_demos')} demos, "
                     f"{meta.get('demo_steps')} steps, mean phases per demo {meta.get('mean_phases_per_demo'):.1f}; "
                     f"wall {meta.get('wall_s'):.0f} s; command `{meta.get('command')}`")
    return "\n".join(lines) + "\n"


def run_bench(cfg: BenchConfig, out_dir: Path = Path("reports")) -> dict:
    t0 = time.perf_counter()
    torch.set_num_threads(1)
    task = make_task(cfg.task, cfg.max_steps)
    encoder, enc_desc = load_encoder(cfg.checkpoint, cfg.seed)
    demos = record_demos(task, encoder, cfg.n_demos, cfg.seed)
    rows = []
    with tqdm(total=len(VARIANTS) * cfg.train_steps[-1], desc=f"stage2 {cfg.task}", unit="step",
              mininterval=2.0) as progress:
        for v in VARIANTS:
            rows += train_and_eval(v, demos, task, encoder, cfg, progress)
    episodes = cfg.n_positions * cfg.n_trials
    steps_arg = ",".join(str(s) for s in cfg.train_steps)
    meta = {
        "encoder": enc_desc,
        "feature_dim": encoder.feature_dim,
        "n_demos": cfg.n_demos,
        "demo_steps": int(demos.action.size),
        "mean_phases_per_demo": float(np.mean(demos.n_phases)),
        "expert_on_eval_episodes": expert_ceiling(task, cfg.n_positions, cfg.n_trials, cfg.seed),
        "config": asdict(cfg),
        "wall_s": time.perf_counter() - t0,
        "command": f"python -m vla_adapter stage2-bench --task {cfg.task} --steps {steps_arg} --demos {cfg.n_demos}"
                   + (f" --checkpoint {cfg.checkpoint}" if cfg.checkpoint else ""),
    }
    report = merge_report(out_dir / "stage2.json", cfg.task, rows, meta, episodes)
    plot_report(report, out_dir / "stage2_success.png")
    _atomic_write(out_dir / "stage2.md", markdown_table(report))
    return report


# ----------------------------------------------------------------------------- CLI

def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("stage2-bench", help="Stage 2 on simulated button / fries tasks")
    p.add_argument("--task", choices=TASKS, required=True)
    p.add_argument("--steps", default="250,500,1000,2000,4000", help="comma-separated training steps to evaluate")
    p.add_argument("--demos", type=int, default=200, help="expert demonstrations (default 200)")
    p.add_argument("--checkpoint", default=None, help="trained TacMamba checkpoint (default: random init)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="reports", help="directory for stage2.json / stage2_success.png / stage2.md")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    try:
        steps = tuple(int(s) for s in str(args.steps).split(",") if s.strip())
    except ValueError as err:
        raise ValueError(f"--steps must be comma-separated integers, got {args.steps!r}") from err
    cfg = BenchConfig(task=args.task, n_demos=args.demos, train_steps=steps, seed=args.seed,
                      checkpoint=args.checkpoint)
    report = run_bench(cfg, Path(args.out))
    for r in report["results"]:
        if r["task"] == cfg.task:
            print(f"{r['task']:6s} {r['variant']:22s} steps {r['train_steps']:6d}  "
                  f"global {100 * r['global_success']:5.1f} %  atomic {100 * r['atomic_success']:5.1f} %")
    print(f"wrote {Path(args.out) / 'stage2.json'}, stage2_success.png, stage2.md")
    return 0
