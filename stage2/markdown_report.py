"""``stage2.md``: the report's rows as a table with intervals, and per run the expert ceiling, the encoder's
scores on the simulator's streams, the segmentations' boundary F1, the sample-efficiency ratio, the vision-only
trend and the targets met or missed."""

from __future__ import annotations

from sim_tasks import TASKS
from stage2.report import row_hz, run_key
from tacbase.markdown_table import markdown_table


def _pct(x) -> str:
    return "n/a" if x is None else f"{100 * x:.0f} %"


def _ci(r: dict, key: str) -> str:
    ci = r.get(key)
    return f"[{100 * ci[0]:.0f}, {100 * ci[1]:.0f}]" if ci else ""


def _num(x) -> str:
    return "n/a" if x is None else f"{x:.2f}"


def _targets(task: str, hz: int, rows: list[dict], meta: dict) -> list[str]:
    out = []
    last = max((r["train_steps"] for r in rows), default=0)
    by = {(r["variant"], r["train_steps"]): r for r in rows}
    ts = by.get(("true_state", last))
    if ts:
        out.append(f"true-state >= 95 % global at {last} steps: {_pct(ts['global_success'])} -> "
                   f"{'met' if ts['global_success'] >= 0.95 else 'MISSED'}")
    pu = by.get(("tactile_phase_uniform", last))
    if pu and task in ("button", "fries"):
        out.append(f"tactile phase-uniform >= 90 % global at {last} steps: {_pct(pu['global_success'])} -> "
                   f"{'met' if pu['global_success'] >= 0.9 else 'MISSED'}")
    eff = meta.get("sample_efficiency") or {}
    if eff:
        ci = eff.get("ci95") or [None, None]
        text = (f"sample efficiency (steps to 80 % global, uniform / phase-uniform): {_num(eff.get('ratio'))} "
                f"(95 % interval {_num(ci[0])} .. {_num(ci[1])}; uniform "
                f"{'reaches' if eff.get('reached_uniform') else 'does not reach'} 80 %, phase-uniform "
                f"{'reaches' if eff.get('reached_phase_uniform') else 'does not reach'})")
        if eff.get("reached_phase_uniform") and not eff.get("reached_uniform") and last:
            text += (f"; uniform does not reach 80 % within {last} steps, so the ratio is > "
                     f"{last / eff['steps_phase_uniform']:.2f}")
        if eff.get("reached_uniform") and not eff.get("reached_phase_uniform") and last:
            text += (f"; phase-uniform does not reach 80 % within {last} steps, so the ratio is < "
                     f"{eff['steps_uniform'] / last:.2f}")
        out.append(text + "; paper: about 2.5")
    vis = sorted((r for r in rows if r["variant"] == "vision_only"), key=lambda r: r["train_steps"])
    if vis:
        peak = max(vis, key=lambda r: r["global_success"])
        falls = vis[-1]["global_success"] < peak["global_success"] and vis[-1]["ci95_global"][1] < \
            peak["global_success"] if "ci95_global" in vis[-1] else None
        out.append(f"vision-only at {vis[-1]['train_steps']} steps: {_pct(vis[-1]['global_success'])} global "
                   f"{_ci(vis[-1], 'ci95_global')} (peak {_pct(peak['global_success'])} at {peak['train_steps']}); "
                   f"falls with training: {'yes' if falls else 'no (within the interval)'}")
    return out


def render_markdown(report: dict) -> str:
    """The markdown page of `report` (the ``stage2.json`` dict); success columns in percent."""
    res = report["results"]
    rows = [(r["task"], row_hz(r), r["variant"], r["train_steps"] or "-",
             f"{100 * r['global_success']:.0f} % {_ci(r, 'ci95_global')}",
             f"{100 * r['atomic_success']:.0f} % {_ci(r, 'ci95_atomic')}",
             " / ".join(f"{100 * g:.0f}" for g in r.get("per_seed_global", []))) for r in res]
    lines = ["# Stage 2 on simulated tasks", "",
             f"Closed-loop evaluation: {report['episodes']} episodes (initial positions x trials) per training seed "
             "and point, the same episodes for every variant and seed. Success = mean over training seeds x "
             "episodes; brackets: 95 % interval (cluster bootstrap over training seeds x initial positions, "
             "`stage2.statistics`). Training steps: snapshots of one cosine-schedule run per seed. The expert row "
             "is the scripted expert (not trained). Timings: wall-clock on a shared 2-core machine, load averages "
             "recorded.", "",
             markdown_table(["task", "policy Hz", "variant", "train steps", "global success [95 % CI]",
                             "atomic success [95 % CI]", "global per seed [%]"], rows), ""]
    keys = sorted({(r["task"], row_hz(r)) for r in res}, key=lambda k: (TASKS.index(k[0]), k[1]))
    for task, hz in keys:
        meta = report.get("runs", {}).get(run_key(task, hz), {})
        mine = [r for r in res if r["task"] == task and row_hz(r) == hz]
        lines.append(f"## {task} at {hz} Hz")
        lines.append("")
        lines.append(f"- command: `{meta.get('command')}`")
        if meta.get("wall_s") is not None:
            la0, la1 = meta.get("loadavg_start", [None]), meta.get("loadavg_end", [None])
            lines.append(f"- wall {meta['wall_s'] / 60:.1f} min (encoder {meta.get('encoder_wall_s', 0) / 60:.1f} "
                         f"min); 1-min load average at start {la0[0]:.1f}, at end {la1[0]:.1f} (shared 2-core "
                         f"machine); a full bench within 30 min: {'met' if meta['wall_s'] <= 1800 else 'MISSED'}")
        lines.append(f"- encoder: {meta.get('encoder')}")
        sc = meta.get("encoder_scores") or {}
        if sc:
            parts = [f"{k.replace('_', ' ')} {100 * v:.1f} %" for k, v in sc.items() if isinstance(v, float)]
            lines.append(f"- encoder on {sc.get('heldout_demos')} held-out simulator demonstrations: "
                         + ", ".join(parts) + " (count head target >= 99 %)")
            errs = sc.get("count_head_errors")
            if errs:
                lines.append(f"- count head errors: {100 * errs['error_rate_near_event']:.3f} % of the ticks within "
                             f"+-{errs['near_event_ticks']} ticks of a true event (read early / late), "
                             f"{100 * errs['error_rate_far_from_events']:.3f} % farther (events missed, added or "
                             f"forgotten; in {errs['streams_with_far_errors']} of {sc.get('heldout_demos')} "
                             "demonstrations)")
        drop = (meta.get("task_config") or {}).get("click_drop_frac")
        if drop is not None:
            lines.append(f"- a click happens where the press force has fallen {100 * drop:.0f} % of the switch "
                         "curve's peak-to-valley drop (`ButtonTaskConfig.click_drop_frac`)")
        f1 = meta.get("segmentation_boundary_f1") or {}
        if f1:
            lines.append(f"- phases for Phase-Uniform Sampling: {meta.get('phases')} "
                         f"({meta.get('mean_phases_per_demo', 0):.1f} per demonstration); boundary F1 against the "
                         "ground-truth sub-tasks (+-1 decision): " + ", ".join(
                             f"{k} {v['f1']:.2f} (P {v['precision']:.2f}, R {v['recall']:.2f})" for k, v in f1.items()))
        lines.append(f"- {meta.get('n_demos')} demonstrations, {meta.get('demo_steps')} decisions; "
                     f"{meta.get('ticks_per_decision')} ticks per decision (action chunk), time limit "
                     f"{meta.get('max_decisions')} decisions")
        for t in _targets(task, hz, mine, meta):
            lines.append(f"- {t}")
        lines.append("")
    return "\n".join(lines)
