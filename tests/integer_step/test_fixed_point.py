"""Integer primitives and tables of QUANTIZATION.md against exact Python integer / float64 arithmetic."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from integer_step.errors import QuantizationError
from integer_step.fixed_point import div_round, div_round_shl, isqrt, mulshift, quantize_multiplier, rshift_round
from integer_step.lut import LN2, exp2_table, exp2neg_q30, log1px_table, sigmoid_q15, sigmoid_table, softplus_q26


@settings(max_examples=300, deadline=None)
@given(st.integers(-(2**55), 2**55), st.integers(0, 40))
def test_rshift_round_is_floor_of_half_up(v, s):
    expect = v if s == 0 else (v + (1 << (s - 1))) >> s
    assert int(rshift_round(np.int64(v), s)) == expect
    if s:
        assert expect == math.floor(v / 2**s + 0.5) or abs(v) > 2**52   # float check only where exact


@settings(max_examples=300, deadline=None)
@given(st.integers(-(2**40), 2**40), st.integers(1, 2**30))
def test_div_round_half_away(a, b):
    q = (abs(a) + b // 2) // b
    assert int(div_round(np.int64(a), np.int64(b))) == (-q if a < 0 else q)


@settings(max_examples=300, deadline=None)
@given(st.integers(-(2**45), 2**45), st.integers(0, 30), st.integers(1, 2**30))
def test_div_round_shl_equals_exact(a, k, b):
    assume((abs(a) << k) // b < 2**62)          # the spec's precondition: the result fits int64
    n = abs(a) << k
    q = (n + b // 2) // b
    assert int(div_round_shl(np.int64(a), k, np.int64(b))) == (-q if a < 0 else q)


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**62 - 1))
def test_isqrt_exact(n):
    assert int(isqrt(np.int64(n))) == math.isqrt(n)


@settings(max_examples=200, deadline=None)
@given(st.floats(1e-12, 1e3), st.sampled_from([15, 31]))
def test_quantize_multiplier_precision(r, bits):
    m, s = quantize_multiplier(r, bits)      # ratios up to 2^(bits-2) are right shifts
    assert 1 <= s <= 62
    if s < 62:
        assert 2 ** (bits - 1) <= m < 2**bits
        assert abs(m / 2**s - r) <= r * 2.0 ** -(bits - 1)


def test_quantize_multiplier_rejects_huge_and_negative():
    with pytest.raises(QuantizationError, match="too large"):
        quantize_multiplier(2.0**40, 31, "big")
    with pytest.raises(QuantizationError, match="finite"):
        quantize_multiplier(-1.0)


def test_mulshift_matches_real_ratio():
    m, s = quantize_multiplier(0.0123, 31)
    a = np.arange(-30000, 30000, 7, dtype=np.int64)
    np.testing.assert_allclose(mulshift(a, m, s), np.round(a * 0.0123), atol=1)


def test_sigmoid_table_interpolation_error():
    s_v = 16.0 / 32767
    mp, sp = quantize_multiplier(s_v * 16 * 65536)
    v = np.arange(-32768, 32768, dtype=np.int64)
    got = sigmoid_q15(v, mp, sp, sigmoid_table()) / 32768.0
    assert np.abs(got - 1 / (1 + np.exp(-v * s_v))).max() < 8e-5


def test_exp2_table_error_and_slow_decays():
    t = np.round(np.linspace(0, 12, 50001) * 2**24).astype(np.int64)
    got = exp2neg_q30(t, exp2_table()) / 2.0**30
    assert np.abs(got - 2.0 ** (-t / 2.0**24)).max() < 1e-6
    # a slow mode, Delta |A| = 1e-4: 1 - dA must be right to < 0.2 %
    tq = np.int64(round(1e-4 / LN2 * 2**24))
    one_minus = 1 - exp2neg_q30(tq, exp2_table()) / 2.0**30
    assert abs(one_minus / -math.expm1(-1e-4) - 1) < 2e-3


def test_softplus_relative_error_down_to_slow_deltas():
    s_v = 12.0 / 32767
    mt, st_ = quantize_multiplier(s_v * 2**24 / LN2)
    mv, sv = quantize_multiplier(s_v * 2**26)
    v = np.arange(-26000, 32768, dtype=np.int64)      # softplus from ~7e-5 up to 12
    got = softplus_q26(v, [mt, st_, mv, sv], exp2_table(), log1px_table()) / 2.0**26
    ref = np.logaddexp(0, v * s_v)
    assert (np.abs(got - ref) / ref).max() < 2e-3
    assert np.abs(got - ref).max() < 2e-6
