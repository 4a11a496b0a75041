"""The replay: what each controller configuration would do on a machine, from a recorded test.

:func:`replay` takes the command trajectory of a recorded log (circle, line or free path:
``x_cmd``/``y_cmd``), conditions it (:mod:`dbbkit.sim.conditioning`), designs the
controllers from an identified machine profile (:func:`dbbkit.control.design.design`,
through a :class:`~dbbkit.control.variants.DesignCache`), runs each configuration of
DESIGN.md through the identified plant (:func:`dbbkit.sim.replay_inputs.replay_plant`) in
the closed-loop kernel (:func:`dbbkit.sim.simulate.run_closed_loop`), and analyses every
simulated log with :func:`dbbkit.dbb.analyze.analyze`. It also replays the recorded
configuration and validates the model against the recording
(:mod:`dbbkit.sim.validation`; with the gains fitted from the log when it was recorded
with ``P`` or ``P+VFF``, :mod:`dbbkit.ident.recorded_gains`), and gives every metric a 95 %
prediction interval (:func:`prediction_intervals`). The method is described in
:mod:`dbbkit.sim.replay` and docs/replay.md.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

from dbbkit.control.design import ControllerDesign
from dbbkit.control.variants import DesignCache
from dbbkit.dbb.metric_registry import comparison_names, comparison_values
from dbbkit.errors import DbbkitError, SimulationError
from dbbkit.ident.profile import MachineProfile
from dbbkit.ident.recorded_gains import fit_recorded_gains
from dbbkit.log.configuration import CONFIGURATIONS, Configuration
from dbbkit.log.model import ServoLog
from dbbkit.sim.conditioning import prepare_reference
from dbbkit.sim.replay_case import replay_case
from dbbkit.sim.replay_inputs import (check_inputs, log_name, recorded_configuration,
                                      replay_plant)
from dbbkit.sim.replay_result import ConfigurationRun, ReferenceInfo, ReplayResult
from dbbkit.sim.simulate import run_closed_loop
from dbbkit.sim.validation import validate_replay

__all__ = ["replay", "prediction_intervals"]


def _sub(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else float(a) - float(b)


def replay(log: ServoLog, profile: MachineProfile, controllers: Sequence[str] | None = None, *,
           design: ControllerDesign | str | None = None, seed: int = 0,
           smooth_hz: float | None = None, validate: bool = True,
           n_draws: int = 0, design_cache: DesignCache | None = None) -> ReplayResult:
    """Replay a recorded log's commands through controller configurations (module docstring).

    Parameters
    ----------
    log : ServoLog
        A recorded test with ``a_cmd`` (and, for the recorded analysis and the
        validation, ``a_fb``) of the contouring axes.
    profile : MachineProfile
        The identified machine (:func:`dbbkit.identify`), at the log's sample period.
    controllers : sequence of Configuration or str, optional
        Configurations to predict (default the six of DESIGN.md,
        :data:`dbbkit.log.configuration.CONFIGURATIONS`); names are parsed
        (:meth:`~dbbkit.log.configuration.Configuration.parse`).
    design : ControllerDesign, ``'recorded-gains'`` or None
        None: ``dbbkit.design(profile)``; ``'recorded-gains'``: the same with the position
        gains estimated from the recorded P/P+VFF log
        (:func:`dbbkit.control.variants.design_with_gains`); or a
        design as is.
    seed : int
        Measurement-noise seed of the simulations (the identified plant has no noise).
    smooth_hz : float, optional
        Reference smoothing [Hz] (:func:`dbbkit.sim.conditioning.prepare_reference`).
    validate : bool
        Replay the recorded configuration and compare (default True).
    n_draws : int
        Plant draws for the prediction intervals (:func:`prediction_intervals`; 0 = none).
    design_cache : DesignCache, optional
        Where the designs of ``design=None`` and ``'recorded-gains'`` are looked up and
        kept (default: a new cache for this call). Pass one cache to many replays of the
        same profile to design it once.

    Returns
    -------
    ReplayResult
        The predictions, the validation, the recorded analysis and the design.

    Raises
    ------
    SimulationError
        No commands, commands that never move, a sample period or lead different from the
        profile's, unknown controllers.
    DesignError
        The profile's models are unstable or the DDOB inverse is not realisable.
    """
    from dbbkit.dbb.analyze import analyze

    cache = DesignCache() if design_cache is None else design_cache
    name = log_name(log)
    cmd_axes = check_inputs(log, profile, name)
    notes: list[str] = []
    confs = list(dict.fromkeys(Configuration.parse(c) for c in (controllers or CONFIGURATIONS)))
    rec_name, rec_conf = recorded_configuration(log, notes)

    fb_axes = [a for a in cmd_axes if f"{a}_fb" in log.columns]
    # design first: its errors (unstable model, DDOB) are the ones that say what to do
    if isinstance(design, ControllerDesign):
        des, des_kind = design, "given"
    elif design in (None, "auto"):
        des, des_kind = cache.design(profile), "design(profile)"
    elif design != "recorded-gains":
        raise SimulationError(f"design must be None, 'recorded-gains' or a ControllerDesign, "
                              f"got {design!r}", field="design")
    else:
        des, des_kind = None, "recorded-gains"
    axes = tuple(a for a in cmd_axes if a in (des.axes if des is not None else profile.axes))
    if not axes:
        raise SimulationError(f"the log's axes ({', '.join(cmd_axes)}) are not in the profile "
                              f"'{profile.machine}' ({', '.join(profile.axes)})", path=name,
                              field="axes")
    if len(axes) < len(cmd_axes):
        notes.append(f"axes {', '.join(a for a in cmd_axes if a not in axes)} are not in the "
                     f"design and were not replayed")
    reference, ref_info = prepare_reference(log, axes, smooth_hz=smooth_hz)
    fitted = None
    if rec_conf is not None and all(a in fb_axes for a in axes):
        fitted = fit_recorded_gains(log, reference, rec_conf.blocks)
    if des is None:
        if fitted is None:
            raise SimulationError("design='recorded-gains' needs a recorded P or P+VFF log "
                                  "with velocity commands (a_vcmd) whose gains can be fitted",
                                  path=name, field="design")
        des = cache.design(profile, {a: g.kp_rpm_per_mm for a, g in fitted.items()})
    plant, fb_quantum = replay_plant(profile, log, axes)
    ref = ReferenceInfo.from_info(ref_info, fb_quantum)
    if ref.smoothed and ref.quantum_mm is not None:
        notes.append(f"the command is quantised ({ref.quantum_mm * 1e3:g} um): it was "
                     f"smoothed by a zero-phase {ref.smooth_hz:g} Hz low-pass before "
                     f"the replay (the ZPETC would amplify the steps); replayed errors are "
                     f"against the smoothed command")
    elif ref.smoothed:
        notes.append(f"the command was smoothed by a zero-phase {ref.smooth_hz:g} Hz low-pass "
                     f"before the replay (smooth_hz); replayed errors are against the "
                     f"smoothed command")
    md = {k: v for k, v in log.metadata.to_mapping().items()
          if k not in ("controller", "source", "seed")}
    md.update({"source": "dbbkit-replay", "replay_of": name,
               "replay_profile": profile.machine})
    md.pop("sample_period_s", None)

    def run(conf: Configuration, d: ControllerDesign) -> ConfigurationRun:
        sim = run_closed_loop(plant, d, conf, reference,
                              metadata={**md, "controller": conf.name}, seed=seed)
        res = analyze(sim, paths=[f"{name} [{conf.name} replayed]"])
        return ConfigurationRun(conf, sim, res, comparison_values(res))

    recorded = recorded_metrics = None
    if fb_axes:
        recorded = analyze(log, paths=[name])
        recorded_metrics = comparison_values(recorded)
    else:
        notes.append("the log has no feedback (a_fb): no recorded analysis and no validation")
    runs = {c.name: run(c, des) for c in confs}

    validation = None
    validating = validate and rec_conf is not None and recorded is not None
    if validating:
        vdes, gains = des, "design"
        if fitted is not None:
            vdes = replace(des, axes={a: replace(des.axes[a], kp_rpm_per_mm=g.kp_rpm_per_mm,
                                                 vff_gain=g.vff_rpm_per_mm_s)
                                      for a, g in fitted.items()})
            gains = "recorded"
        else:
            notes.append(f"validation replays {rec_name} with the designed gains (the recorded "
                         f"gains cannot be estimated from this log)")
        vrun = run(rec_conf, vdes)
    intervals: dict[str, Any] = {}
    vci = heldout = None
    if n_draws > 0:
        vpair = (rec_conf, vdes) if validating else None
        try:
            intervals, vci, heldout = prediction_intervals(
                log, profile, des, confs, n_draws=n_draws, seed=seed, validation=vpair,
                recorded=recorded_metrics, nominal={c: r.metrics for c, r in runs.items()},
                nominal_validation=vrun.metrics if vpair is not None else None,
                smooth_hz=smooth_hz)
        except DbbkitError as exc:
            notes.append(f"no prediction intervals: {exc.message}")
    if validating:
        validation = validate_replay(log, vrun, recorded_metrics, fitted, gains, axes, ci95=vci)
        if not validation.ok:
            notes.append("MODEL NOT VALIDATED: " + "; ".join(validation.reasons) +
                         ": do not trust these predictions; re-identify the machine")
    return ReplayResult(name=name, source=log, recorded_controller=rec_name, recorded=recorded,
                        recorded_metrics=recorded_metrics, runs=runs, validation=validation,
                        design=des, reference=ref, design_kind=des_kind,
                        notes=tuple(notes), intervals=intervals, validation_interval=vci,
                        heldout_error=heldout, recorded_configuration=rec_conf)


def prediction_intervals(log: ServoLog, profile: MachineProfile, des: ControllerDesign,
                         controllers: Sequence[Configuration | str], *, n_draws: int = 12,
                         seed: int = 0,
                         validation: tuple[Configuration | str, ControllerDesign] | None = None,
                         recorded: Mapping[str, float | None] | None = None,
                         nominal: Mapping[str, Mapping[str, float | None]] | None = None,
                         nominal_validation: Mapping[str, float | None] | None = None,
                         smooth_hz: float | None = None):
    """95 % prediction intervals of every configuration's metrics on one log.

    The configurations are replayed on ``n_draws`` plants drawn from the profile's
    parameter covariances, each with a random encoder-grid phase and noise seed
    (:func:`dbbkit.sim.tuning.predict_intervals`; the same draws for every configuration).
    The validation run (``validation``: the recorded configuration and its design) gets the
    interval of the model alone; every other configuration's interval is then widened by
    the **held-out prediction error** of the validation run, as a relative error per
    metric: ``|replayed - recorded| / recorded`` times the configuration's prediction (the
    replay of the recorded configuration is a prediction of a test not used for
    identification, so its error measures what the parameter draws cannot: the model's
    structural error). ``G_um`` and ``reversal_um`` need the full analysis of each draw and
    get no interval (``None``).

    Parameters
    ----------
    log : ServoLog
        The recorded test.
    profile : MachineProfile
        The identified machine, with its parameter covariances.
    des : ControllerDesign
        The design of the predicted configurations.
    controllers : sequence of Configuration or str
        The predicted configurations.
    n_draws : int
        Plants drawn.
    seed : int
        Seed of the draws and of the measurement noise.
    validation : (Configuration or str, ControllerDesign), optional
        The recorded configuration and the design it is replayed with.
    recorded : mapping metric -> float or None, optional
        The recording's metrics [µm] (for the held-out error).
    nominal : mapping controller name -> metric -> float or None, optional
        The full analyses' metrics of the nominal replays [µm]; each interval is widened
        to hold them.
    nominal_validation : mapping metric -> float or None, optional
        The same for the validation run.
    smooth_hz : float, optional
        Reference smoothing [Hz] (:func:`dbbkit.sim.conditioning.prepare_reference`).

    Returns
    -------
    intervals : dict controller name -> metric -> [lo, hi] or None
        [µm]
    validation_interval : dict metric -> [lo, hi] or None, or None
        [µm]
    heldout_error : dict metric -> replayed - recorded [unit of the metric], or None
    """
    from dbbkit.sim import prediction as tu
    confs = [Configuration.parse(c) for c in controllers]
    case = replay_case(log, profile, paper=des, controller=confs[0]
                       if confs else Configuration.parse("P"), smooth_hz=smooth_hz)
    plants = tu.draw_plants(profile, case.plant, n_draws, seed=seed)
    names = comparison_names(case.axes)
    vci = heldout = None
    rel: dict[str, float] = {}
    if validation is not None:
        vconf, vdes = validation
        _, ci = tu.predict_intervals(case, vdes, profile, controller=Configuration.parse(vconf),
                                     plants=plants, seed=seed)
        vci = {m: ci.get(m) for m in names}
        if recorded is not None and nominal_validation is not None:
            heldout = {m: _sub(nominal_validation.get(m), recorded.get(m)) for m in names}
            for m in names:
                r, d = recorded.get(m), heldout.get(m)
                if r and d is not None:
                    rel[m] = abs(d) / abs(r)
    out: dict[str, dict[str, list[float] | None]] = {}
    for conf in confs:
        c = conf.name
        nom, ci = tu.predict_intervals(case, des, profile, controller=conf, plants=plants,
                                       seed=seed)
        base = (nominal or {}).get(c) or nom
        row: dict[str, list[float] | None] = {}
        for m in names:
            if m not in ci:
                row[m] = None
                continue
            lo, hi = ci[m]
            v = base.get(m)
            if v is not None:   # the interval holds the full analysis' value too
                lo, hi = min(lo, v), max(hi, v)
            pad = rel.get(m, 0.0) * abs(v if v is not None else nom[m])
            row[m] = [max(lo - pad, 0.0), hi + pad]
        out[c] = row
    return out, vci, heldout
