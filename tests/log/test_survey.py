"""From an unknown file to a map: ``dbbkit info`` lists what a foreign file holds and
``--suggest-map`` prints a starter map that, after the obvious edit, reads the file."""
from __future__ import annotations

import json
import re

import numpy as np
import pytest
import scipy.io
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dbbkit import read_log, write_log
from dbbkit.cli import main
from dbbkit.errors import UnknownFormatError
from dbbkit.log.survey import detect_layout, guess_signal, survey
from .formats.test_mapped import SEMICOLON, _tsv_headerless
from .matlab_fixtures import write_dspace, write_dspace_v73


def _suggest(capsys, path) -> tuple[str, str]:
    assert main(["info", str(path), "--suggest-map"]) == 0
    cap = capsys.readouterr()
    return cap.out, cap.err


def _uncomment(text: str, edits: dict[str, str]) -> str:
    """The obvious edit: give a canonical name to commented source lines."""
    for source, canon in edits.items():
        text, n = re.subn(rf"^# \?_\? = {re.escape(source)}", f"{canon} = {source}", text,
                          flags=re.M)
        assert n == 1, (source, text)
    return text


@pytest.mark.parametrize("name,expected", [
    ("X1_CommandPosition", "x_cmd"), ("X1_ActualPosition", "x_fb"), ("y_target", "y_cmd"),
    ("EncoderX", "x_fb"), ("xposr", "x_cmd"), ("PosY", "y_fb"), ("z.fb", "z_fb"),
    ("Iq_X", "x_cur"), ("torqueY", "y_cur"), ("SpeedX", "x_vel"), ("X vel cmd", "x_vcmd"),
    ("Soll X", "x_cmd"), ("Ist Y", "y_fb"), ("Y1_CurrentFeedback", "y_cur"),
    ("Pos", None), ("demand", None), ("ux", None), ("spare", None), ("XYpos", None),
])
def test_guess_signal(name, expected):
    assert guess_signal(name)[0] == expected


def test_dspace_info_and_suggested_map_reads_as_is(tmp_path, capsys):
    p = tmp_path / "run.mat"
    t, sigs = write_dspace(p, n=400)
    text, err = _suggest(capsys, p)
    assert 'format = "dspace"' in text and "--suggest-map" not in text
    for line in ('x_cmd = "xposr"', 'y_cmd = "yposr"', 'x_fb = "EncoderX"', 'y_fb = "EncoderY"'):
        assert any(ln.startswith(line) for ln in text.splitlines()), line
    assert re.search(r"^# \?_\? = \"Watch\"", text, re.M)   # unclear axis: commented
    m = tmp_path / "my.toml"
    m.write_text(text.replace('# test = "circle"', 'test = "circle"'))
    log = read_log(p, map=m)
    assert np.array_equal(log["x_fb"], sigs["Model Root/EncoderX/Pos"])
    assert np.array_equal(log.t, t) and log.metadata.test == "circle"
    assert "suggested" in err and text not in err


def test_v73_dspace_suggests_the_same(tmp_path, capsys):
    a, b = tmp_path / "a.mat", tmp_path / "b.mat"
    write_dspace(a, n=100)
    write_dspace_v73(b, n=100)
    ta, _ = _suggest(capsys, a)
    tb, _ = _suggest(capsys, b)
    assert ta.replace("a.mat", "b.mat") == tb


def test_headerless_tsv_info_and_map_after_edit(tmp_path, capsys):
    data = _tsv_headerless()
    p = tmp_path / "drive.tsv"
    p.write_text("".join("\t".join(repr(float(v)) for v in row) + "\n" for row in data))
    assert main(["info", str(p)]) == 0
    cap = capsys.readouterr()
    assert "6 columns" in cap.out and "no header" in cap.out
    assert "column 2" in cap.out and "--suggest-map" in cap.err
    text, _ = _suggest(capsys, p)
    assert "header = false" in text and "column = { column = 1 }" in text
    assert "scale = 0.001" in text                                # steps of 1, taken as ms
    m = tmp_path / "my.toml"
    m.write_text(_uncomment(text, {"{ column = 2 }": "x_cmd", "{ column = 4 }": "x_fb"}))
    log = read_log(p, map=m)
    assert np.array_equal(log.t, data[:, 0] * 1e-3)
    assert np.array_equal(log["x_cmd"], data[:, 1]) and np.array_equal(log["x_fb"], data[:, 3])


def test_semicolon_csv_detected_and_suggested(tmp_path, capsys):
    p = tmp_path / "export.csv"
    p.write_text(SEMICOLON)
    info = survey(p)
    lay = info["layout"]
    assert (lay["delimiter"], lay["decimal"], lay["comment"], lay["skip_rows"], lay["header"]) \
        == (";", ",", "#", 2, True)
    assert [c["name"] for c in info["columns"]] == ["Zeit [s]", "Soll X", "Ist X", "Soll Y",
                                                    "Ist Y"]
    assert info["columns"][2]["first"] == [9.998, 9.997, 9.996]
    text, _ = _suggest(capsys, p)
    m = tmp_path / "my.toml"
    m.write_text(text)
    log = read_log(p, map=m)                                  # all names were sure
    assert log["x_fb"].tolist() == [9.998, 9.997, 9.996] and log.axes == ("x", "y")


def test_matrix_mat_info_and_map_after_edit(tmp_path, capsys):
    from .formats.test_matfile import _matrix
    data = _matrix()
    p = tmp_path / "lab.mat"
    scipy.io.savemat(p, {"data": data})
    assert main(["info", str(p), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["variables"][0]["what"] == "a 20000x7 double matrix"
    assert main(["info", str(p)]) == 0
    assert "a 20000x7 double matrix" in capsys.readouterr().out
    text, _ = _suggest(capsys, p)
    assert 'column = { source = "data", column = 1 }' in text
    m = tmp_path / "my.toml"
    m.write_text(_uncomment(text, {'{ source = "data", column = 2 }': "x_cmd",
                                   '{ source = "data", column = 3 }': "x_fb"}))
    log = read_log(p, map=m)
    assert np.array_equal(log["x_cmd"], data[:, 1]) and np.array_equal(log.t, data[:, 0])


def test_struct_mat_lists_paths(tmp_path, capsys):
    t = np.arange(100) * 1e-3
    scipy.io.savemat(tmp_path / "s.mat", {"trace": {"time": t, "x": {"cmd": np.sin(t),
                                                                     "act": np.sin(t)}}})
    info = survey(tmp_path / "s.mat")
    paths = [v["path"] for v in info["variables"]]
    assert "trace.x.cmd" in paths and "trace.time" in paths
    text, _ = _suggest(capsys, tmp_path / "s.mat")
    m = tmp_path / "my.toml"
    m.write_text(text)
    log = read_log(tmp_path / "s.mat", map=m)
    assert np.array_equal(log.t, t) and np.array_equal(log["x_cmd"], np.sin(t))


def test_known_formats_need_no_map_and_junk_is_unknown(tmp_path, capsys):
    from .conftest import circle_log
    p = tmp_path / "x.csv"
    write_log(circle_log(20), p)
    assert main(["info", str(p), "--suggest-map"]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and "needs no map" in cap.err
    junk = tmp_path / "junk.bin"
    junk.write_bytes(bytes(range(256)) * 4)
    assert main(["info", str(junk)]) == 2
    assert "unknown log format" in capsys.readouterr().err
    with pytest.raises(UnknownFormatError):
        survey(junk)


rows = st.lists(st.lists(st.floats(-1e4, 1e4, allow_nan=False).map(lambda v: round(v, 3)),
                         min_size=3, max_size=3), min_size=3, max_size=20)


@settings(max_examples=50, deadline=None)
@given(rows=rows, delimiter=st.sampled_from([",", ";", "\t", "whitespace"]),
       decimal=st.sampled_from([".", ","]), header=st.booleans(),
       preamble=st.lists(st.sampled_from(["Export", "Machine: M1 test run"]), max_size=2))
def test_detect_layout_finds_what_was_written(rows, delimiter, decimal, header, preamble):
    if decimal == delimiter:
        decimal = "."
    sep = " " if delimiter == "whitespace" else delimiter
    fmt = (lambda v: repr(v).replace(".", ",")) if decimal == "," else repr
    lines = preamble + (["a" + sep + "b" + sep + "c"] if header else []) + \
        [sep.join(fmt(v) for v in r) for r in rows] + [""]
    found = detect_layout(lines)
    assert found is not None
    layout, start, ncol = found
    assert ncol == 3 and start == len(preamble) + header
    assert layout.header == header and layout.skip_rows == len(preamble)
    if any(("." in fmt(v) or "," in fmt(v)) for r in rows for v in r):
        assert layout.decimal == decimal
    if delimiter in (";", "\t"):
        assert layout.delimiter == delimiter


@settings(max_examples=80, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(prefix=st.sampled_from([b"", b"t,a\n", b"MATLAB 5.0 MAT-file", b"MATLAB 7.3 MAT-file",
                               b"\x89HDF\r\n\x1a\n", b"1;2\n3;4\n",
                               b"# x\n1 2\n"]),
       body=st.binary(max_size=300))
def test_info_on_arbitrary_bytes_is_exit_0_or_2(tmp_path, capsys, prefix, body):
    p = tmp_path / "junk.dat"
    p.write_bytes(prefix + body)
    assert main(["info", str(p)]) in (0, 2)
    assert main(["info", str(p), "--suggest-map"]) in (0, 2)
    err = capsys.readouterr().err
    assert "Traceback" not in err
