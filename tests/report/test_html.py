"""The HTML report: content, autoescaping, self-containment, no-clobber output."""
from __future__ import annotations

import re

import pytest

import dbbkit.report.analysis as report_analysis
from dbbkit.errors import DbbkitError, OutputError
from dbbkit.log.registry import write_log
from dbbkit.report.html import Report, render_report
from dbbkit.report.records import Cell, Table


@pytest.fixture
def folder(tmp_path, make_circle, ref_analysis, monkeypatch):
    """Six circle logs (two controllers, two feeds, CCW; one CW) and the independent analysis."""
    monkeypatch.setattr(report_analysis, "_analyze",
                        lambda logs, *_: (ref_analysis(logs, [lg.source_path for lg in logs]), None))
    d = tmp_path / "logs"
    d.mkdir()
    for feed in (1000, 3000):
        for ctrl, lag, rerr in (("P+VFF", 0.003, 5.0), ("P+ZPETC+DDOB+CCC+NC", 0.0002, 1.0)):
            write_log(make_circle(feed=feed, controller=ctrl, lag_s=lag, radius_err_um=rerr,
                                  n=3000, seed=feed),
                      d / f"c{feed}_{ctrl.replace('+', '_')}_ccw.csv")
    write_log(make_circle(feed=3000, controller="P+VFF", direction="cw", lag_s=0.003,
                          radius_err_um=5.0, n=3000), d / "c3000_P_VFF_cw.csv")
    (d / "README.md").write_text("not a log\n")
    return d


def _svgs(html: str) -> list[str]:
    return re.findall(r"<svg.*?</svg>", html, re.S)


def test_report_of_a_folder_has_every_section(folder, tmp_path):
    out = render_report([folder], tmp_path / "r.html", command_line="dbbkit report logs")
    html = out.read_text(encoding="utf-8")
    for title in ("Summary by feed rate and controller", "Contour error by controller and feed",
                  "Circle tests", "Inputs"):
        assert title in html
    assert "dbbkit report logs" in html
    # one polar + one contour + one tracking figure per circle test (4 tests, one paired),
    # plus 2 bar charts per direction of the single radius, plus one feed-sweep figure per
    # controller (each tested at two feeds)
    assert len(_svgs(html)) == 4 * 3 + 4 + 2
    assert "Feed sweeps: geometry or servo" in html
    assert "README.md" in html  # listed as skipped
    # SHA-256 of each log is listed
    import hashlib
    for p in folder.glob("*.csv"):
        assert hashlib.sha256(p.read_bytes()).hexdigest() in html


def test_best_value_marked_per_row(folder, tmp_path):
    html = render_report([folder], tmp_path / "r.html").read_text(encoding="utf-8")
    summary = html.split("<h2>Summary by feed rate and controller")[1].split(
        "<h2>Contour error by controller")[0]
    tables = re.findall(r"<table>.*?</table>", summary, re.S)
    assert len(tables) == 2  # the max contour at a glance, then every metric
    glance = re.findall(r"<tr.*?</tr>", tables[0], re.S)[1:]
    rows = re.findall(r"<tr.*?</tr>", tables[1], re.S)
    contour_rows = [r for r in rows if "max contour" in r] + glance
    assert contour_rows
    for r in contour_rows:
        cells = re.findall(r'<td class="num( best)?"[^>]*>([^<]*)</td>', r)
        vals = [(b, float(v)) for b, v in cells if v not in ("—",)]
        if len(vals) >= 2:
            best = min(v for _, v in vals)
            assert all((b == " best") == (v == best) for b, v in vals)
    # the full controller (1 µm radius error) beats P+VFF (5 µm) on max contour
    assert any("best" in r for r in contour_rows)


def test_metadata_is_escaped(tmp_path, make_circle, ref_analysis, monkeypatch):
    monkeypatch.setattr(report_analysis, "_analyze",
                        lambda logs, *_: (ref_analysis(logs, [lg.source_path for lg in logs]), None))
    evil = "<script>alert('x')</script>"
    p = tmp_path / "evil.csv"
    write_log(make_circle(machine=evil, notes=evil, controller=evil, n=2000), p)
    html = render_report([p], tmp_path / "r.html", command_line=f"dbbkit report {evil}",
                         title=evil).read_text(encoding="utf-8")
    assert "<script" not in html
    assert "&lt;script&gt;" in html


def test_self_contained(folder, tmp_path):
    html = render_report([folder], tmp_path / "r.html").read_text(encoding="utf-8")
    assert "<script" not in html
    assert not re.search(r'(src|href)="(https?:)?//', html)
    assert "<link" not in html
    assert "@media print" in html
    # ids are unique across the inline SVGs
    ids = re.findall(r'\sid="([^"]+)"', html)
    assert len(ids) == len(set(ids))


def test_refuses_to_overwrite(folder, tmp_path):
    out = tmp_path / "r.html"
    out.write_text("keep")
    with pytest.raises(OutputError, match="already exists"):
        render_report([folder], out)
    assert out.read_text() == "keep"
    render_report([folder], out, force=True)
    assert out.read_text() != "keep"


def test_bad_inputs(tmp_path):
    with pytest.raises(DbbkitError, match="no such file"):
        render_report([tmp_path / "missing.csv"], tmp_path / "r.html")
    bad = tmp_path / "x.json"
    bad.write_text('{"hello": 1}')
    with pytest.raises(DbbkitError, match="not a dbbkit"):
        render_report([bad], tmp_path / "r.html")
    bad.write_text('{"hello": ')
    with pytest.raises(DbbkitError, match="x.json:1: not valid JSON"):
        render_report([bad], tmp_path / "r.html")


def test_analysis_json_input_without_logs(tmp_path, make_circle, ref_analysis):
    import json
    a = ref_analysis([make_circle(n=2000)])
    p = tmp_path / "a.json"
    p.write_text(json.dumps(a))
    html = render_report([p], tmp_path / "r.html").read_text(encoding="utf-8")
    assert "Only the analysis result is available" in html
    assert "Error-source diagnosis" in html


def test_report_class_builds_sections(tmp_path):
    from matplotlib.figure import Figure
    rep = Report("Notebook <b>report</b>", meta=[("machine", "m1")])
    sec = rep.add_section("Results")
    fig = Figure()
    fig.add_subplot().plot([0, 1], [1, 0])
    rep.add_figure(fig, "a line", section=sec)
    rep.add_table({"controller": ["P", "P+VFF"], "max contour [µm]": [40.0, 22.2]},
                  "results", section=sec)
    rep.add_table(Table(["a", "b"], [[Cell("x"), Cell("1", best=True, numeric=True)]]))
    rep.add_text("done", section="Conclusion")
    out = rep.save(tmp_path / "n.html")
    html = out.read_text(encoding="utf-8")
    assert "Notebook &lt;b&gt;report&lt;/b&gt;" in html
    assert len(_svgs(html)) == 1 and "22.2" in html and "Conclusion" in html
    assert 'class="num best"' in html
    with pytest.raises(TypeError):
        rep.add_figure(object())


def test_parallel_equals_serial(folder, tmp_path):
    a = render_report([folder], tmp_path / "a.html", jobs=1).read_text(encoding="utf-8")
    b = render_report([folder], tmp_path / "b.html", jobs=2).read_text(encoding="utf-8")
    strip = lambda h: re.sub(r"\d{4}-\d\d-\d\d \d\d:\d\d [A-Z]*", "DATE", h)  # noqa: E731
    assert strip(a) == strip(b)
