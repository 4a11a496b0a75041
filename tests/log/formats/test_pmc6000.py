"""PMC6000 trace: DESIGN.md layout, scalings, column order, quantisation round trip."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dbbkit import read_log, write_log
from dbbkit.errors import LogParseError
from dbbkit.log.model import ServoLog
from ..conftest import circle_log, metadata

DESIGN_EXAMPLE = """[PMC6000 TRACE]
Ts_us=1000
Axes=X,Y
CountsPerMM=1000
RpmPerCount=0.1
AmpsPerCount=0.001
Machine=leadwell-mcv-op
Test=circle
Controller=P+VFF
Feed=3000
Radius=50
CenterX=0
CenterY=0
Direction=CCW
[DATA]
N X.CMD X.FB X.VCMD X.VEL X.IQ Y.CMD Y.FB Y.VCMD Y.VEL Y.IQ
0 50000 50000 0 0 120 0 0 0 0 -80
1 50000 49999 15 12 130 50 48 300 298 -75
"""


def test_design_example_scalings(tmp_path):
    p = tmp_path / "trace.pmc"
    p.write_text(DESIGN_EXAMPLE)
    log = read_log(p)
    assert log.source_format == "pmc6000"
    assert log["t"].tolist() == [0.0, 0.001]
    assert log["x_fb"].tolist() == [50.0, 49.999]
    assert log["y_cmd"].tolist() == [0.0, 0.05]
    assert log["y_vcmd"][1] == pytest.approx(30.0)      # 300 counts * 0.1 rpm
    assert log["x_cur"].tolist() == pytest.approx([0.12, 0.13])
    md = log.metadata
    assert (md.machine, md.test, md.controller, md.direction) == (
        "leadwell-mcv-op", "circle", "P+VFF", "ccw")
    assert (md.feed_mm_min, md.radius_mm, md.center_x_mm, md.sample_period_s) == (
        3000.0, 50.0, 0.0, 0.001)
    assert log.header["CountsPerMM"] == "1000"


def test_columns_in_any_order_and_optional_absent(tmp_path):
    text = DESIGN_EXAMPLE.split("[DATA]")[0] + "[DATA]\nY.FB X.FB N Y.CMD X.CMD\n" \
        "5 7 0 6 8\n9 10 1 11 12\n"
    p = tmp_path / "o.txt"
    p.write_text(text)
    log = read_log(p)
    assert list(log.columns) == ["t", "x_cmd", "x_fb", "y_cmd", "y_fb"]
    assert log["x_cmd"].tolist() == [0.008, 0.012]
    assert log["y_fb"].tolist() == [0.005, 0.009]


def test_per_axis_counts_override(tmp_path):
    text = DESIGN_EXAMPLE.replace("CountsPerMM=1000", "CountsPerMM=1000\nY.CountsPerMM=10000")
    p = tmp_path / "a.pmc"
    p.write_text(text)
    log = read_log(p)
    assert log["y_cmd"][1] == 0.005 and log["x_fb"][1] == 49.999


def _quantised_logs():
    n = st.integers(2, 30)
    pos = st.floats(-1e6, 1e6, allow_nan=False)
    vel = st.floats(-1e5, 1e5, allow_nan=False)
    cur = st.floats(-1e3, 1e3, allow_nan=False)

    @st.composite
    def logs(draw):
        k = draw(n)
        start = draw(st.integers(0, 10**6))
        cols = {"t": (start + np.arange(k)) * 1e-3}
        for a in draw(st.lists(st.sampled_from("xyz"), min_size=1, max_size=3, unique=True)):
            cols[f"{a}_cmd"] = np.array(draw(st.lists(pos, min_size=k, max_size=k)))
            cols[f"{a}_fb"] = np.array(draw(st.lists(pos, min_size=k, max_size=k)))
            if draw(st.booleans()):
                cols[f"{a}_vel"] = np.array(draw(st.lists(vel, min_size=k, max_size=k)))
            if draw(st.booleans()):
                cols[f"{a}_cur"] = np.array(draw(st.lists(cur, min_size=k, max_size=k)))
        md = draw(metadata(odd=False)).replace(sample_period_s=1e-3)
        return ServoLog(columns=cols, metadata=md)
    return logs()


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(log=_quantised_logs(), cpm=st.sampled_from([1000.0, 2048.0, 10000.0]))
def test_quantised_round_trip(tmp_path, log, cpm):
    """read(write(v)) == round(v * scale) / scale, and write -> read -> write is identical."""
    a, b = tmp_path / "a.pmc", tmp_path / "b.pmc"
    write_log(log, a, force=True, counts_per_mm=cpm, rpm_per_count=0.01, amps_per_count=0.001)
    back = read_log(a, validate=False)
    assert list(back.columns) == list(log.columns)
    for name, v in log.columns.items():
        if name == "t":
            expect = np.round(v / 1e-3) * 1000 / 1e6
        elif name.endswith(("_cmd", "_fb")):
            expect = np.round(v * cpm) / cpm
        elif name.endswith("_vel"):
            expect = np.round(v / 0.01) * 0.01
        else:
            expect = np.round(v / 0.001) * 0.001
        assert np.array_equal(back[name], expect), name
    write_log(back, b, force=True)
    assert a.read_bytes() == b.read_bytes()
    md = log.metadata.to_mapping()
    got = back.metadata.to_mapping()
    for key, val in md.items():
        assert got[key] == val, key


@pytest.mark.parametrize("body,line,field,match", [
    ("0 1 2\n1 2\n", 18, None, "expected 3 fields"),
    ("0 1 2\n1 2 x\n", 18, "X.FB", "not an integer: 'x'"),
    ("0 1 2\n1 2 2.5\n", 18, "X.FB", "not an integer"),
    ("", 17, None, "header only"),
])
def test_bad_rows(tmp_path, body, line, field, match):
    head = DESIGN_EXAMPLE.split("[DATA]")[0] + "[DATA]\nN X.CMD X.FB\n"
    p = tmp_path / "b.pmc"
    p.write_text(head + body)
    with pytest.raises(LogParseError, match=match) as info:
        read_log(p)
    assert info.value.line == line and info.value.field == field


def test_missing_scale_and_unknown_column(tmp_path):
    p = tmp_path / "s.pmc"
    p.write_text("[PMC6000 TRACE]\nTs_us=1000\n[DATA]\nN X.CMD X.FB\n0 1 1\n1 1 1\n")
    with pytest.raises(LogParseError, match="CountsPerMM"):
        read_log(p)
    p.write_text("[PMC6000 TRACE]\nTs_us=1000\nCountsPerMM=1\n[DATA]\nN X.CMD X.FB X.TEMP\n"
                 "0 1 1 1\n1 1 1 1\n")
    with pytest.raises(LogParseError, match="unknown column") as info:
        read_log(p)
    assert info.value.field == "X.TEMP"
    p.write_text("[PMC6000 TRACE]\nCountsPerMM=1\n[DATA]\nN X.CMD X.FB\n0 1 1\n1 1 1\n")
    with pytest.raises(LogParseError, match="Ts_us"):
        read_log(p)


def test_written_header_matches_design_layout(tmp_path):
    p = tmp_path / "w.pmc"
    write_log(circle_log(5), p)
    lines = p.read_text().splitlines()
    assert lines[0] == "[PMC6000 TRACE]" and "Ts_us=1000" in lines and "Axes=X,Y" in lines
    assert "Direction=CCW" in lines and "Feed=3000" in lines
    data = lines.index("[DATA]")
    assert lines[data + 1] == "N X.CMD X.FB X.VCMD X.VEL X.IQ Y.CMD Y.FB Y.VCMD Y.VEL Y.IQ"
    assert all(tok.lstrip("-").isdigit() for tok in lines[data + 2].split())


def test_reading_a_sample_trace_imports_no_pandas(tmp_path, monkeypatch):
    """Arrow's to_numpy imports pandas (about 0.3 s); the reader views the int64 buffers."""
    import subprocess
    import sys
    from pathlib import Path

    from dbbkit.log.formats import pmc6000
    traces = sorted((Path(__file__).resolve().parents[3] / "sample_logs").glob("*.pmc"))
    assert traces, "the committed PMC6000 sample logs are missing"
    p = tmp_path / "chunked.pmc"  # several Arrow chunks per column (8 MiB blocks)
    write_log(circle_log(200_000), p)
    code = ("import sys; from dbbkit import read_log; "
            "logs = [read_log(a) for a in sys.argv[1:]]; "
            "print('pandas' in sys.modules, logs[0].n_samples > 0, logs[1].n_samples)")
    out = subprocess.run([sys.executable, "-c", code, str(traces[0]), str(p)],
                         capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "True", "200000"]
    back = read_log(p)
    monkeypatch.setattr(pmc6000, "_fast_single_space", lambda body, ncol: None)
    want = read_log(p)  # the same trace through pandas' C parser
    for name in back.columns:
        assert back[name].tobytes() == want[name].tobytes(), name
