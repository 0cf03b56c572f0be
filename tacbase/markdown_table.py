"""GitHub-flavoured markdown tables, the format every report in ``reports/`` is read in."""

from __future__ import annotations

from collections.abc import Sequence


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[object]],
                   align: Sequence[str] | None = None) -> str:
    """A markdown table: one header row, one alignment row, one line per row (cells stringified as given).

    `align` holds one of ``"l"``, ``"r"``, ``"c"`` per column (default: left). Pipes in cells are escaped.
    """
    n = len(headers)
    align = list(align) if align is not None else ["l"] * n
    if len(align) != n:
        raise ValueError(f"markdown_table: {len(align)} alignments for {n} columns")
    marks = {"l": "---", "r": "---:", "c": ":---:"}

    def cells(row) -> str:
        if len(row) != n:
            raise ValueError(f"markdown_table: a row has {len(row)} cells, the header {n}")
        return "| " + " | ".join(str(c).replace("|", "\\|") for c in row) + " |"

    lines = [cells(headers), "|" + "|".join(marks[a] for a in align) + "|"]
    lines += [cells(r) for r in rows]
    return "\n".join(lines) + "\n"
