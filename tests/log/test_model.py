"""ServoLog and Metadata: the recording model of DESIGN.md."""
from __future__ import annotations

import numpy as np
import pytest

from dbbkit.errors import LogValidationError
from dbbkit.log.model import (CANONICAL_COLUMNS, Metadata, ServoLog, is_sealed, seal_array,
                              unit_of)
from .conftest import circle_log


def test_canonical_units():
    assert unit_of("t") == "s" and unit_of("y_fb") == "mm" and unit_of("z_vel") == "rpm"
    assert unit_of("x_cur") == "A"
    with pytest.raises(LogValidationError):
        unit_of("x_speed")
    assert len(CANONICAL_COLUMNS) == 16


def test_columns_are_read_only_copies_in_canonical_order():
    x = np.arange(3.0)
    log = ServoLog(columns={"x_fb": x, "t": x, "x_cmd": x})
    assert list(log.columns) == ["t", "x_cmd", "x_fb"]
    x[0] = 99
    assert log["x_fb"][0] == 0
    with pytest.raises(ValueError):
        log["x_fb"][0] = 1
    with pytest.raises(LogValidationError, match="not a canonical"):
        ServoLog(columns={"t": x, "speed": x})


def _assert_immutable(arr):
    """No public numpy path makes ``arr`` (or a view of it) writeable."""
    assert not arr.flags.writeable and is_sealed(arr)
    for view in (arr, arr[1:], arr[::2], arr.view(), arr.reshape(-1), np.asarray(arr)):
        with pytest.raises(ValueError):
            view.setflags(write=True)
        with pytest.raises(ValueError):
            view[...] = 0.0
    with pytest.raises(TypeError):
        memoryview(arr)[0] = 1.0
    assert not np.frombuffer(arr).flags.writeable
    base = arr
    while isinstance(base, np.ndarray):  # the owner is no writable numpy array either
        base = base.base
    assert not isinstance(base, np.ndarray)


def test_every_signal_is_sealed_through_every_public_path():
    log = circle_log(50)
    arrays = [*log.columns.values(), log.t, log["x_fb"], log.get("y_cmd"),
              *log.slice(5, 20).columns.values(), *log.replace(warnings=("w",)).columns.values()]
    for arr in arrays:
        _assert_immutable(arr)
    with pytest.raises(ValueError):
        log["x_fb"] += 1.0
    with pytest.raises(TypeError):
        log.columns["x_fb"] = np.zeros(50)  # the mapping is a read-only proxy
    import pickle
    for arr in pickle.loads(pickle.dumps(log)).columns.values():
        _assert_immutable(arr)


def test_read_only_view_of_a_writable_array_is_copied():
    """A caller's read-only view does not protect its writable base: the log copies it."""
    x = np.arange(10.0)
    view = x.view()
    view.setflags(write=False)
    log = ServoLog(columns={"t": view, "x_cmd": view, "x_fb": view})
    x[:] = -1.0
    assert np.array_equal(log["x_fb"], np.arange(10.0))
    assert not np.shares_memory(log["t"], x)


def test_sealed_arrays_are_held_without_a_copy():
    """seal_array hands a buffer over: the log holds that memory itself (zero copy)."""
    t = np.arange(10.0)
    sealed = {k: seal_array(t * (i + 1), k) for i, k in enumerate(("t", "x_cmd", "x_fb"))}
    log = ServoLog(columns=sealed)
    for k, arr in sealed.items():
        assert log[k] is arr
    assert log.slice(2, 5)["t"].base is not None and np.shares_memory(log.slice(2, 5)["t"], log.t)
    ints = seal_array(np.arange(4), "t")  # converted once to float64
    assert ints.dtype == np.float64 and is_sealed(ints)
    with pytest.raises(LogValidationError, match="one-dimensional"):
        seal_array(np.zeros((2, 2)), "t")


def test_derived_helpers():
    log = circle_log(1000, period=1e-3)
    assert log.sample_period_s == 1e-3
    assert log.duration_s == pytest.approx(1.0)
    assert log.axes == ("x", "y")
    assert np.array_equal(log.tracking_error_mm("x"), log["x_cmd"] - log["x_fb"])


def test_velocity_from_feedback_when_absent():
    t = np.arange(100) * 1e-3
    fb = 2.0 * t  # 2 mm/s
    log = ServoLog(columns={"t": t, "x_cmd": fb, "x_fb": fb},
                   metadata=Metadata.from_mapping({"lead_mm": 10}))
    assert np.allclose(log.velocity_rpm("x"), 2.0 * 60 / 10)  # 12 rpm
    with pytest.raises(LogValidationError, match="lead_mm"):
        ServoLog(columns={"t": t, "x_cmd": fb, "x_fb": fb}).velocity_rpm("x")


def test_metadata_parsing_and_extra_keys():
    md = Metadata.from_mapping({"feed_mm_min": "3000", "direction": "CCW", "shift": "night"})
    assert md.feed_mm_min == 3000.0 and md.direction == "ccw"
    assert md.extra == {"shift": "night"}
    assert md.to_mapping() == {"feed_mm_min": 3000.0, "direction": "ccw", "shift": "night"}
    assert md.replace(feed_mm_min=100).feed_mm_min == 100.0


def test_dataframe_round_trip():
    log = circle_log(20)
    df = log.to_dataframe()
    back = ServoLog.from_dataframe(df)
    assert df.index.name == "t" and "t" not in df.columns
    assert np.array_equal(df.index.to_numpy(), log.t) and df.attrs["units"]["x_fb"] == "mm"
    assert back.metadata == log.metadata
    assert all(np.array_equal(back[c], log[c]) for c in log.columns)


def test_servolog_pickles_for_worker_processes():
    import pickle
    log = circle_log()
    back = pickle.loads(pickle.dumps(log))
    assert back.metadata == log.metadata and back.source_format == log.source_format
    assert list(back.columns) == list(log.columns)
    for name in log.columns:
        assert np.array_equal(back[name], log[name])
        assert not back[name].flags.writeable
