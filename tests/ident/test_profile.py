"""The machine profile on the one serialisation mechanism: exact round trips, old files,
clear errors naming the field."""
import json
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dbbkit.errors import ProfileError
from dbbkit.ident.profile import (AxisProfile, CoulombViscousFit, CoulombViscousSide,
                                  DriveModel, FrictionCorrectionCheck, FrictionModel,
                                  FrictionSegment, MachineProfile, VelocityModel,
                                  builtin_profile, load_profile)

finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
positive = st.floats(1e-6, 1e3, allow_nan=False, allow_infinity=False)
maybe = lambda s: st.none() | s  # noqa: E731
cov = st.integers(1, 3).flatmap(
    lambda n: st.tuples(*[st.tuples(*[maybe(finite)] * n)] * n))


@st.composite
def velocity_models(draw):
    delay = draw(st.integers(0, 3))
    num = (0.0,) * delay + tuple(draw(st.lists(finite.filter(lambda c: c != 0), min_size=1,
                                               max_size=4)))
    den = (1.0,) + tuple(draw(st.lists(finite, max_size=4)))
    return VelocityModel(
        num, den, delay, draw(maybe(finite)), "vcmd", "vel",
        na=draw(maybe(st.integers(0, 20))), nb=draw(maybe(st.integers(0, 20))),
        fit_percent_prediction=draw(maybe(finite)),
        order_selection=draw(maybe(st.text(max_size=20))),
        residuals_white=draw(maybe(st.booleans())),
        friction_corrected=draw(maybe(st.booleans())),
        friction_correction=draw(maybe(st.builds(FrictionCorrectionCheck, st.booleans(),
                                                 finite, finite, st.text(max_size=10)))),
        coef_cov=draw(maybe(cov)))


segments = st.builds(FrictionSegment, maybe(finite), maybe(finite),
                     st.lists(finite, min_size=1, max_size=4).map(tuple),
                     st.booleans(), st.booleans())
frictions = st.builds(FrictionModel, st.lists(segments, min_size=1, max_size=3).map(tuple),
                      st.just("rpm"), st.sampled_from(["A", "Nm"]), maybe(cov))
drives = st.builds(DriveModel, positive, finite, finite, st.just("P"),
                   inertia_r2=maybe(finite), inertia_lag_samples=maybe(st.integers(0, 5)),
                   loop_fit_max_error=maybe(finite), loop_fit_band_hz=maybe(positive))
sides = st.builds(CoulombViscousSide, finite, finite, maybe(cov))
axes = st.builds(AxisProfile, velocity_models(), maybe(frictions), maybe(drives),
                 friction_coulomb_viscous=maybe(st.builds(CoulombViscousFit, sides, sides,
                                                          maybe(finite))),
                 kp_paper_vu_per_um=maybe(positive),
                 k_position_increment_per_velocity_unit=maybe(positive))
profiles = st.builds(MachineProfile, st.text(max_size=12), positive, positive,
                     st.dictionaries(st.sampled_from("xyz"), axes, min_size=1),
                     identified_from=maybe(st.lists(st.text(max_size=8)).map(tuple)),
                     source=maybe(st.text(max_size=8)), ccc_gain_paper=maybe(finite))


def _nan_free(p):
    return json.loads(json.dumps(p.to_json(), allow_nan=False))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(profiles)
def test_round_trip_is_exact(profile):
    text = json.dumps(profile.to_json(), indent=1, allow_nan=False)
    back = MachineProfile.from_json(json.loads(text))
    assert json.dumps(back.to_json(), indent=1, allow_nan=False) == text
    assert back == MachineProfile.from_json(_nan_free(back))
    assert list(json.loads(text))[:5] == ["dbbkit_profile", "machine", "sample_period_s",
                                          "lead_mm", "axes"]


def test_builtin_round_trip_and_typed_paper_gain():
    p = builtin_profile()
    back = MachineProfile.from_json(json.loads(json.dumps(p.to_json())))
    assert back == p
    ax = back.axes["x"]
    assert ax.kp_paper_vu_per_um == 0.035
    assert ax.paper_kp_rpm_per_mm(10.0) == pytest.approx(182.136, abs=1e-3)
    assert p.to_json()["axes"]["x"]["kp_paper_vu_per_um"] == 0.035
    assert p.to_json()["source"] == p.source


def test_old_file_layout_still_loads(tmp_path):
    """A minimal profile as early versions wrote it: no delay (leading zeros), friction
    segments without bounds, no drive, an unknown key (kept and written back)."""
    raw = {"dbbkit_profile": 1, "machine": "m", "sample_period_s": 0.001, "lead_mm": 10,
           "axes": {"x": {"velocity_model": {"num": [0, 0, 0.1, 0.05], "den": [1, -0.85]},
                          "friction": {"segments": [{"coef": [0.5, 0.001]}]},
                          "future_key": {"a": 1}}},
           "comment": "hand-written"}
    f = tmp_path / "p.json"
    f.write_text(json.dumps(raw))
    p = load_profile(f)
    vm = p.axes["x"].velocity_model
    assert vm.delay == 2 and vm.num == (0.0, 0.0, 0.1, 0.05) and vm.input == "vcmd"
    seg = p.axes["x"].friction.segments[0]
    assert seg.lo is None and seg.hi is None and seg.hi_incl is True
    out = p.to_json()
    assert out["comment"] == "hand-written" and out["axes"]["x"]["future_key"] == {"a": 1}


def _broken(path, value):
    d = builtin_profile().to_json()
    *head, last = path.split(".")
    node = d
    for k in head:
        node = node[k]
    if value is KeyError:
        del node[last]
    else:
        node[last] = value
    return d


@pytest.mark.parametrize("path,value,match", [
    ("sample_period_s", KeyError, "missing key 'sample_period_s'"),
    ("sample_period_s", "1ms", "field 'sample_period_s': must be a number"),
    ("lead_mm", -1.0, "> 0"),
    ("dbbkit_profile", 2, "unsupported dbbkit_profile"),
    ("axes", {}, "at least one axis"),
    ("axes.x.velocity_model", KeyError, "missing key 'axes.x.velocity_model'"),
    ("axes.x.velocity_model.num", [0, "a"], r"field 'axes.x.velocity_model.num\[1\]': must be a num"),
    ("axes.x.velocity_model.den", [0.0, 1.0], "den\\[0\\] != 0"),
    ("axes.x.velocity_model.delay", 2.5, "field 'axes.x.velocity_model.delay': must be an integer"),
    ("axes.x.friction.segments", KeyError, "missing key 'axes.x.friction.segments'"),
    ("axes.y.drive.inertia_A_s2_per_rad", 0.0, "inertia must be > 0"),
    ("axes.y.drive.loop_gain", None, "field 'axes.y.drive.loop_gain': must not be null"),
    ("axes.x.kp_paper_vu_per_um", "fast", "field 'axes.x.kp_paper_vu_per_um': must be a number"),
])
def test_bad_field_is_a_profile_error_naming_it(tmp_path, path, value, match):
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(_broken(path, value)))
    with pytest.raises(ProfileError, match=match) as exc:
        load_profile(f)
    assert exc.value.path == str(f)
    field = exc.value.field
    assert field and (field.startswith(path) or path.startswith(field.split("[")[0]))
    assert str(f) in str(exc.value)


def test_h0_and_dc_gain():
    d = DriveModel(8.6e-3, 0.157, 0.61)
    assert d.h0_rpm_per_torque(1e-3) == pytest.approx(1e-3 / 8.6e-3 * 60 / (2 * math.pi))
    assert VelocityModel((0.0, 0.2), (1.0, -0.8), 1).dc_gain == pytest.approx(1.0)
