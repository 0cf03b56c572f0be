"""The decision clock every simulated task shares: force ticks per policy decision and the time limit."""

from __future__ import annotations

from sim_tasks.errors import SimTaskError


def check_decision_timing(ticks_per_step: int, max_steps: int) -> None:
    """Refuse a decision period outside 2..100 ticks (10 Hz ... 1 Hz at 100 Hz force, the two policy rates of
    Stage 2 and the range between) or a time limit outside 20..1000 decisions."""
    if not 2 <= ticks_per_step <= 100:
        raise SimTaskError(f"ticks_per_step must be in 2..100, got {ticks_per_step}")
    if not 20 <= max_steps <= 1000:
        raise SimTaskError(f"max_steps must be in 20..1000, got {max_steps}")
