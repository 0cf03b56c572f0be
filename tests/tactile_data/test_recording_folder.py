"""A folder of recordings as a dataset: every file validated, bad ones kept with their error."""

import numpy as np
import pytest

from tactile_data import TactileDataError
from tactile_data.recording_folder import folder_table_rows, load_folder, recording_files
from tactile_data.recordings import from_arrays, save_recording


def test_folder_lists_validates_and_tabulates(tmp_path):
    save_recording(tmp_path / "b.csv", from_arrays(np.ones(300), {"label_count": np.zeros(300, int)}))
    save_recording(tmp_path / "a.npz", from_arrays(np.ones(200)))
    (tmp_path / "c.npz").write_bytes(b"junk")
    (tmp_path / "notes.txt").write_text("ignored")
    (tmp_path / ".hidden.npz").write_bytes(b"ignored")
    assert [p.name for p in recording_files(tmp_path)] == ["a.npz", "b.csv", "c.npz"]
    entries = load_folder(tmp_path)
    assert [e.error is None for e in entries] == [True, True, False]
    assert "c.npz" in str(entries[2].error)
    rows = folder_table_rows(entries)
    assert rows[0][:3] == ["a.npz", "ok", "200"] and rows[0][6] == "no"
    assert rows[1][6] == "yes" and rows[2][1] == "BAD"


def test_empty_or_missing_folder_is_named(tmp_path):
    with pytest.raises(TactileDataError, match="no recordings"):
        recording_files(tmp_path)
    with pytest.raises(TactileDataError, match="not a directory"):
        recording_files(tmp_path / "missing")
