"""The ~1 Hz policy side: query the mailbox on a fixed period while the 100 Hz link runs, and keep a
timing log that shows whether the fast path was ever held up by the slow one.

Each consumer tick records when it read the mailbox, what it got (valid, seq, age), how long the
projection and the policy call took, and the force-sample -> token-available latency. The fast
path's own log (``SerialLink.timing``) is then cut into the windows in which the consumer was busy:
if the consumer blocked the link, frames would stop arriving during those windows (a gap of several
10 ms ticks). ``fast_path_report`` compares the largest frame-to-frame gap inside busy windows with
the largest gap overall.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from vla_adapter.errors import VlaAdapterError
from vla_adapter.serial_link import FrameTiming


@dataclass(frozen=True)
class ConsumerTick:
    """One policy step of the consumer. Latencies in ms; None where the read had nothing to measure."""

    tick: int
    t_start_s: float          # time.monotonic() when the step began [s]
    t_end_s: float            # when the policy answered [s]
    valid: bool
    reason: str
    seq: int
    state_age_ms: float | None        # age of the state at read time (host receive -> read)
    project_ms: float                 # h_t -> z_tac
    infer_ms: float                   # policy round trip (websocket + stand-in)
    sample_to_token_ms: float | None  # device force sample -> z_tac computed (needs a shared clock)
    sample_to_mailbox_ms: float | None  # device force sample -> state published in the mailbox


def run_consumer(step: Callable[[], dict], period_s: float, n_ticks: int,
                 on_tick: Callable[[ConsumerTick], None] | None = None) -> list[ConsumerTick]:
    """Call ``step()`` every ``period_s`` [s] for ``n_ticks`` policy steps (fixed-rate schedule, no drift).

    ``step`` returns a dict with keys of ConsumerTick other than tick/t_start_s/t_end_s.
    """
    if not period_s > 0:
        raise VlaAdapterError(f"period_s must be > 0 s, got {period_s}")
    if n_ticks < 1:
        raise VlaAdapterError(f"n_ticks (policy steps) must be >= 1, got {n_ticks}")
    log = []
    next_t = time.monotonic()
    for i in range(n_ticks):
        t0 = time.monotonic()
        fields = step()
        rec = ConsumerTick(tick=i, t_start_s=t0, t_end_s=time.monotonic(), **fields)
        log.append(rec)
        if on_tick is not None:
            on_tick(rec)
        next_t += period_s
        time.sleep(max(0.0, next_t - time.monotonic()))
    return log


def fast_path_report(frames: list[FrameTiming], ticks: list[ConsumerTick], tick_period_s: float = 0.01) -> dict:
    """Frame-arrival gaps of the 100 Hz link inside and outside the consumer's busy windows [ms].

    `tick_period_s`: the device tick period [s] (0.01 at 100 Hz). With fewer than 3 frames only ``frames``.
    """
    if len(frames) < 3:
        return {"frames": len(frames)}
    rx = np.array([f.host_rx_time_s for f in frames])
    gen = np.array([f.mailbox_generation for f in frames])
    # A gap across a reconnect (mailbox generation changed) is the device being away, not the
    # host being blocked: report it separately.
    same = gen[1:] == gen[:-1]
    gaps = np.diff(rx) * 1e3
    busy = np.zeros(gaps.size, bool)
    frames_in_busy = 0
    busy_s = 0.0
    for t in ticks:
        busy |= (rx[1:] >= t.t_start_s) & (rx[:-1] <= t.t_end_s)
        frames_in_busy += int(np.sum((rx >= t.t_start_s) & (rx <= t.t_end_s)))
        busy_s += t.t_end_s - t.t_start_s
    reconnect_gaps = gaps[~same]
    gaps, busy = gaps[same], busy[same]
    if gaps.size == 0:  # every gap spans a reconnect: nothing to say about the host holding the link up
        return {"frames": int(rx.size), "reconnect_gaps_ms": [float(g) for g in reconnect_gaps]}
    publish_ms = np.array([f.publish_s * 1e3 for f in frames])
    out = {
        "frames": int(rx.size),
        "rx_rate_hz": float((rx.size - 1) / (rx[-1] - rx[0])) if rx[-1] > rx[0] else 0.0,
        "gap_ms_p50": float(np.percentile(gaps, 50)),
        "gap_ms_p99": float(np.percentile(gaps, 99)),
        "gap_ms_max": float(gaps.max()),
        "gap_ms_max_while_consumer_busy": float(gaps[busy].max()) if busy.any() else None,
        "consumer_busy_ms_total": busy_s * 1e3,
        "frames_received_while_consumer_busy": frames_in_busy,
        "reconnect_gaps_ms": [float(g) for g in reconnect_gaps],
        "frames_expected_while_consumer_busy": busy_s / tick_period_s,
        "publish_ms_max": float(publish_ms.max()),
        "publish_ms_p99": float(np.percentile(publish_ms, 99)),
    }
    return out


def ticks_as_dicts(ticks: list[ConsumerTick]) -> list[dict]:
    """The consumer log as JSON-ready dicts (None stays None: null, not NaN)."""
    return [asdict(t) for t in ticks]
