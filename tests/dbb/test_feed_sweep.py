"""The joint feed model against injected truth: four feeds, both directions."""
import numpy as np
import pytest

from dbbkit.dbb.analyze import analyze as _analyze
from dbbkit.dbb.feed_sweep import feed_sweep, group_sweeps, weighted_mean
from dbbkit.report.text import format_feed_sweep

from .synth import Errors, circle_pair


def analyze(logs, **kw):
    """The analysis as its JSON mapping (typed results have ``to_json``)."""
    r = _analyze(logs, **kw)
    return r.to_json() if hasattr(r, "to_json") else r

FEEDS = (2000.0, 3000.0, 4500.0, 6000.0)
ALPHA_URAD = 40.0
SERVO_MS = 0.3
R_STATIC_UM = 2.0
K_UM_PER_MPM2 = -0.5  # radius change per (m/min)^2


def radius_change(logs, feed):
    """Move the feedback radially by static + k F^2 (a known dynamic radius change)."""
    dr_mm = (R_STATIC_UM + K_UM_PER_MPM2 * (feed / 1000.0) ** 2) * 1e-3
    out = []
    for lg in logs:
        x, y = np.asarray(lg["x_fb"]), np.asarray(lg["y_fb"])
        th = np.arctan2(y, x)
        out.append(lg.replace(columns={**lg.columns, "x_fb": x + dr_mm * np.cos(th),
                                       "y_fb": y + dr_mm * np.sin(th)}))
    return out


@pytest.fixture(scope="module")
def sweep_results():
    e = Errors(alpha_rad=ALPHA_URAD * 1e-6, tau_x_s=0.001 + SERVO_MS * 1e-3, tau_y_s=0.001,
               backlash_x_mm=0.003, noise_mm=2e-4)
    return [analyze(radius_change(circle_pair(50.0, f, e, seed=int(f)), f)) for f in FEEDS]


def test_static_and_dynamic_parts_within_5_percent(sweep_results):
    sw = feed_sweep(sweep_results)
    assert sw["feeds_mm_min"] == list(FEEDS)
    sq = sw["static"]["squareness_urad"]
    assert sq["value"] == pytest.approx(ALPHA_URAD, rel=0.05)
    assert sq["ci95"][0] <= sq["value"] <= sq["ci95"][1]
    assert sw["dynamic"]["servo_mismatch_ms"]["value"] == pytest.approx(SERVO_MS, rel=0.05)
    assert sw["static"]["radius_change_um"]["value"] == pytest.approx(R_STATIC_UM, rel=0.05)
    assert sw["dynamic"]["radius_change_um_per_mpm2"]["value"] == pytest.approx(
        K_UM_PER_MPM2, rel=0.05)
    assert sw["static"]["backlash_um"]["x"]["value"] == pytest.approx(3.0, rel=0.1)
    assert len(sw["per_feed"]) == 4
    for p in sw["per_feed"]:
        assert set(p["reversal_spike_um"]) == {"x", "y"} and "vibration" in p
    assert "squareness" in sw["verdict"].split("|")[0]
    assert "servo mismatch" in sw["verdict"].split("|")[1]
    text = format_feed_sweep(sw)
    assert "feed sweep" in text and "servo mismatch" in text


def test_one_direction_per_feed_separates_squareness_and_servo():
    e = Errors(alpha_rad=ALPHA_URAD * 1e-6, tau_x_s=0.001 + SERVO_MS * 1e-3, tau_y_s=0.001,
               noise_mm=2e-4)
    res = [analyze(circle_pair(50.0, f, e, seed=int(f))[0]) for f in FEEDS]
    assert all(r["diagnosis"]["squareness_urad"] is None for r in res)
    sw = feed_sweep(res)
    assert sw["static"]["squareness_urad"]["value"] == pytest.approx(ALPHA_URAD, rel=0.05)
    assert sw["dynamic"]["servo_mismatch_ms"]["value"] == pytest.approx(SERVO_MS, rel=0.05)


def test_grouping_needs_two_feeds_of_one_circle(sweep_results):
    assert group_sweeps(sweep_results) == [[0, 1, 2, 3]]
    assert group_sweeps(sweep_results[:1]) == []


def test_weighted_mean_widens_when_values_disagree():
    m, u = weighted_mean([1.0, 1.0], [0.1, 0.1])
    assert m == 1.0 and u == pytest.approx(0.1 / np.sqrt(2))
    m2, u2 = weighted_mean([0.0, 2.0], [0.1, 0.1])
    assert m2 == pytest.approx(1.0) and u2 > 0.5


def test_cli_analyze_adds_the_feed_sweep(tmp_path, capsys):
    """``dbbkit analyze LOG...`` of one circle at two feeds: each analysis carries the
    joint ``feed_sweep`` and the text prints its table and verdict."""
    import json

    from dbbkit.cli import main
    from dbbkit.log.registry import write_log
    e = Errors(alpha_rad=ALPHA_URAD * 1e-6, noise_mm=2e-4)
    paths = []
    for f in (3000.0, 6000.0):
        for lg in circle_pair(50.0, f, e, seed=int(f)):
            p = tmp_path / f"c{int(f)}_{lg.metadata.direction}.csv"
            write_log(lg, p)
            paths.append(str(p))
    out = tmp_path / "a.json"
    assert main(["analyze", *paths, "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "feed sweep: F 3000, 6000" in text and "geometry (fix by compensation)" in text
    doc = json.loads(out.read_text())
    assert isinstance(doc, list) and len(doc) == 2
    sw = doc[0]["feed_sweep"]
    assert sw == doc[1]["feed_sweep"]
    assert sw["feeds_mm_min"] == [3000.0, 6000.0]
    assert set(sw["static"]) >= {"center_offset_um", "squareness_urad", "scale_mismatch_ppm",
                                 "backlash_um", "cyclic_error_um", "radius_change_um"}
    assert set(sw["dynamic"]) == {"servo_mismatch_ms", "radius_change_um_per_mpm2"}
    assert sw["static"]["squareness_urad"]["value"] == pytest.approx(ALPHA_URAD, rel=0.05)
    lo, hi = sw["static"]["squareness_urad"]["ci95"]
    assert lo < sw["static"]["squareness_urad"]["value"] < hi


def test_batch_writes_feed_sweeps(sweep_results):
    from dbbkit.batch.run import feed_sweeps
    entries = [{"id": f"e{i}", "kind": "pair", "status": "ok", "analysis": r}
               for i, r in enumerate(sweep_results)]
    entries.append({"id": "bad", "kind": "log", "status": "error", "analysis": None})
    out = feed_sweeps(entries)
    assert len(out) == 1 and out[0]["entries"] == ["e0", "e1", "e2", "e3"]
    assert out[0]["dynamic"]["servo_mismatch_ms"]["value"] == pytest.approx(SERVO_MS, rel=0.05)
