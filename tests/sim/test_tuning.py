"""Fast objective replays, prediction intervals and the tuner, on the sample logs.

Truth is the built-in ``paper-vmc`` (the simulator that wrote ``sample_logs/``): a design
tuned on the profile identified from the sample identification logs and the recorded
P+VFF circles is simulated on the true machine and on a perturbed one."""
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from dbbkit.control.design import design
from dbbkit.control.margins import design_margins
from dbbkit.dbb.analyze import analyze
from dbbkit.ident.identify import identify
from dbbkit.log.registry import read_log
from dbbkit.sim import tuning as tu
from dbbkit.sim.machine import paper_vmc
from dbbkit.sim.replay import metrics_of
from dbbkit.sim.simulate import FULL, run_closed_loop

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"
FEEDS = (3000, 5000)   # a reduced budget: two feeds, a small population, a fixed seed


@pytest.fixture(scope="module")
def profile():
    paths = sorted(SAMPLES.glob("prbs_*.pmc")) + sorted(SAMPLES.glob("sweep_*.pmc"))
    assert len(paths) == 4, "sample_logs/ must hold the PRBS and sweep logs"
    return identify([read_log(p) for p in paths]).profile


@pytest.fixture(scope="module")
def logs():
    return [read_log(SAMPLES / f"circle_R50_F{f}_CCW_P-VFF.pmc") for f in FEEDS]


@pytest.fixture(scope="module")
def tuned(profile, logs):
    lines = []
    res = tu.tune(logs, profile, maxiter=4, popsize=4, seed=0, n_draws=8,
                  progress=lines.append, progress_every_s=0.0)
    return res, lines


def _on(plant, case):
    return dataclasses.replace(plant, axes={a: dataclasses.replace(
        p, encoder_resolution_mm=case.quantum_mm) for a, p in plant.axes.items()})


def test_objective_metrics_equal_the_full_analysis(profile, logs):
    case = tu.make_case(logs[0], profile)
    des = design(profile, ddob_cutoff_hz=80)
    fast = tu.objective_metrics(case, des)
    sim = run_closed_loop(case.plant, des, FULL, case.reference,
                          metadata={**case.metadata, "controller": FULL}, geometry=case.geometry)
    full = metrics_of(analyze(sim))
    for k in ("contour_max_um", "contour_rms_um", "tracking_x_max_um", "tracking_y_rms_um"):
        assert fast[k] == pytest.approx(full[k], abs=1e-9)
    assert fast["vcmd_x_max_rpm"] == pytest.approx(np.max(np.abs(sim["x_vcmd"])))
    assert case.recorded_max["vcmd_x"] > 0 and case.noise_fb_mm["x"] == pytest.approx(
        0.001 / 12 ** 0.5)


def test_tuned_design_beats_the_paper_design_on_the_true_machine(tuned, logs):
    res, lines = tuned
    assert lines and "evaluated" in lines[-1] and "best" in lines[-1]
    for case in res.cases:
        true = _on(paper_vmc(), case)
        t = tu.objective_metrics(case, res.design, plant=true)["contour_max_um"]
        p = tu.objective_metrics(case, res.paper, plant=true)["contour_max_um"]
        assert t <= 0.8 * p, (case.name, t, p)


def test_predicted_intervals_cover_the_true_machine(tuned):
    res, _ = tuned
    for case, test in zip(res.cases, res.record["tests"]):
        true = _on(paper_vmc(), case)
        for kind, des in (("predicted", res.design), ("paper", res.paper)):
            m = tu.objective_metrics(case, des, plant=true)
            for key in ("contour_max_um", "tracking_x_max_um", "tracking_y_max_um"):
                lo, hi = test[kind]["metrics_ci95"][key]
                assert lo <= m[key] <= hi, (case.name, kind, key, lo, m[key], hi)


def test_tuned_design_is_stable_with_margins_on_a_perturbed_machine(tuned, profile):
    """One extra sample of delay and a 10 % gain error (either sign) on the true machine:
    still stable, with margins, and the circle still tracks."""
    res, _ = tuned
    rec = res.record
    assert all(rec["constraints"]["satisfied"].values())
    for loop in ("axis_x", "axis_y", "ddob_x", "ddob_y", "ccc"):
        for key, lim in (("gain_margin_db", 6.0), ("phase_margin_deg", 40.0)):
            v = rec["margins"][loop][key]
            assert v is None or v >= lim          # None: no crossover (unlimited margin)
    for g in (1.1, 0.9):
        axes = {}
        for a, ap in profile.axes.items():
            vm = ap.velocity_model
            axes[a] = dataclasses.replace(ap, velocity_model=dataclasses.replace(
                vm, num=(0.0,) + tuple(g * c for c in vm.num), delay=vm.delay + 1, coef_cov=None))
        ms = design_margins(dataclasses.replace(profile, axes=axes), res.design,
                            model_band=False)
        for name, m in ms.items():
            assert m.stable and m.gain_margin_db > 3.0 and m.phase_margin_deg > 30.0, (g, name)
        pv = paper_vmc()
        pert = dataclasses.replace(pv, axes={a: dataclasses.replace(
            p, velocity_num=(0.0,) + tuple(g * c for c in p.velocity_num))
            for a, p in pv.axes.items()})
        for case in res.cases:
            m = tu.objective_metrics(case, res.design, plant=_on(pert, case))
            assert m["contour_max_um"] < 10.0 and m["vcmd_x_max_rpm"] < 1000.0


def test_tuning_record_has_the_documented_keys(tuned):
    rec = tuned[0].record
    for key in ("objective", "bounds", "constraints", "margins", "parameters", "tests",
                "paper_parameters", "optimizer"):
        assert key in rec
    t = rec["tests"][0]
    assert set(t["predicted"]["metrics_ci95"]) >= {"contour_max_um", "tracking_x_max_um"}
    assert t["paper"]["metrics"]["contour_max_um"] > t["predicted"]["metrics"]["contour_max_um"]
    assert rec["optimizer"]["evaluations"] > 20
    assert tuned[0].design.tuning is rec


def test_design_file_round_trips_and_drives_simulate_and_replay(tuned, tmp_path, capsys):
    """DESIGN.json of a tuned design: the dbbkit design layout plus the tuning record; it
    applies to the machine --machine names (here the true paper-vmc) and to a replay."""
    import json
    from dbbkit.cli import main
    from dbbkit.control.design import design_from_json, design_to_json, load_design
    res, _ = tuned
    data = design_to_json(res.design)
    assert data["dbbkit_design"] == 1 and "tuning" in data and "tuning" not in data["extra"]
    path = tmp_path / "tuned.json"
    path.write_text(json.dumps(data, allow_nan=False))
    again = load_design(path)
    assert again.axes["x"].ddob.order == res.design.axes["x"].ddob.order
    assert again.axes["x"].ddob.cutoff_hz == pytest.approx(res.design.axes["x"].ddob.cutoff_hz)
    assert again.tuning["parameters"] == data["tuning"]["parameters"]
    assert design_to_json(design_from_json(data)) == data
    out = tmp_path / "sim.mcap"
    assert main(["simulate", "--machine", "paper-vmc", "--design", str(path), "--feed", "3000",
                 "-o", str(out)]) == 0
    sim = read_log(out)
    case = res.cases[0]
    true = tu.objective_metrics(case, res.design, plant=_on(paper_vmc(), case))
    got = metrics_of(analyze(sim))["contour_max_um"]
    assert got == pytest.approx(true["contour_max_um"], abs=1.01)   # another trajectory start
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    capsys.readouterr()
    assert main(["simulate", "--design", str(bad), "-o", str(tmp_path / "x.mcap")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.json" in err[0]


def test_cli_tune_writes_a_design_and_prints_progress(profile, tmp_path, capsys):
    from dbbkit.cli import main
    import json
    prof = tmp_path / "p.json"
    profile.save(prof)
    out = tmp_path / "d.json"
    log = str(SAMPLES / "circle_R50_F5000_CCW_P-VFF.pmc")
    assert main(["tune", log, "--profile", str(prof), "-o", str(out), "--maxiter", "1",
                 "--popsize", "2", "--draws", "2", "--cutoff-bounds", "20,120"]) == 0
    text = capsys.readouterr().out
    assert "evaluated" in text and "best" in text and "wrote" in text
    data = json.loads(out.read_text())
    rec = data["tuning"]
    assert rec["bounds"]["ddob_cutoff_hz"] == [20.0, 120.0]
    assert 20.0 <= rec["parameters"]["ddob_cutoff_hz"] <= 120.0
    for loop in ("axis_x", "axis_y"):
        assert {"gain_margin_db", "phase_margin_deg"} <= set(rec["margins"][loop])
    assert main(["tune", log, "--profile", str(prof), "-o", str(out)]) == 2   # no --force
    assert "exists" in capsys.readouterr().err


def test_batched_objective_equals_the_per_run_objective(profile, logs):
    """The tuner's batched kernel call (dbbkit.sim.objective) and the per-run objective of
    the intervals give the same numbers for the same designs."""
    from dbbkit.sim.objective import prepare_replay
    cases = [tu.make_case(lg, profile) for lg in logs]
    preps = [prepare_replay(lg, profile) for lg in logs]
    designs = [design(profile, ddob_cutoff_hz=fc) for fc in (30.0, 90.0)]
    fast = tu.objective_batch(cases, designs, FULL, preps)
    slow = tu.objective_batch(cases, designs, FULL)
    for a, b in zip(fast, slow):
        for ma, mb in zip(a, b):
            assert set(ma) == set(mb)
            for k in ma:
                assert ma[k] == pytest.approx(mb[k], abs=1e-9), k


def test_batched_intervals_equal_the_draws_replayed_one_by_one(profile, logs):
    """predict_intervals replays the nominal plant and every draw (its own plant, quantiser
    phase and noise seed) in one batched kernel call: the numbers are exactly those of
    objective_metrics run draw by draw."""
    from dbbkit.sim.prediction import draw_plants, objective_metrics, predict_intervals
    case = tu.make_case(logs[0], profile)
    des = design(profile)
    draws = draw_plants(profile, case.plant, 5, seed=3)
    nominal, ci = predict_intervals(case, des, profile, plants=draws, seed=3)
    assert nominal == objective_metrics(case, des)
    rng = np.random.default_rng([3, 11])
    q = case.quantum_mm
    assert q > 0
    vals = {m: [] for m in nominal}
    for k, pl in enumerate(draws):
        off = {a: float(rng.uniform(-0.5, 0.5)) * q for a in case.axes}
        for m, v in objective_metrics(case, des, plant=pl, offset_mm=off,
                                      seed=3 + 1 + k).items():
            vals[m].append(v)
    for m, v in vals.items():
        lo, hi = np.percentile(np.asarray(v), [2.5, 97.5])
        assert ci[m] == [float(max(min(lo, nominal[m]), 0.0)), float(max(hi, nominal[m]))]
