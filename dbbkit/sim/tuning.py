"""``dbbkit tune``: the integrated controller tuned on recorded tests.

:func:`tune` runs differential evolution over :class:`dbbkit.control.tune.TuningSpace`
with the constraints of :class:`~dbbkit.control.tune.TuningConstraints`, scored by the
worst predicted max contour error over all given tests (fast objective replays of
:mod:`dbbkit.sim.prediction` on cases prepared by :func:`dbbkit.sim.replay_case.replay_case`),
then computes the prediction intervals of the final and the paper design.
:func:`dbbkit.report.text.format_tuning` is the CLI's summary. docs/tuning.md explains the method.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from dbbkit.control.design import ControllerDesign
from dbbkit.errors import DbbkitError, SimulationError
from dbbkit.ident.profile import MachineProfile
from dbbkit.log.configuration import Configuration
from dbbkit.log.model import ServoLog
from dbbkit.sim.prediction import (OBJECTIVE_METRICS, ReplayCase, draw_plants,
                                   objective_metrics, predict_intervals)
from dbbkit.sim.replay_case import noise_levels, replay_case
from dbbkit.sim.simulate import FULL

#: :func:`dbbkit.sim.replay_case.replay_case` under its name in this module's first release
make_case = replay_case

__all__ = ["tune", "TuneResult", "make_case", "objective_metrics",
           "draw_plants", "predict_intervals", "ReplayCase", "OBJECTIVE_METRICS",
           "noise_levels"]


# ---- tune ---------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class TuneResult:
    """What :func:`tune` found: the tuned design and its ``tuning`` record.

    Attributes
    ----------
    design : ControllerDesign
        The tuned design (its ``tuning`` record attached).
    paper : ControllerDesign
        The paper design on the same profile (the starting point and the reference).
    record : dict
        The ``tuning`` record: space, constraints, search, predicted metrics and intervals
        of both designs (errors in µm).
    cases : tuple of ReplayCase
        The recorded tests tuned on.
    """

    design: ControllerDesign
    paper: ControllerDesign
    record: dict[str, Any]
    cases: tuple[ReplayCase, ...] = field(default=())


def _as_dict(m, axes: Sequence[str]) -> dict[str, float]:
    """An :class:`dbbkit.sim.objective.ObjectiveMetrics` under the names of
    :data:`dbbkit.sim.prediction.OBJECTIVE_METRICS`."""
    out: dict[str, float] = {}
    for a in axes:
        out[f"tracking_{a}_max_um"] = float(m.tracking_max_um[a])
        out[f"tracking_{a}_rms_um"] = float(m.tracking_rms_um[a])
    out["contour_max_um"] = float(m.contour_max_um)
    out["contour_rms_um"] = float(m.contour_rms_um)
    for a in axes:
        out[f"vcmd_{a}_max_rpm"] = float(m.vcmd_max_rpm[a])
        out[f"cur_{a}_max"] = float(m.cur_max_A[a])
    return out


def objective_batch(cases: Sequence[ReplayCase], designs: Sequence[ControllerDesign],
                    controller: str, preps: Sequence[Any] | None = None
                    ) -> list[list[dict[str, float]]]:
    """Objective metrics of every design on every case: ``out[design][case]``.

    With ``preps`` (:func:`dbbkit.sim.objective.prepare_replay` of each case's log) all
    designs of a case run in one call of the batched kernel
    (:func:`dbbkit.sim.objective.replay_objectives`, threads across the cores); without,
    one run per pair through :func:`dbbkit.sim.prediction.objective_metrics` (the same
    numbers, a test checks it).

    Parameters
    ----------
    cases : sequence of ReplayCase
        The recorded tests.
    designs : sequence of ControllerDesign
        The candidate designs.
    controller : str
        The controller configuration replayed.
    preps : sequence, optional
        :func:`dbbkit.sim.objective.prepare_replay` of each case's log.

    Returns
    -------
    list of list of dict
        ``out[design][case]``: metric -> value (units as
        :func:`dbbkit.sim.prediction.objective_metrics`).
    """
    if preps is None:
        return [[objective_metrics(c, d, controller=controller) for c in cases]
                for d in designs]
    from dbbkit.sim.objective import replay_objectives
    out: list[list[dict[str, float]]] = [[{} for _ in cases] for _ in designs]
    for j, (c, prep) in enumerate(zip(cases, preps)):
        for i, m in enumerate(replay_objectives(prep, list(designs), controller=controller)):
            out[i][j] = _as_dict(m, c.axes)
    return out


def limit_bases(cases, paper_metrics, base: str = "recorded-or-paper"
                ) -> list[dict[str, float]]:
    """Per case the actuator maxima the limits refer to: the recorded maximum of each
    ``vcmd_<a>`` / ``cur_<a>``, or (``base='recorded-or-paper'``, the default) the larger
    of it and the paper design's predicted maximum, so that the paper design itself is
    always within the limits (on the sample logs it needs 1.4 x the recorded P+VFF current
    on Y at the reversals, where its friction compensation steps).

    Parameters
    ----------
    cases : sequence of ReplayCase
        The recorded tests (their ``recorded_max``).
    paper_metrics : sequence of dict
        The paper design's objective metrics per case.
    base : {'recorded', 'recorded-or-paper'}
        Which maximum the limits refer to.

    Returns
    -------
    list of dict of str to float
        Per case, ``vcmd_<a>`` [rpm] and ``cur_<a>`` [torque unit] -> the limit base.
    """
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
         controller: Configuration | str = FULL,
         progress: Callable[[str], None] | None = None,
         progress_every_s: float = 2.0, smooth_hz: float | None = None) -> TuneResult:
    """Tune the integrated controller on recorded tests (``dbbkit tune``; module docstring).

    Parameters
    ----------
    logs : sequence of ServoLog
        Recorded tests (circles, lines, paths) of the machine, any controller.
    profile : MachineProfile
        The identified machine (with covariances for the intervals and robust stability).
    space : TuningSpace, optional
        Parameters and bounds (default :class:`~dbbkit.control.tune.TuningSpace`).
    constraints : TuningConstraints, optional
        Margins and limits (default :class:`~dbbkit.control.tune.TuningConstraints`).
    maxiter, popsize, seed : int
        Differential-evolution budget and seed (:func:`dbbkit.control.tune.optimise`).
    n_draws : int
        Plant draws for the prediction intervals of the final and the paper design.
    controller : Configuration or str
        Configuration tuned (default the full ``P+ZPETC+DDOB+CCC+NC``; its blocks decide
        which parameters matter).
    progress : callable, optional
        Receives progress lines (candidates evaluated, best so far).
    progress_every_s : float
        Least time between progress lines [s].
    smooth_hz : float, optional
        Smoothing of quantised commands (:func:`dbbkit.sim.replay.prepare_reference`: None
        smooths only a quantised command, 0 never, a positive value at that cut-off [Hz]).

    Returns
    -------
    TuneResult
        The tuned design, the paper design and the record.

    Raises
    ------
    SimulationError, DesignError
        Bad logs or profile; no feasible candidate.
    """
    from dbbkit.control import tune as ct
    from dbbkit.control.design import design as make_design

    space = space or ct.TuningSpace()
    constraints = constraints or ct.TuningConstraints()
    conf = Configuration.parse(controller)
    name, blocks = conf.name, conf.blocks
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
    start = ct.paper_parameters(paper, space.axes)
    from dbbkit.sim.objective import prepare_replay
    preps = [prepare_replay(lg, profile, smooth_hz=smooth_hz) for lg in logs]
    paper_ms = [objective_metrics(c, paper, controller=name) for c in cases]
    bases = limit_bases(cases, paper_ms, constraints.limit_base)

    def score_batch(plist: list[dict[str, float]]) -> list[tuple[float, bool]]:
        out: list[tuple[float, bool] | None] = [None] * len(plist)
        designs, idx = [], []
        for i, params in enumerate(plist):
            try:
                des = ct.candidate_design(profile, params, axes=space.axes)
                lin = ct.linear_constraints(profile, des, constraints, noise_fb_mm=noise_fb,
                                            noise_vel_rpm=noise_vel,
                                            noise_reference_rpm=noise_ref,
                                            band_cache=band_cache)
            except DbbkitError:
                out[i] = (ct.PENALTY * 10.0, False)
                continue
            if lin["violation"] > 0:      # not simulated: the analytic checks failed
                out[i] = (ct.PENALTY + lin["violation"], False)
                continue
            designs.append(des)
            idx.append(i)
        if designs:
            for i, ms in zip(idx, objective_batch(cases, designs, name, preps)):
                worst = max(m["contour_max_um"] for m in ms)
                viol, _ = _limit_violation(cases, ms, constraints.limit_factor, bases)
                if viol > 0 or not math.isfinite(worst):
                    out[i] = (ct.PENALTY + viol + (0 if math.isfinite(worst) else 100.0),
                              False)
                else:
                    out[i] = (worst, True)
        return out  # type: ignore[return-value]

    opt = ct.optimise(None, space, maxiter=maxiter, popsize=popsize, seed=seed, start=start,
                      progress=progress, progress_every_s=progress_every_s,
                      score_batch=score_batch)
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
    tuned = replace(tuned, source="dbbkit tune", tuning=record)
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
