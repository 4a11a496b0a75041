"""QC20-W open capture (ballbar.csv + capture.json): checks, round trip, garbage."""
from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dbbkit import read_log
from dbbkit.errors import DbbkitError, LogParseError, LogValidationError
from dbbkit.log.formats.qc20 import HEADER, SCHEMA, read_capture, sniff, write_capture
from dbbkit.log.registry import sniff_format

SETTINGS = settings(max_examples=40, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])


def _capture(tmp_path, n=50, **kw):
    dl = np.linspace(-3.0, 5.0, n)
    return write_capture(tmp_path, dl, **kw), dl


def test_read_written_capture(tmp_path):
    p, dl = _capture(tmp_path, first_index=7, nominal_sample_rate_hz=500.0)
    cap = read_capture(p)
    assert np.array_equal(cap.length_delta_um, dl)
    assert np.array_equal(cap.sample_index, np.arange(50) + 7)
    assert np.allclose(cap.time_s, (np.arange(50) + 7) / 500.0, rtol=0, atol=1e-15)
    assert cap.nominal_sample_rate_hz == 500.0 and cap.dropped_samples == 0
    assert cap.info["schema"] == SCHEMA
    assert sniff_format(p).name == "qc20"


def test_sniffed_by_header_only(tmp_path):
    assert sniff((HEADER + "\n0,0.0,1.0,0.0\n").encode(), tmp_path / "x.txt")
    assert sniff(("\ufeff" + HEADER + "\r\n").encode("utf-8"), tmp_path / "x.csv")
    assert not sniff(b"sample_index,time_s,length_delta_um\n", tmp_path / "x.csv")
    assert not sniff(b"# dbbkit-polar: 1\nangle_deg,radial_deviation_um\n", tmp_path / "x.csv")
    assert not sniff(b"t,x_cmd,x_fb\n", tmp_path / "x.csv")


def test_dropped_samples_are_counted(tmp_path):
    idx = np.array([0, 1, 2, 5, 6, 7])
    p = write_capture(tmp_path, np.zeros(6), sample_index=idx)
    assert read_capture(p).dropped_samples == 2


def test_missing_capture_json(tmp_path):
    p, _ = _capture(tmp_path)
    (tmp_path / "capture.json").unlink()
    with pytest.raises(LogValidationError, match="no capture.json beside it"):
        read_capture(p)


@pytest.mark.parametrize("info, match", [
    ({"schema": "qc20_capture_v2", "nominal_sample_rate_hz": 1000}, "schema must be"),
    ({"schema": SCHEMA}, "nominal_sample_rate_hz must be"),
    ({"schema": SCHEMA, "nominal_sample_rate_hz": -5}, "nominal_sample_rate_hz must be"),
    ({"schema": SCHEMA, "nominal_sample_rate_hz": 1000, "downsampling_factor": 0.5},
     "downsampling_factor"),
    ({"schema": SCHEMA, "nominal_sample_rate_hz": 1000, "sample_count": 49}, "truncated"),
    ({"schema": SCHEMA, "nominal_sample_rate_hz": 2000}, "is not sample_index"),
    ([1, 2], "JSON object"),
])
def test_bad_capture_json(tmp_path, info, match):
    p, _ = _capture(tmp_path)
    (tmp_path / "capture.json").write_text(json.dumps(info))
    with pytest.raises(DbbkitError, match=match):
        read_capture(p)


def test_not_json(tmp_path):
    p, _ = _capture(tmp_path)
    (tmp_path / "capture.json").write_text("{schema: oops")
    with pytest.raises(LogParseError, match="not valid JSON") as info:
        read_capture(p)
    assert info.value.line == 1


def test_bad_rows_name_their_line(tmp_path):
    p, _ = _capture(tmp_path, n=5)
    lines = p.read_text().splitlines()
    lines[3] = "2,0.002,abc,0.002"
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(LogParseError, match="not a number") as info:
        read_capture(p)
    assert info.value.line == 4 and info.value.field == "length_delta_um"
    lines[3] = "1,0.001,1.0,0.001"  # index repeats
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(LogValidationError, match="strictly increase") as info:
        read_capture(p)
    assert info.value.line == 4


def test_registry_needs_the_test_description(tmp_path):
    p, _ = _capture(tmp_path)
    with pytest.raises(LogValidationError, match="--ballbar-test"):
        read_log(p)


@SETTINGS
@given(dl=st.lists(st.floats(min_value=-2e3, max_value=2e3, allow_nan=False), min_size=2,
                   max_size=60),
       rate=st.sampled_from([250.0, 1000.0, 1024.0, 2000.0]),
       first=st.integers(min_value=0, max_value=10 ** 7))
def test_round_trip(tmp_path, dl, rate, first):
    p = write_capture(tmp_path, np.array(dl), nominal_sample_rate_hz=rate, first_index=first)
    cap = read_capture(p)
    assert np.array_equal(cap.length_delta_um, np.array(dl))
    assert np.array_equal(cap.sample_index, np.arange(len(dl)) + first)
    assert cap.nominal_sample_rate_hz == rate


@SETTINGS
@given(body=st.binary(max_size=300))
def test_garbage_raises_only_dbbkit_errors(tmp_path, body):
    p, _ = _capture(tmp_path, n=3)
    p.write_bytes(HEADER.encode() + b"\n" + body)
    try:
        cap = read_capture(p)
    except DbbkitError:
        return
    assert cap.n_samples >= 2


@SETTINGS
@given(text=st.text(max_size=200))
def test_garbage_capture_json_raises_only_dbbkit_errors(tmp_path, text):
    p, _ = _capture(tmp_path, n=3)
    (tmp_path / "capture.json").write_text(text)
    with pytest.raises(DbbkitError):
        read_capture(p)
