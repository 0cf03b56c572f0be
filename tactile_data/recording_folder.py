"""A folder of recordings as a dataset: one ``.csv`` / ``.npz`` episode per file, labelled when it has
``label_count``. Every file goes through the one validation layer (:func:`tactile_data.recordings.load_recording`);
a bad file is reported by name with its error, never skipped silently.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .errors import TactileDataError
from .recordings import Recording, load_recording

RECORDING_SUFFIXES = (".csv", ".npz")
MAX_FOLDER_FILES = 100_000


@dataclass
class FolderEntry:
    """One file of a recording folder: its path and either the loaded recording or the error that refused it."""

    path: Path
    recording: Recording | None = None
    error: TactileDataError | None = None


def recording_files(directory: str | Path) -> list[Path]:
    """The ``.csv`` / ``.npz`` files directly in `directory`, sorted by name (hidden files excluded)."""
    d = Path(directory)
    if not d.is_dir():
        raise TactileDataError(f"{d}: not a directory")
    files = sorted(p for p in d.iterdir()
                   if p.is_file() and p.suffix.lower() in RECORDING_SUFFIXES and not p.name.startswith("."))
    if not files:
        raise TactileDataError(f"{d}: no recordings (expected .csv or .npz files, one episode each)")
    if len(files) > MAX_FOLDER_FILES:
        raise TactileDataError(f"{d}: {len(files)} recordings, more than the limit of {MAX_FOLDER_FILES}")
    return files


def load_folder(directory: str | Path, nan_policy: str = "reject", timing_policy: str = "reject") -> list[FolderEntry]:
    """Every recording of `directory`, validated; a refused file keeps its :class:`TactileDataError`."""
    entries = []
    for p in recording_files(directory):
        try:
            entries.append(FolderEntry(p, recording=load_recording(p, nan_policy, timing_policy)))
        except TactileDataError as exc:
            entries.append(FolderEntry(p, error=exc))
    return entries


def folder_table_rows(entries: list[FolderEntry]) -> list[list[str]]:
    """One row per file: file, status, samples, duration [s], rate [Hz], channels, labelled, masked (NaN) samples,
    gaps, force range [N]."""
    rows = []
    for e in entries:
        if e.recording is None:
            rows.append([e.path.name, "BAD", "-", "-", "-", "-", "-", "-", "-", "-"])
            continue
        s = e.recording.summary()
        rows.append([e.path.name, "ok", str(s["samples"]), f"{s['duration_s']:.2f}", f"{s['measured_rate_hz']:.4g}",
                     str(s["channels"]), "yes" if "label_count" in s["labels"] else "no", str(s["masked_samples"]),
                     str(s["gaps"]), f"[{s['force_min_N']:.4g}, {s['force_max_N']:.4g}]"])
    return rows


FOLDER_TABLE_HEADERS = ("file", "status", "samples", "duration s", "rate Hz", "channels", "labelled", "masked",
                        "gaps", "force N")
