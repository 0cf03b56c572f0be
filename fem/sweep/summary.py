"""What a designer looks at after a sweep: the best designs by an objective, a Pareto plot, sensitivities.

Default objective: maximise the smaller of the two gains (fingertip, fingerpad; kPa/N) subject to the gain
ratio within [0.5, 2], R^2 >= 0.99, small strain and a contact-body minimum wall >= 0.8 mm.
``--objective max:<column>`` or ``min:<column>`` ranks by another column under the same constraints.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from tacbase.atomic_output import atomic_write_text, atomic_write_with
from tacbase.markdown_table import markdown_table

from .grid import GridError
from .point import RESULT_COLUMNS

RATIO_RANGE = (0.5, 2.0)
MIN_R2 = 0.99
MIN_WALL_MM = 0.8
DEFAULT_OBJECTIVE = "max:min_gain"


@dataclass(frozen=True)
class Objective:
    """``sense`` ``max`` or ``min`` of ``column`` (``min_gain`` = the smaller of the two gains)."""

    sense: str
    column: str

    @classmethod
    def parse(cls, text: str) -> Objective:
        sense, _, column = text.partition(":")
        allowed = ["min_gain", *RESULT_COLUMNS]
        if sense not in ("max", "min") or column not in allowed:
            raise GridError(f"--objective {text!r}: expected max:<column> or min:<column> with a column from "
                            f"{allowed}")
        return cls(sense, column)

    def value(self, row: dict) -> float | None:
        if self.column == "min_gain":
            a, b = row.get("gain_fingertip_kpa_per_n"), row.get("gain_fingerpad_kpa_per_n")
            return None if a is None or b is None else min(a, b)
        v = row.get(self.column)
        return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else None

    def describe(self) -> str:
        what = "the smaller of the fingertip and fingerpad gains" if self.column == "min_gain" else f"`{self.column}`"
        return f"{'maximise' if self.sense == 'max' else 'minimise'} {what}"


def admissible(row: dict) -> bool:
    """The constraints every ranked design meets (see the module docstring)."""
    r = row.get("gain_ratio")
    return (row.get("status") == "ok" and r is not None and RATIO_RANGE[0] <= r <= RATIO_RANGE[1]
            and (row.get("r2_min") or 0.0) >= MIN_R2 and bool(row.get("small_strain"))
            and (row.get("min_wall_mm") or 0.0) >= MIN_WALL_MM)


def ranked(rows: list[dict], objective: Objective) -> list[dict]:
    """Admissible rows, best first."""
    ok = [r for r in rows if admissible(r) and objective.value(r) is not None]
    return sorted(ok, key=objective.value, reverse=objective.sense == "max")


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _closest(ok: list[dict]) -> str:
    ratios = [r["gain_ratio"] for r in ok if r.get("gain_ratio")]
    if not ratios:
        return ""
    best = min(ratios, key=lambda x: abs(x - 1.0) if x >= 1 else abs(1.0 / x - 1.0))
    return f"; the ratio closest to 1 is {best:.2f} (range {min(ratios):.2f}-{max(ratios):.2f})"


def render_markdown(rows: list[dict], params: list[str], objective: Objective, top: int, meta: dict) -> str:
    """``sweep.md``: counts, the objective and its constraints, the best designs, the factor-2 question."""
    n = {s: sum(r["status"] == s for r in rows) for s in ("ok", "infeasible", "failed")}
    best = ranked(rows, objective)
    within2 = [r for r in rows if r["status"] == "ok" and r.get("gain_ratio")
               and RATIO_RANGE[0] <= r["gain_ratio"] <= RATIO_RANGE[1]]
    ok = [r for r in rows if r["status"] == "ok"]
    secs = [r["seconds"] for r in ok if r.get("seconds")]
    cols = ["point_id", *params, "gain_fingertip_kpa_per_n", "gain_fingerpad_kpa_per_n", "gain_ratio", "r2_min",
            "max_displacement_mm", "strain_p95", "min_wall_mm", "contact_body_mass_g"]
    lines = [
        "# Fingertip design sweep", "",
        f"Grid `{meta['grid']}`: {len(rows)} points ({n['ok']} ok, {n['infeasible']} infeasible, {n['failed']} "
        f"failed) over {', '.join(f'`{p}`' for p in params)}. Each point: CAD build and checks, one tet mesh "
        f"({meta['mesh']}), fingertip and fingerpad loads 0-{meta['max_load_n']:g} N with unilateral sensor "
        f"contact. Engine: {meta['engine']}."
        + (f" Seconds per ok point (CAD + mesh + solve, median): {sorted(secs)[len(secs) // 2]:.1f}." if secs else ""),
        "",
        f"Objective: {objective.describe()}, subject to gain ratio (fingerpad / fingertip) in "
        f"[{RATIO_RANGE[0]:g}, {RATIO_RANGE[1]:g}], R^2 >= {MIN_R2}, small strain (largest displacement < 10% of "
        f"the body's smallest dimension) and contact-body minimum wall >= {MIN_WALL_MM} mm.", "",
        f"**Fingertip and fingerpad gains within a factor 2 of each other: {'yes' if within2 else 'no'}** -- "
        f"{len(within2)} of {n['ok']} solved designs{_closest(ok)}; "
        f"{sum(bool(r.get('small_strain')) for r in within2)} of those stay within small strain, where the linear "
        "model holds.",
        "",
        f"## Best designs ({min(top, len(best))} of {len(best)} admissible)", "",
    ]
    if best:
        lines.append(markdown_table(cols, [[_fmt(r.get(c)) for c in cols] for r in best[:top]]))
    else:
        lines.append("No design meets every constraint.\n")
    lines += ["## All points", "", markdown_table(["point_id", "status", *params, "gain_fingertip_kpa_per_n",
                                                   "gain_fingerpad_kpa_per_n", "error"],
                                                  [[r["point_id"], r["status"], *[_fmt(r.get(p)) for p in params],
                                                    _fmt(r.get("gain_fingertip_kpa_per_n")),
                                                    _fmt(r.get("gain_fingerpad_kpa_per_n")),
                                                    (r.get("error") or "")[:120]] for r in rows]),
              "![Pareto](pareto.png)", "", "![sensitivity](sensitivity.png)", ""]
    if meta.get("verification"):
        v = meta["verification"]
        lines.insert(4, f"Verification on the first feasible point: patch-test displacement error "
                        f"{v['patch_test_displacement_error']:.1e}, cantilever / Timoshenko "
                        f"{v['cantilever_ratio_to_timoshenko']:.4f}, max equilibrium error "
                        f"{v['max_equilibrium_error']:.1e}.\n")
    return "\n".join(lines)


def write_plots(out: Path, rows: list[dict], params: list[str]) -> None:
    """``pareto.png`` (fingertip vs fingerpad gain, colour = strain_p95) and ``sensitivity.png`` (each gain
    against each swept parameter)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r["status"] == "ok"]
    fig, ax = plt.subplots(figsize=(6.4, 5.2))
    if ok:
        sc = ax.scatter([r["gain_fingertip_kpa_per_n"] for r in ok], [r["gain_fingerpad_kpa_per_n"] for r in ok],
                        c=[r["strain_p95"] for r in ok], cmap="viridis", s=36, edgecolors="k", linewidths=0.4)
        fig.colorbar(sc, ax=ax, label="strain (95th-percentile von Mises / E)")
        hi = max(max(r["gain_fingertip_kpa_per_n"], r["gain_fingerpad_kpa_per_n"]) for r in ok) * 1.1
        for k, style in ((1.0, "-"), (2.0, ":"), (0.5, ":")):
            ax.plot([0, hi], [0, k * hi], "k" + style, lw=0.8)
        ax.set_xlim(0, hi)
        ax.set_ylim(0, hi)
    ax.set_xlabel("fingertip gain [kPa/N]")
    ax.set_ylabel("fingerpad gain [kPa/N]")
    ax.set_title("sweep: gains (lines: ratio 1, 0.5 and 2)")
    fig.tight_layout()
    atomic_write_with(out / "pareto.png", lambda fh: fig.savefig(fh, format="png", dpi=110))
    plt.close(fig)

    fig, axes = plt.subplots(1, max(len(params), 1), figsize=(4.2 * max(len(params), 1), 3.8), squeeze=False)
    for ax, p in zip(axes[0], params):
        xs = sorted({r[p] for r in ok}, key=lambda v: (isinstance(v, str), v))
        for key, color in (("gain_fingertip_kpa_per_n", "tab:red"), ("gain_fingerpad_kpa_per_n", "tab:green")):
            pos = [xs.index(r[p]) if isinstance(r[p], str) else r[p] for r in ok]
            ax.scatter(pos, [r[key] for r in ok], color=color, s=18, label=key.split("_")[1])
        if xs and isinstance(xs[0], str):
            ax.set_xticks(range(len(xs)), xs, rotation=20)
        ax.set_xlabel(p)
        ax.set_ylabel("gain [kPa/N]")
        ax.legend(fontsize=8)
    fig.tight_layout()
    atomic_write_with(out / "sensitivity.png", lambda fh: fig.savefig(fh, format="png", dpi=100))
    plt.close(fig)


def write_markdown(out: Path, text: str) -> None:
    atomic_write_text(out / "sweep.md", text)
