"""design(): assembly, gain rules, JSON round trip, printed form, bad input, CLI."""
import json
import math

import numpy as np
import pytest

from dbbkit.cli import main
from dbbkit.control.design import (DEFAULT_KV_PER_S, design, design_from_json, design_to_json,
                                   paper_design)
from dbbkit.errors import DesignError
from dbbkit.ident.profile import MachineProfile, builtin_profile, paper_models

PM = paper_models()


def _profile_json(**axis_changes):
    d = builtin_profile().to_json()
    for a, vm in axis_changes.items():
        if vm is None:
            del d["axes"][a]
        else:
            d["axes"][a]["velocity_model"].update(vm)
    return d


def test_paper_design_reproduces_printed_values():
    d = paper_design()
    for a in "xy":
        ax = d.axes[a]
        np.testing.assert_allclose(ax.zpetc.coef, PM["Z" + a]["coef_zpos3_to_zneg2"], rtol=1e-10)
        assert ax.zpetc.preview == 3
        assert ax.kv_per_s == pytest.approx(PM["derived"][a.upper()]["Kv_eff_per_s"],
                                                     rel=1e-9)
        np.testing.assert_allclose(ax.ddob.q_den, PM["Q" + a]["den"], atol=1e-12)
        assert ax.ddob.b0 == PM["V" + a]["num"][3]
    assert d.ccc_gain == 1.3
    assert d.axes["x"].kp_rpm_per_mm == pytest.approx(0.035 * 1000 * 6 * 0.8673, rel=1e-4)


def test_velocity_model_design_and_kv_matching():
    prof = builtin_profile()
    d = design(prof)
    assert d.zpetc_source == "velocity-model"
    assert d.kv_mismatch_percent == pytest.approx(1.86, abs=0.02)
    m = design(prof, kv_per_s=30.5)
    for a in "xy":
        assert m.axes[a].kv_per_s == pytest.approx(30.5, rel=1e-12)
        v = prof.axes[a].velocity_model
        assert m.axes[a].vff_gain * v.dc_gain * prof.lead_mm / 60 == pytest.approx(1.0)
    assert m.kv_mismatch_percent < 1e-9
    # without the paper's keys the default Kv is matched
    raw = prof.to_json()
    for a in "xy":
        raw["axes"][a].pop("kp_paper_vu_per_um")
    plain = design(MachineProfile.from_json(raw))
    assert plain.axes["x"].kv_per_s == pytest.approx(DEFAULT_KV_PER_S)
    assert plain.axes["y"].kv_per_s == pytest.approx(DEFAULT_KV_PER_S)


def test_json_round_trip():
    d = design(builtin_profile())
    j = design_to_json(d)
    text = json.dumps(j, allow_nan=False)
    back = design_from_json(json.loads(text))
    assert design_to_json(back) == j
    np.testing.assert_array_equal(back.axes["x"].zpetc.coef, d.axes["x"].zpetc.coef)
    with pytest.raises(DesignError, match="malformed"):
        design_from_json({"dbbkit_design": 1, "axes": {"x": {}}})


def test_design_with_unacceptable_and_mirrored_zeros():
    """A velocity model with a zero at -1.2 designs: ZPETC gets a DPF (+1 preview), the DDOB
    mirrors the zero by Eq. 18."""
    raw = _profile_json(x={"num": [0, 0, 0, 0.08, 0.096], "den": [1, -0.83]})
    d = design(MachineProfile.from_json(raw))
    assert d.axes["x"].zpetc.n_unacceptable_zeros == 1
    assert d.axes["x"].zpetc.preview == 4
    assert d.axes["x"].ddob.n_mirrored_zeros == 1
    with pytest.raises(DesignError, match="Eq. 18"):
        design(MachineProfile.from_json(raw), ddob_allpass=False)


@pytest.mark.parametrize("kw,raw,match", [
    ({}, {"x": {"num": [0, 0, 0, 0.2], "den": [1, -1.05]}}, "unstable"),
    ({}, {"y": None}, "no axis 'y'"),
    ({"ddob_cutoff_hz": 0.0}, {}, "cut-off"),
    ({"ddob_cutoff_hz": -30.0}, {}, "cut-off"),
    ({}, {"x": {"num": [0, 0, 0, 0.1, 0.1], "den": [1, -0.8]}}, "unit circle"),
    ({"zpetc_source": "magic"}, {}, "zpetc_source"),
    ({"kv_per_s": 30.0, "zpetc_source": "printed"}, {}, "kv_per_s"),
    ({"kv_per_s": 400.0}, {}, "unstable"),
    ({"ccc_gain": 50.0}, {}, "ccc_gain"),
    ({}, {"x": {"delay": 2}}, "delay"),
])
def test_bad_input(kw, raw, match):
    with pytest.raises(DesignError, match=match):
        design(MachineProfile.from_json(_profile_json(**raw)), **kw)


def test_cli_design_builtin_and_profile(tmp_path, capsys):
    out = tmp_path / "out.json"
    assert main(["design", "--machine", "paper-vmc", "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "Zx(z^-1)" in printed and "Qx(z^-1)" in printed
    j = json.loads(out.read_text())
    assert j["dbbkit_design"] == 1 and set(j["axes"]) == {"x", "y"}
    assert math.fsum(j["axes"]["x"]["zpetc"]["coef"]) == pytest.approx(1.0, abs=1e-13)
    # exists -> refuses without --force
    assert main(["design", "--machine", "paper-vmc", "-o", str(out)]) == 2
    assert "exists" in capsys.readouterr().err
    # a profile file, exported first
    prof = tmp_path / "p.json"
    assert main(["design", "--machine", "paper-vmc", "--export-profile", str(prof),
                 "--zpetc-source", "printed"]) == 0
    assert "382.87771 z^3" in capsys.readouterr().out
    out2 = tmp_path / "out2.json"
    assert main(["design", str(prof), "-o", str(out2), "--kv", "30.5"]) == 0
    capsys.readouterr()
    j2 = json.loads(out2.read_text())
    assert j2["axes"]["y"]["extra"]["kv_per_s"] == pytest.approx(30.5)


def test_cli_design_bad_profile(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(_profile_json(x={"num": [0, 0, 0, 0.2], "den": [1, -1.05]})))
    assert main(["design", str(bad), "-o", str(tmp_path / "o.json")]) == 2
    err = capsys.readouterr().err
    assert "unstable" in err and "re-identify" in err and str(bad) in err
    assert err.count("\n") == 1
    assert main(["design", "--machine", "paper-vmc", "--cutoff-hz", "-1"]) == 2
    assert "cut-off" in capsys.readouterr().err
    assert not (tmp_path / "o.json").exists()


# ---- the design file on the one serialisation mechanism ---------------------------------
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from dbbkit.control.ccc import CccMargins  # noqa: E402
from dbbkit.control.ddob import DdobFilter  # noqa: E402
from dbbkit.control.design import (AxisDesign, ControllerDesign, LoopPolynomials,  # noqa: E402
                                   PositionLoop, load_design)
from dbbkit.control.friction_comp import FrictionCompensator  # noqa: E402
from dbbkit.control.zpetc import ZpetcFilter  # noqa: E402
from dbbkit.ident.profile import FrictionSegment  # noqa: E402

_f = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
_arr = st.lists(_f, min_size=1, max_size=5).map(lambda v: np.asarray(v, float))
_opt = lambda s: st.none() | s  # noqa: E731
_poly = st.lists(_f, min_size=1, max_size=4).map(tuple)
_cplx = st.builds(complex, _f, _f)
_zpetc = st.builds(ZpetcFilter, _arr, st.integers(0, 8), st.integers(0, 3), _opt(_arr),
                   _opt(_arr), st.lists(_cplx, max_size=3).map(tuple),
                   st.lists(_cplx, max_size=2).map(tuple), st.sampled_from(["", "printed"]))
_ddob = st.builds(DdobFilter, _arr, _arr, _arr, _arr, _arr, _arr, _f, _opt(_arr), _opt(_arr),
                  _opt(_f), st.integers(0, 2), st.integers(1, 5))
_seg = st.builds(FrictionSegment, _opt(_f), _opt(_f), _poly, st.booleans(), st.booleans())
_fc = st.builds(FrictionCompensator, st.lists(_seg, min_size=1, max_size=3).map(tuple), _f,
                _f, st.sampled_from(["A", "Nm"]))
_margin = _f | st.just(math.inf)
_axis = st.builds(
    AxisDesign, _f, _f, _zpetc, _ddob, _opt(_fc), kv_per_s=_opt(_f),
    kp_rule=_opt(st.text(max_size=10)), v_dc_gain=_opt(_f), v_delay=_opt(st.integers(0, 5)),
    position_loop=_opt(st.builds(PositionLoop, _poly, _poly, _f, _f)),
    vff_gain_unit=_opt(st.just("rpm per mm/s")),
    zpetc_inverted_loop=_opt(st.builds(LoopPolynomials, _poly, _poly)),
    kp_paper_rpm_per_mm=_opt(_f), source=_opt(st.just("paper-printed")))
_designs = st.builds(
    ControllerDesign, st.text(max_size=10), st.floats(1e-4, 1.0), st.floats(0.1, 100.0), _f,
    st.dictionaries(st.sampled_from("xyz"), _axis, min_size=1, max_size=2),
    zpetc_source=_opt(st.sampled_from(["velocity-model", "printed"])),
    ccc_level=_opt(st.just("position-error")),
    axes_order=_opt(st.lists(st.sampled_from("xyz"), max_size=2).map(tuple)),
    kv_mismatch_percent=_opt(_f),
    ccc_margins=_opt(st.builds(CccMargins, _margin, _margin, _margin, _f, _f)),
    gains=_opt(st.just("recorded")), source=_opt(st.just("dbbkit tune")),
    tuning=_opt(st.dictionaries(st.text(max_size=5), _f, max_size=3)))


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_designs)
def test_design_json_round_trip_is_exact(d):
    text = json.dumps(design_to_json(d), indent=1, allow_nan=False)
    back = design_from_json(json.loads(text))
    assert json.dumps(design_to_json(back), indent=1, allow_nan=False) == text
    keys = list(json.loads(text))
    assert keys[:7] == ["dbbkit_design", "machine", "sample_period_s", "lead_mm", "ccc_gain",
                        "axes", "extra"] and keys[7] == "units"
    if d.ccc_margins is not None:   # an unlimited margin is null in the file and inf again
        assert back.ccc_margins == d.ccc_margins


def test_designed_figures_are_typed_and_keep_their_keys():
    d = design(builtin_profile())
    j = design_to_json(d)
    ax = d.axes["x"]
    assert j["axes"]["x"]["extra"]["kv_per_s"] == ax.kv_per_s
    assert j["axes"]["x"]["extra"]["position_loop"]["lag_ms"] == ax.position_loop.lag_ms
    assert j["axes"]["x"]["extra"]["kp_paper_rpm_per_mm"] == ax.kp_paper_rpm_per_mm
    assert list(j["axes"]["x"]["extra"]) == ["kv_per_s", "kp_rule", "v_dc_gain", "v_delay",
                                             "position_loop", "vff_gain_unit",
                                             "zpetc_inverted_loop", "kp_paper_rpm_per_mm"]
    assert j["extra"]["ccc_margins"]["gain_margin"] == d.ccc_margins.gain_margin
    assert j["extra"]["axes_order"] == ["x", "y"] and d.axes_order == ("x", "y")
    assert j["axes"]["x"]["ddob"]["law"] == "dhat = F1 v - F2 w; w = u - dhat"
    assert j["axes"]["x"]["friction_comp"]["velocity"] == "reference"
    # the paper's Kp comes from the profile's typed fields, and only from there
    p = builtin_profile()
    bare = MachineProfile.from_json({**p.to_json(), "axes": {
        a: {k: v for k, v in ax_json.items() if k != "kp_paper_vu_per_um"}
        for a, ax_json in p.to_json()["axes"].items()}})
    assert design(bare).axes["x"].kv_per_s == pytest.approx(DEFAULT_KV_PER_S)
    assert design(bare).axes["x"].kp_paper_rpm_per_mm is None


def test_old_design_file_with_unknown_keys_loads_and_keeps_them(tmp_path):
    j = design_to_json(design(builtin_profile()))
    j["axes"]["x"]["extra"]["note_from_the_future"] = [1, 2]
    j["extra"]["operator"] = "ana"
    j["calibration"] = {"date": "2026-01-01"}
    del j["axes"]["x"]["zpetc"]["zeros"], j["axes"]["x"]["ddob"]["q"]
    f = tmp_path / "d.json"
    f.write_text(json.dumps(j))
    d = load_design(f)
    assert d.axes["x"].zpetc.zeros == () and d.axes["x"].ddob.q_num is None
    out = design_to_json(d)
    assert out["axes"]["x"]["extra"]["note_from_the_future"] == [1, 2]
    assert out["extra"]["operator"] == "ana" and out["calibration"] == {"date": "2026-01-01"}


@pytest.mark.parametrize("path,value,match", [
    ("sample_period_s", "1e-3", "field 'sample_period_s': must be a number"),
    ("axes.x.kp_rpm_per_mm", None, "field 'axes.x.kp_rpm_per_mm': must not be null"),
    ("axes.x.zpetc.preview", 3.5, "field 'axes.x.zpetc.preview': must be an integer"),
    ("axes.x.zpetc.coef", [1.0, "x"], "field 'axes.x.zpetc.coef': must be a list of numbers"),
    ("axes.x.ddob.f1", KeyError, "missing key 'axes.x.ddob.f1.num'"),
    ("axes.x.extra.kv_per_s", "fast", "field 'axes.x.extra.kv_per_s': must be a number"),
    ("extra.ccc_margins", [], "field 'extra.ccc_margins': must be an object"),
    ("axes.y.friction_comp.segments", KeyError, "missing key 'axes.y.friction_comp.segments'"),
    ("dbbkit_design", 7, "unsupported dbbkit_design 7"),
])
def test_bad_design_field_is_a_design_error_naming_it(tmp_path, path, value, match):
    d = design_to_json(design(builtin_profile()))
    *head, last = path.split(".")
    node = d
    for k in head:
        node = node[k]
    if value is KeyError:
        del node[last]
    else:
        node[last] = value
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(d))
    with pytest.raises(DesignError, match=match) as exc:
        load_design(f)
    assert exc.value.path == str(f) and str(f) in str(exc.value)
    assert exc.value.field and exc.value.field.startswith(path.split(".f1")[0])
