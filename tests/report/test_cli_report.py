"""``dbbkit report``: success prints the output; bad input is exit 2 with one line."""
from __future__ import annotations

import json

from dbbkit.cli import main


def test_cli_report(tmp_path, capsys, make_circle, ref_analysis):
    a = tmp_path / "a.json"
    a.write_text(json.dumps(ref_analysis([make_circle(n=1500)])))
    out = tmp_path / "r.html"
    assert main(["report", str(a), "-o", str(out), "--title", "Acceptance <test>"]) == 0
    assert "wrote" in capsys.readouterr().out
    html = out.read_text(encoding="utf-8")
    assert "Acceptance &lt;test&gt;" in html and "dbbkit report" in html
    assert main(["report", str(a), "-o", str(out)]) == 2  # exists, no --force
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "already exists" in err and "Traceback" not in err


def test_cli_report_bad_input(tmp_path, capsys):
    assert main(["report", str(tmp_path / "nope.mcap"), "-o", str(tmp_path / "r.html")]) == 2
    err = capsys.readouterr().err
    assert "nope.mcap" in err and "no such file" in err
    assert not (tmp_path / "r.html").exists()


def test_cli_report_nothing_analysed_is_exit_2(tmp_path, capsys, ramped_capture):
    """A capture with less than one revolution at constant feed: no page of notes."""
    out = tmp_path / "r.html"
    assert main(["report", str(ramped_capture), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "no input could be analysed" in err and str(ramped_capture) in err
    assert "less than one revolution" in err and "--allow-partial-arc" in err
    assert not out.exists()


def test_cli_report_allow_partial_arc(tmp_path, capsys, ramped_capture):
    out = tmp_path / "r.html"
    assert main(["report", str(ramped_capture), "-o", str(out), "--allow-partial-arc"]) == 0
    html = out.read_text(encoding="utf-8")
    assert "Not analysed" not in html
    assert "Partial arc" in html and "every figure" in html


def test_cli_report_some_analysed_still_writes(tmp_path, capsys, ramped_capture, make_circle):
    """One good log beside the bad one: the report is written, the bad one is a note."""
    from dbbkit.log.registry import write_log
    good = ramped_capture.parent / "good.csv"
    write_log(make_circle(n=7000), good)  # 401 deg
    out = tmp_path / "r.html"
    assert main(["report", str(ramped_capture.parent), "-o", str(out)]) == 0
    assert "Not analysed" in out.read_text(encoding="utf-8")


def test_cli_analyze_html_reads_each_log_once(tmp_path, capsys, monkeypatch):
    """``analyze --html`` reports the logs and results it holds: no log is read again."""
    import hashlib
    from pathlib import Path

    import dbbkit.log.registry as registry
    samples = Path(__file__).resolve().parents[2] / "sample_logs"
    logs = [samples / f"circle_R50_F8000_{d}_P-VFF.pmc" for d in ("CCW", "CW")]
    reads = []
    real = registry.read_log
    monkeypatch.setattr(registry, "read_log",
                        lambda p, *a, **k: reads.append(p) or real(p, *a, **k))
    out = tmp_path / "r.html"
    assert main(["analyze", *map(str, logs), "--html", str(out)]) == 0
    assert sorted(map(str, reads)) == sorted(map(str, logs))
    html = out.read_text(encoding="utf-8")
    assert "1 analysis result(s) passed in by the caller" in html
    assert "R50 F8000 · P+VFF · CCW+CW" in html
    for p in logs:
        assert hashlib.sha256(p.read_bytes()).hexdigest() in html
    assert main(["analyze", *map(str, logs), "--html", str(out)]) == 2  # exists, no --force
    assert "already exists" in capsys.readouterr().err
