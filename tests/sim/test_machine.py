"""The plant model: drive path, friction fit, from_profile, linearised velocity model."""
import math

import numpy as np
import pytest
from scipy.signal import freqz

from dbbkit.errors import SimulationError
from dbbkit.ident.profile import builtin_profile
from dbbkit.sim.machine import (PAPER_PLANT_FRICTION, AxisPlant, CoulombViscousFriction,
                                PlantModel, drive_path, fit_p_drive, paper_vmc)


def test_drive_path_is_h0_m_over_1_plus_gdm():
    h0, g, p = 1.11, 0.157, 0.61
    num, den = drive_path(h0, g, p)
    w = np.linspace(0.01, 3.0, 50)
    z1 = np.exp(-1j * w)
    m = z1 / (1 - z1)
    d = z1 * (1 - p) / (1 - p * z1)
    _, h = freqz(num, den, worN=w)
    np.testing.assert_allclose(h, h0 * m / (1 + g * d * m), rtol=1e-12)


def test_paper_vmc_units_follow_notes():
    plant = paper_vmc()
    ax = plant.axes["x"]
    # h0 = Ts / J * 60 / (2 pi) rpm per torque unit per sample, J_eff = 8.6e-3
    assert ax.h0_rpm_per_torque == pytest.approx(1e-3 / 8.6e-3 * 60 / (2 * math.pi))
    assert plant.lead_mm == 10.0 and plant.sample_period_s == 1e-3
    assert ax.encoder_resolution_mm == 0.001 and plant.feedback == "encoder"


@pytest.mark.parametrize("axis", ["x", "y"])
def test_friction_fit_reproduces_notes_values(axis):
    fit = CoulombViscousFriction.fit(builtin_profile().axes[axis].friction)
    ref = PAPER_PLANT_FRICTION[axis]
    assert fit.coulomb_pos == pytest.approx(ref.coulomb_pos, abs=0.003)
    assert fit.coulomb_neg == pytest.approx(ref.coulomb_neg, abs=0.003)
    assert fit.viscous_pos == pytest.approx(ref.viscous_pos, abs=2e-5)
    assert fit.viscous_neg == pytest.approx(ref.viscous_neg, abs=2e-5)


@pytest.mark.parametrize("axis, g, p", [("x", 0.157, 0.61), ("y", 0.139, 0.57)])
def test_p_drive_fit_is_near_notes(axis, g, p):
    """NOTES.md 1.7 fits (g, p) = (0.157, 0.61) / (0.139, 0.57); the Y fit is flat in p
    (NOTES: residual 0.019), so p is checked loosely and the fit quality tightly."""
    vm = builtin_profile().axes[axis].velocity_model
    gf, pf = fit_p_drive(vm.num, vm.den)
    assert gf == pytest.approx(g, abs=0.005) and pf == pytest.approx(p, abs=0.06)
    w = np.linspace(0.2, 2 * np.pi * 10e-3, 60)
    _, hv = freqz(vm.num, vm.den, worN=w)
    z1 = np.exp(-1j * w)
    gdm = gf * z1 * (1 - pf) / (1 - pf * z1) * z1 / (1 - z1)
    assert np.abs(gdm / (1 + gdm) - hv).max() < 0.03


def test_from_profile_builds_the_same_loop_as_paper_vmc():
    prof = builtin_profile()
    a, b = PlantModel.from_profile(prof), paper_vmc()
    for ax in "xy":
        assert a.axes[ax].velocity_num == b.axes[ax].velocity_num
        np.testing.assert_allclose(a.axes[ax].drive_num, b.axes[ax].drive_num)
        np.testing.assert_allclose(a.axes[ax].drive_den, b.axes[ax].drive_den)


def test_linearised_velocity_model_dc_gain():
    plant = paper_vmc()
    num, den = plant.linearised_velocity_model("x", viscous=0.002)
    ax = plant.axes["x"]
    v1 = sum(ax.velocity_num) / sum(ax.velocity_den)
    gd1 = sum(ax.drive_num) / sum(ax.drive_den)
    assert num.sum() / den.sum() == pytest.approx(v1 / (1 + 0.002 * gd1))


def test_unstable_or_improper_models_are_rejected():
    good = paper_vmc().axes["x"]
    with pytest.raises(SimulationError, match="unstable"):
        AxisPlant((0, 1.0), (1, -1.5), good.drive_num, good.drive_den).check("x")
    with pytest.raises(SimulationError, match="strictly proper"):
        AxisPlant((1.0, 0.5), (1, -0.5), good.drive_num, good.drive_den).check("x")


# ---- the plant on the one serialisation mechanism -------------------------------------------
import json  # noqa: E402

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from dbbkit.sim.machine import CuttingForce  # noqa: E402

_f = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
_nonneg = st.floats(0.0, 1e-2, allow_nan=False)
_frictions = st.builds(CoulombViscousFriction, _f, _f, _f, _f)
_cutting = st.builds(CuttingForce, _f, _f, _nonneg, _nonneg,
                     st.just(math.inf) | st.floats(1.0, 10.0))


@st.composite
def _plants(draw):
    axes = {}
    for a in draw(st.lists(st.sampled_from("xyz"), min_size=1, max_size=3, unique=True)):
        pole = draw(st.floats(-0.9, 0.9))
        h0, g, p = draw(st.floats(0.1, 2.0)), draw(st.floats(0.01, 0.5)), draw(st.floats(0, 0.8))
        dn, dd = drive_path(h0, g, p)
        axes[a] = AxisPlant((0.0, draw(st.floats(0.01, 1.0))), (1.0, pole), dn, dd,
                            draw(_frictions), draw(_nonneg), draw(_nonneg), draw(_nonneg),
                            draw(_nonneg), draw(_nonneg), draw(st.none() | _cutting))
    return PlantModel(draw(st.text(max_size=8)), draw(st.floats(1e-4, 1e-2)),
                      draw(st.floats(1.0, 20.0)), axes,
                      draw(st.sampled_from(["encoder", "linear_scale"])),
                      tuple(draw(st.lists(st.text(max_size=10), max_size=2))),
                      draw(st.none() | st.just(builtin_profile())))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_plants())
def test_plant_json_round_trip_is_exact(plant):
    plant.check()
    text = json.dumps(plant.to_json(), allow_nan=False)
    back = PlantModel.from_json(json.loads(text))
    assert back == plant
    assert json.dumps(back.to_json(), allow_nan=False) == text


def test_plant_from_profile_keeps_its_profile_typed():
    plant = PlantModel.from_profile(builtin_profile())
    assert plant.profile == builtin_profile()
    assert paper_vmc().profile.axes["x"].kp_paper_vu_per_um == 0.035


@pytest.mark.parametrize("path,value,match", [
    ("sample_period_s", None, "field 'sample_period_s': must not be null"),
    ("feedback", "laser", "feedback must be one of"),
    ("axes.x.velocity_num", [0.1, 0.2], "strictly proper"),
    ("axes.x.friction.coulomb_pos", "high", "field 'axes.x.friction.coulomb_pos': must be a number"),
    ("axes.x.drive_den", KeyError, "missing key 'axes.x.drive_den'"),
    ("dbbkit_plant", 0, "unsupported dbbkit_plant 0"),
])
def test_bad_plant_field_is_a_simulation_error_naming_it(path, value, match):
    d = paper_vmc().to_json()
    *head, last = path.split(".")
    node = d
    for k in head:
        node = node[k]
    if value is KeyError:
        del node[last]
    else:
        node[last] = value
    with pytest.raises(SimulationError, match=match) as exc:
        PlantModel.from_json(d, path="plant.json")
    assert exc.value.path == "plant.json"
    assert exc.value.field and (exc.value.field.startswith(path)
                                or path.startswith(exc.value.field))
