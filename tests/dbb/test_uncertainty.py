"""Significance and intervals of the diagnosis on realistic (coloured) noise.

Truth is injected into the synthetic circles of :mod:`tests.dbb.synth`; the noise is
AR(1) on each axis with a correlation of 0.95 from one millisecond to the next.
"""
import numpy as np
import pytest
from scipy.signal import lfilter

from dbbkit.dbb.analyze import analyze as _analyze
from dbbkit.dbb.uncertainty import holm

from .synth import Errors, circle_pair


def analyze(logs, **kw):
    """The analysis as its JSON mapping (typed results have ``to_json``)."""
    r = _analyze(logs, **kw)
    return r.to_json() if hasattr(r, "to_json") else r


def coloured(logs, *, phi=0.95, sigma_mm=0.001, vib_mm=0.0, vib_hz=8.0, seed=0):
    """AR(1) noise of marginal ``sigma_mm`` on each axis, and a radial vibration."""
    out = []
    rng = np.random.default_rng(seed)
    for lg in logs:
        n = lg.n_samples
        cols = dict(lg.columns)
        th = np.arctan2(np.asarray(lg["y_cmd"]), np.asarray(lg["x_cmd"]))
        vib = vib_mm * np.sin(2 * np.pi * vib_hz * lg.t + rng.uniform(0, 2 * np.pi))
        for axis, proj in (("x", np.cos(th)), ("y", np.sin(th))):
            w = rng.normal(0.0, sigma_mm * np.sqrt(1 - phi * phi), n + 3000)
            e = lfilter([1.0], [1.0, -phi], w)[3000:]
            cols[f"{axis}_fb"] = np.asarray(lg[f"{axis}_fb"]) + e + vib * proj
        out.append(lg.replace(columns=cols))
    return out


def significant_sources(unc):
    """Paths of the uncertainty entries flagged significant."""
    out = []

    def walk(node, path):
        if isinstance(node, dict):
            if node.get("significant"):
                out.append(path)
            for k, v in node.items():
                if isinstance(v, dict):
                    walk(v, f"{path}.{k}" if path else k)
    walk(unc, "")
    return out


def test_holm_step_down():
    p = {"a": 0.001, "b": 0.02, "c": 0.04, "d": 0.5}
    assert holm(p) == {"a": True, "b": False, "c": False, "d": False}
    assert holm({"a": 0.01, "b": 0.02}) == {"a": True, "b": True}  # 0.01 <= .025, .02 <= .05
    assert holm({"a": 0.01}, m=10) == {"a": False}


@pytest.fixture(scope="module")
def null_case():
    logs = coloured(circle_pair(50.0, 3000.0, Errors()), sigma_mm=0.001, vib_mm=0.004,
                    seed=11)
    return analyze(logs)


def test_null_case_flags_only_the_vibration(null_case):
    d = null_case["diagnosis"]
    flagged = significant_sources(d["uncertainty"])
    assert flagged == ["vibration.amplitude_um"], flagged
    assert not any(s["significant"] for s in d["reversal_spikes"])
    assert d["vibration"]["significant"]
    assert d["vibration"]["frequency_hz"] == pytest.approx(8.0, rel=0.02)
    assert d["vibration"]["amplitude_um"] == pytest.approx(4.0, rel=0.10)
    lo, hi = d["uncertainty"]["vibration"]["frequency_hz"]["ci95"]
    assert lo < 8.0 < hi
    assert d["periodic_residual"] == "vibration"
    assert d["noise"]["correlation_time_samples"] > 10  # the residual is not white


def test_threshold_reported_is_the_threshold_applied(null_case):
    d = null_case["diagnosis"]
    thr = d["reversal_spike_threshold_um"]
    for s in d["reversal_spikes"]:
        assert s["significant"] == (abs(s["height_um"]) > thr)


def test_null_case_false_positive_rate():
    """No source and white+coloured noise: at most 1 analysis in 10 flags anything
    (the family-wise level is 5 %; 10 runs keep the test quick)."""
    hits = 0
    for seed in range(10):
        logs = coloured(circle_pair(50.0, 6000.0, Errors(), seed=seed), sigma_mm=0.001,
                        seed=100 + seed)
        if significant_sources(analyze(logs)["diagnosis"]["uncertainty"]):
            hits += 1
    assert hits <= 1


def test_backlash_interval_coverage():
    """30 noise seeds, known backlash, coloured noise: the 95 % interval covers the
    truth in at least 85 % of the runs (docs/analysis.md quotes the figure)."""
    truth = {"x": 3.0, "y": -2.0}
    cover = {"x": 0, "y": 0}
    runs = 30
    for seed in range(runs):
        logs = coloured(circle_pair(50.0, 6000.0, Errors(backlash_x_mm=0.003,
                                                         backlash_y_mm=-0.002), seed=seed),
                        sigma_mm=0.001, seed=500 + seed)
        u = analyze(logs)["diagnosis"]["uncertainty"]["backlash_um"]
        for a in ("x", "y"):
            lo, hi = u[a]["ci95"]
            cover[a] += lo <= truth[a] <= hi
    assert cover["x"] >= 0.85 * runs and cover["y"] >= 0.85 * runs, cover


def test_report_table_shows_intervals_vibration_and_greys_non_significant(null_case):
    from types import SimpleNamespace

    from dbbkit.report.circle import diagnosis_tables
    run = SimpleNamespace(analysis=null_case, meta=lambda key, default=None: "ballbar")
    table = [t for t in diagnosis_tables(run) if t.caption == "Error-source diagnosis"][0]
    rows = {r[0].text: r[1] for r in table.rows}
    assert "±" in rows["backlash [µm]"].text and rows["backlash [µm]"].muted
    vib = rows["vibration [Hz, µm]"]
    assert vib.text.startswith("8 ± ") and " Hz, 4 ± " in vib.text and not vib.muted


def test_text_summary_shows_half_widths_and_not_observable():
    from dbbkit.report.text import format_summary
    logs = circle_pair(50.0, 6000.0, Errors(backlash_x_mm=0.003, noise_mm=2e-4),
                       feedback="encoder")
    text = format_summary(analyze(logs))
    assert "+-" in text
    assert "scale mismatch ppm" in text and "not observable (encoder feedback" in text


def test_partial_arc_backlash_of_an_axis_that_does_not_reverse_is_null():
    """An arc without an x reversal cannot observe x backlash (it is a centre offset)."""
    from .synth import circle_log
    lg = circle_log(50.0, 3000.0, "ccw", Errors(backlash_x_mm=0.003, noise_mm=2e-4))
    th = np.degrees(np.arctan2(np.asarray(lg["y_cmd"]), np.asarray(lg["x_cmd"])))
    keep = np.nonzero((th > 5) & (th < 110))[0]  # 105 deg: y reverses (90), x does not
    run = keep[:int(np.argmax(np.diff(keep) > 1))] if np.any(np.diff(keep) > 1) else keep
    sl = slice(int(run[0]), int(run[-1]) + 1)  # the first pass through the quadrant
    part = lg.replace(columns={k: np.asarray(v)[sl] for k, v in lg.columns.items()})
    d = analyze(part, allow_partial_arc=True)["diagnosis"]
    assert d["backlash_um"]["x"] is None and d["backlash_um"]["y"] is not None
    assert "backlash_x" in d["not_observable"] and "reversal" in d["not_observable"]["backlash_x"]
    sources = [c["source"] for c in d["contributions"]]
    assert len(sources) == len(set(sources)) and "backlash_x" not in sources


def test_chi2_sf_and_normal_isf_against_scipy():
    """The closed forms that spare the analysis a scipy.special import, against it."""
    from scipy.special import chdtrc, ndtri

    from dbbkit.dbb.uncertainty import chi2_sf, normal_isf
    for k in range(1, 15):
        for q in (0.0, 1e-9, 0.3, 1.0, 4.7, 20.0, 80.0, 300.0):
            ref = float(chdtrc(k, q))
            assert chi2_sf(k, q) == pytest.approx(ref, rel=1e-12, abs=1e-300)
    for p in (0.4, 0.05, 1e-3, 1e-7, 1e-30, 1e-300):
        assert normal_isf(p) == pytest.approx(float(-ndtri(p)), rel=1e-14)
