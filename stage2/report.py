"""``stage2.json``: the results of every task in one report, checked before a run and merged after it.

Layout: ``{"episodes": int, "results": [row, ...], "runs": {run key: meta}}`` with one row per (task, policy_hz,
variant, train_steps): ``task``, ``variant``, ``train_steps`` (0 for the untrained scripted expert),
``global_success``, ``atomic_success`` (fractions in [0, 1], means over training seeds x evaluation episodes),
``seed`` (the run's base seed; the training seeds are ``training_seeds``), ``ci95_global`` / ``ci95_atomic``
([lo, hi], ``stage2.statistics``), ``policy_hz``, ``per_seed_global``, ``train_loss_last100``, ``outcomes``.
``episodes`` counts the evaluation episodes per training seed and point. Running one task at one policy rate
replaces only those rows and that run entry (key ``task``, or ``task@10Hz`` for a rate other than 1 Hz).
"""

from __future__ import annotations

import json
from pathlib import Path

from sim_tasks import TASKS
from stage2.config import VARIANTS
from stage2.errors import Stage2Error

REPORT_NAME = "stage2.json"


def _field_error(path: Path, where: str, value, expected: str) -> Stage2Error:
    return Stage2Error(f"{path}: {where} is {value!r}, expected {expected}; fix or move the file, or pass "
                       "--overwrite to replace the report")


def _check_row(path: Path, i: int, row) -> None:
    if not isinstance(row, dict):
        raise _field_error(path, f"results[{i}]", row, "an object")
    checks = (("task", lambda v: v in TASKS, f"one of {list(TASKS)}"),
              ("variant", lambda v: v in VARIANTS, f"one of {list(VARIANTS)}"),
              ("train_steps", lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0,
               "a non-negative integer"),
              ("global_success", lambda v: isinstance(v, (int, float)) and 0 <= v <= 1, "a fraction in [0, 1]"),
              ("atomic_success", lambda v: isinstance(v, (int, float)) and 0 <= v <= 1, "a fraction in [0, 1]"))
    for key, ok, expected in checks:
        if not ok(row.get(key)):
            raise _field_error(path, f"results[{i}].{key}", row.get(key), expected)


def load_earlier_report(path: Path, episodes: int, overwrite: bool = False) -> dict:
    """The report at `path` to merge into, checked whole (call it before training): a new empty report when
    there is none, or with `overwrite`; a :class:`Stage2Error` naming the file, field and value when it is
    malformed or holds results on another number of evaluation episodes (those rows are not comparable)."""
    empty = {"episodes": episodes, "results": [], "runs": {}}
    if overwrite or not path.exists():
        return empty
    try:
        report = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise Stage2Error(f"{path}: not JSON ({exc}); fix or move it, or pass --overwrite to replace it") from None
    if not isinstance(report, dict):
        raise _field_error(path, "the top level", type(report).__name__, "an object")
    if not isinstance(report.get("episodes"), int):
        raise _field_error(path, "episodes", report.get("episodes"), "an integer")
    if not isinstance(report.get("results"), list):
        raise _field_error(path, "results", report.get("results"), "a list of rows")
    if not isinstance(report.get("runs", {}), dict):
        raise _field_error(path, "runs", report.get("runs"), "an object keyed by task")
    for i, row in enumerate(report["results"]):
        _check_row(path, i, row)
    if report["episodes"] != episodes:
        raise Stage2Error(f"{path}: episodes is {report['episodes']}, this run evaluates {episodes} episodes per "
                          "point; its rows would not be comparable: choose another --out, or pass --overwrite "
                          "to replace the report")
    return {"episodes": episodes, "results": report["results"], "runs": report.get("runs", {})}


def run_key(task: str, policy_hz: int) -> str:
    """The ``runs`` key of a task at a policy rate: the task's name at 1 Hz, ``task@10Hz`` otherwise."""
    return task if policy_hz == 1 else f"{task}@{policy_hz}Hz"


def row_hz(row: dict) -> int:
    """A row's policy rate (rows written before rates were recorded were all 10 Hz)."""
    return int(row.get("policy_hz", 10))


def merge_rows(report: dict, task: str, rows: list[dict], meta: dict, policy_hz: int = 1) -> dict:
    """A new report: `report` without `task`'s rows and run at `policy_hz`, plus `rows` and `meta`, sorted by
    task, policy rate, variant, training steps."""
    results = [r for r in report["results"] if not (r["task"] == task and row_hz(r) == policy_hz)] + rows
    results.sort(key=lambda r: (TASKS.index(r["task"]), row_hz(r), VARIANTS.index(r["variant"]), r["train_steps"]))
    key = run_key(task, policy_hz)
    runs = {k: v for k, v in report["runs"].items() if k != key}
    runs[key] = meta
    return {"episodes": report["episodes"], "results": results, "runs": runs}
