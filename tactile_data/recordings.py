"""User force recordings: CSV / NPZ load, save, validation and resampling to the 100 Hz stream.

Formats
-------
* CSV: header ``t_s,force_N`` or ``t_s,force_N_1,...,force_N_k`` (k channels), optionally followed by
  integer ``label_*`` columns; an optional first comment line ``# sample_rate_hz=<rate>`` declares
  the rate. One sample per line, time in seconds, force in newtons.
* NPZ: ``t_s`` (T,), ``force_N`` (T,) or (T, C), optional ``sample_rate_hz`` (scalar) and per-tick
  ``label_*`` (T,) integer arrays.

NaN / inf policy (``nan_policy``)
---------------------------------
* ``"reject"`` (default): any non-finite force raises :class:`TactileDataError` naming the file, line
  (CSV line number, or NPZ array index) and value.
* ``"mask"``: the sample is kept as invalid in ``Recording.valid`` (False) and its force is filled by
  holding the last valid value of that channel (the first valid value before any valid sample), so that
  a causal encoder never sees the future and no NaN reaches it. ``summary()`` reports masked samples.
Non-finite or non-monotone timestamps are always rejected.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tacbase.atomic_output import atomic_write_with

from .errors import TactileDataError

NAN_POLICIES = ("reject", "mask")
RATE_TOLERANCE = 0.02   # measured vs declared sample rate, relative


@dataclass
class Recording:
    """``t_s`` (T,) s, ``force_N`` (T, C) float32 N, ``valid`` (T,) bool, ``labels`` {name: (T,) int64},
    ``sample_rate_hz`` the declared (or, if none was declared, measured) rate."""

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
        return int(self.t_s.size)

    @property
    def n_channels(self) -> int:
        return int(self.force_N.shape[1])

    @property
    def measured_rate_hz(self) -> float:
        return float(1.0 / np.median(np.diff(self.t_s))) if self.n_samples > 1 else float("nan")

    def summary(self) -> dict:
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
            "labels": sorted(self.labels),
        }


def _err(path, where: str, msg: str) -> TactileDataError:
    return TactileDataError(f"{path}: {where}: {msg}")


def _check_times(path, t: np.ndarray, line_of) -> None:
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        i = int(bad[0])
        raise _err(path, line_of(i), f"timestamp t_s={t[i]!r} is not finite")
    d = np.diff(t)
    bad = np.flatnonzero(d <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise _err(path, line_of(i), f"timestamps not strictly increasing: t_s={t[i]!r} after {t[i - 1]!r}")


def _apply_nan_policy(path, force: np.ndarray, policy: str, line_of,
                      columns) -> tuple[np.ndarray, np.ndarray]:
    if policy not in NAN_POLICIES:
        raise TactileDataError(f"nan_policy={policy!r} must be one of {NAN_POLICIES}")
    finite = np.isfinite(force)
    if finite.all():
        return force, np.ones(force.shape[0], dtype=bool)
    if policy == "reject":
        i, c = (int(v[0]) for v in np.nonzero(~finite))
        raise _err(path, line_of(i), f"non-finite force {columns[c]}={force[i, c]!r} (use nan_policy='mask' "
                   "to mask such samples)")
    valid = finite.all(axis=1)
    if not valid.any():
        raise _err(path, "all samples", "no finite force sample at all")
    out = force.copy()
    for c in range(out.shape[1]):
        ok = finite[:, c]
        idx = np.where(ok, np.arange(out.shape[0]), 0)
        np.maximum.accumulate(idx, out=idx)   # index of the last valid sample at or before each tick
        first = int(np.argmax(ok))
        idx[:first] = first
        out[:, c] = out[idx, c]
    return out, valid


def _check_rate(path, t: np.ndarray, declared: float | None) -> float:
    if t.size < 2:
        raise _err(path, "data", f"need at least 2 samples, got {t.size}")
    measured = 1.0 / float(np.median(np.diff(t)))
    if declared is None:
        return measured
    if not np.isfinite(declared) or declared <= 0:
        raise _err(path, "sample_rate_hz", f"declared rate {declared!r} must be a positive number")
    if abs(measured - declared) > RATE_TOLERANCE * declared:
        raise _err(path, "sample_rate_hz", f"declared {declared:g} Hz but timestamps give {measured:.4g} Hz "
                   f"(tolerance {RATE_TOLERANCE:.0%})")
    return float(declared)


def _read_csv(path: Path, nan_policy: str) -> Recording:
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise TactileDataError(f"{path}: cannot read: {e}") from e
    lines = text.splitlines()
    declared, first = None, 0
    if lines and lines[0].startswith("#"):
        key, _, val = lines[0].lstrip("#").partition("=")
        if key.strip() != "sample_rate_hz":
            raise _err(path, "line 1", f"unknown comment {lines[0]!r} (only '# sample_rate_hz=<rate>')")
        try:
            declared = float(val)
        except ValueError:
            raise _err(path, "line 1", f"sample_rate_hz value {val.strip()!r} is not a number") from None
        first = 1
    rows = list(csv.reader(io.StringIO("\n".join(lines[first:]))))
    if not rows:
        raise _err(path, f"line {first + 1}", "missing header 't_s,force_N'")
    header = [h.strip() for h in rows[0]]
    hline = first + 1
    if len(header) < 2 or header[0] != "t_s":
        raise _err(path, f"line {hline}", f"header {','.join(header)!r} must start with 't_s,force_N'")
    fcols = [h for h in header[1:] if h.startswith("force_N")]
    lcols = [h for h in header[1:] if h.startswith("label_")]
    if len(fcols) + len(lcols) != len(header) - 1:
        bad = [h for h in header[1:] if h not in fcols and h not in lcols]
        raise _err(path, f"line {hline}", f"unknown column(s) {bad} (allowed: force_N, force_N_<k>, label_*)")
    ok_names = ["force_N"] if len(fcols) == 1 else [f"force_N_{k}" for k in range(1, len(fcols) + 1)]
    if header[1: 1 + len(fcols)] != ok_names:
        raise _err(path, f"line {hline}",
                   f"force columns {fcols} must be {ok_names} in this order, right after t_s")
    data = rows[1:]
    if not data:
        raise _err(path, f"line {hline + 1}", "no samples after the header")
    ncol = len(header)
    vals = np.empty((len(data), 1 + len(fcols)))
    labs = np.empty((len(data), len(lcols)), dtype=np.int64)
    for r, row in enumerate(data):
        ln = hline + 1 + r
        if len(row) != ncol:
            raise _err(path, f"line {ln}", f"expected {ncol} values, got {len(row)}: {','.join(row)!r}")
        for c in range(1 + len(fcols)):
            try:
                vals[r, c] = float(row[c])
            except ValueError:
                raise _err(path, f"line {ln}",
                           f"column {header[c]} value {row[c]!r} is not a number") from None
        for c, name in enumerate(lcols):
            s = row[1 + len(fcols) + c].strip()
            try:
                labs[r, c] = int(s)
            except ValueError:
                raise _err(path, f"line {ln}", f"column {name} value {s!r} is not an integer") from None

    def line_of(i):
        return f"line {hline + 1 + i}"

    t = vals[:, 0]
    _check_times(path, t, line_of)
    force, valid = _apply_nan_policy(path, vals[:, 1:], nan_policy, line_of, fcols)
    rate = _check_rate(path, t, declared)
    return Recording(t_s=t, force_N=force, sample_rate_hz=rate, valid=valid, source=str(path),
                     labels={n: labs[:, c] for c, n in enumerate(lcols)}, declared_rate_hz=declared)


def _read_npz(path: Path, nan_policy: str) -> Recording:
    try:
        z = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as e:
        raise TactileDataError(f"{path}: cannot read NPZ: {e}") from e
    with z:
        for k in ("t_s", "force_N"):
            if k not in z.files:
                raise _err(path, "arrays", f"missing array {k!r} (has {sorted(z.files)})")
        t = np.asarray(z["t_s"], dtype=np.float64)
        f = np.asarray(z["force_N"], dtype=np.float64)
        declared = float(z["sample_rate_hz"]) if "sample_rate_hz" in z.files else None
        labels = {k: np.asarray(z[k]) for k in z.files if k.startswith("label_")}
    if t.ndim != 1:
        raise _err(path, "t_s", f"must be 1-D, got shape {t.shape}")
    f = f[:, None] if f.ndim == 1 else f
    if f.ndim != 2 or f.shape[0] != t.size:
        raise _err(path, "force_N", f"shape {f.shape} does not match t_s ({t.size},) (want (T,) or (T, C))")
    for k, v in labels.items():
        if v.shape != t.shape:
            raise _err(path, k, f"shape {v.shape} does not match t_s {t.shape}")
        if not np.issubdtype(v.dtype, np.integer):
            if not (np.all(np.isfinite(v)) and np.all(v == np.round(v))):
                i = int(np.flatnonzero(~np.isfinite(v) | (v != np.round(v)))[0])
                raise _err(path, f"{k}[{i}]", f"label value {v[i]!r} is not an integer")
        labels[k] = v.astype(np.int64)

    def line_of(i):
        return f"index {i}"

    _check_times(path, t, line_of)
    cols = ["force_N"] if f.shape[1] == 1 else [f"force_N[:, {c}]" for c in range(f.shape[1])]
    force, valid = _apply_nan_policy(path, f, nan_policy, line_of, cols)
    rate = _check_rate(path, t, declared)
    return Recording(t_s=t, force_N=force, sample_rate_hz=rate, labels=labels, valid=valid, source=str(path),
                     declared_rate_hz=declared)


def load_recording(path: str | Path, nan_policy: str = "reject") -> Recording:
    """Load and validate a ``.csv`` or ``.npz`` recording (see module docstring)."""
    p = Path(path)
    if nan_policy not in NAN_POLICIES:
        raise TactileDataError(f"nan_policy={nan_policy!r} must be one of {NAN_POLICIES}")
    if not p.is_file():
        raise TactileDataError(f"{p}: no such file")
    suf = p.suffix.lower()
    if suf == ".csv":
        return _read_csv(p, nan_policy)
    if suf == ".npz":
        return _read_npz(p, nan_policy)
    raise TactileDataError(f"{p}: unknown recording format {suf!r} (use .csv or .npz)")


def _atomic_write(path: Path, write) -> None:
    atomic_write_with(path, write)


def save_recording(path: str | Path, rec: Recording) -> None:
    """Write ``rec`` as CSV or NPZ (by suffix), atomically (temp file + os.replace)."""
    p = Path(path)
    suf = p.suffix.lower()
    if suf not in (".csv", ".npz"):
        raise TactileDataError(f"{p}: unknown recording format {suf!r} (use .csv or .npz)")
    if suf == ".npz":
        arrays = {"t_s": rec.t_s, "force_N": rec.force_N[:, 0] if rec.n_channels == 1 else rec.force_N,
                  "sample_rate_hz": np.float64(rec.sample_rate_hz)}
        arrays.update({k: np.asarray(v, np.int64) for k, v in rec.labels.items()})
        _atomic_write(p, lambda fh: np.savez(fh, **arrays))
        return
    fcols = ["force_N"] if rec.n_channels == 1 else [f"force_N_{k}" for k in range(1, rec.n_channels + 1)]
    lnames = sorted(rec.labels)

    def write(fh):
        buf = io.StringIO()
        buf.write(f"# sample_rate_hz={rec.sample_rate_hz:.10g}\n")
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["t_s", *fcols, *lnames])
        for i in range(rec.n_samples):
            w.writerow([f"{rec.t_s[i]:.6f}", *(f"{v:.6g}" for v in rec.force_N[i]),
                        *(int(rec.labels[k][i]) for k in lnames)])
        fh.write(buf.getvalue().encode())

    _atomic_write(p, write)


def resample(rec: Recording, rate_hz: float = 100.0) -> Recording:
    """Resample onto a uniform ``rate_hz`` grid starting at ``t_s[0]``.

    Force: linear interpolation. Labels and validity: zero-order hold of the last original sample at
    or before each new tick (causal: a new tick never takes a label from the future); a new sample is
    invalid if either original neighbour was invalid.
    """
    if not np.isfinite(rate_hz) or rate_hz <= 0:
        raise TactileDataError(f"resample: rate_hz={rate_hz!r} must be > 0")
    t0, t1 = rec.t_s[0], rec.t_s[-1]
    n = int(np.floor((t1 - t0) * rate_hz + 1e-9)) + 1
    t = t0 + np.arange(n) / rate_hz
    f = np.stack([np.interp(t, rec.t_s, rec.force_N[:, c]) for c in range(rec.n_channels)], axis=1)
    prev = np.clip(np.searchsorted(rec.t_s, t, side="right") - 1, 0, rec.n_samples - 1)
    nxt = np.clip(prev + 1, 0, rec.n_samples - 1)
    exact = np.isclose(rec.t_s[prev], t)
    valid = rec.valid[prev] & (exact | rec.valid[nxt])
    labels = {k: v[prev] for k, v in rec.labels.items()}
    return Recording(t_s=t, force_N=f, sample_rate_hz=float(rate_hz), labels=labels, valid=valid,
                     source=rec.source, declared_rate_hz=float(rate_hz))


def from_arrays(force_N: np.ndarray, labels: dict[str, np.ndarray] | None = None,
                sample_rate_hz: float = 100.0) -> Recording:
    """Wrap a generated stream (T,) or (T, C) as a recording with t_s = k / rate."""
    f = np.asarray(force_N)
    t = np.arange(f.shape[0]) / float(sample_rate_hz)
    return Recording(t_s=t, force_N=f, sample_rate_hz=float(sample_rate_hz), labels=dict(labels or {}),
                     declared_rate_hz=float(sample_rate_hz))
