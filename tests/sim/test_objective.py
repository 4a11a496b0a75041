"""Objective-only replays equal the full replay's analysis of the same runs.

Known truth: :func:`dbbkit.sim.replay.replay` simulates each configuration, builds the
ServoLog and runs the whole analysis (ISO 230-4 window, contour error to the commanded
path); :func:`replay_objectives` must give the same max/RMS contour and tracking numbers
for the same designs, and the largest velocity and torque commands of the simulated logs.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from dbbkit.control.design import design
from dbbkit.dbb.analyze import analyze
from dbbkit.errors import SimulationError
from dbbkit.ident.profile import builtin_profile
from dbbkit.log.registry import read_log
from dbbkit.sim.machine import PlantModel, paper_vmc
from dbbkit.sim.objective import ObjectiveMetrics, prepare_replay, replay_objectives
from dbbkit.sim.replay import metrics_of, replay
from dbbkit.sim.simulate import CONFIGURATIONS, run_closed_loop, simulate

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"
SAMPLE = SAMPLES / "circle_R50_F8000_CCW_P-VFF.pmc"


@pytest.fixture(scope="module")
def truth():
    plant = paper_vmc()
    prof = plant.profile
    return plant, prof, design(prof)


@pytest.fixture(scope="module")
def recorded(truth):
    plant, _, des = truth
    return simulate(plant, "circle", 8000.0, 50.0, "cw", "P+VFF", design=des)


def _same(obj: ObjectiveMetrics, metrics: dict, log) -> None:
    np.testing.assert_allclose(obj.contour_max_um, metrics["contour_max_um"], rtol=1e-12)
    np.testing.assert_allclose(obj.contour_rms_um, metrics["contour_rms_um"], rtol=1e-12)
    for a in "xy":
        np.testing.assert_allclose(obj.tracking_max_um[a], metrics[f"tracking_{a}_max_um"],
                                   rtol=1e-12)
        np.testing.assert_allclose(obj.tracking_rms_um[a], metrics[f"tracking_{a}_rms_um"],
                                   rtol=1e-12)
        np.testing.assert_allclose(obj.vcmd_max_rpm[a], np.abs(log[f"{a}_vcmd"]).max(),
                                   rtol=1e-12)
        np.testing.assert_allclose(obj.cur_max_A[a], np.abs(log[f"{a}_cur"]).max(), rtol=1e-12)


@pytest.mark.parametrize("source", ["synthetic", "sample log"])
def test_objectives_equal_full_replay_analysis(truth, recorded, source):
    """Every configuration, on a float-command log and on a quantised sample log (whose
    command is smoothed before the replay)."""
    _, prof, des = truth
    if source == "sample log":
        assert SAMPLE.is_file(), f"{SAMPLE} missing: python -m dbbkit.sim.samples sample_logs"
        log, prof = read_log(SAMPLE), builtin_profile("paper-vmc")
        des = design(prof)
    else:
        log = recorded
    full = replay(log, prof, CONFIGURATIONS, design=des, validate=False)
    prep = prepare_replay(log, prof)
    assert prep.reference_info["smoothed"] == (source == "sample log")
    for c in CONFIGURATIONS:
        (obj,) = replay_objectives(prep, [des], controller=c)
        _same(obj, full.runs[c].metrics, full.runs[c].log)
        assert obj.contour_max_um > 0 and obj.contour_rms_um < obj.contour_max_um


def test_contour_is_distance_to_path_not_tracking_norm(truth, recorded):
    """On a circle at speed the tracking error is mostly along the path: the contour error
    is far smaller than |(ex, ey)| would say."""
    _, prof, des = truth
    (obj,) = replay_objectives(recorded, [des], controller="P", profile=prof)
    norm = np.hypot(obj.tracking_max_um["x"], obj.tracking_max_um["y"])
    assert obj.contour_max_um < 0.5 * norm


def test_batch_of_draws_equals_one_by_one(truth, recorded):
    """Many (plant, design) pairs in one call: each equals its own full simulation and
    analysis (perturbed gains, friction and drive gain per draw; designs of different
    filter orders in one batch)."""
    plant, prof, des = truth
    prep = prepare_replay(recorded, prof)
    rng = np.random.default_rng(5)
    pairs = []
    for k in range(5):
        s = 1.0 + 0.1 * rng.standard_normal(2)
        p = prep.plant.with_axes(backlash_mm=0.001 * k)
        p = replace(p, axes={a: replace(ax, drive_num=np.asarray(ax.drive_num) * s[0],
                                        friction=replace(ax.friction,
                                                         coulomb_pos=ax.friction.coulomb_pos * s[1]))
                             for a, ax in p.axes.items()})
        d = replace(des, axes={a: replace(ax, kp_rpm_per_mm=ax.kp_rpm_per_mm * s[1])
                               for a, ax in des.axes.items()})
        pairs.append((p, d))
    c = "P+ZPETC+DDOB+CCC+NC"
    batch = replay_objectives(prep, pairs, controller=c, threads=2)
    assert len({o.contour_max_um for o in batch}) == len(pairs)
    for (p, d), obj in zip(pairs, batch):
        log = run_closed_loop(p, d, c, prep.reference_mm, metadata={**prep.metadata,
                                                                    "controller": c},
                              geometry=prep.geometry)
        _same(obj, metrics_of(analyze(log)), log)
    # the same draws given as plants= and designs=
    again = replay_objectives(prep, [d for _, d in pairs], plants=[p for p, _ in pairs],
                              controller=c, threads=1)
    assert again == batch


def test_line_path_uses_every_sample(truth):
    plant, prof, des = truth
    log = simulate(plant, "line", 3000.0, 20.0, controller="P+VFF", design=des)
    full = replay(log, prof, ["P+ZPETC"], design=des, validate=False)
    (obj,) = replay_objectives(log, [des], controller="P+ZPETC", profile=prof)
    _same(obj, full.runs["P+ZPETC"].metrics, full.runs["P+ZPETC"].log)


def test_bad_input(truth, recorded):
    plant, prof, des = truth
    prep = prepare_replay(recorded, prof)
    with pytest.raises(SimulationError, match="profile"):
        replay_objectives(recorded, [des], controller="P")
    with pytest.raises(SimulationError, match="designs"):
        replay_objectives(prep, ["not a design"], controller="P")
    with pytest.raises(SimulationError, match="plants"):
        replay_objectives(prep, [des, des], plants=[plant], controller="P")
    with pytest.raises(SimulationError, match="controller"):
        replay_objectives(prep, [des], controller="P+PID")
    other = PlantModel.from_profile(replace(prof, sample_period_s=2e-3))
    with pytest.raises(SimulationError, match="sample period"):
        replay_objectives(prep, [(other, des)], controller="P")
