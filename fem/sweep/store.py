"""A sweep directory on disk: one JSON file per finished point (the resume state) and the result tables.

``DIR/points/<point_id>.json`` is written atomically as each point finishes, so an interrupted sweep keeps every
finished row and a re-run skips them (``ok`` and ``infeasible`` rows are done; ``failed`` rows are retried).
``DIR/sweep.parquet`` and ``DIR/sweep.csv`` hold one row per point of the grid, in grid order.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

from tacbase.atomic_output import (
    MANIFEST_NAME,
    OutputError,
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    read_manifest,
    write_manifest,
)

SWEEP_COMMAND = "fem sweep"  # the command name in the directory's manifest
DONE_STATUSES = ("ok", "infeasible")


def prepare_dir(out: Path, extra: dict) -> None:
    """Create or reopen `out` for a sweep: new, empty, or an earlier ``fem sweep`` directory (resumed).

    Raises :class:`OutputError` for a regular file, a directory no toolkit command wrote, another command's
    output, or a path that cannot be created or written -- before any work starts.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out}: exists and is not a directory")
    if out.is_dir() and any(out.iterdir()):
        m = read_manifest(out)
        if m is None:
            raise OutputError(f"--out {out}: the directory holds files that no toolkit command wrote; "
                              "choose a new or empty directory")
        if m["command"] != SWEEP_COMMAND:
            raise OutputError(f"--out {out}: holds the output of {m['command']!r}, not of {SWEEP_COMMAND!r}; "
                              "choose another directory")
    try:
        (out / "points").mkdir(parents=True, exist_ok=True)
        write_manifest(out, SWEEP_COMMAND, complete=False, extra=extra)
    except OSError as exc:
        raise OutputError(f"--out {out}: cannot write there ({exc.strerror or exc})") from None


def finish_dir(out: Path, extra: dict) -> None:
    """Mark the sweep complete: a manifest with every file's checksum."""
    write_manifest(out, SWEEP_COMMAND, complete=True, extra=extra)


def write_row(out: Path, row: dict) -> None:
    """Store one finished row atomically (NaN is refused: a missing number is None)."""
    atomic_write_json(Path(out) / "points" / f"{row['point_id']}.json", row)


def read_rows(out: Path) -> dict[str, dict]:
    """Every stored row by point id (unreadable files are skipped: that point is simply run again)."""
    rows = {}
    for p in sorted((Path(out) / "points").glob("*.json")):
        try:
            row = json.loads(p.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(row, dict) and row.get("point_id") == p.stem:
            rows[p.stem] = row
    return rows


def write_tables(out: Path, rows: list[dict], columns: list[str]) -> None:
    """``sweep.parquet`` and ``sweep.csv`` with `columns` in order (None -> null / empty cell)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pylist([{c: r.get(c) for c in columns} for r in rows])
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    atomic_write_bytes(Path(out) / "sweep.parquet", sink.getvalue().to_pybytes())
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow(["" if r.get(c) is None else r.get(c) for c in columns])
    atomic_write_text(Path(out) / "sweep.csv", buf.getvalue())


__all__ = ["SWEEP_COMMAND", "DONE_STATUSES", "MANIFEST_NAME", "prepare_dir", "finish_dir", "write_row", "read_rows",
           "write_tables"]
