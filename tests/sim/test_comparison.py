"""The comparison.json schema: percentage conventions and the keys of a replay's entry."""
from __future__ import annotations

import json

import pytest
from _replay_logs import recorded, truth  # noqa: F401 (fixtures)

from dbbkit.dbb.metric_registry import comparison_names
from dbbkit.sim.comparison import (CONVENTIONS, REPLAY_VERSION, build_comparison,
                                   comparison_entry, improvement, validation_entry)
from dbbkit.sim.replay_log import replay
from dbbkit.sim.validation import CONTOUR_DIFF_ABS_UM, CONTOUR_DIFF_REL, NRMSE_MAX


def test_both_percentage_conventions_paper_example():
    # NOTES.md pitfall 11: 22.2 -> 8.2 um is "reduced by 63 %" and "by 171 %"
    imp = improvement(22.2, 8.2)
    assert imp["pct_of_before"] == pytest.approx(100 * 14.0 / 22.2)
    assert imp["pct_of_after"] == pytest.approx(100 * 14.0 / 8.2)
    assert round(imp["pct_of_before"]) == 63 and round(imp["pct_of_after"]) == 171
    assert improvement(10.0, 20.0)["pct_of_before"] == pytest.approx(-100.0)
    assert improvement(0.0, 1.0)["pct_of_before"] is None
    assert improvement(None, 1.0) == {"pct_of_before": None, "pct_of_after": None}


METRICS = comparison_names(("x", "y"))


@pytest.fixture(scope="module")
def result(truth, recorded):
    _, prof, des = truth
    return replay(recorded, prof, ["P", "P+ZPETC"], design=des)


VALIDATION_KEYS = ["controller", "gains", "fitted_gains", "nrmse", "fit_percent",
                   "max_contour_recorded_um", "max_contour_replayed_um",
                   "max_contour_diff_um", "rms_contour_diff_um", "ok", "reasons", "metrics",
                   "metrics_ci95", "recorded_within_ci95"]
ENTRY_KEYS = ["name", "path", "sha256", "samples", "metadata", "recorded_controller",
              "reference", "recorded", "validation", "heldout_error", "configurations",
              "notes"]


def test_entry_has_the_documented_keys_in_order(result):
    v = validation_entry(result.validation)
    assert list(v) == VALIDATION_KEYS
    assert v["fit_percent"] == result.validation.fit_percent
    assert v["metrics"] == result.validation.run.metrics
    files = {"P": {"log": "a/P.mcap", "analysis": "a/P.json"},
             "__validation__": {"log": "a/recorded-P-VFF.mcap", "analysis": "x"}}
    e = comparison_entry(result, files)
    assert list(e) == ENTRY_KEYS
    assert list(e["validation"]) == VALIDATION_KEYS + ["files"]
    assert e["validation"]["files"] == files["__validation__"]
    assert e["recorded_controller"] == "P+VFF" and e["samples"] == result.source.n_samples
    assert e["reference"] == {"smoothed": False, "quantum_mm": None, "smooth_hz": None,
                              "feedback_quantum_mm": result.reference.feedback_quantum_mm,
                              "design": "given"}
    fit = e["validation"]["fitted_gains"]
    assert list(fit) == ["x", "y"] and list(fit["x"]) == [
        "kp_rpm_per_mm", "vff_rpm_per_mm_s", "residual_rms_rpm", "relative_residual"]
    assert fit["x"]["kp_rpm_per_mm"] == result.validation.fitted_gains["x"].kp_rpm_per_mm
    assert list(e["configurations"]) == ["P", "P+ZPETC"]
    p = e["configurations"]["P"]
    assert list(p) == ["metrics", "metrics_ci95", "improvement_percent",
                       "improvement_vs_replayed_percent", "files"]
    assert p["files"] == files["P"] and e["configurations"]["P+ZPETC"]["files"] == {}
    assert p["metrics_ci95"] is None                       # no plant draws
    for m, v in p["metrics"].items():
        assert p["improvement_percent"][m] == improvement(result.recorded_metrics[m], v)
        assert p["improvement_vs_replayed_percent"][m] == improvement(
            result.validation.run.metrics[m], v)


def test_document(result, truth):
    _, prof, _ = truth
    doc = build_comparison([result], prof)
    assert json.loads(json.dumps(doc, allow_nan=False)) == doc
    assert doc["dbbkit_replay"] == REPLAY_VERSION and doc["design"] == "given"
    assert doc["controllers"] == ["P", "P+ZPETC"] and doc["metrics"] == list(METRICS)
    assert doc["conventions"] == CONVENTIONS and doc["baseline"] == "recorded"
    assert doc["validation_thresholds"] == {"nrmse_max": NRMSE_MAX,
                                            "contour_diff_abs_um": CONTOUR_DIFF_ABS_UM,
                                            "contour_diff_rel": CONTOUR_DIFF_REL}
    assert doc["profile"] == {"machine": prof.machine, "sample_period_s": prof.sample_period_s,
                              "lead_mm": prof.lead_mm}
    assert "table1" in doc["tables"]
