"""Sections fed by the other layers: real analysis, identification, design, replay."""
from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from conftest import replay_comparison

from dbbkit.report.html import render_report

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "sample_logs"


@pytest.fixture
def replay_dir(tmp_path):
    d = tmp_path / "replay"
    d.mkdir()
    (d / "comparison.json").write_text(json.dumps(replay_comparison(flagged=True)))
    return d


def test_replay_section(replay_dir, tmp_path):
    html = render_report([replay_dir], tmp_path / "r.html").read_text(encoding="utf-8")
    assert "Replay: predicted controllers" in html
    assert "Model validation" in html and "FLAGGED: nrmse x 0.4 &gt; 0.25" in html
    assert "should not be trusted" in html
    assert "Table 1, computed" in html and "••  74 %" in html
    # both conventions of the improvement, stated
    assert "(before − after)/before" in html and "(before − after)/after" in html
    assert "+91 % / +957 %" in html  # (44.4-4.2)/44.4 and (44.4-4.2)/4.2
    assert "Simulated logs not found" in html
    assert len(re.findall(r"<svg", html)) == 2  # predicted max and RMS bars


def test_real_analysis_numbers_in_report(tmp_path):
    from dbbkit.dbb.analyze import analyze
    from dbbkit.log.registry import read_log
    paths = [SAMPLES / "circle_R50_F8000_CCW_P-VFF.pmc", SAMPLES / "circle_R50_F8000_CW_P-VFF.pmc"]
    result = analyze([read_log(p) for p in paths]).to_json()
    html = render_report(paths, tmp_path / "r.html", jobs=1).read_text(encoding="utf-8")
    g = result["circle"]["G_lsc_um"]
    assert f"CCW: G {g['ccw']:.2f} µm" in html and f"CW: G {g['cw']:.2f} µm" in html
    assert f"G(b) {result['circle']['G_b_um']:.2f} µm" in html
    assert "ISO 230-4:2022" in html and "Annex E" in html
    assert "Contributions to G, ranked" in html
    assert "evaluation arc" in html


def test_design_and_profile_sections(tmp_path):
    from dbbkit.ident.profile import builtin_profile
    prof = tmp_path / "profile.json"
    builtin_profile("paper-vmc").save(prof)
    html = render_report([prof], tmp_path / "r.html").read_text(encoding="utf-8")
    assert "Controller design · paper-vmc" in html
    assert "Coefficients in the paper&#39;s printed form" in html
    assert "Kp [rpm/mm]" in html
    assert "Machine profile · paper-vmc" in html
    assert len(re.findall(r"<svg", html)) >= 3  # friction + one Bode per axis


def test_identification_section(tmp_path):
    logs = [SAMPLES / f"{k}_{a}.pmc" for k in ("sweep", "prbs") for a in ("X", "Y")]
    html = render_report(logs, tmp_path / "r.html").read_text(encoding="utf-8")
    assert "paper Fig. 8" in html
    assert "ARX free-run simulation against measurement" in html
    assert "H1 estimate" in html and "residual ACF" in html


@pytest.mark.parametrize("machine", ["paper-vmc", "xy-stage"])
def test_paper_figures_named_only_for_the_paper_machine(machine, make_circle, ref_analysis,
                                                        replay_dir):
    """The paper's Figs. 15/16 and 19/20 are named for the paper's machine, never for a
    foreign one (its charts are not the paper's figures)."""
    from dbbkit.report.replay import _bars
    from dbbkit.report.runs import Run
    from dbbkit.report.summary import comparison_sections
    runs = []
    for feed in (1000.0, 3000.0):
        for ctrl in ("P+VFF", "P+ZPETC"):
            lg = make_circle(feed=feed, controller=ctrl, machine=machine)
            runs.append(Run(ref_analysis([lg]), [lg]))
    text = " ".join(str(b) for s in comparison_sections(runs) for b in s.blocks)
    assert ("Figs. 15/16" in text) == (machine == "paper-vmc")
    tables = json.loads((replay_dir / "comparison.json").read_text())["tables"]
    captions = " ".join(b.caption for b in _bars(tables, machine))
    assert captions and ("(paper Figs. 15, 16)" in captions) == (machine == "paper-vmc")
