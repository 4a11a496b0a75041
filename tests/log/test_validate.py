"""The validation policy applied on every read (bad values, time base, units)."""
from __future__ import annotations

import numpy as np
import pytest

from dbbkit.errors import LogValidationError
from dbbkit.log.model import Metadata, ServoLog
from dbbkit.log.validate import PERIOD_TOLERANCE, _median_near, timing, validate_log


def _log(t, **cols) -> ServoLog:
    t = np.asarray(t, dtype=float)
    base = {"t": t, "x_cmd": np.zeros_like(t), "x_fb": np.zeros_like(t)}
    base.update(cols)
    meta = base.pop("meta", {})
    return ServoLog(columns=base, metadata=Metadata.from_mapping(meta))


T = np.arange(10) * 1e-3


def test_a_clean_log_passes_without_warnings():
    log = validate_log(_log(T, meta={"sample_period_s": 1e-3}))
    assert log.warnings == ()


def test_required_columns():
    with pytest.raises(LogValidationError, match="'x_fb' is missing") as info:
        validate_log(ServoLog(columns={"t": T, "x_cmd": T}))
    assert info.value.field == "x_fb"
    with pytest.raises(LogValidationError, match="'t' is missing"):
        validate_log(ServoLog(columns={"x_cmd": T, "x_fb": T}))
    with pytest.raises(LogValidationError, match="no axis"):
        validate_log(ServoLog(columns={"t": T, "x_vel": T}))


def test_lengths_and_sample_count():
    with pytest.raises(LogValidationError, match="'x_fb' has 9 samples") as info:
        validate_log(_log(T, x_fb=np.zeros(9)))
    assert info.value.field == "x_fb"
    with pytest.raises(LogValidationError, match="at least 2"):
        validate_log(_log(T[:1]))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_names_column_and_sample(bad):
    x = np.zeros(10)
    x[6] = bad
    with pytest.raises(LogValidationError, match="at sample 7") as info:
        validate_log(_log(T, x_fb=x))
    assert info.value.field == "x_fb"


def test_time_must_strictly_increase():
    t = T.copy()
    t[4] = t[3]
    with pytest.raises(LogValidationError, match="duplicate timestamp at sample 5"):
        validate_log(_log(t))
    t = T.copy()
    t[4] = t[3] - 1e-4
    with pytest.raises(LogValidationError, match="decreasing timestamp at sample 5"):
        validate_log(_log(t))


def test_time_jump_is_error_unless_allowed():
    t = np.concatenate([T[:5], T[5:] + 3e-3])  # 3 samples missing after sample 5
    with pytest.raises(LogValidationError, match="about 3 sample") as info:
        validate_log(_log(t))
    assert info.value.field == "t"
    log = validate_log(_log(t), allow_time_jumps=True)
    assert len(log.warnings) == 1 and "first at sample 6" in log.warnings[0]
    tb = timing(t, 1e-3)
    assert (tb.jumps, tb.dropped_samples, tb.first_jump_sample) == (1, 3, 6)


def test_jitter_is_reported():
    rng = np.random.default_rng(1)
    t = np.arange(1000) * 1e-3 + rng.uniform(-5e-5, 5e-5, 1000)  # +-5 % jitter
    log = validate_log(_log(t))
    assert len(log.warnings) == 1 and "jitter" in log.warnings[0]
    tb = timing(t, 1e-3)
    assert 5e-5 < tb.jitter_max_s <= 1e-4 and tb.jumps == 0
    assert tb.jitter_rms_s == pytest.approx(1e-4 / np.sqrt(6), rel=0.15)  # diff of 2 uniforms


def test_metadata_period_must_match_time_base():
    with pytest.raises(LogValidationError, match="disagrees") as info:
        validate_log(_log(T, meta={"sample_period_s": 2e-3}))
    assert info.value.field == "sample_period_s"


@pytest.mark.parametrize("key,value,match", [
    ("feed_mm_min", 0, "> 0"), ("radius_mm", -1, "> 0"), ("direction", "left", "one of"),
    ("feed_mm_min", "fast", "number"), ("test", "wobble", "one of"),
    ("center_x_mm", "nan", "finite")])
def test_metadata_types_and_ranges(key, value, match):
    with pytest.raises(LogValidationError, match=match) as info:
        Metadata.from_mapping({key: value})
    assert info.value.field == key


def _timing_reference(t, period_s=None):
    """The time-base figures computed the plain way (full-length temporaries, BLAS dot)."""
    dt = np.diff(t)
    median = float(np.median(dt))
    ref = float(period_s) if period_s is not None else median
    jumps = np.flatnonzero(dt > 1.5 * ref)
    dropped = int(np.round(dt[jumps] / ref).sum() - jumps.size) if jumps.size else 0
    dev = np.delete(dt, jumps) - ref
    jmax = float(max(dev.max(), -dev.min())) if dev.size else 0.0
    rms = float(np.sqrt(dev @ dev / dev.size)) if dev.size else 0.0
    return median, ref, jmax, rms, int(jumps.size), dropped, \
        (int(jumps[0]) + 2 if jumps.size else None)


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.extra.numpy import arrays  # noqa: E402


@st.composite
def _time_bases(draw):
    """Increasing time bases: regular steps with jitter, gaps, long runs (several of the
    jitter's blocks) and odd or even step counts."""
    n = draw(st.integers(2, 200_000)) if draw(st.booleans()) else draw(st.integers(2, 60))
    period = draw(st.sampled_from([1e-4, 1e-3, 0.004, 0.1]))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    jitter = draw(st.sampled_from([0.0, 1e-4, 0.02, 0.3]))
    dt = period * (1 + jitter * rng.uniform(-1, 1, n - 1))
    for _ in range(draw(st.integers(0, 3))):
        dt[rng.integers(0, n - 1)] *= draw(st.sampled_from([2.0, 3.7, 20.0]))
    t = draw(st.floats(-1e3, 1e3)) + np.concatenate([[0.0], np.cumsum(dt)])
    scale = draw(st.sampled_from([None, 1.0, 1.0 + 0.99 * PERIOD_TOLERANCE, 0.5, 1.0015]))
    return t, None if scale is None else period * scale


@settings(max_examples=60, deadline=None)
@given(case=_time_bases())
def test_timing_matches_the_plain_computation(case):
    t, period = case
    ref = _timing_reference(t, period)
    tb = timing(t, period)
    dt = np.diff(t)
    given_dt = timing(t, period, dt=dt)
    assert np.array_equal(dt, np.diff(t))  # a caller's steps are not modified
    for got in (tb, given_dt):
        assert (got.median_step_s, got.period_s, got.jitter_max_s) == ref[:3]
        assert got.jitter_rms_s == pytest.approx(ref[3], rel=1e-12, abs=0)
        assert (got.jumps, got.dropped_samples, got.first_jump_sample) == ref[4:]


@settings(max_examples=60, deadline=None)
@given(case=_time_bases())
def test_period_check_agrees_with_the_median_rule(case):
    """validate_log decides by counting where it can; the decision is the median rule's."""
    t, period = case
    if period is None:
        period = float(np.median(np.diff(t)))
    median = float(np.median(np.diff(t)))
    disagrees = abs(period - median) > PERIOD_TOLERANCE * period
    log = _log(t, meta={"sample_period_s": period})
    try:
        validate_log(log, allow_time_jumps=True)
    except LogValidationError as exc:
        assert exc.field == "sample_period_s" and disagrees
        assert f"median step {median:.9g} s" in str(exc)
    else:
        assert not disagrees


@settings(max_examples=200, deadline=None)
@given(dt=arrays(np.float64, st.integers(1, 40),
                 elements=st.sampled_from([0.98, 0.989, 0.98999, 0.99, 0.99001, 1.0, 1.00999,
                                           1.01, 1.01001, 1.02, 5.0])),
       period=st.sampled_from([1.0, 1e-3]))
def test_counting_never_passes_a_median_outside_the_band(dt, period):
    dt = dt * period
    if _median_near(dt, period, PERIOD_TOLERANCE):
        assert abs(period - np.median(dt)) <= PERIOD_TOLERANCE * period


@settings(max_examples=80, deadline=None)
@given(n=st.integers(2, 200_000), jitter=st.sampled_from([0.0, 1e-9, 1e-6, 4e-6, 2e-5]),
       period=st.sampled_from([1e-3, 1e-3 * (1 + 5e-3), 2.5e-4]), seed=st.integers(0, 99))
def test_the_blocked_time_checks_equal_the_whole_array_ones(n, jitter, period, seed):
    """One pass over cache-sized blocks gives the whole-array Timing bit for bit, or
    leaves the log to the whole-array checks."""
    import math

    from dbbkit.log.validate import _median_near, _regular_steps, _steps
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3 + rng.normal(0, jitter, n)
    got = _regular_steps(t, period)
    dt = np.diff(t)
    if got is None:
        assert not (dt.min() > 0 and not (dt > 1.5 * period).any()
                    and _median_near(dt, period, 0.01))
        return
    want = _steps(dt, float(period), float("nan"))
    assert dt.min() > 0 and _median_near(dt, period, 0.01)
    for name in ("period_s", "jitter_max_s", "jitter_rms_s", "jumps", "dropped_samples",
                 "first_jump_sample"):
        assert getattr(got, name) == getattr(want, name), name
    assert math.isnan(got.median_step_s)
