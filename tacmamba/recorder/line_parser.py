"""Text lines as hobby boards print them: ``force`` or ``t,force`` per line, comma or whitespace separated.

The first good line fixes the layout (1 field: force only; 2 fields: time, force); a later line with another
field count, a field that is not a number, NaN/inf, a line longer than MAX_LINE_BYTES or non-ASCII bytes is a
bad line: counted and skipped, never fatal (boards print banners at boot, and a serial line corrupts bytes).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

MAX_LINE_BYTES = 128   # longer than any "t,force" line; a longer run is noise or a binary stream
TIME_UNITS_S = {"s": 1.0, "ms": 1e-3, "us": 1e-6}
_SEP = re.compile(r"[,;\s]+")


@dataclass
class LineCounters:
    """good: parsed samples; bad: skipped lines (not numbers, NaN/inf, wrong field count, too long, not ASCII)."""

    good: int = 0
    bad: int = 0
    non_finite: int = 0
    last_bad: str = ""


@dataclass
class LineParser:
    """Incremental: ``feed(bytes) -> [(t_s or None, force)]``; the time is scaled by ``time_unit_s``."""

    time_unit_s: float = 1.0
    counters: LineCounters = field(default_factory=LineCounters)
    n_fields: int | None = None
    _buf: bytearray = field(default_factory=bytearray)
    _overlong: bool = False

    def reset_stream(self) -> None:
        """Forget a partial line (new connection); the layout and counters are kept."""
        self._buf.clear()
        self._overlong = False

    def feed(self, data: bytes) -> list[tuple[float | None, float]]:
        out = []
        start = 0
        while True:
            end = data.find(b"\n", start)
            part = data[start:] if end < 0 else data[start:end]
            if self._overlong or len(self._buf) + len(part) > MAX_LINE_BYTES:
                self._buf.clear()
                if not self._overlong:
                    self._bad(f"line longer than {MAX_LINE_BYTES} bytes")
                self._overlong = end < 0
            else:
                self._buf += part
            if end < 0:
                return out
            if self._buf:
                sample = self._parse(bytes(self._buf))
                if sample is not None:
                    out.append(sample)
            self._buf.clear()
            self._overlong = False
            start = end + 1

    def _bad(self, why: str) -> None:
        self.counters.bad += 1
        self.counters.last_bad = why

    def _parse(self, raw: bytes) -> tuple[float | None, float] | None:
        try:
            text = raw.decode("ascii").strip()
        except UnicodeDecodeError:
            self._bad("non-ASCII bytes")
            return None
        if not text:
            return None
        fields = _SEP.split(text)
        if len(fields) not in (1, 2) or (self.n_fields is not None and len(fields) != self.n_fields):
            self._bad(f"{len(fields)} fields in {text[:40]!r}")
            return None
        try:
            values = [float(f) for f in fields]
        except ValueError:
            self._bad(f"not a number: {text[:40]!r}")
            return None
        if not all(math.isfinite(x) for x in values):
            self.counters.non_finite += 1
            self._bad(f"NaN/inf: {text[:40]!r}")
            return None
        self.n_fields = len(fields)
        self.counters.good += 1
        if len(values) == 1:
            return None, values[0]
        return values[0] * self.time_unit_s, values[1]
