"""analyze(): the JSON contract of DESIGN.md, bad inputs, properties, the CLI."""
import hashlib
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbbkit.cli import main
from dbbkit.dbb.analyze import analyze, analyze_details, group_logs
from dbbkit.report.text import format_summary
from dbbkit.errors import AnalysisError
from dbbkit.log.model import Metadata, ServoLog
from dbbkit.log.registry import write_log

from .synth import Errors, circle_log, circle_pair

E = Errors(ox_mm=0.002, backlash_x_mm=0.003, tau_x_s=0.0011, tau_y_s=0.001, noise_mm=2e-4)


@pytest.fixture(scope="module")
def pair():
    return circle_pair(50.0, 3000.0, E)


@pytest.fixture(scope="module")
def pair_result(pair):
    return analyze(pair).to_json()


TOP = {"dbbkit_version", "logs", "tracking_um", "contour_um", "circle", "diagnosis"}
CIRCLE = {"radius_mm", "center_mm", "feed_mm_min", "directions", "G_lsc_um", "G_mz_um",
          "F_max_um", "F_min_um", "G_b_um", "H_um", "D_um"}
DIAG = {"backlash_um", "reversal_spike_um", "servo_mismatch_ms", "squareness_urad",
        "scale_mismatch_ppm", "center_offset_um", "cyclic_error_um", "contributions",
        "observable"}


def test_json_keys_of_design_md(pair_result):
    r = pair_result
    assert TOP <= set(r)
    assert set(r["logs"][0]) >= {"path", "sha256", "samples", "metadata"}
    assert set(r["tracking_um"]) == {"x", "y"}
    assert set(r["tracking_um"]["x"]) == {"max", "rms"}
    assert set(r["contour_um"]) == {"max", "rms", "path"} and r["contour_um"]["path"] == "circle"
    assert CIRCLE <= set(r["circle"])
    assert r["circle"]["directions"] == ["ccw", "cw"]
    for key in ("G_lsc_um", "G_mz_um", "F_max_um", "F_min_um"):
        assert set(r["circle"][key]) == {"ccw", "cw"}
    assert DIAG <= set(r["diagnosis"])
    for c in r["diagnosis"]["contributions"]:
        assert set(c) >= {"source", "percent", "G_after_um"}
    assert {"squareness", "scale_mismatch"} <= set(r["diagnosis"]["observable"])
    assert r["iso230_4"]["edition"] == "ISO 230-4:2022"
    assert r["iso230_4"]["centre"]["G_mz_um"] == "minimum-zone"
    text = json.dumps(r, allow_nan=False)  # plain numbers, no NaN
    assert json.loads(text) == r


def test_both_directions_give_bidirectional_figures(pair_result):
    c = pair_result["circle"]
    for key in ("G_b_um", "H_um", "D_um"):
        assert isinstance(c[key], float)
    assert c["G_b_um"] >= max(c["G_mz_um"].values()) - 1e-9  # MZ of one <= any zone
    for d in ("ccw", "cw"):
        assert c["G_mz_um"][d] <= c["G_lsc_um"][d]


def test_one_direction_leaves_bidirectional_keys_null(pair):
    r = analyze(pair[0]).to_json()
    assert r["circle"]["directions"] == ["ccw"]
    assert r["circle"]["G_b_um"] is None and r["circle"]["H_um"] is None
    assert r["diagnosis"]["servo_mismatch_ms"] is None
    assert r["diagnosis"]["squareness_urad"] is None


def test_contour_is_radial_deviation_not_tracking_norm(pair):
    det = analyze_details(pair)
    run = det.runs[0]
    lg = pair[0]
    w = run.window
    radial = (np.hypot(lg["x_fb"], lg["y_fb"]) - 50.0) * 1e3
    np.testing.assert_allclose(run.contour_error_um[w], radial[w], atol=1e-9)
    norm = np.hypot(lg["x_cmd"] - lg["x_fb"], lg["y_cmd"] - lg["y_fb"]) * 1e3
    assert det.result.to_json()["contour_um"]["max"] < 0.5 * norm[w].max()
    assert run.model_um[w].shape == run.radial_deviation_lsc_um[w].shape
    assert np.all(np.isnan(run.model_um[~w]))


@settings(max_examples=4, deadline=None)
@given(st.sampled_from([1, 2, 3]))
def test_rotating_by_90_degrees_swaps_axis_results(quarter):
    e = Errors(backlash_x_mm=0.004, backlash_y_mm=0.001, ox_mm=0.002, oy_mm=-0.001,
               noise_mm=1e-4)
    logs = circle_pair(50.0, 3000.0, e)
    a = analyze(logs).to_json()
    c, s = np.cos(quarter * np.pi / 2), np.sin(quarter * np.pi / 2)
    rot = []
    for lg in logs:
        cols = {"t": lg.t}
        for kind in ("cmd", "fb"):
            x, y = lg[f"x_{kind}"], lg[f"y_{kind}"]
            cols[f"x_{kind}"] = np.round(c, 12) * x - np.round(s, 12) * y
            cols[f"y_{kind}"] = np.round(s, 12) * x + np.round(c, 12) * y
        rot.append(lg.replace(columns=cols))
    b = analyze(rot).to_json()
    swap = quarter % 2 == 1
    ax = {"x": "y", "y": "x"} if swap else {"x": "x", "y": "y"}
    for k in ("x", "y"):
        assert b["diagnosis"]["backlash_um"][ax[k]] == pytest.approx(
            a["diagnosis"]["backlash_um"][k], abs=0.05)
        assert b["tracking_um"][ax[k]]["max"] == pytest.approx(a["tracking_um"][k]["max"],
                                                               abs=1e-6)
    for d in ("ccw", "cw"):
        assert b["circle"]["G_lsc_um"][d] == pytest.approx(a["circle"]["G_lsc_um"][d],
                                                           abs=1e-6)
    ox, oy = a["diagnosis"]["center_offset_um"]["x"], a["diagnosis"]["center_offset_um"]["y"]
    assert b["diagnosis"]["center_offset_um"]["x"] == pytest.approx(
        np.round(c, 12) * ox - np.round(s, 12) * oy, abs=0.02)


@settings(max_examples=5, deadline=None)
@given(st.floats(-0.05, 0.05), st.floats(-0.05, 0.05))
def test_g_is_invariant_to_a_rigid_shift_of_the_feedback(dx, dy):
    lg = circle_log(50.0, 3000.0, "ccw", E)
    a = analyze(lg).to_json()
    moved = lg.replace(columns={**lg.columns, "x_fb": lg["x_fb"] + dx, "y_fb": lg["y_fb"] + dy})
    b = analyze(moved).to_json()
    for key in ("G_lsc_um", "G_mz_um"):
        assert b["circle"][key]["ccw"] == pytest.approx(a["circle"][key]["ccw"], abs=1e-6)
    assert b["diagnosis"]["center_offset_um"]["x"] == pytest.approx(
        a["diagnosis"]["center_offset_um"]["x"] + dx * 1e3, abs=0.01)


def line_log(n=2000):
    t = np.arange(n) * 1e-3
    s = np.clip(t * 50.0, 0, 80.0)
    x, y = s * 0.6, s * 0.8
    rng = np.random.default_rng(0)
    return ServoLog(columns={"t": t, "x_cmd": x, "y_cmd": y, "x_fb": x + rng.normal(0, 1e-3, n),
                             "y_fb": y + rng.normal(0, 1e-3, n)},
                    metadata=Metadata.from_mapping({"test": "line", "sample_period_s": 1e-3}))


def test_line_log_uses_the_line_and_no_circle():
    lg = line_log()
    r = analyze(lg).to_json()
    assert r["contour_um"]["path"] == "line"
    assert r["circle"] is None and r["diagnosis"] is None
    # the exact perpendicular distance to the line 0.8 x - 0.6 y = 0 (right of travel +)
    ce = (0.8 * lg["x_fb"] - 0.6 * lg["y_fb"]) * 1e3
    assert r["contour_um"]["max"] == pytest.approx(np.abs(ce).max(), rel=1e-9)


def test_polyline_for_free_paths():
    n = 3000
    t = np.arange(n) * 1e-3
    a = t * 2.0
    x, y = 20 * np.cos(a) + 5 * np.cos(3 * a), 20 * np.sin(a)  # not a circle
    lg = ServoLog(columns={"t": t, "x_cmd": x, "y_cmd": y, "x_fb": x + 0.001, "y_fb": y},
                  metadata=Metadata.from_mapping({"test": "path"}))
    assert analyze(lg).to_json()["contour_um"]["path"] == "polyline"


@pytest.mark.parametrize("make,match", [
    (lambda: [line_log().replace(metadata=Metadata.from_mapping({"test": "circle"}))],
     "not a circle"),
    (lambda: [circle_log(50.0, 3000.0, "ccw", E).slice(0, 30)], "too few samples"),
    (lambda: [circle_log(50.0, 3000.0, "ccw", E).slice(0, 4000)], "less than one revolution"),
    (lambda: [circle_log(50.0, 3000.0, "ccw", E), circle_log(150.0, 3000.0, "cw", E)],
     "different radii"),
    (lambda: [circle_log(50.0, 3000.0, "ccw", E), circle_log(50.0, 5000.0, "cw", E)],
     "different feeds"),
    (lambda: [circle_log(50.0, 3000.0, "ccw", E), circle_log(50.0, 3000.0, "ccw", E, seed=3)],
     "two ccw circles"),
    (lambda: [circle_log(50.0, 3000.0, "ccw", E), line_log()], "not a circle"),
])
def test_bad_inputs_raise_analysis_error(make, match):
    with pytest.raises(AnalysisError, match=match):
        analyze(make()).to_json()


def test_partial_arc_when_allowed():
    lg = circle_log(50.0, 3000.0, "ccw", E).slice(0, 4000)
    r = analyze(lg, allow_partial_arc=True).to_json()
    assert r["circle"]["partial_arc"] is True
    assert r["iso230_4"]["evaluation"]["ccw"]["sweep_deg"] < 360
    assert any("partial arc" in n for n in r["notes"])


def test_one_log_holding_both_directions(pair):
    a, b = pair
    t = np.concatenate([a.t, a.t[-1] + 1e-3 + b.t])
    cols = {"t": t, **{k: np.concatenate([a[k], b[k]]) for k in ("x_cmd", "y_cmd", "x_fb",
                                                                  "y_fb")}}
    md = a.metadata.replace(direction=None)
    both = ServoLog(columns=cols, metadata=Metadata.from_mapping(
        {k: v for k, v in md.to_mapping().items() if k != "direction"}))
    r = analyze(both).to_json()
    assert r["circle"]["directions"] == ["ccw", "cw"]
    assert r["circle"]["H_um"] is not None


def test_other_planes():
    lg = circle_log(50.0, 3000.0, "ccw", Errors(backlash_x_mm=0.003, noise_mm=1e-4),
                    plane="yz")
    r = analyze(lg).to_json()
    assert r["circle"]["plane"] == "yz"
    assert set(r["tracking_um"]) == {"y", "z"}
    assert r["diagnosis"]["axes"] == {"x": "y", "y": "z"}
    assert r["diagnosis"]["backlash_um"]["x"] == pytest.approx(3.0, abs=0.3)


def test_sha256_and_paths_from_the_file(tmp_path, pair):
    p = tmp_path / "c.csv"
    write_log(pair[0], p)
    from dbbkit.log.registry import read_log
    r = analyze(read_log(p)).to_json()
    assert r["logs"][0]["sha256"] == hashlib.sha256(p.read_bytes()).hexdigest()
    assert r["logs"][0]["path"] == str(p)
    r2 = analyze(pair[0], paths=["shown.csv"]).to_json()
    assert r2["logs"][0]["path"] == "shown.csv" and r2["logs"][0]["sha256"] is None


def test_group_logs_pairs_opposite_directions(pair):
    other = circle_log(150.0, 3000.0, "ccw", E)
    assert group_logs([pair[0], other, pair[1]]) == [[0, 2], [1]]


def test_summary_table(pair_result):
    text = format_summary(pair_result)
    assert "G (LSC) um" in text and "G(b) um" in text and "backlash" in text


def test_cli(tmp_path, pair, capsys):
    a, b = tmp_path / "ccw.csv", tmp_path / "cw.csv"
    write_log(pair[0], a)
    write_log(pair[1], b)
    assert main(["analyze", str(a), str(b), "--json", "-"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["circle"]["directions"] == ["ccw", "cw"]
    js = tmp_path / "r.json"
    assert main(["analyze", str(a), "--json", str(js)]) == 0
    assert "G (LSC)" in capsys.readouterr().out and js.exists()
    assert main(["analyze", str(a), "--json", str(js)]) == 2  # exists, no --force
    assert "already exists" in capsys.readouterr().err
    c = tmp_path / "r150.csv"
    write_log(circle_log(150.0, 3000.0, "cw", E), c)
    assert main(["analyze", str(a), str(c)]) == 2
    err = capsys.readouterr().err
    assert "different radii" in err and "Traceback" not in err and len(err.splitlines()) == 1


def test_ballbar_polar_trace_goes_through_the_same_evaluation(tmp_path):
    from dbbkit.log.registry import read_log
    p = tmp_path / "bb.csv"
    ang = np.arange(3600) * 0.1
    dev = 2 * np.cos(np.radians(2 * ang)) + 1.5 * np.cos(np.radians(ang))  # um
    rows = "".join(f"{a:.17g},{v:.17g}\n" for a, v in zip(ang, dev))
    p.write_text("# dbbkit-polar: 1\n# radius_mm: 150\n# feed_mm_min: 1000\n# direction: ccw\n"
                 "angle_deg,radial_deviation_um\n" + rows)
    r = analyze(read_log(p)).to_json()
    assert r["iso230_4"]["annex_e_feedback_test"] is False
    assert r["iso230_4"]["evaluation"]["ccw"]["samples"] == 3600  # the whole trace
    assert r["circle"]["G_lsc_um"]["ccw"] == pytest.approx(4.0, abs=0.01)
    assert r["diagnosis"]["scale_mismatch_ppm"] == pytest.approx(2 * 2 / 150e3 * 1e6, rel=1e-3)
    assert r["diagnosis"]["center_offset_um"]["x"] == pytest.approx(1.5, abs=1e-3)
    assert all(r["diagnosis"]["observable"].values())


def test_an_undeclared_partial_arc_is_measured_as_a_path():
    lg = circle_log(50.0, 3000.0, "ccw", E).slice(0, 4000)
    lg = lg.replace(metadata=Metadata.from_mapping({"sample_period_s": 0.001}))
    r = analyze(lg).to_json()
    assert r["contour_um"]["path"] == "polyline" and r["circle"] is None
    assert any("less than one revolution" in n for n in r["notes"])


def test_nominal_circle_from_commands_when_metadata_is_missing_or_wrong():
    e = Errors(noise_mm=1e-4)
    lg = circle_log(50.0, 3000.0, "ccw", e, center=(10.0, -5.0))
    md = {k: v for k, v in lg.metadata.to_mapping().items()
          if k not in ("center_x_mm", "center_y_mm")}
    r = analyze(lg.replace(metadata=Metadata.from_mapping(md))).to_json()
    assert r["circle"]["center_mm"] == pytest.approx([10.0, -5.0], abs=1e-9)
    assert r["circle"]["radius_mm"] == 50.0
    assert not any("does not match" in n for n in r["notes"])
    wrong = lg.replace(metadata=lg.metadata.replace(radius_mm=49.0))
    r = analyze(wrong).to_json()
    assert r["circle"]["radius_mm"] == pytest.approx(50.0, abs=1e-9)
    assert any("does not match" in n for n in r["notes"])


def test_the_analysis_in_two_threads_equals_the_serial_one(monkeypatch):
    """The diagnosis beside the ISO 230-4 figures and the bootstrap in two threads: the
    same JSON and the same per-sample arrays, bit for bit (a pair long enough to split
    the bootstrap's pass in two)."""
    from dbbkit.dbb import _threads
    logs = circle_pair(50.0, 3000.0, E, sample_period_s=2e-4)
    assert logs[0].n_samples > 30_000
    out = {}
    for force in (False, True):
        monkeypatch.setattr(_threads, "FORCE", force)
        out[force] = analyze_details(logs)
    a, b = out[False], out[True]
    assert json.dumps(a.result.to_json()) == json.dumps(b.result.to_json())
    for ra, rb in zip(a.runs, b.runs):
        for name in ("radial_deviation_lsc_um", "model_um", "contour_error_um"):
            np.testing.assert_array_equal(getattr(ra, name), getattr(rb, name))


def test_threaded_path_search_with_glitches_and_errors_equals_the_serial_one(monkeypatch):
    """The path and windows taken ahead in a thread while the glitches are searched: a
    log with recorder glitches (taken again from the repaired log) and a partial arc
    (the error of the serial run, raised where it is) give what the serial run gives."""
    from dbbkit.dbb import _threads

    from .synth import ramped_revolution_log
    log, _ = ramped_revolution_log(60.0, 2886.0, repeats=(2100, 4000), skips=(2101, 4350),
                                   radius_error_mm=0.005, noise_mm=3e-4)
    out, err = {}, {}
    for force in (False, True):
        monkeypatch.setattr(_threads, "FORCE", force)
        out[force] = json.dumps(analyze(log, allow_partial_arc=True).to_json())
        with pytest.raises(AnalysisError) as exc:
            analyze(log)
        err[force] = str(exc.value)
    assert out[True] == out[False] and '"count": 4' in out[True]
    assert err[True] == err[False] and "less than one revolution" in err[True]
