"""Replay of one log: known-truth agreement, smoothed commands, paths, bad input.

Known truth: a log simulated on the built-in ``paper-vmc`` and replayed with its own
profile and design must reproduce the direct simulation of every configuration (the
identified plant ``PlantModel.from_profile(builtin_profile())`` equals ``paper_vmc()`` up
to the 3-digit rounding of the plant friction, NOTES.md 3.1 item 14). The fixtures
``truth`` and ``recorded`` are in ``tests/sim/_replay_logs.py``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _replay_logs import (  # noqa: F401 (fixtures)
    DDOB_UNREALISABLE, UNSTABLE, circle_log, quantised, recorded, truth)

import dbbkit
from dbbkit.control.variants import DesignCache
from dbbkit.dbb.analyze import analyze
from dbbkit.dbb.metric_registry import comparison_values as metrics_of
from dbbkit.errors import DesignError, SimulationError
from dbbkit.ident.profile import builtin_profile
from dbbkit.log.model import ServoLog
from dbbkit.log.registry import read_log
from dbbkit.sim.conditioning import prepare_reference
from dbbkit.sim.machine import paper_vmc
from dbbkit.sim.replay_log import replay
from dbbkit.sim.simulate import CONFIGURATIONS, simulate

FEED, RADIUS = 8000.0, 50.0      # as the fixtures of _replay_logs.py
SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"


@pytest.fixture(scope="module")
def replayed(truth, recorded):
    _, prof, des = truth
    return replay(recorded, prof, design=des)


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


def test_paper_directions_in_the_prediction(replayed):
    m = {c: r.metrics for c, r in replayed.runs.items()}
    assert m["P"]["tracking_x_max_um"] > 10 * m["P+ZPETC"]["tracking_x_max_um"]
    assert m["P+ZPETC+DDOB"]["contour_max_um"] < m["P+ZPETC"]["contour_max_um"]
    assert m["P+ZPETC+DDOB+CCC+NC"]["contour_max_um"] < m["P+VFF"]["contour_max_um"]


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
    assert raw.reference.smoothed is False and raw.reference.quantum_mm == pytest.approx(1e-3)
    # into velocity-command spikes of tens of rpm, absent when smoothed
    full = "P+ZPETC+DDOB+CCC+NC"
    for a in ("x", "y"):
        spikes = np.abs(raw.runs[full].log[f"{a}_vcmd"] - replayed.runs[full].log[f"{a}_vcmd"])
        smooth = np.abs(r.runs[full].log[f"{a}_vcmd"] - replayed.runs[full].log[f"{a}_vcmd"])
        assert spikes.max() > 20.0 and spikes.max() > 10 * smooth.max()


def test_smoothing_a_float_command_on_request(truth, recorded):
    _, prof, des = truth
    r = replay(recorded, prof, ["P"], design=des, smooth_hz=10.0, validate=False)
    assert r.reference.smoothed and r.reference.smooth_hz == 10.0
    assert r.reference.quantum_mm is None
    assert any("smoothed by a zero-phase 10 Hz low-pass" in n for n in r.notes)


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


# ---- bad input -----------------------------------------------------------------------------
@pytest.mark.parametrize("log, profile, err, match", [
    (circle_log(cmd=False), builtin_profile(), SimulationError, "no commanded positions"),
    (circle_log(ts=2e-3), builtin_profile(), SimulationError, "resample the log"),
    (circle_log(), UNSTABLE, DesignError, "unstable"),
    (circle_log(), DDOB_UNREALISABLE, DesignError, "DDOB"),
])
def test_bad_input_raises(log, profile, err, match):
    with pytest.raises(err, match=match):
        replay(log, profile)


def test_commands_that_never_move():
    log = circle_log()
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


# ---- the design cache the caller owns ------------------------------------------------------
def test_replays_share_the_design_cache_they_are_given(truth, recorded):
    _, prof, _ = truth
    cache = DesignCache()
    a = replay(recorded, prof, ["P"], design_cache=cache, validate=False)
    b = replay(recorded, prof, ["P"], design_cache=cache, validate=False)
    assert len(cache) == 1 and a.design is b.design
    assert a.design_kind == "design(profile)"
    # recorded gains: a second entry, designed with the fitted gains to 4 digits
    g = replay(recorded, prof, ["P"], design="recorded-gains", design_cache=cache,
               validate=False)
    assert len(cache) == 2 and g.design_kind == "recorded-gains"
    for ax in ("x", "y"):
        assert g.design.axes[ax].kp_rpm_per_mm == pytest.approx(
            a.design.axes[ax].kp_rpm_per_mm, rel=1e-3)
    # without a cache nothing is shared between calls (no process-wide state)
    c = replay(recorded, prof, ["P"], validate=False)
    assert c.design is not a.design
    assert c.runs["P"].metrics == a.runs["P"].metrics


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
