"""User force recordings: CSV / NPZ load, save, and resampling onto the encoder's tick grid.

Formats
-------
* CSV: header ``t_s,force_N`` or ``t_s,force_N_1,...,force_N_k`` (k channels), optionally followed by
  integer ``label_*`` columns; an optional first comment line ``# sample_rate_hz=<rate>`` declares
  the rate. One sample per line, time in seconds, force in newtons.
* NPZ: ``t_s`` (T,), ``force_N`` (T,) or (T, C), optional ``sample_rate_hz`` (scalar) and per-tick
  ``label_*`` (T,) integer arrays. Loaded with ``allow_pickle=False``, headers checked before loading.

Every check (sizes, dtypes, finiteness, ranges, timing) is in :mod:`tactile_data.recording_validation`, the one
validation layer that ``data check``, ``eval``, ``embed`` and ``firmware_sim run`` share through
:func:`load_recording` / :func:`load_ticks`.

Policies
--------
* ``nan_policy="reject"`` (default): any non-finite force raises :class:`TactileDataError` naming the file, line
  (CSV line number, or NPZ array index) and value. ``"mask"``: the sample is kept as invalid in
  ``Recording.valid`` (False) and its force holds the last valid value of that channel (the first valid value
  before any valid sample), so that a causal encoder never sees the future and no NaN reaches it.
* ``timing_policy="reject"`` (default): gaps and jitter in the timestamps are errors. ``"mask"``: accepted;
  :func:`load_ticks` resamples onto the uniform grid and marks the ticks inside gaps invalid (never
  interpolated silently).
Non-finite, non-increasing or duplicate timestamps are always rejected.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tacbase.atomic_output import atomic_write_with

from . import recording_validation as v
from .errors import TactileDataError
from .npz_reader import read_npz
from .recording_validation import MAX_TICKS, NAN_POLICIES, RATE_TOLERANCE, TIMING_POLICIES  # noqa: F401

MAX_CSV_FIELD_CHARS = 64   # longer than any number a sensor prints; a longer field is not a sample


@dataclass
class Recording:
    """``t_s`` (T,) float64 s, ``force_N`` (T, C) float32 N, ``valid`` (T,) bool, ``labels`` {name: (T,) int64},
    ``sample_rate_hz`` the declared (or, if none was declared, measured) rate in Hz."""

    t_s: np.ndarray
    force_N: np.ndarray
    sample_rate_hz: float
    labels: dict[str, np.ndarray] = field(default_factory=dict)
    valid: np.ndarray | None = None
    source: str = "<memory>"
    declared_rate_hz: float | None = None

    def __post_init__(self):
        self.t_s = np.asarray(self.t_s, dtype=np.float64)
        f = np.asarray(self.force_N, dtype=np.float32)
        self.force_N = f[:, None] if f.ndim == 1 else f
        if self.valid is None:
            self.valid = np.ones(self.t_s.size, dtype=bool)

    @property
    def n_samples(self) -> int:
        """T, the number of samples."""
        return int(self.t_s.size)

    @property
    def n_channels(self) -> int:
        """C, the number of force channels."""
        return int(self.force_N.shape[1])

    @property
    def measured_rate_hz(self) -> float:
        """1 / median sample interval [Hz] (NaN for fewer than 2 samples)."""
        return float(1.0 / np.median(np.diff(self.t_s))) if self.n_samples > 1 else float("nan")

    @property
    def gaps(self) -> int:
        """Intervals longer than GAP_PERIODS sample periods (only a ``timing_policy="mask"`` load keeps any)."""
        return int(v.timing_irregularities(self.t_s, self.sample_rate_hz)[0].size) if self.n_samples > 1 else 0

    @property
    def uniform(self) -> bool:
        """True when every interval is one sample period within TIMING_TOLERANCE."""
        if self.n_samples < 2:
            return True
        gaps, jitter = v.timing_irregularities(self.t_s, self.sample_rate_hz)
        return not (gaps.size or jitter.size)

    def summary(self) -> dict:
        """File, samples, duration [s], declared / measured rate [Hz], channels, force range [N], masked
        samples, gaps, label names."""
        fv = self.force_N[self.valid] if self.valid.any() else self.force_N[:0]
        return {
            "file": self.source,
            "samples": self.n_samples,
            "duration_s": float(self.t_s[-1] - self.t_s[0]) if self.n_samples else 0.0,
            "declared_rate_hz": self.declared_rate_hz,
            "measured_rate_hz": self.measured_rate_hz,
            "channels": self.n_channels,
            "force_min_N": float(fv.min()) if fv.size else float("nan"),
            "force_max_N": float(fv.max()) if fv.size else float("nan"),
            "masked_samples": int((~self.valid).sum()),
            "gaps": self.gaps,
            "labels": sorted(self.labels),
        }


def _validated(path, t, f, columns, labels, declared, line_of, nan_policy, timing_policy) -> Recording:
    """The checks both formats share, in order, then the Recording."""
    v.check_times(path, t, line_of)
    force, valid = v.check_forces(path, f, columns, line_of, nan_policy)
    labels = {k: v.check_label(path, k, a, t.size, line_of) for k, a in labels.items()}
    rate = v.check_rate(path, t, declared)
    v.check_timing(path, t, rate, timing_policy, line_of)
    return Recording(t_s=t, force_N=force, sample_rate_hz=rate, valid=valid, source=str(path), labels=labels,
                     declared_rate_hz=declared)


def _csv_rows(path: Path, text: str, first: int) -> list[list[str]]:
    reader = csv.reader(io.StringIO(text))
    rows = []
    try:
        for row in reader:
            if len(rows) > v.MAX_SAMPLES:
                raise v.fail(path, f"line {first + reader.line_num}",
                             f"more than {v.MAX_SAMPLES} samples (MAX_SAMPLES)")
            rows.append(row)
    except csv.Error as exc:
        raise v.fail(path, f"line {first + reader.line_num}", f"not CSV ({exc})") from None
    return rows


def _parse_float(path, ln: int, column: str, s: str) -> float:
    if len(s) > MAX_CSV_FIELD_CHARS:
        raise v.fail(path, f"line {ln}", f"column {column} value of {len(s)} characters: expected a number "
                     f"(at most {MAX_CSV_FIELD_CHARS} characters)")
    try:
        return float(s)
    except ValueError:
        raise v.fail(path, f"line {ln}", f"column {column} value {s!r} is not a number") from None


def _parse_label(path, ln: int, column: str, s: str) -> int:
    s = s.strip()
    try:
        x = int(s) if len(s) <= MAX_CSV_FIELD_CHARS else None
    except ValueError:
        x = None
    if x is None:
        raise v.fail(path, f"line {ln}", f"column {column} value {s[:40]!r} is not an integer")
    if not 0 <= x <= v.MAX_LABEL:
        raise v.fail(path, f"line {ln}", f"column {column} value {x}: expected an integer in [0, {v.MAX_LABEL}]")
    return x


def _read_csv(path: Path, nan_policy: str, timing_policy: str) -> Recording:
    size = path.stat().st_size
    if size > v.MAX_FILE_BYTES:
        raise TactileDataError(f"{path}: file is {size} bytes, more than the limit of {v.MAX_FILE_BYTES} bytes")
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as e:
        raise TactileDataError(f"{path}: not a text CSV file (byte {e.start} is not UTF-8)") from None
    declared, first = None, 0
    if text.startswith("#"):
        line0, _, text = text.partition("\n")
        key, _, val = line0.lstrip("#").partition("=")
        if key.strip() != "sample_rate_hz":
            raise v.fail(path, "line 1", f"unknown comment {line0[:80]!r} (only '# sample_rate_hz=<rate>')")
        declared = _parse_float(path, 1, "sample_rate_hz", val.strip())
        first = 1
    rows = _csv_rows(path, text, first)
    if not rows:
        raise v.fail(path, f"line {first + 1}", "missing header 't_s,force_N'")
    header = [h.strip() for h in rows[0]]
    hline = first + 1
    if len(header) < 2 or header[0] != "t_s":
        raise v.fail(path, f"line {hline}", f"header {','.join(header)[:80]!r} must start with 't_s,force_N'")
    fcols = [h for h in header[1:] if h.startswith("force_N")]
    lcols = [h for h in header[1:] if h.startswith("label_")]
    if len(fcols) + len(lcols) != len(header) - 1:
        bad = [h for h in header[1:] if h not in fcols and h not in lcols]
        raise v.fail(path, f"line {hline}", f"unknown column(s) {bad} (allowed: force_N, force_N_<k>, label_*)")
    ok_names = ["force_N"] if len(fcols) == 1 else [f"force_N_{k}" for k in range(1, len(fcols) + 1)]
    if header[1: 1 + len(fcols)] != ok_names:
        raise v.fail(path, f"line {hline}", f"force columns {fcols} must be {ok_names} in this order, right after t_s")
    if len(fcols) > v.MAX_CHANNELS:
        raise v.fail(path, f"line {hline}", f"{len(fcols)} force columns: expected 1 .. {v.MAX_CHANNELS}")
    data = rows[1:]
    if not data:
        raise v.fail(path, f"line {hline + 1}", "no samples after the header")
    ncol = len(header)
    vals = np.empty((len(data), 1 + len(fcols)))
    labs = np.empty((len(data), len(lcols)), dtype=np.int64)
    for r, row in enumerate(data):
        ln = hline + 1 + r
        if len(row) != ncol:
            raise v.fail(path, f"line {ln}", f"expected {ncol} values, got {len(row)}: {','.join(row)[:80]!r}")
        for c in range(1 + len(fcols)):
            vals[r, c] = _parse_float(path, ln, header[c], row[c])
        for c, name in enumerate(lcols):
            labs[r, c] = _parse_label(path, ln, name, row[1 + len(fcols) + c])

    def line_of(i):
        return f"line {hline + 1 + i}"

    return _validated(path, vals[:, 0], vals[:, 1:], fcols, {n: labs[:, c] for c, n in enumerate(lcols)},
                      declared, line_of, nan_policy, timing_policy)


def _read_npz(path: Path, nan_policy: str, timing_policy: str) -> Recording:
    z = read_npz(path, max_bytes=v.MAX_FILE_BYTES, max_elements=v.MAX_SAMPLES * v.MAX_CHANNELS,
                 wanted=lambda k: k in ("t_s", "force_N", "sample_rate_hz") or k.startswith("label_"))
    for k in ("t_s", "force_N"):
        if k not in z:
            raise v.fail(path, "arrays", f"missing array {k!r} (has {sorted(z)})")
    for k in ("t_s", "force_N"):
        v.check_real_dtype(path, k, z[k])
    t = np.asarray(z["t_s"], dtype=np.float64)
    f = v.check_shape(path, t, np.asarray(z["force_N"], dtype=np.float64))
    declared = None
    if "sample_rate_hz" in z:
        r = z["sample_rate_hz"]
        v.check_real_dtype(path, "sample_rate_hz", r)
        if r.size != 1 or r.ndim > 1:
            raise v.fail(path, "sample_rate_hz", f"shape {r.shape}: expected a scalar")
        declared = float(r.reshape(()))
    labels = {k: z[k] for k in z if k.startswith("label_")}
    cols = ["force_N"] if f.shape[1] == 1 else [f"force_N[:, {c}]" for c in range(f.shape[1])]
    return _validated(path, t, f, cols, labels, declared, lambda i: f"index {i}", nan_policy, timing_policy)


def load_recording(path: str | Path, nan_policy: str = "reject", timing_policy: str = "reject") -> Recording:
    """Load and validate a ``.csv`` or ``.npz`` recording at its own rate (see the module docstring)."""
    p = Path(path)
    v.check_policy("nan_policy", nan_policy, NAN_POLICIES)
    v.check_policy("timing_policy", timing_policy, TIMING_POLICIES)
    if not p.is_file():
        raise TactileDataError(f"{p}: no such file")
    suf = p.suffix.lower()
    if suf == ".csv":
        return _read_csv(p, nan_policy, timing_policy)
    if suf == ".npz":
        return _read_npz(p, nan_policy, timing_policy)
    raise TactileDataError(f"{p}: unknown recording format {suf!r} (use .csv or .npz)")


def load_ticks(path: str | Path, rate_hz: float = 100.0, n_channels: int | None = None, *,
               nan_policy: str = "reject", timing_policy: str = "reject",
               on_resample: Callable[[str], None] | None = None) -> Recording:
    """A validated recording on the uniform `rate_hz` tick grid, as an encoder or firmware consumes it.

    Resampled (see :func:`resample`) when its rate differs from `rate_hz` or its timing is not uniform
    (only possible with ``timing_policy="mask"``); `on_resample(message)` is told so. `n_channels`, when
    given, must equal the recording's channel count (a channel is never dropped or invented).
    Returns force (ticks, C) float32 [N], t_s (ticks,) s, valid (ticks,) bool, labels (ticks,) int64.
    """
    rec = load_recording(path, nan_policy=nan_policy, timing_policy=timing_policy)
    if n_channels is not None and rec.n_channels != n_channels:
        raise TactileDataError(f"{path}: force_N has {rec.n_channels} channel(s): the model expects {n_channels}")
    if abs(rec.sample_rate_hz - rate_hz) > 1e-6 * rate_hz or not rec.uniform:
        if on_resample is not None:
            on_resample(f"resampling {path} from {rec.sample_rate_hz:.4g} Hz"
                        f"{'' if rec.uniform else ' (irregular timing)'} to {rate_hz:.4g} Hz")
        rec = resample(rec, rate_hz)
    return rec


def save_recording(path: str | Path, rec: Recording) -> None:
    """Write ``rec`` as CSV or NPZ (by suffix), atomically (temp file + os.replace)."""
    p = Path(path)
    suf = p.suffix.lower()
    if suf not in (".csv", ".npz"):
        raise TactileDataError(f"{p}: unknown recording format {suf!r} (use .csv or .npz)")
    if suf == ".npz":
        arrays = {"t_s": rec.t_s, "force_N": rec.force_N[:, 0] if rec.n_channels == 1 else rec.force_N,
                  "sample_rate_hz": np.float64(rec.sample_rate_hz)}
        arrays.update({k: np.asarray(a, np.int64) for k, a in rec.labels.items()})
        atomic_write_with(p, lambda fh: np.savez(fh, **arrays))
        return
    fcols = ["force_N"] if rec.n_channels == 1 else [f"force_N_{k}" for k in range(1, rec.n_channels + 1)]
    lnames = sorted(rec.labels)

    def write(fh):
        buf = io.StringIO()
        buf.write(f"# sample_rate_hz={rec.sample_rate_hz:.10g}\n")
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["t_s", *fcols, *lnames])
        for i in range(rec.n_samples):
            w.writerow([f"{rec.t_s[i]:.6f}", *(f"{x:.6g}" for x in rec.force_N[i]),
                        *(int(rec.labels[k][i]) for k in lnames)])
        fh.write(buf.getvalue().encode())

    atomic_write_with(p, write)


def resample(rec: Recording, rate_hz: float = 100.0) -> Recording:
    """Resample onto a uniform ``rate_hz`` grid starting at ``t_s[0]`` (at most MAX_TICKS ticks, checked first).

    Force: linear interpolation. Labels and validity: zero-order hold of the last original sample at
    or before each new tick (causal: a new tick never takes a label from the future); a new sample is
    invalid if either original neighbour was invalid, or if it falls inside a gap of the original timing
    (an interval longer than GAP_PERIODS of its sample periods).
    """
    n = v.resampled_length(rec.t_s[0], rec.t_s[-1], rate_hz, rec.source)
    t = rec.t_s[0] + np.arange(n) / rate_hz
    f = np.stack([np.interp(t, rec.t_s, rec.force_N[:, c]) for c in range(rec.n_channels)], axis=1)
    prev = np.clip(np.searchsorted(rec.t_s, t, side="right") - 1, 0, rec.n_samples - 1)
    nxt = np.clip(prev + 1, 0, rec.n_samples - 1)
    exact = np.isclose(rec.t_s[prev], t)
    valid = rec.valid[prev] & (exact | rec.valid[nxt])
    gap_after = np.zeros(rec.n_samples, dtype=bool)
    gap_after[v.timing_irregularities(rec.t_s, rec.sample_rate_hz)[0]] = True
    valid &= exact | ~gap_after[prev]
    labels = {k: a[prev] for k, a in rec.labels.items()}
    return Recording(t_s=t, force_N=f, sample_rate_hz=float(rate_hz), labels=labels, valid=valid,
                     source=rec.source, declared_rate_hz=float(rate_hz))


def from_arrays(force_N: np.ndarray, labels: dict[str, np.ndarray] | None = None,
                sample_rate_hz: float = 100.0) -> Recording:
    """Wrap a generated stream, force (T,) or (T, C) [N] and labels {name: (T,)}, as a recording with
    t_s = k / rate [s]."""
    f = np.asarray(force_N)
    t = np.arange(f.shape[0]) / float(sample_rate_hz)
    return Recording(t_s=t, force_N=f, sample_rate_hz=float(rate_hz_checked(sample_rate_hz)),
                     labels=dict(labels or {}), declared_rate_hz=float(sample_rate_hz))


def rate_hz_checked(rate_hz: float) -> float:
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise TactileDataError(f"sample_rate_hz={rate_hz!r}: expected a positive number")
    return float(rate_hz)
