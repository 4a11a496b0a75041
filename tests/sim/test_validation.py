"""Model validation: the NRMSE, the max-contour rule and its thresholds, a wrong model flagged."""
from __future__ import annotations

import math

import numpy as np
import pytest
from _replay_logs import recorded, truth  # noqa: F401 (fixtures)

from dbbkit.ident.profile import MachineProfile
from dbbkit.log.configuration import Configuration
from dbbkit.log.model import Metadata, ServoLog
from dbbkit.sim.replay_log import replay
from dbbkit.sim.replay_result import ConfigurationRun
from dbbkit.sim.validation import (CONTOUR_DIFF_ABS_UM, CONTOUR_DIFF_REL, NRMSE_MAX, nrmse,
                                   validate_replay)


def test_nrmse_is_normalised_by_the_recorded_spread():
    rng = np.random.default_rng(0)
    e_rec = rng.normal(0.0, 2.0, 5000) + 7.0           # the mean does not count
    assert nrmse(e_rec, e_rec) == 0.0
    noise = rng.normal(0.0, 0.5, 5000)
    expect = np.linalg.norm(noise) / np.linalg.norm(e_rec - e_rec.mean())
    assert nrmse(e_rec + noise, e_rec) == pytest.approx(expect)
    assert nrmse(e_rec + noise, e_rec) == pytest.approx(0.25, rel=0.05)
    assert nrmse(np.ones(4), np.ones(4)) == 0.0
    assert math.isinf(nrmse(np.zeros(4), np.ones(4)))


def _logs(err_scale: float):
    """A recording with a sine tracking error and a 'replay' whose error is scaled."""
    t = np.arange(2000) * 1e-3
    cmd = np.sin(2 * np.pi * t)
    e = 1e-3 * np.sin(2 * np.pi * 5 * t)
    md = Metadata(sample_period_s=1e-3)
    rec = ServoLog({"t": t, "x_cmd": cmd, "x_fb": cmd - e, "y_cmd": cmd, "y_fb": cmd - e}, md)
    sim = ServoLog({"t": t, "x_cmd": cmd, "x_fb": cmd - err_scale * e, "y_cmd": cmd,
                    "y_fb": cmd - e}, md)
    return rec, sim


def _run(sim, max_um, rms_um=1.0):
    return ConfigurationRun(Configuration.parse("P+VFF"), sim, None,
                            {"contour_max_um": max_um, "contour_rms_um": rms_um})


def test_thresholds_of_the_rule():
    rec, same = _logs(1.0)
    v = validate_replay(rec, _run(same, 10.0 + 0.9 * CONTOUR_DIFF_ABS_UM),
                        {"contour_max_um": 10.0, "contour_rms_um": 0.5}, None, "design",
                        ("x", "y"))
    assert v.ok and v.reasons == () and v.nrmse == {"x": 0.0, "y": 0.0}
    assert v.controller == "P+VFF" and v.configuration == Configuration.parse("p+vff")
    assert v.max_contour_diff_um == pytest.approx(0.9 * CONTOUR_DIFF_ABS_UM)
    assert v.rms_contour_diff_um == pytest.approx(0.5)
    assert v.fit_percent == {"x": 100.0, "y": 100.0}
    # above the absolute limit (the relative one is smaller for a 10 um recording)
    v = validate_replay(rec, _run(same, 10.0 + 1.1 * CONTOUR_DIFF_ABS_UM),
                        {"contour_max_um": 10.0}, None, "design", ("x", "y"))
    assert not v.ok and "max contour error replayed" in v.reasons[0]
    # a 40 um recording: the relative limit (10 um) applies
    big = 40.0 * CONTOUR_DIFF_REL
    assert validate_replay(rec, _run(same, 40.0 + 0.9 * big), {"contour_max_um": 40.0},
                           None, "design", ("x", "y")).ok
    assert not validate_replay(rec, _run(same, 40.0 - 1.1 * big), {"contour_max_um": 40.0},
                               None, "design", ("x", "y")).ok
    # NRMSE above its limit on X only
    _, off = _logs(1.0 + 1.2 * NRMSE_MAX)
    v = validate_replay(rec, _run(off, 10.0), {"contour_max_um": 10.0}, None, "design",
                        ("x", "y"))
    assert v.nrmse["x"] == pytest.approx(1.2 * NRMSE_MAX) and v.nrmse["y"] == 0.0
    assert not v.ok and v.reasons == (f"tracking-error NRMSE on X is {v.nrmse['x']:.3f} > "
                                      f"{NRMSE_MAX:g}",)


def test_with_an_interval_the_difference_counts_from_its_nearer_end():
    rec, same = _logs(1.0)
    far = 10.0 + 5 * CONTOUR_DIFF_ABS_UM
    v = validate_replay(rec, _run(same, far), {"contour_max_um": 10.0}, None, "design",
                        ("x", "y"), ci95={"contour_max_um": [9.0, far]})
    assert v.ok and v.recorded_within_ci95 is True
    v = validate_replay(rec, _run(same, far), {"contour_max_um": 10.0}, None, "design",
                        ("x", "y"), ci95={"contour_max_um": [10.5 + CONTOUR_DIFF_ABS_UM, far]})
    assert not v.ok and v.recorded_within_ci95 is False and "outside" in v.reasons[0]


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
