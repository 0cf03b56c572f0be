"""NativeStep (firmware_sim.native_step): the generated integer C built with the host cc, bit-exact with the numpy
ReferenceStep over a 2000-tick stream, with the ReferenceStep call shape; the cache and the no-compiler fallback."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_sim.cross_build import have_host_gcc
from integer_step import KernelInputError, ReferenceStep, quantize_input
from tactile_data import GeneratorConfig, generate_batch

needs_cc = pytest.mark.skipif(not have_host_gcc(), reason="host C compiler missing")


@pytest.fixture
def cache(tmp_path, monkeypatch):
    from firmware_sim.native_step import CACHE_ENV

    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    return tmp_path / "cache"


@needs_cc
def test_native_step_bit_exact_with_reference_over_2000_ticks(default_image, cache):
    from firmware_sim.native_step import NativeStep

    x, _ = generate_batch(GeneratorConfig(task="button", length_ticks=2000), 1, 5)
    xq = quantize_input(x[0])
    native, ref = NativeStep(default_image), ReferenceStep(default_image)
    sn, sr = native.init_state(1), ref.init_state(1)
    feats_n, feats_r = [], []
    for t in range(xq.shape[0]):
        fn, sn = native.step(xq[t:t + 1], sn)
        fr, sr = ref.step(xq[t:t + 1], sr)
        feats_n.append(fn.copy())
        feats_r.append(fr)
    fn_all, fr_all = np.concatenate(feats_n), np.concatenate(feats_r)
    mism = np.flatnonzero((fn_all != fr_all).any(axis=1))
    assert mism.size == 0, f"native step differs from ReferenceStep at ticks {mism[:10]}"
    assert np.unique(fn_all[:, 0]).size > 50
    assert np.array_equal(sn.revin, sr.revin)
    assert all(np.array_equal(a, b) for a, b in zip(sn.ssm + sn.conv, sr.ssm + sr.conv))


@needs_cc
def test_same_call_shape_state_untouched_batch_and_foreign_state(default_image, cache):
    from firmware_sim.native_step import NativeStep

    native, ref = NativeStep(default_image), ReferenceStep(default_image)
    xq = quantize_input(np.array([[0.5], [3.0], [-1.0]]))
    st = ref.init_state(3)                        # a numpy kernel's state is accepted (packed)
    for _ in range(3):
        fn, sn = native.step(xq, st)
        fr, sr = ref.step(xq, st)
        assert fn.shape == (3, native.n_out) and fn.dtype == np.int16 and np.array_equal(fn, fr)
        st = sr
    before = [a.copy() for a in sn.ssm]
    native.step(xq, sn)                           # the given state is never modified
    assert all(np.array_equal(a, b) for a, b in zip(before, sn.ssm))
    with pytest.raises(KernelInputError, match="21-bit"):
        native.step(np.array([[1 << 20]], np.int64), native.init_state(1))
    with pytest.raises(KernelInputError, match="shape"):
        native.step(np.zeros((1, 2), np.int32), native.init_state(1))


@needs_cc
def test_returned_states_are_integer_states_that_read_write_copy_and_branch(default_image, cache):
    import copy
    import pickle

    from firmware_sim.native_step import NativeStep
    from integer_step import IntegerState

    native, ref = NativeStep(default_image), ReferenceStep(default_image)
    xq = quantize_input(np.array([[0.4], [2.5], [-0.7], [1.1], [0.0], [3.3]]))
    sn, sr = native.init_state(1), ref.init_state(1)
    for t in range(4):
        _, sn = native.step(xq[t:t + 1], sn)
        _, sr = ref.step(xq[t:t + 1], sr)
    assert isinstance(sn, IntegerState) and sn.revin.shape == (native.C, 4) and len(sn.conv) == native.n_layers
    assert np.array_equal(sn.revin, sr.revin) and all(np.array_equal(a, b) for a, b in
                                                      zip(sn.conv + sn.ssm, sr.conv + sr.ssm))
    # an older state steps again (branching) with the same integers
    f1, _ = native.step(xq[4:5], sn)
    f2, _ = native.step(xq[5:6], sn)
    assert np.array_equal(f1, ref.step(xq[4:5], sr)[0]) and np.array_equal(f2, ref.step(xq[5:6], sr)[0])
    # copies are plain, independent IntegerStates
    for c in (sn.copy(), pickle.loads(pickle.dumps(sn)), copy.deepcopy(sn)):
        assert type(c) is IntegerState and np.array_equal(c.ssm[1], sn.ssm[1]) and c.ssm[1] is not sn.ssm[1]
    # writes into the arrays and assigned arrays are what the next step reads
    sn.ssm[0][:] = 7
    sr.ssm[0][:] = 7
    sn.conv[1] = np.full_like(sr.conv[1], -3)
    sr.conv[1] = np.full_like(sr.conv[1], -3)
    sn.revin = sr.revin.copy()
    fn, sn2 = native.step(xq[4:5], sn)
    fr, sr2 = ref.step(xq[4:5], sr)
    assert np.array_equal(fn, fr) and all(np.array_equal(a, b) for a, b in zip(sn2.ssm + sn2.conv, sr2.ssm + sr2.conv))
    assert np.all(sn.ssm[0] == 7) and np.all(sn.conv[1] == -3)          # the given state untouched
    with pytest.raises(KernelInputError, match="state does not match"):
        native.step(xq[:1], IntegerState(np.zeros((1, 3), np.int64), sr.conv, sr.ssm))


@needs_cc
def test_host_cpu_build_is_keyed_and_the_portable_build_gives_the_same_integers(default_image, cache, monkeypatch):
    from firmware_sim import native_step

    tuned = native_step.NativeStep(default_image)
    monkeypatch.setattr(native_step, "host_cpu_flags", lambda cc: ((), "portable"))
    portable = native_step.NativeStep(default_image)
    assert portable.library != tuned.library
    xq = quantize_input(generate_batch(GeneratorConfig(task="button", length_ticks=500), 1, 3)[0][0])
    sa, sb = tuned.init_state(1), portable.init_state(1)
    for t in range(xq.shape[0]):
        fa, sa = tuned.step(xq[t:t + 1], sa)
        fb, sb = portable.step(xq[t:t + 1], sb)
        assert np.array_equal(fa, fb)


@needs_cc
def test_library_is_cached_by_image_and_source(default_image, tiny_image, cache):
    from firmware_sim.native_step import NativeStep

    a, b, c = NativeStep(default_image), NativeStep(default_image), NativeStep(tiny_image)
    assert a.library == b.library and a.library.parent.parent == cache
    assert c.library != a.library
    assert not [p for p in cache.iterdir() if p.name.startswith(".build-")]    # no build leftovers


def test_no_compiler_falls_back_with_one_note_or_a_named_error(default_image, cache, monkeypatch, capsys):
    from firmware_sim import native_step

    monkeypatch.setattr(native_step, "host_compiler", lambda: None)
    with pytest.raises(native_step.NativeStepUnavailable, match="no C compiler"):
        native_step.load_step(default_image, native=True)
    step = native_step.load_step(default_image)
    assert isinstance(step, ReferenceStep)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "numpy integer step" in err


@needs_cc
def test_host_tick_kernel_uses_the_native_step_with_the_same_integers(default_image, cache):
    from firmware_sim.tick_kernels import ReferenceTickKernel

    fast, numpy_k = ReferenceTickKernel(default_image, native=None), ReferenceTickKernel(default_image)
    assert fast.name.startswith("native") and numpy_k.name == "numpy integer reference"
    fast.reset()
    numpy_k.reset()
    for v in (np.arange(40) * 997) % 40000:
        assert np.array_equal(fast.tick(int(v)).out, numpy_k.tick(int(v)).out)


def test_unwritable_cache_is_a_named_error(default_image, tmp_path, monkeypatch):
    from firmware_sim import native_step

    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    monkeypatch.setenv(native_step.CACHE_ENV, str(blocker / "cache"))
    monkeypatch.setattr(native_step, "host_compiler", lambda: "cc")
    with pytest.raises(native_step.NativeStepUnavailable, match=native_step.CACHE_ENV):
        native_step.NativeStep(default_image)
