import subprocess
import sys

import numpy as np
import pytest

from tactile_data import Recording, TactileDataError, load_recording, resample, save_recording
from tactile_data.recordings import from_arrays


def _write(p, text):
    p.write_text(text)
    return p


def test_roundtrip_npz_and_csv(tmp_path):
    f = np.stack([np.sin(np.arange(300) / 10), np.cos(np.arange(300) / 7)], 1).astype(np.float32)
    rec = from_arrays(f, {"label_count": np.arange(300) // 100})
    for suf in (".npz", ".csv"):
        p = tmp_path / f"r{suf}"
        save_recording(p, rec)
        back = load_recording(p)
        assert back.n_channels == 2 and back.n_samples == 300
        np.testing.assert_allclose(back.force_N, f, atol=1e-5)
        np.testing.assert_array_equal(back.labels["label_count"], rec.labels["label_count"])
        assert back.declared_rate_hz == pytest.approx(100.0)
    assert not list(tmp_path.glob("*.tmp"))


def test_errors_name_file_line_value(tmp_path):
    p = _write(tmp_path / "a.csv", "t_s,force_N\n0.00,0.1\n0.01,0.2\n0.01,0.3\n")
    with pytest.raises(TactileDataError, match=r"a\.csv: line 4: .*not strictly increasing.*0\.01"):
        load_recording(p)
    p = _write(tmp_path / "b.csv", "t_s,force_N\n0.00,0.1\n0.01,abc\n")
    with pytest.raises(TactileDataError, match=r"b\.csv: line 3: column force_N value 'abc'"):
        load_recording(p)
    p = _write(tmp_path / "c.csv", "t_s,torque\n0,1\n")
    with pytest.raises(TactileDataError, match=r"line 1.*torque"):
        load_recording(p)
    p = _write(tmp_path / "d.csv", "# sample_rate_hz=200\nt_s,force_N\n0,1\n0.01,1\n0.02,1\n")
    with pytest.raises(TactileDataError, match=r"declared 200 Hz but timestamps give 100 Hz"):
        load_recording(p)
    p = _write(tmp_path / "e.csv", "t_s,force_N\n0,1\n0.01,inf\n0.02,1\n")
    with pytest.raises(TactileDataError, match=r"line 3: non-finite force force_N=inf"):
        load_recording(p)
    np.savez(tmp_path / "f.npz", t_s=np.arange(3) / 100.0, force_N=np.ones(4))
    with pytest.raises(TactileDataError, match=r"f\.npz: force_N: shape"):
        load_recording(tmp_path / "f.npz")


def test_nan_mask_policy_holds_last_valid(tmp_path):
    p = _write(tmp_path / "m.csv", "t_s,force_N\n0,nan\n0.01,1.0\n0.02,nan\n0.03,3.0\n")
    rec = load_recording(p, nan_policy="mask")
    np.testing.assert_array_equal(rec.valid, [False, True, False, True])
    np.testing.assert_allclose(rec.force_N[:, 0], [1.0, 1.0, 1.0, 3.0])
    assert rec.summary()["masked_samples"] == 2


def test_resample_to_100hz():
    t = np.arange(0, 2.0, 1 / 250.0)
    rec = Recording(t_s=t, force_N=np.sin(2 * np.pi * t), sample_rate_hz=250.0,
                    labels={"label_count": (t >= 1.0).astype(int)})
    r = resample(rec, 100.0)
    assert r.measured_rate_hz == pytest.approx(100.0)
    np.testing.assert_allclose(r.force_N[:, 0], np.sin(2 * np.pi * r.t_s), atol=2e-3)
    # labels are causal: the count becomes 1 at the first new tick at or after t = 1 s
    assert r.t_s[np.argmax(r.labels["label_count"])] == pytest.approx(1.0)


def test_data_check_cli(tmp_path):
    p = tmp_path / "ep.npz"
    run = [sys.executable, "-m", "tacmamba", "data"]
    r = subprocess.run(run + ["generate", "--task", "cloth", "--ticks", "1000", "--out", str(p)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    r = subprocess.run(run + ["check", str(p)], capture_output=True, text=True)
    assert r.returncode == 0 and "measured 100 Hz" in r.stdout and "masked samples: 0" in r.stdout
    bad = _write(tmp_path / "bad.csv", "t_s,force_N\n0,1\n-1,2\n")
    r = subprocess.run(run + ["check", str(bad)], capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.startswith("error:") and "line 3" in r.stderr
    assert "Traceback" not in r.stderr
