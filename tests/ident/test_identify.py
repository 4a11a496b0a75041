"""identify() end to end on logs of the simulated paper machine (generated in the tests by
dbbkit.sim; truth = the plant: printed Vx/Vy, NOTES.md 3.1 (14) Coulomb + viscous friction,
J_eff = 8.6e-3), plus bad input and the CLI."""
import json
from pathlib import Path

import numpy as np
import pytest

from dbbkit.errors import IdentificationError
from dbbkit.ident.arx import freqresp
from dbbkit.ident.identify import identify
from dbbkit.report.text import format_identification
from dbbkit.ident.profile import MachineProfile, paper_models
from dbbkit.log.model import Metadata, ServoLog
from dbbkit.sim import machine
from dbbkit.sim import simulate as sim

TS = 1e-3
F_TEST = np.linspace(0.5, 100.0, 300)
NOISE = {"noise_vel_rpm": 0.5, "noise_cur": 0.005}  # encoder 1 um counts by default
SAMPLE_LOGS = Path(__file__).resolve().parents[2] / "sample_logs"


def _logs(axes="xy", noise=NOISE):
    out = []
    for i, a in enumerate(axes):
        out.append(sim.simulate("paper-vmc", test="sweep", axis=a, plant_options=noise, seed=i))
        out.append(sim.simulate("paper-vmc", test="prbs", axis=a, plant_options=noise,
                                seed=10 + i))
    return out


@pytest.fixture(scope="module")
def identified():
    res = identify(_logs())
    return res.profile, res


def _errors(num, den, ref_num, ref_den):
    h, h0 = freqresp(num, den, F_TEST, TS), freqresp(ref_num, ref_den, F_TEST, TS)
    return (float(np.max(np.abs(np.abs(h / h0) - 1))),
            float(np.max(np.abs(np.angle(h / h0, deg=True)))))


@pytest.mark.parametrize("axis", ["x", "y"])
def test_velocity_model_reproduces_plant_within_1pct_1deg(identified, axis):
    """The stored model is friction-corrected, so its truth is the plant's command path V."""
    profile, _ = identified
    vm = profile.axes[axis].velocity_model
    v = paper_models()[f"V{axis}"]
    mag, ph = _errors(vm.num, vm.den, v["num"], v["den"])
    assert mag < 0.01 and ph < 1.0, (mag, ph)
    assert vm.delay == 3 and vm.friction_corrected is True


@pytest.mark.parametrize("axis", ["x", "y"])
def test_apparent_model_is_v_over_one_plus_b_gd(identified, axis):
    """Before correction, a one-directional PRBS sees the viscous feedback: V/(1 + b G_d)."""
    _, report = identified
    ap = report.axes[axis].arx_apparent.model
    num, den = machine.paper_vmc().linearised_velocity_model(axis)
    mag, ph = _errors(ap.num_, ap.den_, num, den)
    assert mag < 0.01 and ph < 1.0, (mag, ph)
    v = paper_models()[f"V{axis}"]
    dc_ratio = (np.sum(ap.num_) / np.sum(ap.den_)) / (np.sum(v["num"]) / np.sum(v["den"]))
    assert dc_ratio < 0.995  # the viscous loop measurably lowers the apparent DC gain


@pytest.mark.parametrize("axis", ["x", "y"])
def test_friction_within_2pct_for_speeds_above_5rpm(identified, axis):
    profile, report = identified
    truth = machine.PAPER_PLANT_FRICTION[axis]
    moving = [p.v_mean_rpm for p in report.axes[axis].friction.plateaus if not p.standstill]
    vmax = min(max(moving), -min(moving))
    grid = np.concatenate([np.linspace(5.0, vmax, 300), -np.linspace(5.0, vmax, 300)])
    err = np.max(np.abs(profile.axes[axis].friction.torque(grid) / truth.torque(grid) - 1))
    assert err < 0.02, err


@pytest.mark.parametrize("axis", ["x", "y"])
def test_drive_model_reproduces_plant(identified, axis):
    profile, _ = identified
    d = profile.axes[axis].drive
    assert d.inertia_A_s2_per_rad == pytest.approx(8.6e-3, rel=0.02)
    g, p = {"x": (0.157, 0.61), "y": (0.139, 0.57)}[axis]
    # the loop is fitted to V (NOTES.md 1.7 says fits of this kind give g, p near these)
    assert d.loop_gain == pytest.approx(g, rel=0.05)
    assert d.lag_pole == pytest.approx(p, abs=0.1)


def test_profile_round_trips_and_design_accepts_it(identified, tmp_path):
    profile, report = identified
    path = profile.save(tmp_path / "p.json")
    data = json.loads(path.read_text())
    assert data["dbbkit_profile"] == 1 and set(data["axes"]) == {"x", "y"}
    assert data["lead_mm"] == 10.0 and data["sample_period_s"] == TS
    again = MachineProfile.from_json(data)
    assert again.axes["x"].velocity_model.num == profile.axes["x"].velocity_model.num
    from dbbkit.control.design import design
    result = design(again)
    assert set(result.axes) == {"x", "y"}


def test_report_holds_what_the_report_plots(identified):
    _, report = identified
    ax = report.axes["x"]
    a = ax.arx
    assert a.t_s.shape == a.measured_rpm.shape == a.simulated_rpm.shape
    assert a.f_hz.shape == a.model_mag_db.shape == a.h1_mag_db.shape == a.coherence.shape
    assert a.residuals.acf.size == 26 and a.residuals.ccf.size == 51
    assert len(a.selection.candidates) == 600
    f = ax.friction
    assert f.v_curve_rpm.shape == f.curves["piecewise"].shape
    assert {r["model"] for r in f.fit.comparison} >= {"piecewise", "coulomb+viscous"}
    text = format_identification(report)
    for needle in ("axis x", "ARX na=", "fit", "residuals", "Coulomb + viscous", "drive"):
        assert needle in text


def test_classification_by_signals_without_metadata():
    logs = [lg.replace(metadata=lg.metadata.replace(test="other")) for lg in _logs("x")]
    report = identify(logs)
    assert [u.role for u in report.logs] == ["sweep", "arx"]


def test_velocity_from_differenced_feedback_and_lead_estimate():
    logs = _logs("x", noise={})
    # lead estimated from a_vel and a_fb when no metadata says it
    no_lead = [lg.replace(metadata=Metadata.from_mapping(
        {k: v for k, v in lg.metadata.to_mapping().items() if k != "lead_mm"})) for lg in logs]
    rep = identify(no_lead)
    prof = rep.profile
    assert prof.lead_mm == pytest.approx(10.0, rel=1e-4)
    assert "estimated" in rep.lead_source
    # without a_vel the velocity comes from differencing a_fb with the lead
    no_vel = [lg.replace(columns={k: v for k, v in lg.columns.items() if k != "x_vel"})
              for lg in logs]
    prof2 = identify(no_vel).profile
    v = paper_models()["Vx"]
    vm = prof2.axes["x"].velocity_model
    mag, ph = _errors(vm.num, vm.den, v["num"], v["den"])
    assert mag < 0.01 and ph < 1.0, (mag, ph)


def _const_log(test="prbs", n=5000):
    t = np.arange(n) * TS
    cols = {"t": t, "x_cmd": np.zeros(n), "x_fb": np.zeros(n), "x_vcmd": np.full(n, 100.0),
            "x_vel": np.full(n, 100.0), "x_cur": np.full(n, 0.9)}
    return ServoLog(cols, Metadata.from_mapping({"test": test, "sample_period_s": TS,
                                                 "lead_mm": 10}))


def test_constant_command_is_rejected():
    with pytest.raises(IdentificationError, match="PRBS or chirp"):
        identify([_const_log()])


def test_sweep_without_arx_log_is_rejected():
    with pytest.raises(IdentificationError, match="no PRBS or chirp log"):
        identify([_logs("x")[0]])


def test_too_short_prbs_is_rejected():
    log = _logs("x", noise={})[1]
    short = log.slice(3000, 3100)
    with pytest.raises(IdentificationError, match="too few samples|not exciting"):
        identify([short], orders=(8, 4, 3))


def test_mismatched_sample_periods_are_rejected():
    a = _const_log()
    b = a.replace(metadata=a.metadata.replace(sample_period_s=2e-3))
    with pytest.raises(IdentificationError, match="sample periods"):
        identify([a, b])


def test_cli_identify(tmp_path, capsys):
    from dbbkit.cli import main
    from dbbkit.log.registry import write_log
    paths = []
    for k, lg in enumerate(_logs("x")):
        p = tmp_path / f"log{k}.pmc"
        write_log(lg, p)
        paths.append(str(p))
    out = tmp_path / "profile.json"
    assert main(["identify", *paths, "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "axis x" in text and out.exists()
    assert json.loads(out.read_text())["axes"]["x"]["velocity_model"]["delay"] == 3
    # exit 2 with one line on bad input: a sweep alone
    assert main(["identify", paths[0], "-o", str(tmp_path / "p2.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "PRBS" in err[0]


def _sample_ident_paths():
    return sorted(p for p in SAMPLE_LOGS.glob("*")
                  if p.is_file() and p.name.split("_")[0] in ("prbs", "chirp", "sweep"))


def test_sample_identification_logs():
    """sample_logs/ (the simulator's PMC6000 traces of the paper machine): the identified
    profile reproduces the machine's velocity models (1 %, 1 deg to 100 Hz), its friction
    (2 % for |v| >= 5 rpm) and its inertia (2 %)."""
    from dbbkit.log.registry import read_log
    paths = _sample_ident_paths()
    assert len(paths) >= 4, "sample_logs/ must hold the sweep and PRBS logs of X and Y"
    logs = [read_log(p) for p in paths]
    assert {lg.metadata.test for lg in logs} <= {"sweep", "prbs", "chirp"}
    report = identify(logs)
    profile = report.profile
    pm = paper_models()
    for a, ap in profile.axes.items():
        v = pm[f"V{a}"]
        mag, ph = _errors(ap.velocity_model.num, ap.velocity_model.den, v["num"], v["den"])
        assert mag < 0.01 and ph < 1.0, (a, mag, ph)
        if ap.friction is not None:
            truth = machine.PAPER_PLANT_FRICTION[a]
            moving = [p.v_mean_rpm for p in report.axes[a].friction.plateaus
                      if not p.standstill]
            vmax = min(max(moving), -min(moving))
            grid = np.concatenate([np.linspace(5.0, vmax, 200), -np.linspace(5.0, vmax, 200)])
            err = np.max(np.abs(ap.friction.torque(grid) / truth.torque(grid) - 1))
            assert err < 0.02, (a, err)
        if ap.drive is not None:
            assert ap.drive.inertia_A_s2_per_rad == pytest.approx(8.6e-3, rel=0.02)


# ---- the friction-feedback correction is validated against the recording -----------------
def _stribeck_a(v):
    av = np.abs(v)
    return np.sign(v) * (0.74 + 0.3 * np.exp(-(av / 20.0) ** 2)) + 0.0019 * v


@pytest.fixture(scope="module")
def friction_rejecting():
    """A drive whose velocity loop rejects friction: the plant's velocity is friction-free
    (``vel = V vcmd``) while the current carries a Stribeck friction (the drive supplies it),
    the case where the P-type correction is wrong."""
    plant = machine.paper_vmc().without_friction()
    out = []
    for i, a in enumerate("xy"):
        sw = sim.simulate(plant, test="sweep", axis=a, plant_options=NOISE, seed=i)
        cols = dict(sw.columns)
        cols[f"{a}_cur"] = cols[f"{a}_cur"] + _stribeck_a(cols[f"{a}_vel"])
        out.append(sw.replace(columns=cols))
        out.append(sim.simulate(plant, test="prbs", axis=a, plant_options=NOISE, seed=10 + i))
    res = identify(out)
    return res.profile, res


@pytest.mark.parametrize("axis", ["x", "y"])
def test_friction_rejecting_loop_keeps_the_uncorrected_model(friction_rejecting, axis):
    profile, report = friction_rejecting
    vm = profile.axes[axis].velocity_model
    check = vm.friction_correction
    assert vm.friction_corrected is False and check.applied is False
    assert check.nrmse_uncorrected < check.nrmse_corrected
    assert any("NOT corrected" in n for n in report.axes[axis].notes)
    v = paper_models()[f"V{axis}"]
    mag, ph = _errors(vm.num, vm.den, v["num"], v["den"])
    assert mag < 0.01 and ph < 1.0, (mag, ph)  # the uncorrected model is the true V here


@pytest.mark.parametrize("axis", ["x", "y"])
def test_p_type_loop_keeps_the_corrected_model(identified, axis):
    profile, report = identified
    check = profile.axes[axis].velocity_model.friction_correction
    assert check.applied is True
    assert check.nrmse_corrected < 0.5 * check.nrmse_uncorrected
    assert "simulates" in check.reason


def test_simulate_velocity_with_friction_matches_the_kernel():
    """The validation's plant simulation is the simulator's plant: the same velocity on an
    open-loop sweep of the paper machine (exactly while sliding; the kernel adds exact
    Karnopp stiction, which differs only around the reversals)."""
    from dbbkit.ident.identify import simulate_velocity_rpm
    from dbbkit.ident.profile import builtin_profile
    lg = sim.simulate("paper-vmc", test="sweep", axis="x")
    prof = builtin_profile("paper-vmc")
    fr = machine.PAPER_PLANT_FRICTION["x"]
    v = lg["x_vel"]
    out = simulate_velocity_rpm(prof.axes["x"].velocity_model.num,
                                prof.axes["x"].velocity_model.den, lg["x_vcmd"],
                                friction=fr.torque, drive=prof.axes["x"].drive)
    moving = np.abs(v) > 5
    assert np.median(np.abs(out - v)[moving]) < 1e-6
    assert np.sqrt(np.mean((out - v) ** 2)) / np.std(v) < 0.002


# ---- parameter uncertainty ---------------------------------------------------------------
def test_profile_stores_parameter_covariances(identified):
    profile, report = identified
    for a, ap in profile.axes.items():
        vm = ap.velocity_model
        n = len(vm.coef_cov_order)
        cov = np.array(vm.coef_cov)
        assert cov.shape == (n, n) and n == vm.na + vm.nb
        assert np.allclose(cov, cov.T) and np.all(np.linalg.eigvalsh(cov) > -1e-18)
        cv = ap.friction_coulomb_viscous
        for side in (cv.positive, cv.negative):
            c = np.array(side.cov)
            assert c.shape == (2, 2) and c[0, 0] > 0 and c[1, 1] > 0
        k = sum(len(s.coef) for s in ap.friction.segments)
        assert np.array(ap.friction.coef_cov).shape == (k, k)
        band = report.axes[a].arx.band
        assert band.n_draws > 100 and band.f_hz.shape == report.axes[a].arx.f_hz.shape
        assert np.all(band.mag_db_lo <= report.axes[a].arx.model_mag_db + 1e-9)
        assert np.all(band.mag_db_hi >= report.axes[a].arx.model_mag_db - 1e-9)
    again = MachineProfile.from_json(json.loads(json.dumps(profile.to_json())))
    assert again.axes["x"].velocity_model.coef_cov == \
        profile.axes["x"].velocity_model.coef_cov
    assert again == profile
    assert json.dumps(again.to_json()) == json.dumps(profile.to_json())
    assert "95 % band" in format_identification(report)


def test_frequency_band_covers_refits_on_fresh_noise():
    """The band is a confidence band: across independent noise realisations of one ARX
    system (white equation error, where the LS covariance is exact), the estimated
    response at 20 Hz falls inside the first fit's band about 95 % of the time, and the
    band's spread matches the spread of the refits."""
    from dbbkit.ident.arx import ArxModel, frequency_band
    import scipy.signal
    num, den = [0.0, 0.2, 0.1], [1.0, -0.7]
    rng = np.random.default_rng(5)
    u = rng.standard_normal(3000)
    fits = []
    for k in range(60):
        y = scipy.signal.lfilter(num, den, u) + scipy.signal.lfilter(
            [1.0], den, 0.05 * rng.standard_normal(u.size))
        fits.append(ArxModel(na=1, nb=2, nk=1).fit(u, y, sample_time_s=1e-3))
    f = np.array([20.0])
    mags = np.array([20 * np.log10(np.abs(m.freqresp(f)[0])) for m in fits])
    m0 = fits[0]
    b = frequency_band(m0.num_, m0.den_, 1, m0.coef_cov_, f, 1e-3, n_draws=2000)
    width = float(b.mag_db_hi[0] - b.mag_db_lo[0])
    spread = float(np.percentile(mags, 97.5) - np.percentile(mags, 2.5))
    assert 0.6 < width / spread < 1.6, (width, spread)
