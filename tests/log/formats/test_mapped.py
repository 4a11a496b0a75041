"""Mapped CSV/TSV/.mat through TOML maps; the shipped UMich map on the real export."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dbbkit import read_log
from dbbkit.errors import LogParseError, MapError

ROOT = Path(__file__).resolve().parents[3]
UMICH = ROOT / "tests" / "data" / "umich_experiment_01.csv"
UMICH_MAP = ROOT / "dbbkit" / "maps" / "umich_mill.toml"


def test_umich_map_on_the_real_export():
    import pandas as pd
    log = read_log(UMICH, map=UMICH_MAP)
    raw = pd.read_csv(UMICH)
    assert log.n_samples == len(raw) == 1055
    assert log.sample_period_s == 0.1                       # 10 Hz, no time column
    assert np.allclose(np.diff(log["t"]), 0.1) and log["t"][0] == 0.0
    for axis in "xy":
        a = axis.upper()
        assert np.array_equal(log[f"{axis}_cmd"], raw[f"{a}1_CommandPosition"].to_numpy())
        assert np.array_equal(log[f"{axis}_fb"], raw[f"{a}1_ActualPosition"].to_numpy())
        assert np.array_equal(log[f"{axis}_cur"], raw[f"{a}1_CurrentFeedback"].to_numpy())
    assert log.axes == ("x", "y", "z")
    assert log.metadata.machine == "umich-smart-mill" and log.metadata.test == "path"
    assert log.source_format == "mapped-csv"


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


DATA = "Time_ms\tPosX\tActX\tI\n0\t1.0\t1.5\t2\n1\t2.0\t2.5\t2\n2\t3.0\t3.5\t2\n"


def test_tsv_time_column_scale_offset(tmp_path):
    data = _write(tmp_path, "d.tsv", DATA)
    cmap = _write(tmp_path, "m.toml", """
format = "tsv"
[time]
column = "Time_ms"
scale = 1e-3
[columns]
x_cmd = { source = "PosX", scale = 10.0, offset = -1.0 }
x_fb = "ActX"
x_cur = { source = "I", scale = 0.5 }
[metadata]
machine = "m1"
feed_mm_min = 100
[units]
x_cur = "Nm"
""")
    log = read_log(data, map=cmap)
    assert log["t"].tolist() == [0.0, 0.001, 0.002]
    assert log["x_cmd"].tolist() == [9.0, 19.0, 29.0]
    assert log["x_fb"].tolist() == [1.5, 2.5, 3.5]
    assert log["x_cur"].tolist() == [1.0, 1.0, 1.0] and log.units["x_cur"] == "Nm"
    assert log.metadata.machine == "m1" and log.metadata.feed_mm_min == 100.0


@pytest.mark.parametrize("toml,key,match", [
    ('[time]\nperiod_s = 0.1\n[columns]\nx_cmd = "PosX"\nx_fb = "Nope"\n', "columns.x_fb",
     "source 'Nope' is not in d.tsv"),
    ('[time]\ncolumn = "Clock"\n[columns]\nx_cmd = "PosX"\nx_fb = "ActX"\n', "time.column",
     "source 'Clock'"),
    ('[time]\nperiod_s = 0.1\n[columns]\nx_speed = "PosX"\n', "columns.x_speed",
     "not a canonical"),
    ('[time]\nperiod_s = -1\n[columns]\nx_cmd = "PosX"\n', "time.period_s", "positive"),
    ('[columns]\nx_cmd = "PosX"\n', "time", "time base"),
    ('[time]\nperiod_s = 0.1\n[columns]\nx_cmd = { source = "PosX", scale = "a" }\n',
     "columns.x_cmd.scale", "number"),
    ('[time]\nperiod_s = 0.1\n[colums]\nx_cmd = "PosX"\n', "colums", "unknown key"),
    ('format = "xls"\n', "format", "one of"),
])
def test_map_errors_name_map_file_and_key(tmp_path, toml, key, match):
    data = _write(tmp_path, "d.tsv", DATA)
    cmap = _write(tmp_path, "m.toml", 'format = "tsv"\n' + toml if "format" not in toml
                  else toml)
    with pytest.raises(MapError, match=match) as info:
        read_log(data, map=cmap)
    assert info.value.path == str(cmap) and info.value.field == key
    assert str(info.value).startswith(f"{cmap}, field '{key}'")


def test_malformed_toml_and_missing_map(tmp_path):
    data = _write(tmp_path, "d.tsv", DATA)
    cmap = _write(tmp_path, "m.toml", "[time\nperiod_s = 1\n")
    with pytest.raises(MapError, match="malformed TOML") as info:
        read_log(data, map=cmap)
    assert info.value.path == str(cmap)
    with pytest.raises(MapError, match="no such map file"):
        read_log(data, map=tmp_path / "none.toml")


def test_text_in_numeric_column_names_line(tmp_path):
    data = _write(tmp_path, "d.tsv", DATA.replace("2.5", "oops"))
    cmap = _write(tmp_path, "m.toml", 'format = "tsv"\n[time]\nperiod_s = 0.1\n[columns]\n'
                  'x_cmd = "PosX"\nx_fb = "ActX"\n')
    with pytest.raises(LogParseError, match="oops") as info:
        read_log(data, map=cmap)
    assert info.value.line == 3 and info.value.field == "ActX"


def test_mat_variables_and_struct_fields(tmp_path):
    import scipy.io
    n = 50
    t = np.arange(n) * 1e-3
    scipy.io.savemat(tmp_path / "r.mat", {
        "time": t.reshape(-1, 1), "xc": np.sin(t),
        "trace": {"y": {"cmd": np.cos(t), "fb": np.cos(t) + 1e-3}, "xfb": np.sin(t) - 1e-3}})
    cmap = _write(tmp_path, "m.toml", """
format = "mat"
[time]
column = "time"
[columns]
x_cmd = "xc"
x_fb = "trace.xfb"
y_cmd = "trace.y.cmd"
y_fb = { source = "trace.y.fb", scale = 1000.0 }
[metadata]
test = "circle"
""")
    log = read_log(tmp_path / "r.mat", map=cmap)
    assert np.array_equal(log["t"], t)
    assert np.array_equal(log["x_fb"], np.sin(t) - 1e-3)
    assert np.array_equal(log["y_cmd"], np.cos(t))
    assert np.allclose(log["y_fb"], (np.cos(t) + 1e-3) * 1000.0)
    bad = _write(tmp_path, "b.toml", '[time]\ncolumn = "time"\n[columns]\nx_cmd = "xc"\n'
                 'x_fb = "trace.zfb"\n')
    with pytest.raises(MapError, match="trace.zfb") as info:
        read_log(tmp_path / "r.mat", map=bad)
    assert info.value.field == "columns.x_fb"


def test_map_can_target_a_renamed_pmc_layout(tmp_path):
    trace = _write(tmp_path, "card.txt", """[RECORDER]
Period=500
Resolution=2000
Vel=0.5
[SAMPLES]
Idx Pos1 Enc1 V1
0 2000 1998 10
1 4000 3990 20
""")
    cmap = _write(tmp_path, "card.toml", """
format = "pmc6000"
[pmc]
section = "RECORDER"
data_section = "SAMPLES"
index_column = "Idx"
period_key = "Period"
[columns]
x_cmd = { source = "Pos1", scale = 0.0005 }
x_fb = { source = "Enc1", scale = 0.0005 }
x_vel = { source = "V1", scale = 0.5 }
[metadata]
machine = "old-card"
""")
    log = read_log(trace, map=cmap)
    assert log["t"].tolist() == [0.0, 0.0005]
    assert log["x_cmd"].tolist() == [1.0, 2.0] and log["x_fb"].tolist() == [0.999, 1.995]
    assert log["x_vel"].tolist() == [5.0, 10.0] and log.metadata.machine == "old-card"
    assert log.metadata.extra["Resolution"] == "2000"
    bad = _write(tmp_path, "bad.toml", cmap.read_text().replace('"Enc1"', '"Enc9"'))
    with pytest.raises(MapError, match="Enc9") as info:
        read_log(trace, map=bad)
    assert info.value.path == str(bad)


def test_pmc_map_renames_signal_patterns_and_header_keys(tmp_path):
    trace = _write(tmp_path, "t.pmc", """[PMC6000 TRACE]
Ts_us=1000
CountsPerMM=100
F=2500
Name=vmc-2
[DATA]
N X.POS X.ENC
0 100 99
1 200 198
""")
    cmap = _write(tmp_path, "p.toml", """
format = "pmc6000"
[pmc]
signals = { cmd = "{AXIS}.POS", fb = "{AXIS}.ENC" }
keys = { feed_mm_min = "F", machine = "Name" }
""")
    log = read_log(trace, map=cmap)
    assert log["x_cmd"].tolist() == [1.0, 2.0] and log["x_fb"].tolist() == [0.99, 1.98]
    assert log.metadata.feed_mm_min == 2500.0 and log.metadata.machine == "vmc-2"
    bad = _write(tmp_path, "q.toml", 'format = "pmc6000"\n[pmc]\nsignals = { pos = "X" }\n')
    with pytest.raises(MapError, match="unknown key") as info:
        read_log(trace, map=bad)
    assert info.value.field == "pmc.signals.pos"


def test_shipped_map_by_name():
    from dbbkit.log.formats.mapped import shipped_maps
    assert "umich_mill" in shipped_maps()
    log = read_log(UMICH, map="umich_mill")
    assert log.metadata.machine == "umich-smart-mill" and log.n_samples == 1055


# ---- text layouts: no header, other delimiters, decimal comma, comments, preambles ----
def _tsv_headerless(n=400):
    """t [ms], target, demand, actual, speed, current: a drive's headerless TSV."""
    rng = np.random.default_rng(3)
    t = np.arange(n, dtype=float)
    target = np.round(5 * np.sin(t / 50), 6)
    actual = np.round(target - 0.01, 6)
    cols = [t, target, np.round(target + 1e-3, 6), actual, np.round(rng.normal(0, 500, n), 3),
            np.round(rng.normal(0, 2, n), 4)]
    return np.column_stack(cols)


HEADERLESS_MAP = """format = "tsv"
[read]
header = false
[time]
column = { column = 1 }
scale = 1e-3
[columns]
x_cmd = { column = 2 }
x_fb = { column = 4 }
x_vel = { column = 5, scale = 0.5 }
x_cur = 6
"""


def test_headerless_tsv_by_column_numbers(tmp_path):
    data = _tsv_headerless()
    p = _write(tmp_path, "drive.tsv", "".join("\t".join(repr(float(v)) for v in row) + "\n"
                                              for row in data))
    log = read_log(p, map=_write(tmp_path, "m.toml", HEADERLESS_MAP))
    assert np.array_equal(log.t, data[:, 0] * 1e-3)
    assert np.array_equal(log["x_cmd"], data[:, 1]) and np.array_equal(log["x_fb"], data[:, 3])
    assert np.array_equal(log["x_vel"], data[:, 4] * 0.5)
    assert np.array_equal(log["x_cur"], data[:, 5])


SEMICOLON = """Recorder export v2.1
Datum;16.12.2026
# channels: time, command, actual
Zeit [s];Soll X;Ist X;Soll Y;Ist Y
0,000;10,0;9,998;0,0;0,001
# pause
0,001;9,999;9,997;0,0628;0,0627

0,002;9,998;9,996;0,1256;0,1255
"""


def test_semicolon_decimal_comma_preamble_and_comments(tmp_path):
    p = _write(tmp_path, "export.csv", SEMICOLON)
    m = _write(tmp_path, "m.toml", """
[read]
delimiter = ";"
decimal = ","
comment = "#"
skip_rows = 2
[time]
column = "Zeit [s]"
[columns]
x_cmd = "Soll X"
x_fb = "Ist X"
y_cmd = { column = 4 }
y_fb = "Ist Y"
""")
    log = read_log(p, map=m)
    assert log.t.tolist() == [0.0, 0.001, 0.002]
    assert log["x_fb"].tolist() == [9.998, 9.997, 9.996]
    assert log["y_cmd"].tolist() == [0.0, 0.0628, 0.1256]
    bad = _write(tmp_path, "bad.csv", SEMICOLON.replace("9,997", "9,9x7"))
    with pytest.raises(LogParseError, match="'9.9x7'") as info:
        read_log(bad, map=m)
    assert info.value.line == 7 and info.value.field == "Ist X"   # comments counted


def test_whitespace_delimiter_and_header_after_comments(tmp_path):
    p = _write(tmp_path, "w.txt", "# trace\n#\n   t     xc    xf\n  0   1.0  1.5\n 1  2.0 2.5\n")
    m = _write(tmp_path, "m.toml", '[read]\ndelimiter = "whitespace"\ncomment = "#"\n'
               '[time]\ncolumn = "t"\n[columns]\nx_cmd = "xc"\nx_fb = { column = 3 }\n')
    log = read_log(p, map=m)
    assert log.t.tolist() == [0.0, 1.0] and log["x_fb"].tolist() == [1.5, 2.5]


@pytest.mark.parametrize("read,columns,field,match", [
    ("header = false", 'x_cmd = "PosX"\nx_fb = { column = 3 }', "columns.x_cmd",
     "header = false a source is a column number"),
    ("", "x_cmd = { column = 9 }\nx_fb = 3", "columns.x_cmd", "column 9 is beyond the 4"),
    ("", 'x_cmd = { source = "PosX", column = 2 }\nx_fb = 3', "columns.x_cmd", "not both"),
    ('delimiter = "::"', 'x_cmd = "PosX"\nx_fb = "ActX"', "read.delimiter", "one character"),
    ('delimiter = ","\ndecimal = ","', 'x_cmd = "PosX"\nx_fb = "ActX"', "read.decimal",
     "another delimiter"),
    ('decimal = "-"', 'x_cmd = "PosX"\nx_fb = "ActX"', "read.decimal", "must be"),
    ('comment = "ab"', 'x_cmd = "PosX"\nx_fb = "ActX"', "read.comment", "one character"),
    ("header = 1", 'x_cmd = "PosX"\nx_fb = "ActX"', "read.header", "true or false"),
    ("", 'x_cmd = { column = true }\nx_fb = "ActX"', "columns.x_cmd.column", ">= 1"),
    ("", 'x_cmd = { scale = 2.0 }\nx_fb = "ActX"', "columns.x_cmd", "needs a 'source'"),
])
def test_layout_errors_name_the_map_key(tmp_path, read, columns, field, match):
    data = _write(tmp_path, "d.tsv", DATA)
    m = _write(tmp_path, "m.toml", f'format = "tsv"\n[read]\n{read}\n[time]\nperiod_s = 0.1\n'
               f'[columns]\n{columns}\n')
    with pytest.raises(MapError, match=match) as info:
        read_log(data, map=m)
    assert info.value.field == field and info.value.path == str(m)


def test_time_forms_are_the_same_everywhere(tmp_path):
    data = _write(tmp_path, "d.tsv", DATA)
    base = 'format = "tsv"\n[columns]\nx_cmd = "PosX"\nx_fb = "ActX"\n[time]\n'
    for time in ('column = "Time_ms"\nscale = 1e-3', "column = 1\nscale = 1e-3",
                 "column = { column = 1 }\nscale = 1e-3",
                 'column = { source = "Time_ms", scale = 1e-3 }'):
        log = read_log(data, map=_write(tmp_path, "m.toml", base + time))
        assert log.t.tolist() == [0.0, 0.001, 0.002], time
    with pytest.raises(MapError, match="given twice") as info:
        read_log(data, map=_write(tmp_path, "m.toml", base + 'column = { column = 1, scale = 1 }'
                                  '\nscale = 1e-3'))
    assert info.value.field == "time.scale"


def test_short_row_names_its_line(tmp_path):
    p = _write(tmp_path, "s.csv", "t,a,b\n0,1,2\n1,1\n2,1,2\n")
    m = _write(tmp_path, "m.toml", '[time]\ncolumn = "t"\n[columns]\nx_cmd = "a"\nx_fb = "b"\n')
    with pytest.raises(LogParseError, match="empty or missing value") as info:
        read_log(p, map=m)
    assert info.value.line == 3 and info.value.field == "b"


values = st.floats(-1e6, 1e6, allow_nan=False).map(lambda v: float(f"{v:.6g}"))


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(rows=st.lists(st.tuples(values, values, values), min_size=1, max_size=12),
       delimiter=st.sampled_from([",", ";", "\t", "|", "whitespace"]),
       decimal=st.sampled_from([".", ","]), header=st.booleans(),
       preamble=st.lists(st.sampled_from(["Export", "Machine: M1", "x"]), max_size=3),
       comments=st.lists(st.integers(0, 12), max_size=3), crlf=st.booleans())
def test_any_layout_round_trips(tmp_path, rows, delimiter, decimal, header, preamble, comments,
                                crlf):
    if decimal == delimiter:
        decimal = "."
    sep = " " if delimiter == "whitespace" else delimiter
    fmt = (lambda v: repr(v).replace(".", ",")) if decimal == "," else repr
    body = [sep.join(fmt(v) for v in r) for r in rows]
    for k in sorted(comments, reverse=True):
        body.insert(min(k, len(body)), "# note")
    head = (["time" + sep + "cmd" + sep + "fb"] if header else [])
    nl = "\r\n" if crlf else "\n"
    p = tmp_path / "r.txt"
    p.write_bytes(nl.join(preamble + head + body + [""]).encode())
    src = ['"time"', '"cmd"', '"fb"'] if header else ["1", "2", "3"]
    m = tmp_path / "m.toml"
    m.write_text(f'format = "csv"\n[read]\ndelimiter = "{delimiter}"\ndecimal = "{decimal}"\n'
                 f'comment = "#"\nskip_rows = {len(preamble)}\nheader = {str(header).lower()}\n'
                 f'[time]\nperiod_s = 0.001\n[columns]\nx_vel = {src[0]}\nx_cmd = {src[1]}\n'
                 f'x_fb = {src[2]}\n'.replace('"\t"', '"\\t"'))
    log = read_log(p, map=m, validate=False)
    arr = np.array(rows, dtype=float)
    assert log["x_vel"].tolist() == arr[:, 0].tolist()
    assert log["x_cmd"].tolist() == arr[:, 1].tolist()
    assert log["x_fb"].tolist() == arr[:, 2].tolist()


# ---- the examples of docs/formats.md, "Reading real captures" -------------------------
def _docs_example(name: str) -> str:
    import re
    text = (ROOT / "docs" / "formats.md").read_text()
    m = re.search(rf"<!-- example: {name} -->\s*```toml\n(.*?)```", text, re.S)
    assert m, f"docs/formats.md lost its '{name}' example"
    return m.group(1)


@pytest.mark.parametrize("stored", ["v5", "v5-transposed", "v7.3"])
def test_docs_matrix_example(tmp_path, stored):
    import scipy.io
    from ..matlab_fixtures import write_v73
    from .test_matfile import _matrix
    data = _matrix()
    p = tmp_path / "lab.mat"
    if stored == "v7.3":
        write_v73(p, {"data": data})
    else:
        scipy.io.savemat(p, {"data": data.T if stored == "v5-transposed" else data})
    log = read_log(p, map=_write(tmp_path, "m.toml", _docs_example("matrix")))
    assert np.array_equal(log.t, data[:, 0]) and np.array_equal(log["x_fb"], data[:, 2])
    assert np.allclose(log["x_vel"], data[:, 3] * 9.549)
    assert np.array_equal(log["x_cur"], data[:, 6])


def test_docs_headerless_example(tmp_path):
    data = _tsv_headerless()
    p = _write(tmp_path, "drive.tsv", "".join("\t".join(repr(float(v)) for v in row) + "\n"
                                              for row in data))
    log = read_log(p, map=_write(tmp_path, "m.toml", _docs_example("headerless")))
    assert np.array_equal(log.t, data[:, 0] * 1e-3)
    assert np.array_equal(log["x_cmd"], data[:, 1]) and np.array_equal(log["x_fb"], data[:, 3])
    assert np.array_equal(log["x_vel"], data[:, 4]) and np.array_equal(log["x_cur"], data[:, 5])


def test_docs_semicolon_example(tmp_path):
    p = _write(tmp_path, "export.csv", SEMICOLON)
    log = read_log(p, map=_write(tmp_path, "m.toml", _docs_example("semicolon")))
    assert log.t.tolist() == [0.0, 0.001, 0.002] and log["y_fb"].tolist() == [0.001, 0.0627,
                                                                               0.1255]


@pytest.mark.parametrize("read,columns,field", [
    ("header = false", 'x_cmd = "PosX"\nx_fb = 3', "columns.x_cmd"),
    ("", "x_cmd = 9\nx_fb = 3", "columns.x_cmd"),
    ('delimiter = "::"', "x_cmd = 2\nx_fb = 3", "read.delimiter"),
    ('decimal = ","\ndelimiter = ","', "x_cmd = 2\nx_fb = 3", "read.decimal"),
    ("", "x_cmd = 2\nx_fb = { column = 3, source = \"ActX\" }", "columns.x_fb"),
])
def test_cli_layout_errors_one_line_exit_2_nothing_written(tmp_path, capsys, read, columns,
                                                           field):
    from dbbkit.cli import main
    data = _write(tmp_path, "d.tsv", DATA)
    m = _write(tmp_path, "m.toml", f'format = "tsv"\n[read]\n{read}\n[time]\nperiod_s = 0.1\n'
               f'[columns]\n{columns}\n')
    out = tmp_path / "o.parquet"
    assert main(["convert", str(data), str(out), "--map", str(m)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(m) in err[0] and f"field '{field}'" in err[0]
    assert "Traceback" not in err[0] and not out.exists()


def test_cli_bad_value_names_data_file_line_and_column(tmp_path, capsys):
    from dbbkit.cli import main
    p = _write(tmp_path, "export.csv", SEMICOLON.replace("9,997", "9,9x7"))
    m = _write(tmp_path, "m.toml", _docs_example("semicolon"))
    out = tmp_path / "o.mcap"
    assert main(["convert", str(p), str(out), "--map", str(m)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{p}:7, field 'Ist X'" in err[0] and not out.exists()


def test_large_file_fast_path_and_exact_error_line(tmp_path):
    """Beyond the 1 MB head: the header is found in the head, values parse in bulk, and
    a bad value deep in the file still names its line (comment lines counted)."""
    n = 30000
    t = np.arange(n) * 1e-3
    rows = [f"{i * 1e-3!r};{float(np.sin(i * 1e-3))!r};{float(np.cos(i * 1e-3))!r}"
            .replace(".", ",")
            for i in range(n)]
    rows.insert(100, "# a comment in the data")
    text = "Export\n# channels\nt;c;f\n" + "\n".join(rows) + "\n"
    p = _write(tmp_path, "big.csv", text)
    assert p.stat().st_size > (1 << 20)
    m = _write(tmp_path, "m.toml", '[read]\ndelimiter = ";"\ndecimal = ","\ncomment = "#"\n'
               'skip_rows = 1\n[time]\ncolumn = "t"\n[columns]\nx_cmd = "c"\nx_fb = 3\n')
    log = read_log(p, map=m)
    assert np.allclose(log.t, t) and np.array_equal(log["x_fb"], np.cos(t))
    lines = text.split("\n")
    k = 25000 + 3 + 1                     # data row 25000 (0-based) sits after one comment
    lines[k] = lines[k].split(";")[0] + ";oops;1"
    bad = _write(tmp_path, "bad.csv", "\n".join(lines))
    with pytest.raises(LogParseError, match="'oops'") as info:
        read_log(bad, map=m)
    assert info.value.line == k + 1 and info.value.field == "c"
