"""The report of objects (``dbbkit.Report``) and the file loader on top of it."""
from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from conftest import replay_comparison

import dbbkit.report.analysis as report_analysis
from dbbkit.errors import DbbkitError, OutputError
from dbbkit.log.registry import read_log, write_log
from dbbkit.report.html import render_report
from dbbkit.report.inputs import json_kind
from dbbkit.report.report import Report

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "sample_logs"
PAIR = [SAMPLES / "circle_R50_F8000_CCW_P-VFF.pmc", SAMPLES / "circle_R50_F8000_CW_P-VFF.pmc"]


def _same_page(html: str) -> str:
    """The page without its clock (the header's date) and the blanks between tags."""
    html = re.sub(r"\d{4}-\d\d-\d\d \d\d:\d\d [A-Z+0-9-]*", "DATE", html)
    return re.sub(r">\s+<", "><", html)


@pytest.fixture
def files(tmp_path):
    """One circle in both directions (CSV logs), a profile and a replay folder."""
    from dbbkit.ident.profile import builtin_profile
    d = tmp_path / "in"
    (d / "replay").mkdir(parents=True)
    for p in PAIR:
        write_log(read_log(p), d / (p.stem + ".csv"))
    builtin_profile("paper-vmc").save(d / "profile.json")
    (d / "replay" / "comparison.json").write_text(json.dumps(replay_comparison()))
    return d


def test_report_from_objects_equals_report_from_files(files, tmp_path, ref_analysis,
                                                      monkeypatch):
    import hashlib
    from dbbkit.dbb.result import analysis_from_json
    monkeypatch.setattr(report_analysis, "_analyze",  # the loader is tested, not the analysis
                        lambda logs, *_: (ref_analysis(logs, [lg.source_path for lg in logs]),
                                          None))
    logs = sorted(files.glob("*.csv"))
    given = files / "given.json"  # an analysis JSON of another log
    other = read_log(SAMPLES / "circle_R50_F8000_CCW_P-ZPETC.mcap")
    given.write_text(json.dumps(ref_analysis([other])))
    paths = [*logs, given, files / "replay"]
    a = render_report(paths, tmp_path / "files.html", jobs=1).read_text(encoding="utf-8")
    rep = Report(jobs=1)
    rep.add_logs([read_log(p) for p in logs])
    rep.add_analysis(analysis_from_json(json.loads(given.read_text())), source=given,
                     sha256=hashlib.sha256(given.read_bytes()).hexdigest())
    comp = files / "replay" / "comparison.json"
    rep.add_replay(json.loads(comp.read_text()), folder=files / "replay",
                   sha256=hashlib.sha256(comp.read_bytes()).hexdigest())
    b = rep.save(tmp_path / "objects.html").read_text(encoding="utf-8")
    assert _same_page(a) == _same_page(b)
    assert "Replay: predicted controllers" in b and "given.json" in b
    assert b.count("P+ZPETC") >= 2 and "G(b)" in b


def test_analysis_details_are_not_analysed_again(files, monkeypatch):
    """``add_analysis(analyze_details(...))`` draws the same pages as the logs would, from
    the arrays it holds: the report analyses nothing itself."""
    from dbbkit.dbb.analyze import analyze_details
    logs = [read_log(p) for p in sorted(files.glob("*.csv"))]
    from_logs = Report(jobs=1)
    from_logs.add_logs(logs)
    a = from_logs.render()
    details = analyze_details(logs, paths=[lg.source_path for lg in logs])

    def refuse(*_a, **_k):
        raise AssertionError("the report analysed a log it was given the analysis of")
    monkeypatch.setattr(report_analysis, "_analyze", refuse)
    rep = Report(jobs=1)
    rep.date = from_logs.date
    rep.add_logs(logs)        # covered by the details: not analysed
    rep.add_analysis(details)
    b = rep.render()
    assert "Circle tests" in b
    # the inputs note counts the analysis passed in; everything else is the same page
    note = '<p class="note">1 analysis result(s) passed in by the caller.</p>'
    assert note in b
    assert _same_page(a) == _same_page(b.replace(note, ""))


def test_a_log_in_memory_is_reported_without_writing_it(tmp_path, monkeypatch, ref_analysis):
    """A log that was never written (as :func:`dbbkit.simulate` returns it)."""
    import dataclasses
    monkeypatch.setattr(report_analysis, "_analyze",
                        lambda logs, *_: (ref_analysis(logs), None))
    log = dataclasses.replace(read_log(PAIR[0]), source_path=None, sha256=None)
    rep = Report(title="Simulated circle", jobs=1)
    rep.add_logs(log)
    html = rep.render()
    assert "Simulated circle" in html and "(in memory)" in html
    assert "Circle tests" in html and "P+VFF" in html
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("method, arg", [
    ("add_logs", "sample_logs/prbs_X.pmc"),
    ("add_logs", [None]),
    ("add_analysis", {"dbbkit_version": "0.1.0"}),
    ("add_identification", "profile.json"),
    ("add_profile", {"dbbkit_profile": 1}),
    ("add_design", {"dbbkit_design": 1}),
    ("add_tuning", {"tests": []}),
    ("add_replay", {"logs": []}),
    ("add_ballbar", 3.0),
])
def test_wrong_type_is_a_dbbkit_error(method, arg):
    rep = Report()
    with pytest.raises(DbbkitError, match=rf"Report\.{method} needs .*, got "):
        getattr(rep, method)(arg)
    assert not rep.has_content


def test_add_identification_once(tmp_path):
    from dbbkit.ident.identify import identify
    ident = identify([read_log(SAMPLES / f"{k}_{a}.pmc")
                      for k in ("sweep", "prbs") for a in ("X", "Y")])
    rep = Report(jobs=1)
    rep.add_identification(ident)
    with pytest.raises(DbbkitError, match="identification already"):
        rep.add_identification(ident)
    assert [f.kind for f in rep._inp.files] == ["profile"]


def test_save_refuses_to_overwrite(tmp_path):
    rep = Report(jobs=1)
    rep.add_replay(replay_comparison())
    out = tmp_path / "r.html"
    out.write_text("keep me")
    with pytest.raises(OutputError, match="exists"):
        rep.save(out)
    assert out.read_text() == "keep me"
    rep.save(out, force=True)
    assert "Replay: predicted controllers" in out.read_text(encoding="utf-8")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.html"]  # no temporary left


def test_generic_sections_follow_the_built_ones(tmp_path):
    rep = Report(jobs=1)
    rep.add_replay(replay_comparison())
    rep.add_text("Backlash on X was adjusted on 2 May.", section="Service notes")
    html = rep.render()
    assert html.index("Replay: predicted controllers") < html.index("Service notes")
    assert "Backlash on X was adjusted" in html
    assert rep.render() == html  # rendered twice, built once: the same page


# ---- the loader: a JSON file's kind is the key it declares --------------------------------
@pytest.mark.parametrize("doc, kind", [
    ({"dbbkit_profile": 1, "machine": "m"}, "profile"),
    ({"dbbkit_design": 1, "axes": {}}, "design"),
    ({"dbbkit_replay": 1, "logs": []}, "replay"),
    ({"dbbkit_baseline": 1, "dbbkit_version": "0.1.0", "entries": {}}, "baseline"),
    ({"dbbkit_batch": 1, "dbbkit_version": "0.1.0"}, "batch results"),
    ({"dbbkit_version": "0.1.0", "logs": []}, "analysis"),
    ([{"dbbkit_version": "0.1.0"}, {"dbbkit_version": "0.1.0"}], "analysis"),
    ({"results": [{"dbbkit_version": "0.1.0"}]}, "analysis"),
    # what the old loader guessed from incidental keys is no dbbkit document
    ({"axes": {}, "ccc_gain": 1.0}, None),
    ({"rows": [], "configurations": {}}, None),
    ({"contour_um": {"max": 1.0}, "tracking_um": {}}, None),
    ([], None), ("text", None),
])
def test_json_kind_is_declared(doc, kind):
    assert json_kind(doc) == kind


def test_unknown_json_is_exit_2_naming_the_file(tmp_path, capsys):
    from dbbkit.cli import main
    bad = tmp_path / "thing.json"
    bad.write_text(json.dumps({"contour_um": {"max": 1.0}, "tracking_um": {}}))
    out = tmp_path / "r.html"
    assert main(["report", str(bad), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(bad) in err and "not a dbbkit JSON" in err
    assert "Traceback" not in err and not out.exists()
    base = tmp_path / "baseline.json"
    base.write_text(json.dumps({"dbbkit_baseline": 1, "dbbkit_version": "x", "entries": {}}))
    assert main(["report", str(base), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "baseline file, not a report input" in err


def test_a_folder_skips_other_json_and_reads_an_analysis(tmp_path, make_circle, ref_analysis):
    d = tmp_path / "logs"
    d.mkdir()
    log = make_circle(n=1500)
    (d / "a.json").write_text(json.dumps(ref_analysis([log])))
    (d / "baseline.json").write_text(json.dumps({"dbbkit_baseline": 1, "dbbkit_version": "x",
                                                 "entries": {}}))
    (d / "notes.json").write_text(json.dumps({"operator": "A. N. Other"}))
    html = render_report([d], tmp_path / "r.html", jobs=1).read_text(encoding="utf-8")
    assert "1 analysis result(s)" in html
    assert "Skipped (not logs or dbbkit JSON): baseline.json, notes.json" in html


def test_a_malformed_analysis_json_names_the_file(tmp_path):
    bad = tmp_path / "a.json"
    bad.write_text(json.dumps({"dbbkit_version": "0.1.0", "logs": "none"}))
    with pytest.raises(DbbkitError, match="not a valid analysis") as exc:
        render_report([bad], tmp_path / "r.html")
    assert str(bad) in str(exc.value)


def test_replay_results_are_reported_from_memory(tmp_path, monkeypatch):
    """``add_replay(replay(...), profile=...)``: the comparison is built from the results
    and the per-log figures drawn from their simulated logs; nothing is written or read."""
    from dbbkit.ident.profile import builtin_profile
    from dbbkit.sim.replay import replay
    prof = builtin_profile("paper-vmc")
    log = read_log(PAIR[0])
    res = replay(log, prof, ["P", "P+ZPETC"])
    rep = Report(jobs=1)
    with pytest.raises(DbbkitError, match="needs profile="):
        rep.add_replay([res])
    with pytest.raises(DbbkitError, match="Report.add_replay needs"):
        rep.add_replay([res, "not a result"], profile=prof)
    rep.add_replay(res, profile=prof)
    import dbbkit.log.registry as registry
    monkeypatch.setattr(registry, "read_log", lambda *a, **k: pytest.fail("read a file"))
    html = rep.render()
    assert "Replay: predicted controllers · paper-vmc" in html
    assert "Predicted contour error against angle" in html
    assert "Model validation: tracking error, recorded against replayed" in html
    assert "Simulated logs not found" not in html
    assert "(in memory)" in html and list(tmp_path.iterdir()) == []


def test_batch_log_page_reads_nothing_again(tmp_path, monkeypatch, ref_analysis):
    """A batch's per-log page is the Report of the logs and analysis the task holds."""
    from dbbkit.batch.reports import write_log_report
    from dbbkit.dbb.result import analysis_from_json
    import dbbkit.log.registry as registry
    log = read_log(PAIR[0])
    analysis = analysis_from_json(ref_analysis([log], [PAIR[0]]))
    monkeypatch.setattr(registry, "read_log", lambda *a, **k: pytest.fail("read a file"))
    out = write_log_report([str(PAIR[0])], [log], analysis, tmp_path / "logs" / "p.html")
    html = out.read_text(encoding="utf-8")
    assert "R50 F8000 · P+VFF · CCW" in html and log.sha256 in html
