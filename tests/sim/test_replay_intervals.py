"""Prediction intervals and held-out error in the replay's comparison.json."""
from pathlib import Path

import numpy as np
import pytest

from dbbkit.ident.identify import identify
from dbbkit.log.registry import read_log
from dbbkit.sim.replay_folder import replay_to_folder

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"


@pytest.fixture(scope="module")
def comparison(tmp_path_factory):
    paths = sorted(SAMPLES.glob("prbs_*.pmc")) + sorted(SAMPLES.glob("sweep_*.pmc"))
    profile = identify([read_log(p) for p in paths]).profile
    log = read_log(SAMPLES / "circle_R50_F5000_CCW_P-VFF.pmc")
    out = tmp_path_factory.mktemp("rp")
    return replay_to_folder([log], profile, out, controllers=["P", "P+ZPETC+DDOB+CCC+NC"],
                            n_draws=6), out


def test_every_configuration_carries_intervals(comparison):
    comp, _ = comparison
    e = comp["logs"][0]
    for c, d in e["configurations"].items():
        ci = d["metrics_ci95"]
        assert set(ci) == set(d["metrics"])
        for m, iv in ci.items():
            if m in ("G_um", "reversal_um"):
                assert iv is None          # not propagated: needs the full analysis per draw
                continue
            lo, hi = iv
            assert lo <= d["metrics"][m] <= hi and hi - lo >= 0
    v = e["validation"]
    assert v["metrics_ci95"]["contour_max_um"][0] <= v["max_contour_replayed_um"] \
        <= v["metrics_ci95"]["contour_max_um"][1]
    assert isinstance(v["recorded_within_ci95"], bool) and v["ok"] is True


def test_heldout_error_is_replayed_minus_recorded_and_widens_the_intervals(comparison):
    comp, _ = comparison
    e = comp["logs"][0]
    ho = e["heldout_error"]
    v = e["validation"]
    assert ho["contour_max_um"] == pytest.approx(v["max_contour_replayed_um"]
                                                 - v["max_contour_recorded_um"])
    rel = abs(ho["contour_max_um"]) / e["recorded"]["contour_max_um"]
    full = e["configurations"]["P+ZPETC+DDOB+CCC+NC"]
    lo, hi = full["metrics_ci95"]["contour_max_um"]
    assert hi - full["metrics"]["contour_max_um"] >= rel * full["metrics"]["contour_max_um"] - 1e-12


def test_bar_chart_data_carry_the_intervals(comparison):
    comp, _ = comparison
    g = comp["tables"]["contour_by_feed"][0]
    ser = g["series"]["P+ZPETC+DDOB+CCC+NC"]
    assert len(ser["max_um_ci95"]) == len(g["feeds_mm_min"]) and ser["max_um_ci95"][0][0] > 0


def test_report_shows_heldout_error_and_intervals(comparison, tmp_path):
    from dbbkit.report.html import render_report
    _, folder = comparison
    out = render_report([folder], tmp_path / "r.html")
    html = out.read_text()
    assert "Held-out prediction error" in html and "95 % prediction intervals" in html
