"""Pure metric functions: definitions, windows, units."""
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from dbbkit.errors import AnalysisError
from dbbkit.metrics import max_abs_um, max_rms_um, peak_to_valley, rms_um, tracking_error_um


def test_tracking_error_is_command_minus_feedback_in_um():
    np.testing.assert_allclose(tracking_error_um([1.0, 2.0], [0.999, 2.002]), [1.0, -2.0])


def test_max_and_rms_over_window():
    e = np.array([3.0, -4.0, 100.0])
    w = np.array([True, True, False])
    assert max_abs_um(e, w) == 4.0
    assert rms_um(e, w) == pytest.approx(np.sqrt(12.5))
    assert max_rms_um(e, w) == {"max": 4.0, "rms": pytest.approx(np.sqrt(12.5))}
    assert peak_to_valley(e, w) == 7.0


@given(arrays(np.float64, st.integers(1, 50), elements=st.floats(-1e6, 1e6)))
def test_rms_never_exceeds_max(values):
    assert rms_um(values) <= max_abs_um(values) * (1 + 1e-12) + 1e-300


def test_bad_windows_raise():
    with pytest.raises(AnalysisError, match="no samples"):
        rms_um(np.ones(3), np.zeros(3, bool))
    with pytest.raises(AnalysisError, match="window mask"):
        rms_um(np.ones(3), np.ones(2, bool))


# ---- median: numpy's, without importing numpy.ma -------------------------------------------
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from dbbkit.metrics import median


def _same(a, b) -> bool:
    return (type(a) is type(b) and np.shape(a) == np.shape(b)
            and np.array_equal(a, b, equal_nan=True))


@settings(max_examples=300, deadline=None)
@given(hnp.arrays(np.float64, st.integers(1, 60),
                  elements=st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                                     st.sampled_from([0.0, -0.0, 1.0, 1.0 + 2e-16])),))
def test_median_is_numpys_value_for_value(x):
    assert _same(median(x), np.median(x))
    assert _same(float(median(x)), float(np.median(x)))


@settings(max_examples=200, deadline=None)
@given(hnp.arrays(np.float64, st.tuples(st.integers(1, 7), st.integers(1, 9)),
                  elements=st.floats(-1e6, 1e6) | st.just(np.nan)), st.sampled_from([0, 1, None]))
def test_median_along_an_axis_is_numpys(x, axis):
    assert _same(median(x, axis=axis), np.median(x, axis=axis))


@given(hnp.arrays(np.int64, st.integers(1, 40), elements=st.integers(-2**40, 2**40)))
def test_median_of_integers_is_numpys(x):
    assert _same(median(x), np.median(x))


def test_median_leaves_numpy_ma_unimported():
    import os
    import subprocess
    import sys
    from pathlib import Path
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join([root] + [p for p in [env.get("PYTHONPATH")] if p])
    code = ("import sys, numpy as np; from dbbkit.metrics import median; "
            "median(np.array([3.0, np.nan, 1.0])); median(np.arange(12.0).reshape(3, 4), axis=1); "
            "assert 'numpy.ma' not in sys.modules, 'numpy.ma imported'; "
            "np.median(np.arange(3.0)); assert 'numpy.ma' in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True, env=env)
