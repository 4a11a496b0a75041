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
        assert ax.extra["kv_per_s"] == pytest.approx(PM["derived"][a.upper()]["Kv_eff_per_s"],
                                                     rel=1e-9)
        np.testing.assert_allclose(ax.ddob.q_den, PM["Q" + a]["den"], atol=1e-12)
        assert ax.ddob.b0 == PM["V" + a]["num"][3]
    assert d.ccc_gain == 1.3
    assert d.axes["x"].kp_rpm_per_mm == pytest.approx(0.035 * 1000 * 6 * 0.8673, rel=1e-4)


def test_velocity_model_design_and_kv_matching():
    prof = builtin_profile()
    d = design(prof)
    assert d.extra["zpetc_source"] == "velocity-model"
    assert d.extra["kv_mismatch_percent"] == pytest.approx(1.86, abs=0.02)
    m = design(prof, kv_per_s=30.5)
    for a in "xy":
        assert m.axes[a].extra["kv_per_s"] == pytest.approx(30.5, rel=1e-12)
        v = prof.axes[a].velocity_model
        assert m.axes[a].vff_gain * v.dc_gain * prof.lead_mm / 60 == pytest.approx(1.0)
    assert m.extra["kv_mismatch_percent"] < 1e-9
    # without the paper's keys the default Kv is matched
    raw = prof.to_json()
    for a in "xy":
        raw["axes"][a].pop("kp_paper_vu_per_um")
    plain = design(MachineProfile.from_json(raw))
    assert plain.axes["x"].extra["kv_per_s"] == pytest.approx(DEFAULT_KV_PER_S)
    assert plain.axes["y"].extra["kv_per_s"] == pytest.approx(DEFAULT_KV_PER_S)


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
