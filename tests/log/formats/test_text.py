"""Shared text-reader helpers: the layout object, and error messages that quote at most a
short excerpt of an offending value, on every text reader (a field of two million
digits gives a one-line error of a few hundred characters, not a 2 MB line)."""
from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbbkit import read_log
from dbbkit.cli import main
from dbbkit.errors import DbbkitError, MAX_MESSAGE_CHARS, excerpt
from dbbkit.log.formats._text import TextLayout, data_line_number, first_rows

HUGE = "1" * 2_000_000
CSV_HEAD = "# dbbkit-log: 1\n# sample_period_s: 0.001\nt,x_cmd,x_fb\n"
LIMIT = 400


@settings(max_examples=100, deadline=None)
@given(st.text(max_size=300), st.integers(5, 80))
def test_excerpt_is_short_one_line_and_keeps_short_values(value, limit):
    out = excerpt(value, limit)
    assert "\n" not in out and len(out) <= 4 * limit + 60
    if len(value) <= limit:
        assert out == repr(value)
    else:
        assert f"({len(value)} characters)" in out


def test_every_message_is_capped():
    err = DbbkitError("x" * 10 * MAX_MESSAGE_CHARS, path="f.csv")
    assert len(str(err)) < MAX_MESSAGE_CHARS + 100 and "characters omitted" in str(err)


def _cases(tmp_path):
    """(data file, map or None) pairs with a 2-million-digit field, one per text reader
    and per place a value is quoted."""
    out = {}
    p = tmp_path / "d.csv"
    p.write_text(f"{CSV_HEAD}0,1,1\n0.001,{HUGE},1\n")
    out["dbbkit-csv data"] = (p, None)
    p = tmp_path / "dt.csv"
    p.write_text(f"{CSV_HEAD}0,1,1\n0.001,1{HUGE}x,1\n")
    out["dbbkit-csv text"] = (p, None)
    p = tmp_path / "dm.csv"
    p.write_text(f"# dbbkit-log: 1\n# feed_mm_min: {HUGE}x\nt,x_cmd,x_fb\n0,1,1\n0.001,1,1\n")
    out["dbbkit-csv metadata"] = (p, None)
    p = tmp_path / "v.csv"
    p.write_text(f"# dbbkit-log: {HUGE}\nt,x_cmd,x_fb\n0,1,1\n")
    out["dbbkit-csv version"] = (p, None)
    p = tmp_path / "t.pmc"
    p.write_text(f"[PMC6000 TRACE]\nTs_us=1000\nCountsPerMM=1000\n[DATA]\nN X.CMD X.FB\n"
                 f"0 1 1\n1 {HUGE} 1\n")
    out["pmc6000 data"] = (p, None)
    p = tmp_path / "h.pmc"
    p.write_text(f"[PMC6000 TRACE]\nTs_us=1{HUGE}x\nCountsPerMM=1000\n[DATA]\n"
                 f"N X.CMD X.FB\n0 1 1\n")
    out["pmc6000 header"] = (p, None)
    p = tmp_path / "p.csv"
    p.write_text(f"# dbbkit-polar: 1\n# radius_mm: 50\n# sample_period_s: 0.001\n"
                 f"angle_deg,radial_deviation_um\n0,1\n1,{HUGE}x\n")
    out["polar data"] = (p, None)
    p = tmp_path / "ph.csv"
    p.write_text(f"# dbbkit-polar: 1\n# radius_mm: 50\n{HUGE}\n0,1\n")
    out["polar header"] = (p, None)
    m = tmp_path / "m.toml"
    m.write_text('[time]\ncolumn = "t"\n[columns]\nx_cmd = "a"\nx_fb = "b"\n')
    p = tmp_path / "map.csv"
    p.write_text(f"t,a,b\n0,1,1\n1,{HUGE},1\n")
    out["mapped csv"] = (p, m)
    p = tmp_path / "mapx.csv"
    p.write_text(f"t,a,b\n0,1,1\n1,{HUGE}x,1\n")
    out["mapped csv text"] = (p, m)
    p = tmp_path / "maph.csv"
    p.write_text(f"t,a,{HUGE}\n0,1,1\n")
    out["mapped header"] = (p, m)
    m2 = tmp_path / "m2.toml"
    m2.write_text(f'[time]\ncolumn = "t"\n[columns]\nx_cmd = "a"\nx_fb = "{HUGE}"\n')
    out["map source"] = (tmp_path / "map.csv", m2)
    m3 = tmp_path / "m3.toml"
    m3.write_text(f'[time]\nperiod_s = "{HUGE}"\n[columns]\nx_cmd = "a"\n')
    out["map value"] = (tmp_path / "map.csv", m3)
    m4 = tmp_path / "m4.toml"
    m4.write_text('[read]\ndelimiter = ";"\ndecimal = ","\nheader = false\n[time]\nperiod_s = 1\n'
                  '[columns]\nx_cmd = 1\nx_fb = 2\n')
    p = tmp_path / "semi.csv"
    p.write_text(f"1,5;2,5\n1,5;{HUGE},5x\n")
    out["mapped decimal comma"] = (p, m4)
    return out


CASES = ["dbbkit-csv data", "dbbkit-csv text", "dbbkit-csv metadata", "dbbkit-csv version",
         "pmc6000 data", "pmc6000 header", "polar data", "polar header", "mapped csv",
         "mapped csv text", "mapped header", "map source", "map value", "mapped decimal comma"]


@pytest.mark.parametrize("case", CASES)
def test_errors_quote_only_a_short_excerpt(tmp_path, case):
    path, cmap = _cases(tmp_path)[case]
    with pytest.raises(DbbkitError) as info:
        read_log(path, map=cmap)
    msg = str(info.value)
    assert len(msg) < LIMIT, msg[:500]
    assert "\n" not in msg


def test_cli_error_line_is_short(tmp_path, capsys):
    path, _ = _cases(tmp_path)["dbbkit-csv data"]
    assert main(["info", str(path)]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and len(err) < LIMIT and str(path) in err


def test_layout_split_and_line_numbers():
    lay = TextLayout(delimiter=";", decimal=",", comment="#", skip_rows=1)
    lines = ["preamble", "# c", "a;b", "", "1,5;2", "# x", "3;4"]
    assert first_rows(lines, lay) == [(2, "a;b")]
    assert lay.split(' "1,5" ; 2 # tail') == ["1,5", "2"]
    assert lay.number("1,5") == 1.5
    assert data_line_number(lines, lay, 3, 0) == 5 and data_line_number(lines, lay, 3, 1) == 7
    ws = TextLayout(delimiter="whitespace")
    assert ws.split("  1 \t 2   3 ") == ["1", "2", "3"]
