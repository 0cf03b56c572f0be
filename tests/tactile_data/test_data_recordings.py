"""Recordings: round trips, resampling, and the one validation layer against malformed and hostile files."""

import io
import os
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tactile_data import Recording, TactileDataError, load_recording, load_ticks, resample, save_recording
from tactile_data.recording_validation import MAX_LABEL, MAX_TICKS
from tactile_data.recordings import from_arrays
from tests.byte_corruption import corrupt

T = np.arange(200) / 100.0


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


def test_csv_errors_name_file_line_value(tmp_path):
    cases = [
        ("t_s,force_N\n0.00,0.1\n0.01,0.2\n0.01,0.3\n", r"a\.csv: line 4: duplicate timestamp.*0\.01"),
        ("t_s,force_N\n0.02,0.1\n0.01,0.2\n", r"line 3: time goes backwards"),
        ("t_s,force_N\n0.00,0.1\n0.01,abc\n", r"line 3: column force_N value 'abc'"),
        ("t_s,torque\n0,1\n", r"line 1.*torque"),
        ("# sample_rate_hz=200\nt_s,force_N\n0,1\n0.01,1\n0.02,1\n", r"declared 200 Hz but timestamps give 100 Hz"),
        ("t_s,force_N\n0,1\n0.01,inf\n0.02,1\n", r"line 3: non-finite force force_N=inf"),
        ("t_s,force_N\n", r"line 2: no samples after the header"),
        ("", r"missing header"),
        ("t_s,force_N\n0.0," + "1" * 200_000 + "\n", r"line 2"),
        ("t_s,force_N,label_count\n0,1,-1\n0.01,1,0\n",
         rf"label_count value -1: expected an integer in \[0, {MAX_LABEL}\]"),
        ("t_s,force_N,label_count\n0,1,100000000000000000000000\n0.01,1,0\n", r"label_count value 1000"),
        ("t_s,force_N\n0,1e300\n0.01,1\n", r"line 2: force force_N=1e\+300 N: expected \|force\| <= 1e\+06"),
    ]
    for text, needle in cases:
        p = _write(tmp_path / "a.csv", text)
        with pytest.raises(TactileDataError, match=needle):
            load_recording(p)
    p = tmp_path / "junk.csv"
    p.write_bytes(os.urandom(64) + b"\xff\xfe")
    with pytest.raises(TactileDataError, match="not a text CSV"):
        load_recording(p)


def _npz(p, **arrays):
    np.savez(p, **arrays)
    return p


NPZ_CASES = [
    ("nan force", dict(t_s=T, force_N=np.where(np.arange(200) == 50, np.nan, 1.0)), r"index 50: non-finite force"),
    ("float32 overflow", dict(t_s=T, force_N=np.full(200, 1e300)), r"index 0: force force_N=1e\+300 N"),
    ("complex force", dict(t_s=T, force_N=np.ones(200) * (1 + 1j)), r"force_N: dtype complex128 is not a real"),
    ("time backwards", dict(t_s=T[::-1].copy(), force_N=np.ones(200)), r"index 1: time goes backwards"),
    ("duplicates", dict(t_s=np.repeat(T[:100], 2), force_N=np.ones(200)), r"index 1: duplicate timestamp"),
    ("1000 s gap", dict(t_s=np.concatenate([T[:100], T[100:] + 1000]), force_N=np.ones(200)),
     r"index 100: gap of 1000\.01 s"),
    ("jitter 1-19 ms", dict(t_s=np.cumsum(np.tile([0.001, 0.019], 100)), force_N=np.ones(200)),
     r"index 2: interval 0\.001 s .* deviates from the sample period 0\.019 s"),
    ("zero channels", dict(t_s=T, force_N=np.ones((200, 0))), r"force_N: 0 channels: expected 1 \.\. 64"),
    ("negative labels", dict(t_s=T, force_N=np.ones(200), label_count=-np.ones(200, np.int64)),
     r"label_count at index 0: label value -1"),
    ("1e30 labels", dict(t_s=T, force_N=np.ones(200), label_count=np.full(200, 1e30)),
     r"label_count at index 0: label value 1e\+30"),
    ("rate wrong shape", dict(t_s=T, force_N=np.ones(200), sample_rate_hz=np.ones(3)),
     r"sample_rate_hz: shape \(3,\): expected a scalar"),
    ("5 samples over 2e5 s", dict(t_s=np.linspace(0, 2e5, 5), force_N=np.ones(5)),
     r"sample_rate_hz: 2e-05 Hz .*expected 1 \.\. 10000 Hz"),
    ("text force", dict(t_s=T, force_N=np.array(["1"] * 200)), r"force_N: dtype <U1 is not a real"),
    ("missing force", dict(t_s=T), r"missing array 'force_N'"),
]


@pytest.mark.parametrize("label,arrays,needle", NPZ_CASES, ids=[c[0] for c in NPZ_CASES])
def test_npz_errors_name_file_index_value(tmp_path, label, arrays, needle):
    p = _npz(tmp_path / "r.npz", **arrays)
    with pytest.raises(TactileDataError, match=r"r\.npz: .*" + needle):
        load_recording(p)


def _member_with_header(shape, dtype="<f8", data=b"") -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": dtype, "fortran_order": False, "shape": shape})
    return buf.getvalue() + data


def test_hostile_npz_files_are_refused_before_loading(tmp_path):
    p = tmp_path / "r.npz"
    with zipfile.ZipFile(p, "w") as zf:
        zf.writestr("t_s.npy", _member_with_header((10 ** 12,)))
        zf.writestr("force_N.npy", _member_with_header((10 ** 12,)))
    with pytest.raises(TactileDataError, match=r"header claims shape \(1000000000000,\)"):
        load_recording(p)
    with zipfile.ZipFile(p, "w") as zf:
        zf.writestr("t_s.npy", _member_with_header((200,), data=T.tobytes()))
        zf.writestr("force_N.npy", _member_with_header((400,), data=T.tobytes()))
    with pytest.raises(TactileDataError, match=r"force_N: header claims shape \(400,\).*holds 1600 data bytes"):
        load_recording(p)
    np.savez(p, t_s=T, force_N=np.array([object()] * 200))
    with pytest.raises(TactileDataError, match="Python objects"):
        load_recording(p)
    np.save(tmp_path / "a.npy", np.ones(10))
    os.replace(tmp_path / "a.npy", p)
    with pytest.raises(TactileDataError, match=r"\.npy array renamed \.npz"):
        load_recording(p)
    for data in (b"", os.urandom(4096)):
        p.write_bytes(data)
        with pytest.raises(TactileDataError, match="not an .npz archive"):
            load_recording(p)


def test_truncated_and_bit_flipped_npz(tmp_path):
    good = _npz(tmp_path / "g.npz", t_s=T, force_N=np.ones(200))
    blob = good.read_bytes()
    p = tmp_path / "r.npz"
    p.write_bytes(blob[: len(blob) // 2])
    with pytest.raises(TactileDataError, match="r.npz"):
        load_recording(p)
    np.savez_compressed(good, t_s=T, force_N=np.ones(200))
    blob = bytearray(good.read_bytes())
    blob[60] ^= 0xFF   # inside the first member's compressed data
    p.write_bytes(bytes(blob))
    with pytest.raises(TactileDataError, match="corrupted .npz archive"):
        load_recording(p)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data(), compressed=st.booleans())
def test_fuzzed_npz_bytes_give_tactile_data_errors_only(tmp_path, data, compressed):
    p = tmp_path / "fuzz.npz"
    (np.savez_compressed if compressed else np.savez)(p, t_s=T, force_N=np.sin(T), label_count=(T > 1).astype(int))
    blob = bytearray(p.read_bytes())
    blob = corrupt(data, blob)
    p.write_bytes(bytes(blob))
    try:
        load_recording(p)
    except TactileDataError:
        pass


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=st.text(max_size=300))
def test_fuzzed_csv_text_gives_tactile_data_errors_only(tmp_path, text):
    p = tmp_path / "fuzz.csv"
    p.write_text("t_s,force_N,label_count\n0,1,0\n" + text, encoding="utf-8", errors="surrogatepass")
    try:
        load_recording(p)
    except TactileDataError:
        pass


def test_nan_mask_policy_holds_last_valid(tmp_path):
    p = _write(tmp_path / "m.csv", "t_s,force_N\n0,nan\n0.01,1.0\n0.02,nan\n0.03,3.0\n")
    rec = load_recording(p, nan_policy="mask")
    np.testing.assert_array_equal(rec.valid, [False, True, False, True])
    np.testing.assert_allclose(rec.force_N[:, 0], [1.0, 1.0, 1.0, 3.0])
    assert rec.summary()["masked_samples"] == 2


def test_timing_mask_policy_resamples_and_masks_gaps(tmp_path):
    t = np.concatenate([np.arange(100), np.arange(100) + 150]) / 100.0
    p = _npz(tmp_path / "gap.npz", t_s=t, force_N=np.ones(200))
    rec = load_recording(p, timing_policy="mask")
    assert rec.gaps == 1 and not rec.uniform
    ticks = load_ticks(p, 100.0, 1, timing_policy="mask")
    assert ticks.n_samples == 250 and ticks.uniform
    # ticks 100..149 lie inside the gap: kept as invalid, never silently interpolated as data
    np.testing.assert_array_equal(np.flatnonzero(~ticks.valid), np.arange(100, 150))
    jitter = _npz(tmp_path / "jit.npz", t_s=np.cumsum(np.tile([0.008, 0.012], 100)), force_N=np.ones(200))
    assert load_ticks(jitter, 100.0, timing_policy="mask").valid.all()


def test_resampled_length_is_bounded_before_allocating(tmp_path):
    rec = Recording(t_s=np.array([0.0, 0.01, 0.02, 0.03, 2e5]), force_N=np.ones(5), sample_rate_hz=100.0)
    with pytest.raises(TactileDataError, match=f"more than the limit of {MAX_TICKS} ticks"):
        resample(rec, 100.0)


def test_resample_to_100hz():
    t = np.arange(0, 2.0, 1 / 250.0)
    rec = Recording(t_s=t, force_N=np.sin(2 * np.pi * t), sample_rate_hz=250.0,
                    labels={"label_count": (t >= 1.0).astype(int)})
    r = resample(rec, 100.0)
    assert r.measured_rate_hz == pytest.approx(100.0)
    np.testing.assert_allclose(r.force_N[:, 0], np.sin(2 * np.pi * r.t_s), atol=2e-3)
    # labels are causal: the count becomes 1 at the first new tick at or after t = 1 s
    assert r.t_s[np.argmax(r.labels["label_count"])] == pytest.approx(1.0)


def test_load_ticks_refuses_a_channel_mismatch(tmp_path):
    p = _npz(tmp_path / "two.npz", t_s=T, force_N=np.ones((200, 2)))
    with pytest.raises(TactileDataError, match="2 channel"):
        load_ticks(p, 100.0, n_channels=1)
