"""Fast objective replays, prediction intervals and ``dbbkit tune``.

A :class:`ReplayCase` holds what every replay of one recorded test shares: the prepared
reference (:func:`dbbkit.sim.replay.prepare_reference`), the identified plant with the
recording's feedback quantum, the CCC geometry, the evaluation window and commanded circle
of the analysis (found once by :func:`dbbkit.dbb.analyze.analyze`), and the recording's
actuator maxima and feedback noise. :func:`objective_metrics` then replays one design in
the closed-loop kernel and computes only the metrics the tuner needs (contour max/RMS,
tracking max/RMS per axis, velocity-command and current maxima per axis) on exactly the
samples and path the full analysis uses (a test checks they agree to 1e-9 um).

Prediction intervals (:func:`predict_intervals`): the design is replayed on ``n_draws``
plants whose velocity-model parameters are drawn from the ARX covariance and whose
Coulomb + viscous friction is drawn from its fit covariance (both stored in the profile
by ``dbbkit identify``), each with a random phase of the feedback quantiser (the true
position of the machine relative to the encoder grid is unknown: the reference and start
are shifted by a uniform fraction of a count per axis) and its own measurement-noise seed.
``ci95 = [2.5 %, 97.5 %]`` percentiles of each metric over the draws, widened to include
the nominal prediction, then widened on each side by the model-error allowance
``model_error_um`` (the held-out prediction error of the recorded configuration, when the
caller has one; see docs/tuning.md).

:func:`tune` is ``dbbkit tune``: differential evolution over
:class:`dbbkit.control.tune.TuningSpace` with the constraints of
:class:`~dbbkit.control.tune.TuningConstraints`, scored by the worst predicted max contour
error over all given tests, then the full analysis and the intervals for the final design.
"""
from __future__ import annotations

import math
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from dbbkit.control.design import ControllerDesign
from dbbkit.errors import DbbkitError, SimulationError
from dbbkit.ident.profile import MachineProfile
from dbbkit.log.model import AXES, ServoLog
from dbbkit.sim.machine import CoulombViscousFriction, PlantModel
from dbbkit.sim.simulate import FULL, parse_controller, run_closed_loop

__all__ = ["ReplayCase", "make_case", "objective_metrics", "draw_plants", "predict_intervals",
           "tune", "TuneResult", "OBJECTIVE_METRICS", "noise_levels"]

MM_TO_UM = 1000.0


def objective_metric_names(axes: Sequence[str]) -> list[str]:
    out = []
    for a in axes:
        out += [f"tracking_{a}_max_um", f"tracking_{a}_rms_um"]
    out += ["contour_max_um", "contour_rms_um"]
    for a in axes:
        out += [f"vcmd_{a}_max_rpm", f"cur_{a}_max"]
    return out


OBJECTIVE_METRICS = tuple(objective_metric_names(("x", "y")))


@dataclass(frozen=True, eq=False)
class ReplayCase:
    """Everything the replays of one recorded test share (module docstring)."""

    name: str
    log: ServoLog
    axes: tuple[str, ...]
    reference: dict[str, np.ndarray]
    plant: PlantModel
    metadata: dict[str, Any]
    geometry: Any
    window: np.ndarray
    path: Any
    recorded_max: dict[str, float]
    noise_fb_mm: dict[str, float]
    noise_vel_rpm: dict[str, float]
    feed_mm_min: float | None
    direction: str | None
    quantum_mm: float

    @property
    def label(self) -> str:
        f = "" if self.feed_mm_min is None else f"F{self.feed_mm_min:g}"
        d = (self.direction or "").upper()
        return " ".join(x for x in (self.name, f, d) if x)


def noise_levels(log: ServoLog, axes: Sequence[str], quantum_mm: float
                 ) -> tuple[dict[str, float], dict[str, float]]:
    """Feedback [mm] and velocity [rpm] measurement noise of a recording per axis.

    The spread at standstill (samples where the command holds still for the first
    dwell, at least 20 of them), floored by the quantisation noise ``q / sqrt(12)`` of the
    signal's quantum (the encoder count; the recorder's velocity step).
    """
    from dbbkit.sim.replay import command_quantum_mm
    fb, vel = {}, {}
    for a in axes:
        cmd = np.asarray(log[f"{a}_cmd"], float)
        moving = np.flatnonzero(np.abs(cmd - cmd[0]) > 0)
        still = slice(0, int(moving[0]) if moving.size else cmd.size)
        f = np.asarray(log[f"{a}_fb"], float)
        sfb = float(np.std(f[still])) if still.stop >= 20 else 0.0
        fb[a] = max(sfb, quantum_mm / math.sqrt(12.0))
        v = log.get(f"{a}_vel")
        if v is None:
            vel[a] = 0.0
            continue
        v = np.asarray(v, float)
        qv = command_quantum_mm(v, min_quantum_mm=1e-9) or 0.0
        sv = float(np.std(v[still])) if still.stop >= 20 else 0.0
        vel[a] = max(sv, qv / math.sqrt(12.0))
    return fb, vel


def make_case(log: ServoLog, profile: MachineProfile, *, paper: ControllerDesign | None = None,
              controller: str = FULL, smooth_hz: float | None = None) -> ReplayCase:
    """Prepare one recorded test for fast replays (module docstring).

    Raises
    ------
    SimulationError
        As :func:`dbbkit.sim.replay.replay` (no commands, sample period or lead mismatch).
    """
    from dbbkit.dbb.analyze import analyze_details
    from dbbkit.geometry import CirclePath
    from dbbkit.sim import replay as rp
    from dbbkit.sim import trajectories as tr

    name = rp._log_name(log)
    cmd_axes = rp._check_inputs(log, profile, name)
    axes = tuple(a for a in cmd_axes if a in profile.axes)
    if len(axes) < 2:
        raise SimulationError("tuning needs a test in a plane (two axes of the profile)",
                              path=name, field="axes")
    reference, _ = rp.prepare_reference(log, axes, smooth_hz=smooth_hz)
    plant, quantum = rp._plant(profile, log, axes)
    md = {k: v for k, v in log.metadata.to_mapping().items()
          if k not in ("controller", "source", "seed", "sample_period_s")}
    md.update({"source": "dbbkit-tune", "replay_of": name})
    ts = profile.sample_period_s
    if md.get("test") == "circle" and md.get("radius_mm"):
        geom = tr.circle_geometry(reference[axes[0]], reference[axes[1]],
                                  (float(md.get("center_x_mm") or 0.0),
                                   float(md.get("center_y_mm") or 0.0)),
                                  float(md["radius_mm"]), str(md.get("direction") or "ccw"))
    else:
        geom = tr.sampled_geometry(reference[axes[0]], reference[axes[1]], ts)
    if paper is None:
        from dbbkit.control.design import design
        paper = design(profile)
    sim = run_closed_loop(plant, paper, controller, reference,
                          metadata={**md, "controller": controller}, geometry=geom)
    det = analyze_details(sim)
    if not det.runs:
        raise SimulationError("the replayed test has no evaluation window", path=name)
    window = np.zeros(sim.n_samples, dtype=bool)
    for r in det.runs:
        window |= np.asarray(r.window, bool)
    path = det.path
    if not isinstance(path, CirclePath) and path is None:
        raise SimulationError("tuning needs a circle, line or path test", path=name)
    rec_max = {}
    for a in axes:
        for sig in ("vcmd", "cur"):
            col = log.get(f"{a}_{sig}")
            if col is not None:
                rec_max[f"{sig}_{a}"] = float(np.max(np.abs(col)))
    fbn, veln = noise_levels(log, axes, quantum or 0.0)
    return ReplayCase(name, log, axes, reference, plant, md, geom, window, path, rec_max,
                      fbn, veln, log.metadata.feed_mm_min, log.metadata.direction,
                      float(quantum or 0.0))


def objective_metrics(case: ReplayCase, des: ControllerDesign, *, controller: str = FULL,
                      plant: PlantModel | None = None, offset_mm: Mapping[str, float] | None
                      = None, seed: int = 0) -> dict[str, float]:
    """Replay ``des`` on the case's plant (or ``plant``) and compute the objective metrics
    (module docstring; errors in um, ``vcmd_<a>_max_rpm`` rpm, ``cur_<a>_max`` in the
    friction model's torque unit). ``offset_mm`` shifts the machine against the encoder
    grid (the errors are computed back in the commanded frame)."""
    pl = case.plant if plant is None else plant
    off = {a: 0.0 for a in case.axes} if offset_mm is None else dict(offset_mm)
    ref = {a: case.reference[a] + off.get(a, 0.0) for a in case.axes}
    sim = run_closed_loop(pl, des, controller, ref, metadata=None, seed=seed,
                          geometry=case.geometry)
    w = case.window
    out: dict[str, float] = {}
    fb = {}
    for a in case.axes:
        fb[a] = np.asarray(sim[f"{a}_fb"]) - off.get(a, 0.0)
        e = (case.reference[a] - fb[a])[w] * MM_TO_UM
        out[f"tracking_{a}_max_um"] = float(np.max(np.abs(e)))
        out[f"tracking_{a}_rms_um"] = float(np.sqrt(np.mean(e * e)))
    ce = case.path.contour_error_mm(fb[case.axes[0]], fb[case.axes[1]])[w] * MM_TO_UM
    out["contour_max_um"] = float(np.max(np.abs(ce)))
    out["contour_rms_um"] = float(np.sqrt(np.mean(ce * ce)))
    for a in case.axes:
        out[f"vcmd_{a}_max_rpm"] = float(np.max(np.abs(sim[f"{a}_vcmd"])))
        out[f"cur_{a}_max"] = float(np.max(np.abs(sim[f"{a}_cur"])))
    return out


# ---- draws of the identified plant -------------------------------------------------------
def draw_plants(profile: MachineProfile, plant: PlantModel, n_draws: int, *, seed: int = 0
                ) -> list[PlantModel]:
    """``n_draws`` plants with the profile's parameter uncertainty (module docstring):
    velocity models from ``velocity_model.coef_cov``, Coulomb + viscous friction from
    ``friction_coulomb_viscous.<side>.cov``; axes without a covariance keep their model."""
    from dbbkit.ident.arx import draw_parameters
    rng = np.random.default_rng([int(seed), 7])
    per_axis: dict[str, list] = {}
    for a, ap in plant.axes.items():
        vm = profile.axes[a].velocity_model if a in profile.axes else None
        cov = None if vm is None else vm.extra.get("coef_cov")
        if cov is not None:
            per_axis[a] = draw_parameters(vm.num, vm.den, int(vm.delay), cov, n_draws,
                                          seed=int(rng.integers(2 ** 31)))
        else:
            per_axis[a] = []
    out = []
    for k in range(n_draws):
        axes = {}
        for a, ap in plant.axes.items():
            changes: dict[str, Any] = {}
            if k < len(per_axis[a]):
                num, den = per_axis[a][k]
                changes["velocity_num"] = tuple(float(c) for c in num)
                changes["velocity_den"] = tuple(float(c) for c in den)
            cv = (profile.axes[a].extra.get("friction_coulomb_viscous")
                  if a in profile.axes else None)
            fr = ap.friction
            if cv is not None and all(isinstance(cv.get(s), Mapping) and "cov" in cv[s]
                                      for s in ("positive", "negative")):
                d = {}
                for side in ("positive", "negative"):
                    c = np.asarray(cv[side]["cov"], float)
                    if np.all(np.isfinite(c)):
                        dfc, db = rng.multivariate_normal([0.0, 0.0], 0.5 * (c + c.T),
                                                          method="eigh")
                    else:
                        dfc = db = 0.0
                    d[side] = (float(dfc), float(db))
                # the positive side's Coulomb level is +Fc, the negative side's -Fc
                fr = CoulombViscousFriction(fr.coulomb_pos + d["positive"][0],
                                            fr.viscous_pos + d["positive"][1],
                                            fr.coulomb_neg - d["negative"][0],
                                            fr.viscous_neg + d["negative"][1])
                changes["friction"] = fr
            axes[a] = replace(ap, **changes) if changes else ap
        out.append(replace(plant, axes=axes))
    return out


def predict_intervals(case: ReplayCase, des: ControllerDesign, profile: MachineProfile, *,
                      controller: str = FULL, n_draws: int = 16, seed: int = 0,
                      model_error_um: Mapping[str, float] | None = None,
                      plants: Sequence[PlantModel] | None = None
                      ) -> tuple[dict[str, float], dict[str, list[float]]]:
    """Nominal objective metrics and their ``ci95`` (module docstring).

    Returns
    -------
    nominal : dict metric -> value
    ci95 : dict metric -> [lo, hi]
    """
    nominal = objective_metrics(case, des, controller=controller)
    draws = list(plants) if plants is not None else draw_plants(profile, case.plant, n_draws,
                                                                seed=seed)
    rng = np.random.default_rng([int(seed), 11])
    q = case.quantum_mm
    vals: dict[str, list[float]] = {m: [] for m in nominal}
    for k, pl in enumerate(draws):
        off = {a: float(rng.uniform(-0.5, 0.5)) * q for a in case.axes} if q > 0 else None
        m = objective_metrics(case, des, controller=controller, plant=pl, offset_mm=off,
                              seed=seed + 1 + k)
        for key, v in m.items():
            vals[key].append(v)
    ci: dict[str, list[float]] = {}
    extra = dict(model_error_um or {})
    for key, v in vals.items():
        arr = np.asarray(v, float)
        if arr.size:
            lo, hi = np.percentile(arr, [2.5, 97.5])
        else:
            lo = hi = nominal[key]
        lo, hi = min(lo, nominal[key]), max(hi, nominal[key])
        pad = float(extra.get(key, 0.0))
        ci[key] = [float(max(lo - pad, 0.0)), float(hi + pad)]
    return nominal, ci


# ---- tune ---------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class TuneResult:
    """What :func:`tune` found: the tuned design and its ``tuning`` record."""

    design: ControllerDesign
    paper: ControllerDesign
    record: dict[str, Any]
    cases: tuple[ReplayCase, ...] = field(default=())


def _worst_contour(cases, des, controller) -> tuple[float, list[dict[str, float]]]:
    ms = [objective_metrics(c, des, controller=controller) for c in cases]
    return max(m["contour_max_um"] for m in ms), ms


def limit_bases(cases, paper_metrics, base: str = "recorded-or-paper"
                ) -> list[dict[str, float]]:
    """Per case the actuator maxima the limits refer to: the recorded maximum of each
    ``vcmd_<a>`` / ``cur_<a>``, or (``base='recorded-or-paper'``, the default) the larger
    of it and the paper design's predicted maximum, so that the paper design itself is
    always within the limits (on the sample logs it needs 1.4 x the recorded P+VFF current
    on Y at the reversals, where its friction compensation steps)."""
    out = []
    for c, pm in zip(cases, paper_metrics):
        d = {}
        for a in c.axes:
            for sig, key in (("vcmd", f"vcmd_{a}_max_rpm"), ("cur", f"cur_{a}_max")):
                rec = c.recorded_max.get(f"{sig}_{a}")
                if rec is None or not rec > 0:
                    continue
                d[f"{sig}_{a}"] = max(rec, pm[key]) if base == "recorded-or-paper" else rec
        out.append(d)
    return out


def _limit_violation(cases, metrics, factor: float, bases) -> tuple[float, dict[str, float]]:
    worst: dict[str, float] = {}
    viol = 0.0
    for c, m, b in zip(cases, metrics, bases):
        for a in c.axes:
            for sig, key in (("vcmd", f"vcmd_{a}_max_rpm"), ("cur", f"cur_{a}_max")):
                rec = b.get(f"{sig}_{a}")
                if rec is None or not rec > 0:
                    continue
                ratio = m[key] / rec
                worst[f"{sig}_{a}.ratio_to_limit_base"] = max(
                    worst.get(f"{sig}_{a}.ratio_to_limit_base", 0.0), ratio)
                viol += max(0.0, ratio - factor) / factor
    return viol, worst


def tune(logs: Sequence[ServoLog], profile: MachineProfile, *, space=None, constraints=None,
         maxiter: int = 12, popsize: int = 6, seed: int = 0, n_draws: int = 16,
         controller: str = FULL, progress: Callable[[str], None] | None = None,
         progress_every_s: float = 2.0, smooth_hz: float | None = None) -> TuneResult:
    """Tune the integrated controller on recorded tests (``dbbkit tune``; module docstring).

    Parameters
    ----------
    logs : sequence of ServoLog
        Recorded tests (circles, lines, paths) of the machine, any controller.
    profile : MachineProfile
        The identified machine (with covariances for the intervals and robust stability).
    space : TuningSpace, optional
    constraints : TuningConstraints, optional
    maxiter, popsize, seed
        Differential-evolution budget and seed (:func:`dbbkit.control.tune.optimise`).
    n_draws : int
        Plant draws for the prediction intervals of the final and the paper design.
    controller : str
        Configuration tuned (default the full ``P+ZPETC+DDOB+CCC+NC``; its blocks decide
        which parameters matter).
    progress : callable, optional
        Receives progress lines (candidates evaluated, best so far).

    Returns
    -------
    TuneResult

    Raises
    ------
    SimulationError, DesignError
        Bad logs or profile; no feasible candidate.
    """
    from dbbkit.control import tune as ct
    from dbbkit.control.design import design as make_design

    space = space or ct.TuningSpace()
    constraints = constraints or ct.TuningConstraints()
    name, blocks = parse_controller(controller)
    if not logs:
        raise SimulationError("tune needs at least one recorded test", field="logs")
    paper = make_design(profile, axes=space.axes)
    cases = [make_case(lg, profile, paper=paper, controller=name, smooth_hz=smooth_hz)
             for lg in logs]
    noise_fb = {a: max(c.noise_fb_mm.get(a, 0.0) for c in cases) for a in space.axes}
    noise_vel = {a: max(c.noise_vel_rpm.get(a, 0.0) for c in cases) for a in space.axes}
    band_cache: dict = {}
    paper_lin = ct.linear_constraints(profile, paper, constraints, noise_fb_mm=noise_fb,
                                      noise_vel_rpm=noise_vel, band_cache=band_cache)
    noise_ref = paper_lin["noise_vcmd_rms_rpm"]
    start = ct.paper_parameters(profile, paper, space.axes)
    paper_ms = [objective_metrics(c, paper, controller=name) for c in cases]
    bases = limit_bases(cases, paper_ms, constraints.limit_base)

    def score(params: dict[str, float]) -> tuple[float, bool]:
        des = ct.candidate_design(profile, params, axes=space.axes)
        lin = ct.linear_constraints(profile, des, constraints, noise_fb_mm=noise_fb,
                                    noise_vel_rpm=noise_vel, noise_reference_rpm=noise_ref,
                                    band_cache=band_cache)
        if lin["violation"] > 0:
            return ct.PENALTY + lin["violation"], False
        worst, ms = _worst_contour(cases, des, name)
        viol, _ = _limit_violation(cases, ms, constraints.limit_factor, bases)
        if viol > 0 or not math.isfinite(worst):
            return ct.PENALTY + viol + (0 if math.isfinite(worst) else 100.0), False
        return worst, True

    opt = ct.optimise(score, space, maxiter=maxiter, popsize=popsize, seed=seed, start=start,
                      progress=progress, progress_every_s=progress_every_s)
    tuned = ct.candidate_design(profile, opt.params, axes=space.axes, final=True)
    lin = ct.linear_constraints(profile, tuned, constraints, noise_fb_mm=noise_fb,
                                noise_vel_rpm=noise_vel, noise_reference_rpm=noise_ref,
                                band_cache=band_cache)
    tests = []
    all_t, all_p = [], []
    for k, c in enumerate(cases):
        plants = draw_plants(profile, c.plant, n_draws, seed=seed + k)
        nt, cit = predict_intervals(c, tuned, profile, controller=name, plants=plants,
                                    seed=seed + k)
        npp, cip = predict_intervals(c, paper, profile, controller=name, plants=plants,
                                     seed=seed + k)
        all_t.append(nt)
        all_p.append(npp)
        tests.append({"name": c.name, "path": c.log.source_path, "feed_mm_min": c.feed_mm_min,
                      "direction": c.direction,
                      "recorded_controller": c.log.metadata.controller,
                      "predicted": {"metrics": nt, "metrics_ci95": cit},
                      "paper": {"metrics": npp, "metrics_ci95": cip},
                      "improvement_percent": _improvement_pct(npp["contour_max_um"],
                                                              nt["contour_max_um"])})
    _, lim_values = _limit_violation(cases, all_t, constraints.limit_factor, bases)
    cvals = dict(lin["values"])
    climits = dict(lin["limits"])
    for k, v in lim_values.items():
        cvals[k] = v
        climits[k] = ["<=", constraints.limit_factor]
    record = {
        "objective": {"name": "worst max contour error over the tests",
                      "metric": "contour_max_um", "aggregate": "max over tests",
                      "controller": name,
                      "value_um": max(t["contour_max_um"] for t in all_t),
                      "paper_value_um": max(p["contour_max_um"] for p in all_p)},
        "optimizer": {"method": "scipy.optimize.differential_evolution", "strategy":
                      "best1bin", "maxiter": int(maxiter), "popsize": int(popsize),
                      "seed": int(seed), "evaluations": opt.evaluations,
                      "feasible_evaluations": opt.feasible_evaluations,
                      "seconds": round(opt.seconds, 3), "converged": opt.converged,
                      "message": opt.message},
        "bounds": space.to_json(),
        "parameters": dict(opt.params),
        "paper_parameters": start,
        "constraints": {"settings": constraints.to_json(),
                        "values": {k: _finite(v) for k, v in cvals.items()},
                        "limits": climits,
                        "satisfied": {k: _satisfied(cvals[k], climits[k]) for k in cvals}},
        "margins": {k: {kk: _finite(vv) for kk, vv in m.items()}
                    for k, m in lin["margins"].items()},
        "paper_margins": {k: {kk: _finite(vv) for kk, vv in m.items()}
                          for k, m in paper_lin["margins"].items()},
        "limit_bases": [{"name": c.name, "recorded_max": dict(c.recorded_max),
                         "paper_predicted_max": {k: pm[k] for k in pm
                                                 if k.startswith(("vcmd_", "cur_"))},
                         "base": b} for c, pm, b in zip(cases, paper_ms, bases)],
        "noise": {"feedback_noise_mm": noise_fb, "velocity_noise_rpm": noise_vel,
                  "standstill_vcmd_rms_rpm": lin["noise_vcmd_rms_rpm"],
                  "paper_standstill_vcmd_rms_rpm": noise_ref},
        "intervals": {"n_draws": int(n_draws), "method": "ARX and friction parameter draws "
                      "from the profile's covariances, random encoder-grid phase and noise "
                      "seed per draw; 2.5/97.5 percentiles, widened to the nominal"},
        "tests": tests,
        "profile": {"machine": profile.machine, "sample_period_s": profile.sample_period_s,
                    "lead_mm": profile.lead_mm},
    }
    extra = {**tuned.extra, "source": "dbbkit tune", "tuning": record}
    tuned = replace(tuned, extra=extra)
    return TuneResult(tuned, paper, record, tuple(cases))


def _finite(v: Any) -> Any:
    """JSON form of a margin: ``inf`` (no crossover, an unlimited margin) and NaN become
    ``None``; ``-inf`` (an unstable loop) becomes the very negative -1e9."""
    if isinstance(v, float) and not math.isfinite(v):
        return -1e9 if v == -math.inf else None
    return v


def _satisfied(value: float, limit: Sequence[Any]) -> bool:
    op, lim = limit
    if isinstance(value, float) and math.isinf(value):
        return value > 0 if op == ">=" else value < 0
    if op == ">=":
        return bool(value >= lim)
    if op == "<":
        return bool(value < lim)
    return bool(value <= lim)


def _improvement_pct(before: float, after: float) -> float | None:
    return None if not before else 100.0 * (before - after) / before


def format_tuning(record: Mapping[str, Any]) -> str:
    """Plain-text summary of a ``tuning`` record (what ``dbbkit tune`` prints)."""
    p, pp = record["parameters"], record["paper_parameters"]
    lines = ["parameter            paper      tuned"]
    for k in p:
        lines.append(f"  {k:<18}{pp.get(k, float('nan')):>9.4g}{p[k]:>11.4g}")
    lines.append("margins (tuned; paper):")
    for k, m in record["margins"].items():
        q = record["paper_margins"].get(k, {})
        lines.append(f"  {k:<8} GM {_num(m['gain_margin_db'])} dB ({_num(q.get('gain_margin_db'))})"
                     f"  PM {_num(m['phase_margin_deg'])} deg ({_num(q.get('phase_margin_deg'))})"
                     f"  robust peak {_num(m.get('robust_peak'), '{:.3f}')}")
    lines.append("per test: max contour error [um] paper -> tuned (95 % interval)")
    for t in record["tests"]:
        a, b = t["paper"], t["predicted"]
        lo, hi = b["metrics_ci95"]["contour_max_um"]
        lines.append(f"  {t['name']:<36} {a['metrics']['contour_max_um']:7.3f} -> "
                     f"{b['metrics']['contour_max_um']:7.3f} [{lo:.3f}, {hi:.3f}]"
                     f"  ({_num(t['improvement_percent'], '{:.0f}')} %)")
    o = record["optimizer"]
    lines.append(f"{o['evaluations']} candidates ({o['feasible_evaluations']} feasible) in "
                 f"{o['seconds']:.1f} s; worst max contour {record['objective']['paper_value_um']:.3f}"
                 f" -> {record['objective']['value_um']:.3f} um")
    return "\n".join(lines)


def _num(v: Any, spec: str = "{:.1f}") -> str:
    if v is None:
        return "-"
    if isinstance(v, str):
        return v
    return spec.format(v)


def stderr_progress(line: str) -> None:
    print(line, file=sys.stderr, flush=True)
