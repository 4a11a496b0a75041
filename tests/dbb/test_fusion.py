"""Fusion of a ballbar capture with encoder logs, against injected truth (fusion_synth)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from dbbkit.cli import main
from dbbkit.dbb.ballbar import analyze_ballbar
from dbbkit.dbb.fusion import fuse, servo_mismatch_ms_from_sin2, squareness_urad_from_sin2
from dbbkit.errors import AnalysisError
from dbbkit.log.ballbar import load_ballbar_test
from dbbkit.log.formats.qc20 import read_capture
from dbbkit.log.registry import write_log

from .fusion_synth import (Truth, description_toml, encoder_logs, motion, true_offset_s,
                           write_ballbar)


def _rel(value, truth):
    return abs(value - truth) / abs(truth)


@pytest.fixture(scope="module")
def two_way(tmp_path_factory):
    d = tmp_path_factory.mktemp("fusion2")
    tr = Truth()
    mot = motion(tr)
    write_ballbar(tr, mot, d)
    description_toml(tr, d / "test.toml")
    return tr, mot, d


def _check(tr, res, offsets, *, both):
    for a, off in zip(res.alignments, offsets):
        assert abs(a.time_offset_s - off) < 1e-3  # within 1 ms
        lo, hi = a.ci95_s
        assert lo < a.time_offset_s < hi and hi - lo < 5e-3
    out, ins = res.outside_loop, res.inside_loop
    # the outside-loop sources, within 5 %
    assert _rel(out["squareness_urad"], tr.squareness_urad) < 0.05
    assert _rel(out["scale_mismatch_ppm"], tr.scale_mismatch_ppm) < 0.05
    assert _rel(out["backlash_um"]["x"], tr.backlash_x_um) < 0.05
    assert _rel(out["backlash_um"]["y"], tr.backlash_y_um) < 0.05
    # the servo errors inside ...
    assert _rel(ins["servo_mismatch_ms"], tr.servo_mismatch_ms) < 0.05
    assert _rel(ins["reversal_spike_um"]["x"], tr.spike_x_um) < 0.1
    assert _rel(ins["reversal_spike_um"]["y"], tr.spike_y_um) < 0.1
    # ... and none of them outside
    if both:
        assert abs(out["servo_mismatch_ms"]) < 0.02 * tr.servo_mismatch_ms
    else:
        assert out["servo_mismatch_ms"] is None
    # reversal residuals outside stay small: the diagnosis places a backlash step where the
    # feedback angle crosses the axis, the table takes up its lost motion where the motor
    # reverses (a few ms later); without backlash they vanish (test below)
    for axis, h in (("x", tr.spike_x_um), ("y", tr.spike_y_um)):
        assert abs(out["reversal_spike_um"][axis]) < 0.3 * h
    # and no outside source inside: the encoder cannot observe them (null), or they are ~0
    def small(v, lim):
        return v is None or abs(v) < lim
    assert small(ins["scale_mismatch_ppm"], 0.02 * tr.scale_mismatch_ppm)
    assert small(ins["backlash_um"]["x"], 0.05 * tr.backlash_x_um)
    assert small(ins["backlash_um"]["y"], 0.05 * tr.backlash_y_um)
    assert small(ins["squareness_urad"], 0.02 * tr.squareness_urad)
    if not both:
        assert ins["squareness_urad"] is None


@pytest.mark.parametrize("rate, one_log", [(500.0, True), (2000.0, False)])
def test_fusion_recovers_offset_and_sources(two_way, rate, one_log):
    tr0, _, d = two_way
    tr = Truth(encoder_rate_hz=rate)
    logs, offsets = encoder_logs(tr, motion(tr), one_log=one_log)
    cap = read_capture(d / "ballbar.csv")
    res = fuse(cap, load_ballbar_test(d / "test.toml"), logs)
    assert len(res.alignments) == len(logs)
    _check(tr, res, offsets, both=True)
    js = res.to_json()
    assert js["time_offset_s"] == res.alignments[0].time_offset_s
    assert js["uncertainty"]["time_offset_s"]["ci95"] == list(res.alignments[0].ci95_s)
    for side in ("inside_loop", "outside_loop"):
        for key in ("backlash_um", "reversal_spike_um", "servo_mismatch_ms", "squareness_urad",
                    "scale_mismatch_ppm", "center_offset_um", "cyclic_error_um",
                    "contributions", "observable"):
            assert key in js[side]
    # agreement: the outside-loop signature's RMS, far above the noise, far below the servo
    assert 0.5 < js["agreement"] < 5.0
    assert {r["loop"] for r in js["sources"]} == {"inside", "outside"}


def test_one_direction_separates_squareness_from_servo_mismatch(tmp_path):
    tr = Truth(directions=("cw",), encoder_rate_hz=2000.0, seed=3)
    mot = motion(tr)
    write_ballbar(tr, mot, tmp_path)
    test = load_ballbar_test(description_toml(tr, tmp_path / "test.toml"))
    logs, offsets = encoder_logs(tr, mot)
    ba = analyze_ballbar(read_capture(tmp_path / "ballbar.csv"), test, logs)
    # a one-direction analysis of either instrument alone cannot split them ...
    assert ba.details.result.to_json()["diagnosis"]["squareness_urad"] is None
    assert ba.details.result.to_json()["diagnosis"]["servo_mismatch_ms"] is None
    # ... fusion can
    _check(tr, ba.fusion, offsets, both=False)
    js = ba.to_json()
    assert js["fusion"]["inside_loop"]["servo_mismatch_ms"] == pytest.approx(
        tr.servo_mismatch_ms, rel=0.05)


def test_no_servo_error_outside_without_mechanical_backlash(tmp_path):
    tr = Truth(directions=("ccw",), backlash_x_um=0.0, backlash_y_um=0.0, seed=5)
    mot = motion(tr)
    write_ballbar(tr, mot, tmp_path)
    test = load_ballbar_test(description_toml(tr, tmp_path / "test.toml"))
    logs, offsets = encoder_logs(tr, mot)
    res = fuse(read_capture(tmp_path / "ballbar.csv"), test, logs)
    assert abs(res.time_offset_s - offsets[0]) < 1e-3
    out = res.outside_loop
    for axis, h in (("x", tr.spike_x_um), ("y", tr.spike_y_um)):
        assert abs(out["reversal_spike_um"][axis]) < 0.1 * h
        assert abs(out["backlash_um"][axis]) < 0.1
    assert _rel(out["squareness_urad"], tr.squareness_urad) < 0.05


def test_clock_drift_is_measured_and_followed(tmp_path):
    """The ballbar's clock 150 ppm fast: the offset moves by 1.2 ms between the arcs."""
    tr = Truth(clock_ppm=150.0, seed=7)
    mot = motion(tr)
    write_ballbar(tr, mot, tmp_path)
    test = load_ballbar_test(description_toml(tr, tmp_path / "test.toml"))
    logs, _ = encoder_logs(tr, mot, origins=(0.25,))
    res = fuse(read_capture(tmp_path / "ballbar.csv"), test, logs)
    a = res.alignments[0]
    assert a.drift_applied
    lo, hi = a.drift_ci95_ppm
    assert lo < a.drift_ppm < hi and abs(a.drift_ppm - 150.0) < 60.0
    for d in ("ccw", "cw"):
        assert abs(a.offset_for(d) - true_offset_s(tr, mot, d, 0.25)) < 0.5e-3
    out = res.outside_loop
    assert _rel(out["squareness_urad"], tr.squareness_urad) < 0.05
    assert _rel(out["scale_mismatch_ppm"], tr.scale_mismatch_ppm) < 0.05
    js = a.to_json()
    assert set(js["time_offset_by_direction_s"]) == {"ccw", "cw"} and js["drift_applied"]


def test_sin2_conversions_invert_the_diagnosis_signatures():
    r, feed = 50.0, 3000.0
    omega = feed / 60 / r
    tau = 0.8e-3
    m = r * 1000 * np.sin(omega * tau) / 2  # R sin(2a)/2 with a = Omega tau / 2, in µm
    assert servo_mismatch_ms_from_sin2(m, radius_mm=r, feed_mm_min=feed,
                                       direction="ccw") == pytest.approx(0.8, rel=1e-9)
    assert servo_mismatch_ms_from_sin2(-m, radius_mm=r, feed_mm_min=feed,
                                       direction="cw") == pytest.approx(0.8, rel=1e-9)
    assert squareness_urad_from_sin2(r * 1000 * 60e-6 / 2, radius_mm=r) == pytest.approx(60.0)


def test_encoder_log_of_another_circle_is_refused(two_way):
    tr, mot, d = two_way
    logs, _ = encoder_logs(tr, mot)
    test = load_ballbar_test(description_toml(tr, d / "r.toml", radius_mm=52.0, start_s=2.5))
    with pytest.raises(AnalysisError, match="radius_mm|R 50"):
        fuse(read_capture(d / "ballbar.csv"), test, logs)


def test_missing_direction_is_refused(two_way):
    tr, mot, d = two_way
    logs, _ = encoder_logs(tr, mot, one_log=False)
    with pytest.raises(AnalysisError, match="no encoder log holds the cw circle"):
        fuse(read_capture(d / "ballbar.csv"), load_ballbar_test(d / "test.toml"), logs[:1])


# ---- command line ---------------------------------------------------------------------------
def test_cli_analyze_fuse_json(two_way, tmp_path, capsys):
    tr, mot, d = two_way
    logs, offsets = encoder_logs(tr, mot)
    enc = tmp_path / "encoder.csv"
    write_log(logs[0], enc)
    out = tmp_path / "out.json"
    html = tmp_path / "r.html"
    rc = main(["analyze", str(d / "ballbar.csv"), "--ballbar-test", str(d / "test.toml"),
               "--fuse", str(enc), "--json", str(out), "--html", str(html)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "fusion (ballbar + encoder log)" in text and "squareness" in text
    js = json.loads(out.read_text())
    assert js["circle"]["directions"] == ["ccw", "cw"]
    assert js["iso230_4"]["feedback"] == "ballbar"
    assert abs(js["fusion"]["time_offset_s"] - offsets[0]) < 1e-3
    assert js["ballbar_test"]["located"]["how"] == "radial moves"
    page = html.read_text()
    assert "Ballbar and encoders: inside and outside the loop" in page
    assert "compensation table" in page and "controller tuning" in page


def _one_line_exit_2(capsys, argv, match):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("dbbkit: error: ")
    assert match in err[0]
    assert "Traceback" not in err[0]


def test_cli_cut_off_arcs_exit_2(two_way, tmp_path, capsys):
    tr, mot, _ = two_way
    write_ballbar(tr, mot, tmp_path, cut_start_s=tr.capture_lead_s + tr.still_s + 2.0)
    toml = description_toml(tr, tmp_path / "test.toml")
    _one_line_exit_2(capsys, ["analyze", str(tmp_path / "ballbar.csv"), "--ballbar-test",
                              str(toml)], "cannot locate the ballbar arcs: found")


def test_cli_wrong_radius_exit_2(two_way, tmp_path, capsys):
    tr, _, d = two_way
    toml = description_toml(tr, tmp_path / "test.toml", radius_mm=100.0)
    _one_line_exit_2(capsys, ["analyze", str(d / "ballbar.csv"), "--ballbar-test", str(toml)],
                     "100 mm at 3000 mm/min")


def test_cli_missing_capture_json_exit_2(two_way, tmp_path, capsys):
    tr, _, d = two_way
    (tmp_path / "ballbar.csv").write_bytes((d / "ballbar.csv").read_bytes())
    _one_line_exit_2(capsys, ["analyze", str(tmp_path / "ballbar.csv"), "--ballbar-test",
                              str(d / "test.toml")], "no capture.json beside it")


def test_cli_fuse_needs_the_test(two_way, capsys):
    _, _, d = two_way
    _one_line_exit_2(capsys, ["analyze", str(d / "ballbar.csv"), "--fuse", str(d / "x.csv")],
                     "--ballbar-test")


def test_batch_and_report_accept_a_capture_with_its_description(two_way, tmp_path, capsys):
    tr, mot, d = two_way
    folder = tmp_path / "tests"
    folder.mkdir()
    for name in ("ballbar.csv", "capture.json"):
        (folder / name).write_bytes((d / name).read_bytes())
    description_toml(tr, folder / "ballbar_test.toml")
    assert main(["batch", str(folder), "-o", str(tmp_path / "out"), "-q", "--no-reports"]) == 0
    res = json.loads((tmp_path / "out" / "results.json").read_text())
    (entry,) = res["entries"]
    assert entry["formats"] == ["qc20"] and entry["status"] == "ok"
    direct = analyze_ballbar(read_capture(d / "ballbar.csv"), load_ballbar_test(d / "test.toml"))
    # lead-in = lead-out: the whole-test log evaluates the same data arcs
    for dd in ("ccw", "cw"):
        assert entry["metrics"][f"circle.G_lsc_um.{dd}"] == pytest.approx(
            direct.details.result.to_json()["circle"]["G_lsc_um"][dd], rel=1e-3)
    logs, _ = encoder_logs(tr, mot)
    enc = tmp_path / "encoder.csv"
    write_log(logs[0], enc)
    html = tmp_path / "r.html"
    assert main(["report", str(folder / "ballbar.csv"), "--ballbar-test",
                 str(folder / "ballbar_test.toml"), "--fuse", str(enc), "-o", str(html)]) == 0
    assert "Ballbar and encoders" in html.read_text()
