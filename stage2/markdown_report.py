"""``stage2.md``: the report's rows as a table, with the expert ceiling and the run of each task."""

from __future__ import annotations

from tacbase.markdown_table import markdown_table


def render_markdown(report: dict) -> str:
    """The markdown page of `report` (the ``stage2.json`` dict); success columns in percent."""
    rows = [(r["task"], r["variant"], r["train_steps"], f"{100 * r['global_success']:.0f} %",
             f"{100 * r['atomic_success']:.0f} %") for r in report["results"]]
    lines = ["# Stage 2 on simulated tasks", "",
             f"Closed-loop evaluation over {report['episodes']} episodes per point (initial positions x trials).",
             "", markdown_table(["task", "variant", "train steps", "global success", "atomic success"], rows)]
    for t, meta in report.get("runs", {}).items():
        ceiling = meta.get("expert_on_eval_episodes")
        if ceiling:
            lines.append(f"- {t}: scripted expert on the same episodes: global "
                         f"{100 * ceiling['global_success']:.0f} %, atomic {100 * ceiling['atomic_success']:.0f} %")
        lines.append(f"- {t}: encoder = {meta.get('encoder')}; {meta.get('n_demos')} demos, "
                     f"{meta.get('demo_steps')} steps, mean phases per demo {meta.get('mean_phases_per_demo'):.1f}; "
                     f"wall {meta.get('wall_s'):.0f} s; command `{meta.get('command')}`")
    return "\n".join(lines) + "\n"
