"""Tests of ``dbbkit batch`` (dbbkit/batch/).

Most tests inject a small, exact analysis function (:func:`exact_analysis`: tracking
error per axis and radial contour error of a circle about its nominal centre), so
discovery, grouping, baselines, JUnit, atomicity and parallelism are tested on known
numbers independently of the analysis module; the tests marked ``real`` run the
real :func:`dbbkit.dbb.analyze.analyze`.
"""
from __future__ import annotations

import json
import re
import shutil
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from dbbkit.batch import BatchResult, run_batch
from dbbkit.report.text import format_batch
from dbbkit.batch.baseline import load_baseline
from dbbkit.batch.checks import (Tolerance, checked_metrics, compare_metrics, parse_tolerances,
                                 stable, stable_float, tolerance_for)
from dbbkit.batch.discover import discover_logs
from dbbkit.batch.progress import Progress
from dbbkit.errors import DbbkitError, OutputError, UsageError
from dbbkit.log.model import Metadata, ServoLog
from dbbkit.log.registry import write_log

ROOT = Path(__file__).resolve().parents[1]


# ---- synthetic circle logs with known errors ---------------------------------------------
def circle_log(*, radius=5.0, feed=1000.0, direction="ccw", backlash_um=2.0, lag_ms=1.0,
               controller="P+VFF", machine="m1", seed=0, ts=0.001) -> ServoLog:
    """One revolution of a commanded circle; feedback lags by ``lag_ms`` and has
    lost motion ``backlash_um`` per axis (a step of that size at every reversal)."""
    v = feed / 60.0
    n = int(2 * np.pi * radius / v / ts) + 1
    t = np.arange(n) * ts
    sgn = 1.0 if direction == "ccw" else -1.0
    th = sgn * v / radius * t
    x_cmd, y_cmd = radius * np.cos(th), radius * np.sin(th)
    thf = sgn * v / radius * (t - lag_ms * 1e-3)
    b = backlash_um * 1e-3
    x_fb = radius * np.cos(thf) - 0.5 * b * np.sign(np.gradient(x_cmd))
    y_fb = radius * np.sin(thf) - 0.5 * b * np.sign(np.gradient(y_cmd))
    rng = np.random.default_rng(seed)
    x_fb = x_fb + rng.normal(0.0, 1e-5, n)
    y_fb = y_fb + rng.normal(0.0, 1e-5, n)
    md = Metadata.from_mapping(dict(sample_period_s=ts, machine=machine, test="circle",
                                    controller=controller, feed_mm_min=feed, radius_mm=radius,
                                    center_x_mm=0.0, center_y_mm=0.0, direction=direction,
                                    lead_mm=10.0))
    return ServoLog(columns={"t": t, "x_cmd": x_cmd, "y_cmd": y_cmd, "x_fb": x_fb,
                             "y_fb": y_fb}, metadata=md)


def exact_analysis(logs):
    """Injected analysis: DESIGN.md keys computed exactly (module level: picklable)."""
    out = {"logs": [{"path": log.source_path, "samples": log.n_samples} for log in logs]}
    out["tracking_um"] = {}
    for a in ("x", "y"):
        e = np.concatenate([log.tracking_error_mm(a) for log in logs]) * 1e3
        out["tracking_um"][a] = {"max": float(np.max(np.abs(e))),
                                 "rms": float(np.sqrt(np.mean(e ** 2)))}
    md = logs[0].metadata
    r = np.concatenate([np.hypot(log["x_fb"] - md.center_x_mm, log["y_fb"] - md.center_y_mm)
                        for log in logs]) - md.radius_mm
    out["contour_um"] = {"max": float(np.max(np.abs(r)) * 1e3),
                         "rms": float(np.sqrt(np.mean(r ** 2)) * 1e3), "path": "circle"}
    out["circle"] = {"directions": [log.metadata.direction for log in logs]}
    return out


def interrupting_analysis(logs):
    """Injected analysis that is interrupted (Ctrl-C) on the third file."""
    if "c3" in Path(logs[0].source_path).name:
        raise KeyboardInterrupt
    return exact_analysis(logs)


def make_folder(root: Path, *, backlash_um=2.0) -> Path:
    """A folder of 2 feeds x 2 directions (dbbkit CSV, one nested folder) + non-logs."""
    (root / "day1" / "r5").mkdir(parents=True)
    for feed in (1000.0, 2000.0):
        for d in ("ccw", "cw"):
            write_log(circle_log(feed=feed, direction=d, backlash_um=backlash_um),
                      root / "day1" / "r5" / f"c_f{feed:g}_{d}.csv")
    (root / "README.md").write_text("# notes\nnot a log\n")
    (root / "baseline.json").write_text("{}")
    return root


def run(src, out, **kw) -> BatchResult:
    kw.setdefault("analysis", exact_analysis)
    kw.setdefault("jobs", 1)
    kw.setdefault("progress", False)
    kw.setdefault("reports", False)
    return run_batch(src, out, **kw)


def without_timestamp(path: Path) -> str:
    return re.sub(r'"generated_utc": "[^"]*"', '"generated_utc": ""', path.read_text())


@pytest.fixture
def plain_pages(monkeypatch):
    """Per-log pages without the (slower) full report: the batch's own plain page."""
    from dbbkit.batch import reports
    monkeypatch.setattr(reports, "full_report_available", lambda: False)


@pytest.fixture
def folder(tmp_path):
    return make_folder(tmp_path / "logs")


# ---- discovery -----------------------------------------------------------------------------
def test_discovery_sniffs_recursively_skips_non_logs_and_reports_damaged_ones(folder):
    (folder / "day1" / "notes.txt").write_text("operator: Lee\n")
    (folder / "day1" / "broken.mcap").write_bytes(b"\x89MCAP0\r\n garbage")   # magic: a log
    (folder / "day1" / "other.mcap").write_bytes(b"PK\x03\x04 not mcap")     # suffix: suspect
    (folder / "empty.pmc").write_bytes(b"")
    (folder / "renamed_log.dat").write_bytes((folder / "day1/r5/c_f1000_ccw.csv").read_bytes())
    (folder / ".hidden.csv").write_bytes((folder / "day1/r5/c_f1000_ccw.csv").read_bytes())
    found = discover_logs(folder)
    assert [f.rel for f in found.logs] == [
        "day1/broken.mcap", "day1/r5/c_f1000_ccw.csv", "day1/r5/c_f1000_cw.csv", "day1/r5/c_f2000_ccw.csv",
        "day1/r5/c_f2000_cw.csv", "renamed_log.dat"]          # found by content, not suffix
    assert [f.format for f in found.logs] == ["mcap"] + ["dbbkit-csv"] * 5
    assert [f.rel for f in found.suspect] == ["day1/other.mcap", "empty.pmc"]
    assert "file is empty" in found.suspect[1].problem
    assert found.skipped == ("README.md", "baseline.json", "day1/notes.txt")


def test_discovery_excludes_the_output_folder(folder, plain_pages):
    out = folder / "out"
    run(folder, out, reports=True)
    assert not any(f.rel.startswith("out/") for f in discover_logs(folder, exclude=(out,)).logs)
    again = run(folder, folder / "out2")   # the first output folder holds no logs anyway
    assert len(again.logs) == 4 and again.exit_code == 0


def test_not_a_folder(tmp_path):
    with pytest.raises(DbbkitError, match="no such folder"):
        run(tmp_path / "nope", tmp_path / "out")


# ---- results, grouping, determinism ---------------------------------------------------------
def test_results_are_complete_grouped_and_paired(folder, tmp_path):
    res = run(folder, tmp_path / "out")
    assert res.exit_code == 0 and not res.errors
    doc = json.loads((tmp_path / "out" / "results.json").read_text())
    assert doc["summary"]["logs"] == 4 and doc["summary"]["pairs"] == 2
    # four groups: feed x direction (machine, test, radius, controller equal)
    keys = [(g["key"]["feed_mm_min"], g["key"]["direction"]) for g in doc["groups"]]
    assert keys == [(1000.0, "ccw"), (1000.0, "cw"), (2000.0, "ccw"), (2000.0, "cw")]
    e = {x["id"]: x for x in doc["entries"]}
    pair = e["pair:day1/r5/c_f1000_ccw.csv+day1/r5/c_f1000_cw.csv"]
    assert pair["analysis"]["circle"]["directions"] == ["ccw", "cw"]
    one = e["day1/r5/c_f1000_ccw.csv"]
    assert one["name"] == "m1 circle R5 F1000 ccw P+VFF"
    assert one["analysis"]["logs"][0]["path"] == "day1/r5/c_f1000_ccw.csv"  # relative
    # the numbers are the injected analysis' numbers, rounded to 12 significant digits
    from dbbkit.log.registry import read_log
    direct = exact_analysis([read_log(folder / "day1/r5/c_f1000_ccw.csv")])
    assert one["metrics"]["contour_um.max"] == pytest.approx(direct["contour_um"]["max"],
                                                             rel=1e-11)
    assert (tmp_path / "out" / "index.html").read_text().count("c_f2000_cw.csv") >= 1


def test_results_json_is_deterministic_across_runs_and_job_counts(folder, tmp_path):
    run(folder, tmp_path / "a", jobs=1)
    run(folder, tmp_path / "b", jobs=2)
    run(folder, tmp_path / "c", jobs=2)
    a = without_timestamp(tmp_path / "a" / "results.json")
    assert a == without_timestamp(tmp_path / "b" / "results.json")
    assert a == without_timestamp(tmp_path / "c" / "results.json")
    # exactly one timestamp field
    assert (tmp_path / "a" / "results.json").read_text().count("generated_utc") == 1


def test_stable_float_formatting():
    assert stable_float(0.1 + 0.2) == 0.3
    assert stable_float(-0.0) == 0.0 and str(stable_float(-0.0)) == "0.0"
    assert stable_float(float("nan")) is None and stable_float(float("inf")) is None
    assert stable_float(1.234567890123456e-7) == 1.23456789012e-7


def test_pairs_need_one_log_per_direction_in_one_folder(folder, tmp_path):
    r5 = folder / "day1" / "r5"
    write_log(circle_log(feed=1000.0, direction="ccw", seed=3), r5 / "c_f1000_ccw_repeat.csv")
    (folder / "day2").mkdir()
    write_log(circle_log(feed=2000.0, direction="ccw"), folder / "day2" / "a.csv")
    res = run(folder, tmp_path / "out")
    pairs = sorted(e["id"] for e in res.entries if e["kind"] == "pair")
    # F1000 is ambiguous (two ccw logs): not paired; day2's log has no partner there
    assert pairs == ["pair:day1/r5/c_f2000_ccw.csv+day1/r5/c_f2000_cw.csv"]
    assert any("not paired (ambiguous: 2 ccw and 1 cw" in w for w in res.warnings)
    assert res.exit_code == 0


# ---- bad input --------------------------------------------------------------------------------
def test_bad_file_among_good_ones(folder, tmp_path):
    (folder / "day1" / "bad.csv").write_text(
        "# dbbkit-log: 1\n# test: circle\nt,x_cmd,x_fb\n0.000,1,1\n0.001,1\n")
    (folder / "day1" / "cut.mcap").write_bytes(b"\x89MCAP0\r\n")
    junit = tmp_path / "junit.xml"
    res = run(folder, tmp_path / "out", junit=junit, jobs=2)
    assert res.exit_code == 2
    assert sorted(e["entry"] for e in res.errors) == ["day1/bad.csv", "day1/cut.mcap"]
    bad = next(e for e in res.errors if e["entry"] == "day1/bad.csv")
    assert bad["stage"] == "read" and "day1/bad.csv:5" in bad["message"]
    assert "expected 3 fields" in bad["message"]
    assert sum(e["status"] == "ok" for e in res.logs) == 4   # the others were processed
    assert "exit 2" in format_batch(res) and "day1/bad.csv:5" in format_batch(res)
    suite = ET.parse(junit).getroot()
    assert suite.get("errors") == "2"
    errs = [c for c in suite.iter("testcase") if c.find("error") is not None]
    assert sorted(c.get("classname") for c in errs) == ["day1/bad.csv", "day1/cut.mcap"]
    doc = json.loads((tmp_path / "out" / "results.json").read_text())
    assert doc["summary"]["errors"] == 2 and doc["summary"]["exit_code"] == 2


def test_analysis_failure_is_a_bad_input_not_a_crash(folder, tmp_path):
    def fails_on_2000(logs):
        if logs[0].metadata.feed_mm_min == 2000:
            from dbbkit.errors import AnalysisError
            raise AnalysisError("less than one revolution", path=logs[0].source_path)
        return exact_analysis(logs)
    res = run(folder, tmp_path / "out", analysis=fails_on_2000, jobs=1)
    assert res.exit_code == 2
    assert {e["entry"] for e in res.errors} == {"day1/r5/c_f2000_ccw.csv",
                                               "day1/r5/c_f2000_cw.csv"}
    assert all(e["stage"] == "analyze" and e["type"] == "AnalysisError" for e in res.errors)
    assert res.errors[0]["message"].startswith("day1/r5/c_f2000_ccw.csv: less than")


def dies_on_2000_cw(logs):
    """Injected analysis whose worker process dies (a SIGBUS, as compiled code touching a
    mapped page that is gone gets) on one file; module level: picklable."""
    if logs[0].metadata.feed_mm_min == 2000 and logs[0].metadata.direction == "cw":
        import faulthandler
        import os
        import signal
        faulthandler.disable()  # no dump of the worker's stack in the test's output
        os.kill(os.getpid(), signal.SIGBUS)
    return exact_analysis(logs)


@pytest.mark.parametrize("extra", [0, 9])
def test_a_worker_that_dies_costs_its_own_file_only(folder, tmp_path, extra):
    """A file whose worker process dies is a bad input of its own: every other file is
    analysed, with the numbers of a run without it; chunks of several files (extra logs)
    and chunks of one."""
    r5 = folder / "day1" / "r5"
    for i in range(extra):
        write_log(circle_log(feed=1500.0, seed=10 + i), r5 / f"more_{i}_ccw.csv")
    res = run(folder, tmp_path / "out", analysis=dies_on_2000_cw, jobs=2, pairs=False)
    assert res.exit_code == 2
    assert [(e["entry"], e["stage"], e["type"]) for e in res.errors] == \
        [("day1/r5/c_f2000_cw.csv", "analyze", "WorkerDied")]
    assert res.errors[0]["message"].startswith("day1/r5/c_f2000_cw.csv: the worker process")
    (r5 / "c_f2000_cw.csv").unlink()
    ref = run(folder, tmp_path / "ref", jobs=1, pairs=False)
    got = {e["id"]: e["metrics"] for e in res.entries if e["id"] != "day1/r5/c_f2000_cw.csv"}
    assert got == {e["id"]: e["metrics"] for e in ref.entries}
    assert len(got) == 3 + extra


# ---- baselines --------------------------------------------------------------------------------
def test_baseline_round_trip(folder, tmp_path):
    base = tmp_path / "baseline.json"
    up = run(folder, tmp_path / "o1", baseline=base, update_baseline=True)
    assert up.exit_code == 0 and up.baseline_updated
    entries = load_baseline(base)
    e = entries["day1/r5/c_f1000_ccw.csv"]
    assert e.name == "m1 circle R5 F1000 ccw P+VFF"
    import hashlib
    assert e.sha256 == (hashlib.sha256((folder / e.paths[0]).read_bytes()).hexdigest(),)
    assert set(e.metrics) == {"contour_um.max", "contour_um.rms", "tracking_um.x.max",
                              "tracking_um.x.rms", "tracking_um.y.max", "tracking_um.y.rms"}
    res = run(folder, tmp_path / "o2", baseline=base, junit=tmp_path / "j.xml", jobs=2)
    assert res.exit_code == 0
    assert res.comparisons and all(c.status == "unchanged" for c in res.comparisons)
    assert not res.new and not res.missing
    suite = ET.parse(tmp_path / "j.xml").getroot()
    assert suite.get("failures") == "0" and int(suite.get("tests")) == 4 * 6


def test_injected_regression_exits_1_and_names_it(folder, tmp_path):
    base = tmp_path / "baseline.json"
    run(folder, tmp_path / "o1", baseline=base, update_baseline=True)
    victim = folder / "day1" / "r5" / "c_f2000_cw.csv"
    victim.unlink()
    write_log(circle_log(feed=2000.0, direction="cw", backlash_um=12.0), victim)
    junit = tmp_path / "j.xml"
    res = run(folder, tmp_path / "o2", baseline=base, junit=junit)
    assert res.exit_code == 1
    reg = {(c.entry, c.metric) for c in res.regressions}
    assert ("day1/r5/c_f2000_cw.csv", "contour_um.max") in reg
    assert all(c.entry == "day1/r5/c_f2000_cw.csv" for c in res.regressions)
    text = format_batch(res)
    assert "regressions:" in text and "m1 circle R5 F2000 cw P+VFF" in text and "exit 1" in text
    by_id = {e["id"]: e for e in res.entries}
    assert by_id["day1/r5/c_f2000_cw.csv"]["baseline_match"] == "content changed"
    assert by_id["day1/r5/c_f2000_cw.csv"]["status"] == "regressed"
    fails = [c for c in ET.parse(junit).getroot().iter("testcase")
             if c.find("failure") is not None]
    assert ("day1/r5/c_f2000_cw.csv", "contour_um.max") in {
        (c.get("classname"), c.get("name")) for c in fails}
    assert "regressed" in (tmp_path / "o2" / "index.html").read_text()
    # a generous tolerance accepts it; an improvement is reported the other way round
    ok = run(folder, tmp_path / "o3", baseline=base, tolerance="*=abs:100")
    assert ok.exit_code == 0 and not ok.regressions


def test_improvement_new_missing_and_moved(folder, tmp_path):
    base = tmp_path / "baseline.json"
    run(folder, tmp_path / "o1", baseline=base, update_baseline=True)
    r5 = folder / "day1" / "r5"
    (r5 / "c_f1000_ccw.csv").unlink()
    write_log(circle_log(feed=1000.0, direction="ccw", backlash_um=0.0, lag_ms=0.0),
              r5 / "c_f1000_ccw.csv")                                  # better
    (r5 / "c_f2000_ccw.csv").rename(folder / "moved.csv")               # moved
    (r5 / "c_f2000_cw.csv").unlink()                                    # missing
    write_log(circle_log(feed=3000.0), r5 / "c_f3000_ccw.csv")          # new
    res = run(folder, tmp_path / "o2", baseline=base, pairs=False)
    assert res.exit_code == 0
    assert {c.metric for c in res.improvements if c.entry == "day1/r5/c_f1000_ccw.csv"} >= {
        "contour_um.max", "tracking_um.x.max"}
    assert res.new == ["day1/r5/c_f3000_ccw.csv"]
    assert "day1/r5/c_f2000_cw.csv" in res.missing
    by_id = {e["id"]: e for e in res.entries}
    assert by_id["moved.csv"]["baseline_match"] == "moved"
    assert by_id["moved.csv"]["status"] == "unchanged"
    text = format_batch(res)
    assert "new (not in baseline): day1/r5/c_f3000_ccw.csv" in text
    assert "missing (in baseline, not found): day1/r5/c_f2000_cw.csv" in text


def test_update_baseline_is_refused_when_an_input_is_bad(folder, tmp_path):
    (folder / "bad.pmc").write_bytes(b"")
    base = tmp_path / "baseline.json"
    res = run(folder, tmp_path / "o", baseline=base, update_baseline=True)
    assert res.exit_code == 2 and not base.exists()
    assert any("baseline not updated" in w for w in res.warnings)


def test_baseline_errors(folder, tmp_path):
    with pytest.raises(DbbkitError, match="baseline file not found"):
        run(folder, tmp_path / "o", baseline=tmp_path / "none.json")
    junk = tmp_path / "junk.json"
    junk.write_text('{"a": 1}')
    with pytest.raises(DbbkitError, match="not a dbbkit baseline"):
        run(folder, tmp_path / "o", baseline=junk)
    with pytest.raises(OutputError, match="not a dbbkit baseline"):
        run(folder, tmp_path / "o", baseline=junk, update_baseline=True)
    with pytest.raises(UsageError, match="needs --baseline"):
        run(folder, tmp_path / "o", update_baseline=True)
    assert not (tmp_path / "o").exists()  # refused before any work


# ---- tolerances -----------------------------------------------------------------------------
def test_tolerance_parsing():
    t = parse_tolerances("contour_um.max=abs:0.5,rel:5%")
    assert t == {"contour_um.max": Tolerance(0.5, 0.05)}
    t = parse_tolerances(["tracking_um.*.max=rel:0.2; diagnosis.backlash_um.x=abs:1",
                          "*=abs:3"])
    assert t == {"tracking_um.*.max": Tolerance(0.0, 0.2),
                 "diagnosis.backlash_um.x": Tolerance(1.0, 0.0), "*": Tolerance(3.0, 0.0)}
    assert parse_tolerances({"contour_um.rms": "abs:0.1"}) == {"contour_um.rms":
                                                              Tolerance(0.1, 0.0)}
    for bad, msg in [("contour_um.max", "expected METRIC="),
                     ("contour_um.max=abs:x", "not a number"),
                     ("contour_um.max=abs:-1", ">= 0"),
                     ("contour_um.max=abs:5%", "use 'rel'"),
                     ("contour_um.max=tol:1", "'abs:A' or 'rel:R'"),
                     ("contuor_um.max=abs:1", "matches no checked metric")]:
        with pytest.raises(UsageError, match=re.escape(msg)):
            parse_tolerances(bad)


def test_tolerance_precedence_and_rule():
    over = parse_tolerances("tracking_um.*.max=abs:2;tracking_um.x.max=abs:7")
    assert tolerance_for("tracking_um.x.max", over) == Tolerance(7.0, 0.0)   # later wins
    assert tolerance_for("tracking_um.y.max", over) == Tolerance(2.0, 0.0)
    assert tolerance_for("contour_um.max", over) == Tolerance(0.5, 0.10)     # default
    # allowed = max(abs, rel * |baseline|): 10 % of 20 = 2 > 0.5
    tol = {"contour_um.max": Tolerance(0.5, 0.10)}
    st = lambda v: compare_metrics("e", "n", {"contour_um.max": 20.0},  # noqa: E731
                                   {"contour_um.max": v}, tol)[0].status
    assert st(21.9) == "unchanged" and st(22.1) == "regressed" and st(17.9) == "improved"
    # magnitudes: a signed metric is worse when its magnitude grows
    c = compare_metrics("e", "n", {"diagnosis.servo_mismatch_ms": -0.2},
                        {"diagnosis.servo_mismatch_ms": -0.5}, {})[0]
    assert c.status == "regressed" and c.delta == pytest.approx(0.3)
    c = compare_metrics("e", "n", {"contour_um.max": 1.0}, {}, {})[0]
    assert c.status == "missing_metric"


def test_checked_metrics_pick_design_keys():
    analysis = {"tracking_um": {"x": {"max": 3.0, "rms": 1.0}},
                "contour_um": {"max": 2.0, "rms": 0.5, "path": "circle"},
                "circle": {"G_lsc_um": {"ccw": 4.0}, "G_b_um": None, "radius_mm": 50.0},
                "diagnosis": {"backlash_um": {"x": 1.5, "y": 0.5},
                              "squareness_urad": 3.0, "servo_mismatch_ms": 0.1}}
    assert checked_metrics(analysis) == {
        "circle.G_lsc_um.ccw": 4.0, "contour_um.max": 2.0, "contour_um.rms": 0.5,
        "diagnosis.backlash_um.x": 1.5, "diagnosis.backlash_um.y": 0.5,
        "diagnosis.servo_mismatch_ms": 0.1, "tracking_um.x.max": 3.0, "tracking_um.x.rms": 1.0}


# ---- outputs: no overwrite, atomicity --------------------------------------------------------
def test_no_overwrite_without_force(folder, tmp_path, plain_pages):
    out = tmp_path / "out"
    run(folder, out, reports=True)
    before = (out / "results.json").read_text()
    with pytest.raises(OutputError, match="already exists"):
        run(folder, out)
    junit = tmp_path / "j.xml"
    junit.write_text("keep")
    with pytest.raises(OutputError, match="already exists"):
        run(folder, tmp_path / "fresh", junit=junit)
    assert junit.read_text() == "keep" and not (tmp_path / "fresh").exists()
    assert (out / "results.json").read_text() == before
    res = run(folder, out, force=True, reports=True)
    assert res.exit_code == 0
    # a JUnit file inside a new output folder is fine (the folder is made for it)
    res = run(folder, tmp_path / "out2", junit=tmp_path / "out2" / "ci" / "j.xml")
    assert (tmp_path / "out2" / "ci" / "j.xml").is_file()
    with pytest.raises(OutputError, match="already exists"):
        run(folder, tmp_path / "out2", junit=tmp_path / "out2" / "ci" / "j.xml",
            force=False)


def test_cli_refuses_existing_output_with_exit_2(folder, tmp_path, monkeypatch, capsys):
    from dbbkit import cli
    from dbbkit.batch import execute, run as run_mod
    monkeypatch.setattr(execute, "default_analysis", exact_analysis)
    monkeypatch.setattr(run_mod, "_require_analysis", lambda: None)
    out = tmp_path / "out"
    args = ["batch", str(folder), "-o", str(out), "--jobs", "1", "--no-reports", "-q"]
    assert cli.main(args) == 0
    assert "exit 0: ok" in capsys.readouterr().out
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert "results.json: output already exists" in err and "Traceback" not in err
    assert cli.main(args + ["--force", "--tolerance", "nonsense"]) == 2
    assert "expected METRIC=" in capsys.readouterr().err


def test_interrupted_run_leaves_no_half_written_file(tmp_path, plain_pages):
    src = tmp_path / "logs"
    src.mkdir()
    for i in range(1, 5):
        write_log(circle_log(feed=1000.0 + i), src / f"c{i}.csv")
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        run(src, out, analysis=interrupting_analysis, junit=tmp_path / "j.xml", reports=True)
    leftovers = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file())
    # only the complete per-log pages of the files done before the interruption
    assert leftovers == ["logs/c1.csv.html", "logs/c2.csv.html"]
    assert not (tmp_path / "j.xml").exists()
    assert not list(tmp_path.rglob("*.tmp"))


def test_index_page_escapes_metadata(tmp_path):
    src = tmp_path / "logs"
    src.mkdir()
    write_log(circle_log(machine="<script>alert(1)</script>"), src / "evil.csv")
    run(src, tmp_path / "out")
    html = (tmp_path / "out" / "index.html").read_text()
    assert "<script>" not in html and "&lt;script&gt;" in html


# ---- progress -----------------------------------------------------------------------------
def test_progress_plain_lines_and_bar():
    import io
    s = io.StringIO()
    p = Progress(3, stream=s, interactive=False)
    for name in ("a", "b", "c"):
        p.update(name)
    lines = s.getvalue().splitlines()
    assert len(lines) == 3 and lines[2].startswith("batch: 3/3 c ok (")
    assert "files/s" in lines[0] and "ETA" in lines[0]
    s = io.StringIO()
    p = Progress(2, stream=s, interactive=True)
    p.update("a")
    p.update("b")
    p.close()
    assert s.getvalue().startswith("\r") and "[" + "#" * 24 + "] 2/2 files" in s.getvalue()
    assert s.getvalue().endswith("\n")


# ---- Dask ---------------------------------------------------------------------------------------
def test_dask_gives_the_same_results_as_a_local_run(folder, tmp_path):
    distributed = pytest.importorskip("distributed")
    (folder / "bad.pmc").write_bytes(b"")
    local = run(folder, tmp_path / "local", jobs=2)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster:
        remote = run(folder, tmp_path / "dask", dask=cluster.scheduler_address)
    assert remote.exit_code == local.exit_code == 2
    assert without_timestamp(tmp_path / "dask" / "results.json") == \
        without_timestamp(tmp_path / "local" / "results.json")


def test_dask_unreachable_scheduler_is_a_clear_error(folder, tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    from dbbkit.batch import execute
    monkeypatch.setattr(execute, "DASK_CONNECT_TIMEOUT_S", 1.0)
    with pytest.raises(UsageError, match="cannot connect to the Dask scheduler"):
        run(folder, tmp_path / "o", dask="tcp://127.0.0.1:9")


# ---- the real analysis ----------------------------------------------------------------------
SAMPLE = ROOT / "sample_logs"
FULL_F8000 = SAMPLE / "circle_R50_F8000_CCW_P-ZPETC-DDOB-CCC-NC.mcap"


def with_backlash(log: ServoLog, axis: str, backlash_um: float) -> ServoLog:
    """``log`` with lost motion ``backlash_um`` added to ``axis``: the feedback trails
    the command by half of it against the direction of motion (a step of the full
    amount at every reversal of the axis)."""
    cols = dict(log.columns)
    direction = np.sign(np.gradient(cols[f"{axis}_cmd"]))
    cols[f"{axis}_fb"] = cols[f"{axis}_fb"] - 0.5e-3 * backlash_um * direction
    return log.replace(columns=cols)


def test_real_analysis_names_an_injected_backlash_regression(tmp_path):
    from dbbkit.log.registry import read_log
    src = tmp_path / "logs"
    src.mkdir()
    shutil.copy(FULL_F8000, src / FULL_F8000.name)
    base = tmp_path / "baseline.json"
    first = run_batch(src, tmp_path / "o1", baseline=base, update_baseline=True, jobs=1,
                      reports=False, progress=False)
    assert first.exit_code == 0, format_batch(first)
    before = first.logs[0]["metrics"]["diagnosis.backlash_um.x"]
    victim = src / FULL_F8000.name
    log = with_backlash(read_log(victim), "x", 10.0)
    victim.unlink()
    write_log(log, victim)
    res = run_batch(src, tmp_path / "o2", baseline=base, jobs=1, reports=False, progress=False,
                    junit=tmp_path / "j.xml")
    assert res.exit_code == 1, format_batch(res)
    reg = {c.metric: c for c in res.regressions}
    assert "diagnosis.backlash_um.x" in reg
    c = reg["diagnosis.backlash_um.x"]
    assert abs(c.value) == pytest.approx(10.0 + abs(before), abs=1.0)   # the injected 10 µm
    assert "diagnosis.backlash_um.x" in format_batch(res)
    assert "paper-vmc circle R50 F8000 ccw P+ZPETC+DDOB+CCC+NC" in format_batch(res)


def test_entries_hold_result_objects_converted_to_json_once(tmp_path):
    """Across worker processes the entries keep the analysis objects and the test key;
    results.json is their JSON (floats made stable), its metrics the registry's."""
    from dbbkit.dbb.result import CircleAnalysis
    from dbbkit.log.testkey import TestKey
    src = tmp_path / "logs"
    src.mkdir()
    for d in ("CCW", "CW"):
        shutil.copy(SAMPLE / f"circle_R50_F8000_{d}_P-ZPETC-DDOB-CCC-NC.mcap", src)
    res = run_batch(src, tmp_path / "o", jobs=2, reports=False, progress=False)
    assert res.exit_code == 0, format_batch(res)
    doc = json.loads((tmp_path / "o" / "results.json").read_text())
    assert [e.kind for e in res.entries] == ["log", "log", "pair"]
    for e, j in zip(res.entries, doc["entries"], strict=True):
        assert isinstance(e.analysis, CircleAnalysis)
        assert e.key == TestKey.from_metadata(e.metadata[0]) and e.key.radius_mm == 50.0
        assert [entry.path for entry in e.analysis.logs] == list(e.paths)   # relative
        assert stable(e.to_json()) == j
        assert j["analysis"] == stable(e.analysis.to_json())
        assert e.metrics == checked_metrics(j["analysis"], pair=e.kind == "pair")
        assert (e["id"], e["status"], e["metrics"]) == (j["id"], j["status"], j["metrics"])
    pair = res.entries[2].analysis
    assert pair.circle.directions == ("ccw", "cw") and pair.circle.G_b_um is not None
    assert set(res.entries[2].metrics) == {
        "circle.G_b_um", "circle.H_um", "diagnosis.backlash_um.x", "diagnosis.backlash_um.y",
        "diagnosis.reversal_spike_um.x", "diagnosis.reversal_spike_um.y",
        "diagnosis.servo_mismatch_ms"}


def test_sample_logs_match_the_committed_baseline(tmp_path, capsys):
    """CI: the baseline check over sample_logs/ (docs/batch.md). After an intentional
    change of the analysis or the sample logs, re-record the baseline with
    ``dbbkit batch sample_logs --update-baseline --baseline sample_logs/baseline.json -o DIR``."""
    from dbbkit import cli
    rc = cli.main(["batch", str(SAMPLE), "--baseline", str(SAMPLE / "baseline.json"),
                   "--jobs", "2", "--no-reports", "-q", "-o", str(tmp_path / "out")])
    captured = capsys.readouterr()
    assert rc == 0, captured.out + captured.err
    doc = json.loads((tmp_path / "out" / "results.json").read_text())
    assert doc["summary"]["logs"] >= 40 and doc["summary"]["missing"] == 0
    assert doc["summary"]["new"] == 0 and doc["summary"]["errors"] == 0


def test_dask_absent_is_a_clear_error(folder, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)   # import fails as if not installed
    with pytest.raises(UsageError, match=re.escape("pip install 'dbbkit[dask]'")):
        run(folder, tmp_path / "o", dask="tcp://127.0.0.1:8786")


@pytest.mark.parametrize("jobs", [1, 2])
def test_allow_partial_arc(tmp_path, ramped_capture, jobs):
    """A one-revolution capture with ramps inside it: bad without the flag, analysed with it
    (in worker processes too: the option travels with the analysis function)."""
    src = ramped_capture.parent
    res = run_batch(src, tmp_path / "o1", jobs=jobs, reports=False, progress=False)
    assert res.exit_code == 2
    res = run_batch(src, tmp_path / "o2", jobs=jobs, reports=False, progress=False,
                    allow_partial_arc=True)
    assert res.exit_code == 0
    doc = json.loads((tmp_path / "o2" / "results.json").read_text())
    (entry,) = doc["entries"]
    assert entry["analysis"]["circle"]["partial_arc"] is True
    assert 250 < entry["analysis"]["iso230_4"]["evaluation"]["ccw"]["sweep_deg"] < 270
    with pytest.raises(UsageError, match="allow_partial_arc"):
        run_batch(src, tmp_path / "o3", analysis=exact_analysis, allow_partial_arc=True)


def test_cli_batch_allow_partial_arc(tmp_path, ramped_capture, capsys):
    from dbbkit.cli import main
    args = ["batch", str(ramped_capture.parent), "--jobs", "1", "-q", "--no-reports"]
    assert main(args + ["-o", str(tmp_path / "o1")]) == 2
    assert main(args + ["-o", str(tmp_path / "o2"), "--allow-partial-arc"]) == 0
