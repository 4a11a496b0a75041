"""The recorded P/P+VFF gains fitted from a log.

Known truth: a P+VFF circle simulated with known gains (the design of the built-in
profile) gives those gains back to 1e-6.
"""
from __future__ import annotations

import numpy as np
import pytest

from dbbkit.control.design import design
from dbbkit.ident.recorded_gains import fit_recorded_gains
from dbbkit.sim.machine import paper_vmc
from dbbkit.sim.simulate import simulate


@pytest.fixture(scope="module")
def known():
    plant = paper_vmc()
    des = design(plant.profile)
    log = simulate(plant, "circle", 8000.0, 50.0, "ccw", "P+VFF", design=des)
    return des, log, {a: np.asarray(log[f"{a}_cmd"], float) for a in ("x", "y")}


def test_fitted_recorded_gains_equal_the_design(known):
    des, log, ref = known
    g = fit_recorded_gains(log, ref, frozenset({"P", "VFF"}))
    for a in ("x", "y"):
        assert g[a].kp_rpm_per_mm == pytest.approx(des.axes[a].kp_rpm_per_mm, rel=1e-6)
        assert g[a].vff_rpm_per_mm_s == pytest.approx(des.axes[a].vff_gain, rel=1e-6)
        assert g[a].relative_residual < 0.05 and g[a].residual_rms_rpm >= 0
    # not a P/VFF configuration: no fit
    assert fit_recorded_gains(log, ref, frozenset({"P", "ZPETC"})) is None


def test_no_fit_without_velocity_commands_or_when_the_model_does_not_hold(known):
    _, log, ref = known
    cols = {k: v for k, v in log.columns.items() if k != "y_vcmd"}
    assert fit_recorded_gains(log.replace(columns=cols), ref, frozenset({"P", "VFF"})) is None
    # a P fit of a P+VFF recording leaves the feedforward in the residual: refused
    assert fit_recorded_gains(log, ref, frozenset({"P"})) is None
