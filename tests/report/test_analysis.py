"""The report's per-direction rows of a bi-directional analysis (report/analysis.py)."""
from __future__ import annotations

from pathlib import Path

import pytest

from dbbkit.dbb.analyze import analyze, analyze_details
from dbbkit.dbb.metric_registry import checked_values, comparison_values, metric
from dbbkit.log.registry import read_log
from dbbkit.report.analysis import direction_runs

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"


def test_direction_runs_equal_single_direction_analyses():
    """Each row read from the pair equals the analysis of that log alone: the tracking and
    contour error over its window and every per-direction figure of the registry."""
    paths = [SAMPLES / f"circle_R50_F3000_{d}_P-VFF.pmc" for d in ("CCW", "CW")]
    assert all(p.is_file() for p in paths), "committed sample logs missing"
    pair = [read_log(p) for p in paths]
    runs = direction_runs(analyze_details(pair))
    assert [r.analysis["circle"]["directions"] for r in runs] == [["ccw"], ["cw"]]
    for run, log in zip(runs, pair, strict=True):
        alone = analyze(log).to_json()
        row = run.analysis
        assert row["split_from_bidirectional"] is True
        assert row["circle"]["G_b_um"] is None and row["circle"]["H_um"] is None
        for m in ("tracking_{axis}_max_um", "tracking_{axis}_rms_um", "contour_max_um",
                  "contour_rms_um", "G_lsc_{direction}_um", "G_mz_{direction}_um",
                  "F_max_{direction}_um", "F_min_{direction}_um"):
            got, want = metric(m).values(row), metric(m).values(alone)
            assert got.keys() == want.keys() and got, m
            assert list(got.values()) == pytest.approx(list(want.values()), rel=1e-9), m
        assert comparison_values(row)["G_um"] == pytest.approx(
            comparison_values(alone)["G_um"], rel=1e-9)
        assert set(checked_values(row)) == {k for k in checked_values(alone)
                                            if not k.startswith("diagnosis.")}
