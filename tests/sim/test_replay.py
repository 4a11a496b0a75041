"""Replay: known-truth agreement, reference preparation, validation, outputs, bad input.

Known truth: a log simulated on the built-in ``paper-vmc`` and replayed with its own
profile and design must reproduce the direct simulation of every configuration (the
identified plant ``PlantModel.from_profile(builtin_profile())`` equals ``paper_vmc()`` up
to the 3-digit rounding of the plant friction, NOTES.md 3.1 item 14).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import dbbkit
from dbbkit.cli import main
from dbbkit.control.design import design
from dbbkit.dbb.analyze import analyze
from dbbkit.errors import DesignError, OutputError, SimulationError
from dbbkit.ident.profile import MachineProfile, builtin_profile
from dbbkit.log.model import ServoLog
from dbbkit.log.registry import read_log, write_log
from dbbkit.sim.machine import paper_vmc
from dbbkit.sim.replay import (CONTOUR_DIFF_ABS_UM, METRICS, NRMSE_MAX, command_quantum_mm,
                               fit_recorded_gains, improvement, metrics_of, prepare_reference,
                               replay, replay_to_folder)
from dbbkit.sim.simulate import CONFIGURATIONS, simulate

FEED, RADIUS = 8000.0, 50.0      # the shortest circle (3.6k samples) keeps this fast
SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"


@pytest.fixture(scope="module")
def truth():
    plant = paper_vmc()
    prof = plant.profile
    return plant, prof, design(prof)


@pytest.fixture(scope="module")
def recorded(truth):
    """A P+VFF circle 'recorded' on the true machine (float commands, 1 um feedback)."""
    plant, _, des = truth
    return simulate(plant, "circle", FEED, RADIUS, "ccw", "P+VFF", design=des)


@pytest.fixture(scope="module")
def replayed(truth, recorded):
    _, prof, des = truth
    return replay(recorded, prof, design=des)


def quantised(log: ServoLog, q: float = 1e-3) -> ServoLog:
    """The log as a PMC6000 recorder stores it: commands in whole counts."""
    cols = dict(log.columns)
    for a in log.axes:
        cols[f"{a}_cmd"] = np.round(log[f"{a}_cmd"] / q) * q
    return log.replace(columns=cols)


# ---- known truth ------------------------------------------------------------------------
def test_replay_of_the_true_model_reproduces_direct_simulation(truth, replayed):
    plant, _, des = truth
    assert list(replayed.runs) == list(CONFIGURATIONS)
    for c, run in replayed.runs.items():
        direct = metrics_of(analyze(simulate(plant, "circle", FEED, RADIUS, "ccw", c,
                                             design=des)))
        for m in ("contour_max_um", "contour_rms_um", "tracking_x_max_um",
                  "tracking_y_max_um"):
            assert run.metrics[m] == pytest.approx(direct[m], abs=0.3), (c, m)
        assert run.metrics["G_um"] == pytest.approx(direct["G_um"], abs=0.6), c


def test_validation_of_the_true_model_is_near_exact(replayed):
    v = replayed.validation
    assert v is not None and v.ok and v.controller == "P+VFF" and v.gains == "recorded"
    assert max(v.nrmse.values()) < 0.01
    assert abs(v.max_contour_diff_um) < 0.3
    assert v.fit_percent["x"] == pytest.approx(100 * (1 - v.nrmse["x"]))


def test_fitted_recorded_gains_equal_the_design(truth, recorded):
    _, _, des = truth
    ref, _ = prepare_reference(recorded, ("x", "y"))
    g = fit_recorded_gains(recorded, ref, frozenset({"P", "VFF"}))
    for a in ("x", "y"):
        assert g[a]["kp_rpm_per_mm"] == pytest.approx(des.axes[a].kp_rpm_per_mm, rel=1e-6)
        assert g[a]["vff_rpm_per_mm_s"] == pytest.approx(des.axes[a].vff_gain, rel=1e-6)
    # not a P/VFF configuration: no fit
    assert fit_recorded_gains(recorded, ref, frozenset({"P", "ZPETC"})) is None


def test_paper_directions_in_the_prediction(replayed):
    m = {c: r.metrics for c, r in replayed.runs.items()}
    assert m["P"]["tracking_x_max_um"] > 10 * m["P+ZPETC"]["tracking_x_max_um"]
    assert m["P+ZPETC+DDOB"]["contour_max_um"] < m["P+ZPETC"]["contour_max_um"]
    assert m["P+ZPETC+DDOB+CCC+NC"]["contour_max_um"] < m["P+VFF"]["contour_max_um"]


# ---- reference preparation ----------------------------------------------------------------
def test_command_quantum_detection():
    t = np.linspace(0, 1, 2001)
    x = 50 * np.cos(t)
    assert command_quantum_mm(x) is None                      # float command
    assert command_quantum_mm(np.round(x * 1000) / 1000) == pytest.approx(1e-3)
    assert command_quantum_mm(np.round(x * 2 ** 24) / 2 ** 24) is None   # below 1 nm
    assert command_quantum_mm(np.zeros(10)) is None


def test_quantised_commands_are_smoothed_and_replay_the_same(truth, recorded, replayed):
    _, prof, des = truth
    q = quantised(recorded)
    ref, info = prepare_reference(q, ("x", "y"))
    assert info["smoothed"] and info["quantum_mm"] == pytest.approx(1e-3)
    for a in ("x", "y"):    # the smoothed staircase is the original command within 2 counts
        dev = ref[a] - recorded[f"{a}_cmd"]
        assert np.max(np.abs(dev)) < 2e-3 and np.sqrt(np.mean(dev ** 2)) < 3e-4
    r = replay(q, prof, ["P+ZPETC", "P+ZPETC+DDOB+CCC+NC"], design=des, validate=False)
    for c, run in r.runs.items():
        assert run.metrics["contour_max_um"] == pytest.approx(
            replayed.runs[c].metrics["contour_max_um"], abs=0.2), c
    # unsmoothed, the ZPETC amplifies the 1 um steps (NOTES.md pitfall 3)
    raw = replay(q, prof, ["P+ZPETC+DDOB+CCC+NC"], design=des, smooth_hz=0, validate=False)
    assert raw.reference["smoothed"] is False
    # into velocity-command spikes of tens of rpm, absent when smoothed
    full = "P+ZPETC+DDOB+CCC+NC"
    for a in ("x", "y"):
        spikes = np.abs(raw.runs[full].log[f"{a}_vcmd"] - replayed.runs[full].log[f"{a}_vcmd"])
        smooth = np.abs(r.runs[full].log[f"{a}_vcmd"] - replayed.runs[full].log[f"{a}_vcmd"])
        assert spikes.max() > 20.0 and spikes.max() > 10 * smooth.max()


# ---- improvement conventions ------------------------------------------------------------
def test_both_percentage_conventions_paper_example():
    # NOTES.md pitfall 11: 22.2 -> 8.2 um is "reduced by 63 %" and "by 171 %"
    imp = improvement(22.2, 8.2)
    assert imp["pct_of_before"] == pytest.approx(100 * 14.0 / 22.2)
    assert imp["pct_of_after"] == pytest.approx(100 * 14.0 / 8.2)
    assert round(imp["pct_of_before"]) == 63 and round(imp["pct_of_after"]) == 171
    assert improvement(10.0, 20.0)["pct_of_before"] == pytest.approx(-100.0)
    assert improvement(0.0, 1.0)["pct_of_before"] is None
    assert improvement(None, 1.0) == {"pct_of_before": None, "pct_of_after": None}


# ---- validation flags a wrong model -------------------------------------------------------
def _modified_profile(prof: MachineProfile, *, inertia_factor=1.0, gain_factor=1.0):
    data = prof.to_json()
    for ax in data["axes"].values():
        ax["drive"]["inertia_A_s2_per_rad"] *= inertia_factor
        ax["velocity_model"]["num"] = [c * gain_factor for c in ax["velocity_model"]["num"]]
    return MachineProfile.from_json(data)


def test_validation_flags_a_model_that_does_not_explain_the_recording(truth, recorded):
    _, prof, _ = truth
    bad = _modified_profile(prof, inertia_factor=0.25)   # friction effects 4x too large
    r = replay(recorded, bad, ["P"])
    v = r.validation
    assert not v.ok and v.reasons
    assert max(v.nrmse.values()) > NRMSE_MAX or abs(v.max_contour_diff_um) > CONTOUR_DIFF_ABS_UM
    assert any("MODEL NOT VALIDATED" in n for n in r.notes)


# ---- paths that are not circles -----------------------------------------------------------
def test_line_replay(truth):
    plant, prof, des = truth
    line = simulate(plant, "line", 3000.0, 20.0, controller="P+VFF", design=des)
    r = replay(line, prof, ["P", "P+ZPETC+DDOB+CCC"], design=des)
    assert r.validation.ok
    for run in r.runs.values():
        assert run.analysis.to_json()["contour_um"]["path"] == "line"
        assert run.metrics["G_um"] is None
    assert (r.runs["P+ZPETC+DDOB+CCC"].metrics["tracking_x_max_um"]
            < r.runs["P"].metrics["tracking_x_max_um"])


# ---- outputs -------------------------------------------------------------------------------
def test_replay_to_folder_layout_and_no_overwrite(truth, recorded, tmp_path):
    _, prof, des = truth
    src = write_log(recorded, tmp_path / "rec.mcap")
    log = read_log(src)
    out = tmp_path / "out"
    comp = replay_to_folder([log], prof, out, controllers=["P", "P+ZPETC+DDOB+CCC+NC"],
                            design=des)
    on_disk = json.loads((out / "comparison.json").read_text())
    assert on_disk == json.loads(json.dumps(comp))
    assert on_disk["controllers"] == ["P", "P+ZPETC+DDOB+CCC+NC"]
    assert on_disk["baseline"] == "recorded"
    assert set(on_disk["conventions"]) == {"pct_of_before", "pct_of_after"}
    assert set(METRICS) <= set(on_disk["metrics"])
    entry = on_disk["logs"][0]
    assert entry["recorded_controller"] == "P+VFF" and entry["validation"]["ok"]
    for c, d in entry["configurations"].items():
        assert set(METRICS) <= set(d["metrics"])
        imp = d["improvement_percent"]["contour_max_um"]
        b, a = entry["recorded"]["contour_max_um"], d["metrics"]["contour_max_um"]
        assert imp["pct_of_before"] == pytest.approx(100 * (b - a) / b)
        assert imp["pct_of_after"] == pytest.approx(100 * (b - a) / a)
        sim = read_log(out / d["files"]["log"])
        assert sim.metadata.controller == c and sim.metadata.source == "dbbkit-replay"
        res = json.loads((out / d["files"]["analysis"]).read_text())
        for key in ("dbbkit_version", "logs", "tracking_um", "contour_um", "circle",
                    "diagnosis"):
            assert key in res
        assert res["contour_um"]["max"] == pytest.approx(d["metrics"]["contour_max_um"])
    assert (out / entry["validation"]["files"]["log"]).exists()
    assert "table1" in on_disk["tables"] and on_disk["tables"]["contour_by_feed"]
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    with pytest.raises(OutputError, match="already exists"):
        replay_to_folder([log], prof, out, controllers=["P"], design=des)
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()} == before
    replay_to_folder([log], prof, out, controllers=["P"], design=des, force=True)


# ---- bad input -----------------------------------------------------------------------------
def _circle_log(ts=1e-3, n=400, cmd=True):
    t = np.arange(n) * ts
    th = np.linspace(0, 2 * np.pi, n)
    cols = {"t": t, "x_fb": 50 * np.cos(th), "y_fb": 50 * np.sin(th)}
    if cmd:
        cols.update({"x_cmd": 50 * np.cos(th), "y_cmd": 50 * np.sin(th)})
    return ServoLog(cols, dbbkit.Metadata(sample_period_s=ts, test="circle",
                                          controller="P+VFF", lead_mm=10.0))


def _profile_with(num=None, den=None):
    data = builtin_profile().to_json()
    for ax in data["axes"].values():
        if num is not None:
            ax["velocity_model"]["num"] = num
        if den is not None:
            ax["velocity_model"]["den"] = den
    return MachineProfile.from_json(data)


UNSTABLE = _profile_with(den=[1.0, -1.05])
DDOB_UNREALISABLE = _profile_with(num=[0.0, 0.0, 0.0, 0.1, 0.1])   # zero at -1


@pytest.mark.parametrize("log, profile, err, match", [
    (_circle_log(cmd=False), builtin_profile(), SimulationError, "no commanded positions"),
    (_circle_log(ts=2e-3), builtin_profile(), SimulationError, "resample the log"),
    (_circle_log(), UNSTABLE, DesignError, "unstable"),
    (_circle_log(), DDOB_UNREALISABLE, DesignError, "DDOB"),
])
def test_bad_input_raises(log, profile, err, match):
    with pytest.raises(err, match=match):
        replay(log, profile)


def test_commands_that_never_move():
    log = _circle_log()
    cols = dict(log.columns)
    cols["x_cmd"] = np.zeros(log.n_samples)
    cols["y_cmd"] = np.zeros(log.n_samples)
    with pytest.raises(SimulationError, match="never move"):
        replay(log.replace(columns=cols), builtin_profile())


def test_unknown_controller_and_recorded_gains_without_p_vff(truth, recorded):
    _, prof, des = truth
    with pytest.raises(SimulationError, match="unknown controller"):
        replay(recorded, prof, ["P+FOO"], design=des)
    nc = recorded.replace(metadata=recorded.metadata.replace(controller="P+ZPETC"))
    with pytest.raises(SimulationError, match="recorded-gains"):
        replay(nc, prof, ["P"], design="recorded-gains")


def _cli(argv, capsys):
    rc = main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@pytest.mark.parametrize("case", ["no-commands", "period", "unstable", "ddob"])
def test_cli_bad_input_exit_2(case, tmp_path, capsys):
    log, prof = {"no-commands": (_circle_log(cmd=False), builtin_profile()),
                 "period": (_circle_log(ts=2e-3), builtin_profile()),
                 "unstable": (_circle_log(), UNSTABLE),
                 "ddob": (_circle_log(), DDOB_UNREALISABLE)}[case]
    lp = write_log(log, tmp_path / "log.csv")
    pp = prof.save(tmp_path / "profile.json")
    rc, out, err = _cli(["replay", str(lp), "--profile", str(pp), "-o",
                         str(tmp_path / "out")], capsys)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dbbkit: error:")
    assert "Traceback" not in err
    assert not (tmp_path / "out" / "comparison.json").exists()


def test_cli_replay_writes_comparison(truth, recorded, tmp_path, capsys):
    _, prof, _ = truth
    lp = write_log(quantised(recorded), tmp_path / "rec.csv")
    pp = prof.save(tmp_path / "profile.json")
    out = tmp_path / "out"
    argv = ["replay", str(lp), "--profile", str(pp), "--controllers", "p+zpetc+ddob",
            "-o", str(out)]
    rc, text, _ = _cli(argv, capsys)
    assert rc == 0 and "validation (P+VFF" in text and "comparison.json" in text
    comp = json.loads((out / "comparison.json").read_text())
    assert comp["controllers"] == ["P+ZPETC+DDOB"]
    assert comp["logs"][0]["reference"]["smoothed"] is True
    rc, _, err = _cli(argv, capsys)
    assert rc == 2 and "already exists" in err
    rc, _, _ = _cli(argv + ["--force"], capsys)
    assert rc == 0


# ---- end to end on the sample logs ----------------------------------------------------------
IDENT_LOGS = ("sweep_X.pmc", "sweep_Y.pmc", "prbs_X.pmc", "prbs_Y.pmc")
#: the subset run in the suite (all 16 recorded P+VFF tests are measured in docs/replay.md)
E2E_LOG = "circle_R50_F3000_CCW_P-VFF.pmc"
#: a prediction on the identified model against the direct run of the same configuration
#: and design on the true machine: max contour error within E2E_TOL_UM + E2E_TOL_REL *
#: direct (measured over all sample circles: within 1.7 um / 3 %, docs/replay.md)
E2E_TOL_UM, E2E_TOL_REL = 1.0, 0.05


def eval_metrics_um(log: ServoLog, window_of: ServoLog) -> tuple[float, float, float]:
    """Independent of dbbkit.analyze: max |tracking error| over the axes, max and RMS of
    |p - c| - R over the evaluation revolution of ``window_of`` (NOTES.md 3.1 item 16)."""
    md = window_of.metadata
    t = log.t
    m = (t >= float(md.extra["eval_start_s"])) & (t <= float(md.extra["eval_stop_s"]))
    ce = (np.hypot(log["x_fb"][m] - md.center_x_mm, log["y_fb"][m] - md.center_y_mm)
          - md.radius_mm) * 1e3
    trk = max(np.abs(log.tracking_error_mm(a)[m]).max() for a in ("x", "y")) * 1e3
    return trk, float(np.abs(ce).max()), float(np.sqrt(np.mean(ce ** 2)))


@pytest.fixture(scope="module")
def identified():
    missing = [n for n in IDENT_LOGS + (E2E_LOG,) if not (SAMPLES / n).exists()]
    assert not missing, (f"sample_logs/ lacks {', '.join(missing)} (regenerate with "
                         f"python -m dbbkit.sim.samples sample_logs)")
    return dbbkit.identify([read_log(SAMPLES / n) for n in IDENT_LOGS]).profile


def test_end_to_end_identified_replay_agrees_with_the_true_machine(identified):
    log = read_log(SAMPLES / E2E_LOG)
    r = replay(log, identified)
    assert r.validation.ok, r.validation.reasons
    assert max(r.validation.nrmse.values()) < 0.1
    plant = paper_vmc()
    md = log.metadata
    for c, run in r.runs.items():
        direct = simulate(plant, "circle", md.feed_mm_min, md.radius_mm, md.direction, c,
                          design=r.design)
        trk_p, max_p, rms_p = eval_metrics_um(run.log, log)
        trk_d, max_d, rms_d = eval_metrics_um(direct, direct)
        assert max_p == pytest.approx(max_d, abs=E2E_TOL_UM + E2E_TOL_REL * max_d), c
        assert rms_p == pytest.approx(rms_d, abs=E2E_TOL_UM + E2E_TOL_REL * rms_d), c
        assert trk_p == pytest.approx(trk_d, abs=E2E_TOL_UM + E2E_TOL_REL * trk_d), c
