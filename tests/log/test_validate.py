"""The validation policy applied on every read (bad values, time base, units)."""
from __future__ import annotations

import numpy as np
import pytest

from dbbkit.errors import LogValidationError
from dbbkit.log.model import Metadata, ServoLog
from dbbkit.log.validate import timing, validate_log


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
