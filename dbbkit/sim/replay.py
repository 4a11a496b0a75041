"""Replay: what each controller configuration would do on a machine, from a recorded test.

:func:`replay` takes the command trajectory of a recorded log (circle, line or free path:
``x_cmd``/``y_cmd``), designs the controllers from an identified machine profile
(:func:`dbbkit.control.design.design`), runs each configuration of DESIGN.md through the
identified plant (:meth:`dbbkit.sim.machine.PlantModel.from_profile`) in the closed-loop
kernel (:func:`dbbkit.sim.simulate.run_closed_loop`), and analyses every simulated log
with :func:`dbbkit.dbb.analyze.analyze` (the keys of DESIGN.md "JSON results").
:func:`replay_to_folder` does this for several logs and writes the outputs.

Reference preparation
---------------------
A recorder stores the command in encoder counts (a PMC6000 trace: 1 count = 1 um). The
ZPETC is an inverse of the position loop with a high-frequency gain of order 10^3
(NOTES.md pitfall 3): fed a staircase it turns each 1 um step into a millimetre spike.
So a command whose increments are integer multiples of a quantum >= :data:`MIN_QUANTUM_MM`
is first smoothed by a zero-phase (forward-backward) 4th-order Butterworth low-pass at
:data:`SMOOTH_HZ` (what a CNC interpolator would have produced before rounding; on the
sample logs this reproduces the unrounded command to 0.7 um and every replayed metric to
0.03 um). Floating-point commands are used as they are. Errors of a replay are against this
reference (its ``a_cmd``). The plant's encoder quantum is the recorded feedback's quantum
(0 when the feedback is not quantised); its feedback topology the log's ``feedback``.

Model validation (:class:`Validation`)
--------------------------------------
Every replay also replays the configuration that was recorded (metadata ``controller``)
and compares it with the recorded feedback:

* ``nrmse[axis] = ||e_sim - e_rec|| / ||e_rec - mean(e_rec)||`` over every sample, with
  ``e`` the tracking error ``cmd - fb`` (``fit_percent = 100 (1 - nrmse)``, the MATLAB
  convention of :mod:`dbbkit.ident.arx`);
* ``max_contour_diff_um`` = replayed minus recorded max contour error (and the RMS).

The model is **flagged** (``ok = False``) when any axis has ``nrmse >`` :data:`NRMSE_MAX`
or ``|max_contour_diff_um| > max(`` :data:`CONTOUR_DIFF_ABS_UM` ``,``
:data:`CONTOUR_DIFF_REL` ``* recorded max contour)``: the identified model then does not
explain the recording, and its predictions should not be trusted.

When the recorded configuration uses only ``P`` and ``VFF`` blocks and the log has the
velocity command ``a_vcmd``, its gains are estimated from the log by least squares of
``vcmd = kp (cmd - fb) + vff dcmd/dt`` per axis (``gains = 'recorded'``), so that the
validation tests the plant model, not a guess of the recorded tuning; otherwise the
designed gains are used (``gains = 'design'``, noted).

``comparison.json`` (written by :func:`replay_to_folder`)
---------------------------------------------------------
::

    {"dbbkit_replay": 1, "dbbkit_version": str,
     "profile": {"machine": str, "sample_period_s": float, "lead_mm": float},
     "design": "design(profile)" | "recorded-gains" | "given",
     "controllers": [str, ...],                 # the configurations replayed
     "metrics": ["tracking_x_max_um", "tracking_x_rms_um", "tracking_y_max_um",
                 "tracking_y_rms_um", "contour_max_um", "contour_rms_um", "G_um",
                 "reversal_um"],
     "baseline": "recorded",
     "conventions": {"pct_of_before": "100 (before - after) / before ...",
                     "pct_of_after": "100 (before - after) / after ..."},
     "validation_thresholds": {"nrmse_max": 0.25, "contour_diff_abs_um": 3.0,
                               "contour_diff_rel": 0.25},
     "logs": [{"name": str, "path": str|null, "sha256": str|null, "samples": int,
               "metadata": {...}, "recorded_controller": str|null,
               "reference": {"smoothed": bool, "quantum_mm": float|null,
                             "smooth_hz": float|null, "feedback_quantum_mm": float|null},
               "recorded": {metric: float|null} | null,
               "validation": {"controller": str, "gains": "recorded"|"design",
                              "fitted_gains": {axis: {"kp_rpm_per_mm", "vff_rpm_per_mm_s",
                                               "residual_rms_rpm"}} | null,
                              "nrmse": {axis: float}, "fit_percent": {axis: float},
                              "max_contour_recorded_um", "max_contour_replayed_um",
                              "max_contour_diff_um", "rms_contour_diff_um",
                              "ok": bool, "reasons": [str], "metrics": {metric: float},
                              "metrics_ci95": {metric: [lo, hi] | null} | null,
                              "recorded_within_ci95": bool | null,
                              "files": {"log": str, "analysis": str}} | null,
               "heldout_error": {metric: float | null} | null,   # validation - recorded
               "configurations": {controller: {
                    "metrics": {metric: float|null},
                    "metrics_ci95": {metric: [lo, hi] | null} | null,
                    "improvement_percent": {metric: {"pct_of_before": float|null,
                                                     "pct_of_after": float|null}},
                    "improvement_vs_replayed_percent": {...same, before = the replay
                                                       of the recorded configuration},
                    "files": {"log": str, "analysis": str}}},
               "notes": [str]}],
     "tables": {...}}                            # dbbkit.sim.tables.paper_tables

``metrics_ci95`` are 95 % prediction intervals (:func:`prediction_intervals`: draws of the
identified parameters, encoder-grid phase and noise seed, widened by the held-out error);
the validation flag counts the max-contour difference from the nearer end of the
validation run's interval. ``heldout_error`` is the validation run's replayed minus
recorded value per metric: the prediction error on a test not used for identification.
Metric values are in the unit their name ends in; ``G_um`` is the ISO 230-4 circular
deviation with the least-squares centre (``circle.G_lsc_um`` of the log's direction;
``null`` for paths that are not circles); ``reversal_um`` is the friction signature at the
axis reversals, the larger over the axes of ``|diagnosis.backlash_um| +
|diagnosis.reversal_spike_um|`` (``null`` without a diagnosis). ``improvement_percent``
compares each configuration's *prediction* with the *measured* recording (the paper's
"before" is the existing controller); ``improvement_vs_replayed_percent`` compares it
with the replay of the recorded configuration on the same model, which cancels part of
the model error. A value is ``null`` when a denominator is 0 or a metric is missing. File
paths are relative to the output folder: ``<log stem>/<controller slug>.mcap`` and
``.json`` (slug: ``+`` -> ``-``), the validation run as ``<log stem>/recorded-<slug>.mcap``.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from dbbkit._io import json_safe, sha256_file
from dbbkit.control.design import AxisDesign, ControllerDesign
from dbbkit.dbb.result import CircleAnalysis, PathAnalysis, analysis_from_json
from dbbkit.errors import DbbkitError, SimulationError
from dbbkit.ident.profile import MachineProfile
from dbbkit.log.model import AXES, ServoLog
from dbbkit.sim.simulate import CONFIGURATIONS, FULL, parse_controller, run_closed_loop

__all__ = ["replay", "replay_to_folder", "ReplayResult",
           "ConfigurationRun", "Validation", "prepare_reference", "command_quantum_mm",
           "fit_recorded_gains", "comparison_entry", "METRICS", "NRMSE_MAX",
           "CONTOUR_DIFF_ABS_UM", "CONTOUR_DIFF_REL", "SMOOTH_HZ"]

#: zero-phase low-pass applied to quantised commands [Hz] (module docstring)
SMOOTH_HZ = 20.0
SMOOTH_ORDER = 4
#: commands quantised coarser than this are smoothed [mm]
MIN_QUANTUM_MM = 1e-6
#: validation thresholds (module docstring)
NRMSE_MAX = 0.25
CONTOUR_DIFF_ABS_UM = 3.0
CONTOUR_DIFF_REL = 0.25
#: a fit of the recorded P/VFF gains is used when its residual is below this fraction of
#: the velocity command's standard deviation
GAIN_FIT_MAX_RESIDUAL = 0.05
REPLAY_VERSION = 1

CONVENTIONS = {
    "pct_of_before": "100 * (before - after) / before: the paper's 'reduced by 60 %' "
                     "(at most 100; negative = worse)",
    "pct_of_after": "100 * (before - after) / after: the paper's 'reduced by 135 %' "
                    "(unbounded; negative = worse)",
}


# ---- reference ----------------------------------------------------------------------------
def command_quantum_mm(values: np.ndarray, *, min_quantum_mm: float = MIN_QUANTUM_MM
                       ) -> float | None:
    """The quantum of a recorded position signal, or None if it is not quantised.

    A signal is quantised with quantum ``q`` (the smallest non-zero step) when ``q >=
    min_quantum_mm`` and >= 99 % of its non-zero steps are integer multiples of ``q``
    (within 1e-3 q).
    """
    d = np.abs(np.diff(np.asarray(values, dtype=float)))
    nz = d[d > 0]
    if nz.size == 0:
        return None
    q = float(nz.min())
    if q < min_quantum_mm:
        return None
    r = nz / q
    if np.mean(np.abs(r - np.round(r)) < 1e-3) < 0.99:
        return None
    return q


def _smooth(x: np.ndarray, ts: float, fc_hz: float) -> np.ndarray:
    from scipy.signal import butter, sosfiltfilt
    if not (0 < fc_hz < 0.5 / ts):
        raise SimulationError(f"smooth_hz must be > 0 and below the Nyquist frequency "
                              f"{0.5 / ts:g} Hz, got {fc_hz!r}", field="smooth_hz")
    sos = butter(SMOOTH_ORDER, fc_hz, fs=1.0 / ts, output="sos")
    if x.size <= 3 * (2 * sos.shape[0] + 1):
        return x.copy()
    x0 = x[0]
    return sosfiltfilt(sos, x - x0, padtype="constant") + x0


def prepare_reference(log: ServoLog, axes: Sequence[str], *, smooth_hz: float | None = None
                      ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The reference positions to replay and how they were obtained.

    Parameters
    ----------
    log : ServoLog
    axes : sequence of str
        Axes whose ``a_cmd`` is used.
    smooth_hz : float, optional
        None: smooth at :data:`SMOOTH_HZ` only when the command is quantised; 0: never;
        a positive value: always, at that cut-off.

    Returns
    -------
    reference : dict axis -> ndarray [mm]
    info : dict
        ``smoothed``, ``quantum_mm`` (largest over the axes, None if not quantised),
        ``smooth_hz``.
    """
    ts = log.sample_period_s
    quanta = [command_quantum_mm(log[f"{a}_cmd"]) for a in axes]
    quantum = max((q for q in quanta if q is not None), default=None)
    if smooth_hz is None:
        fc = SMOOTH_HZ if quantum is not None else None
    elif smooth_hz == 0:
        fc = None
    else:
        fc = float(smooth_hz)
    ref = {}
    for a in axes:
        x = np.asarray(log[f"{a}_cmd"], dtype=float)
        ref[a] = _smooth(x, ts, fc) if fc else x.copy()
    return ref, {"smoothed": fc is not None, "quantum_mm": quantum, "smooth_hz": fc}


# ---- gains of the recorded controller --------------------------------------------------------
def fit_recorded_gains(log: ServoLog, reference: Mapping[str, np.ndarray], blocks: frozenset[str]
                       ) -> dict[str, dict[str, float]] | None:
    """Least-squares estimate of a recorded P or P+VFF controller's gains per axis.

    ``vcmd = kp (r - fb) + vff dr/dt`` (``vff`` only when ``'VFF'`` is in ``blocks``), with
    ``r`` the prepared reference and ``dr/dt`` its central difference [mm/s] (the
    feedforward of :func:`dbbkit.sim.simulate.run_closed_loop`).

    Returns
    -------
    dict or None
        axis -> ``kp_rpm_per_mm``, ``vff_rpm_per_mm_s``, ``residual_rms_rpm``,
        ``relative_residual``; None when the log has no ``a_vcmd`` for every axis, the
        configuration has other blocks, or a fit's residual exceeds
        :data:`GAIN_FIT_MAX_RESIDUAL` of the command's spread.
    """
    if not blocks <= {"P", "VFF"}:
        return None
    ts = log.sample_period_s
    out = {}
    for a, r in reference.items():
        vcmd = log.get(f"{a}_vcmd")
        fb = log.get(f"{a}_fb")
        if vcmd is None or fb is None:
            return None
        cols = [r - fb]
        if "VFF" in blocks:
            cols.append(np.gradient(r) / ts)
        A = np.column_stack(cols)
        coef, *_ = np.linalg.lstsq(A, vcmd, rcond=None)
        res = float(np.sqrt(np.mean((vcmd - A @ coef) ** 2)))
        spread = float(np.std(vcmd))
        if not spread > 0 or res > GAIN_FIT_MAX_RESIDUAL * spread or not coef[0] > 0:
            return None
        out[a] = {"kp_rpm_per_mm": float(coef[0]),
                  "vff_rpm_per_mm_s": float(coef[1]) if len(coef) > 1 else 0.0,
                  "residual_rms_rpm": res, "relative_residual": res / spread}
    return out


def design_with_gains(profile: MachineProfile, kp_rpm_per_mm: Mapping[str, float],
                      **design_options: Any) -> ControllerDesign:
    """:func:`dbbkit.control.design.design` with given position gains per axis.

    Each axis is designed with the velocity constant its ``kp`` gives
    (``Kv = kp V(1) lead / 60``), so the ZPETC inverts the loop with that gain; the CCC
    margins are recomputed for the pair.

    Raises
    ------
    DesignError
        As :func:`~dbbkit.control.design.design` (e.g. the CCC gain destabilises the pair).
    """
    from dbbkit.control.ccc import cetf_margins
    from dbbkit.control.design import design, kv_mismatch_percent, velocity_constant_per_s
    from dbbkit.errors import DesignError

    axes_order = tuple(design_options.pop("axes", ("x", "y")))
    per_axis: dict[str, AxisDesign] = {}
    base = None
    for a in axes_order:
        vm = profile.axes[a].velocity_model if a in profile.axes else None
        if vm is None or a not in kp_rpm_per_mm:
            return design(profile, axes=axes_order, **design_options)
        kv = velocity_constant_per_s(kp_rpm_per_mm[a], vm.dc_gain, profile.lead_mm)
        d = design(profile, kv_per_s=kv, axes=axes_order, **design_options)
        base = base or d
        per_axis[a] = d.axes[a]
    loops = [per_axis[a].position_loop.tf(profile.sample_period_s) for a in axes_order]
    margins = cetf_margins(loops[0], loops[1], base.ccc_gain)
    if margins.max_pole_radius >= 1.0:
        raise DesignError(f"CCC gain C = {base.ccc_gain:g} destabilises the contouring loop "
                          f"with the recorded gains; lower ccc_gain", field="ccc_gain")
    return replace(base, axes=per_axis, ccc_margins=margins, gains="recorded",
                   kv_mismatch_percent=kv_mismatch_percent(
                       [per_axis[a].kv_per_s for a in axes_order]))


_DESIGN_CACHE: dict[str, ControllerDesign] = {}


def _profile_key(profile: MachineProfile, extra: Any = None) -> str:
    text = json.dumps([profile.to_json(), extra], sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def _cached_design(profile: MachineProfile, kp: Mapping[str, float] | None = None
                   ) -> ControllerDesign:
    """design(profile) or design_with_gains, memoised on the profile's content (a design
    takes ~0.5 s; gains are rounded to 4 significant digits for the key)."""
    from dbbkit.control.design import design
    rk = None if kp is None else {a: float(f"{v:.4g}") for a, v in sorted(kp.items())}
    key = _profile_key(profile, rk)
    if key not in _DESIGN_CACHE:
        if len(_DESIGN_CACHE) > 32:
            _DESIGN_CACHE.clear()
        _DESIGN_CACHE[key] = design(profile) if rk is None else design_with_gains(profile, rk)
    return _DESIGN_CACHE[key]


# ---- results --------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class ConfigurationRun:
    """One configuration replayed: the simulated log, its analysis and its metrics."""

    controller: str
    log: ServoLog
    analysis: CircleAnalysis | PathAnalysis
    metrics: dict[str, float | None]


@dataclass(frozen=True, eq=False)
class Validation:
    """The recorded configuration replayed and compared with the recording (module
    docstring)."""

    controller: str
    gains: str
    fitted_gains: dict[str, dict[str, float]] | None
    nrmse: dict[str, float]
    max_contour_recorded_um: float | None
    max_contour_replayed_um: float | None
    max_contour_diff_um: float | None
    rms_contour_diff_um: float | None
    ok: bool
    reasons: tuple[str, ...]
    run: ConfigurationRun
    #: metric -> [lo, hi] of the replayed recorded configuration (None without draws)
    metrics_ci95: Mapping[str, list[float] | None] | None = None
    #: whether the recorded max contour error lies inside its interval
    recorded_within_ci95: bool | None = None

    @property
    def fit_percent(self) -> dict[str, float]:
        """``100 (1 - nrmse)`` per axis."""
        return {a: 100.0 * (1.0 - v) for a, v in self.nrmse.items()}

    def to_json(self) -> dict[str, Any]:
        return {"controller": self.controller, "gains": self.gains,
                "fitted_gains": self.fitted_gains, "nrmse": dict(self.nrmse),
                "fit_percent": self.fit_percent,
                "max_contour_recorded_um": self.max_contour_recorded_um,
                "max_contour_replayed_um": self.max_contour_replayed_um,
                "max_contour_diff_um": self.max_contour_diff_um,
                "rms_contour_diff_um": self.rms_contour_diff_um,
                "ok": self.ok, "reasons": list(self.reasons),
                "metrics": dict(self.run.metrics),
                "metrics_ci95": None if self.metrics_ci95 is None else dict(self.metrics_ci95),
                "recorded_within_ci95": self.recorded_within_ci95}


@dataclass(frozen=True, eq=False)
class ReplayResult:
    """Everything one replay produced.

    Attributes
    ----------
    name : str
        The recorded log's file name (or ``log<k>``).
    source : ServoLog
        The recorded log.
    recorded_controller : str or None
        Canonical name of the recorded configuration (metadata ``controller``).
    recorded : CircleAnalysis, PathAnalysis or None
        Analysis of the recorded log (None when it has no feedback).
    recorded_metrics : dict or None
    runs : mapping controller -> ConfigurationRun
        The predictions, in the order asked for.
    validation : Validation or None
        None when the recorded configuration is unknown or the log has no feedback.
    design : ControllerDesign
    reference : dict
        How the reference was prepared (:func:`prepare_reference`), plus
        ``feedback_quantum_mm``.
    notes : tuple of str
    """

    name: str
    source: ServoLog
    recorded_controller: str | None
    recorded: CircleAnalysis | PathAnalysis | None
    recorded_metrics: dict[str, float | None] | None
    runs: Mapping[str, ConfigurationRun]
    validation: Validation | None
    design: ControllerDesign
    reference: dict[str, Any]
    notes: tuple[str, ...] = field(default=())
    #: controller -> metric -> [lo, hi] (prediction intervals, :func:`prediction_intervals`)
    intervals: Mapping[str, Mapping[str, list[float] | None]] = field(default_factory=dict)
    #: the same for the validation run (the recorded configuration)
    validation_interval: Mapping[str, list[float] | None] | None = None
    #: held-out prediction error of the validation run: metric -> replayed - recorded
    heldout_error: Mapping[str, float | None] | None = None

    @property
    def analyses(self) -> dict[str, CircleAnalysis | PathAnalysis]:
        """controller -> analysis of its simulated log."""
        return {c: r.analysis for c, r in self.runs.items()}


# ---- metrics --------------------------------------------------------------------------------
METRICS_BASE = ("contour_max_um", "contour_rms_um", "G_um", "reversal_um")


def metric_names(axes: Sequence[str]) -> list[str]:
    """Flat metric names of comparison.json, tracking per axis first."""
    out = []
    for a in axes:
        out += [f"tracking_{a}_max_um", f"tracking_{a}_rms_um"]
    return out + list(METRICS_BASE)


METRICS = tuple(metric_names(("x", "y")))


def metrics_of(analysis: Any) -> dict[str, float | None]:
    """The comparison metrics of an analysis.

    Parameters
    ----------
    analysis : CircleAnalysis, PathAnalysis or their JSON mapping
        The analysis of one (replayed or recorded) log.

    Returns
    -------
    dict
        ``tracking_<axis>_max_um``/``_rms_um`` per axis, ``contour_max_um``,
        ``contour_rms_um``, ``G_um`` (largest per-direction G, LSC centre) and
        ``reversal_um`` (largest ``|backlash| + |reversal spike|``), all in µm, None
        where undefined.
    """
    if isinstance(analysis, Mapping):
        analysis = analysis_from_json(analysis)
    out: dict[str, float | None] = {}
    for a, v in analysis.tracking_um.items():
        out[f"tracking_{a}_max_um"] = v.max
        out[f"tracking_{a}_rms_um"] = v.rms
    out["contour_max_um"] = analysis.contour_um.max
    out["contour_rms_um"] = analysis.contour_um.rms
    g = None
    circ = analysis.circle
    if circ is not None and circ.G_lsc_um:
        vals = [v for v in circ.G_lsc_um.values() if v is not None]
        g = max(vals) if vals else None
    out["G_um"] = g
    diag = analysis.diagnosis or {}
    rev = []
    for a in (diag.get("backlash_um") or {}):
        b = (diag.get("backlash_um") or {}).get(a)
        s = (diag.get("reversal_spike_um") or {}).get(a)
        if b is not None or s is not None:
            rev.append(abs(b or 0.0) + abs(s or 0.0))
    out["reversal_um"] = max(rev) if rev else None
    return out


def improvement(before: float | None, after: float | None) -> dict[str, float | None]:
    """Both of the paper's percentage conventions (NOTES.md pitfall 11).

    ``pct_of_before = 100 (before - after) / before`` and
    ``pct_of_after = 100 (before - after) / after``; None where undefined. For the
    paper's DBB result 22.2 -> 8.2 um these are 63 % and 171 %.
    """
    if before is None or after is None:
        return {"pct_of_before": None, "pct_of_after": None}
    d = float(before) - float(after)
    return {"pct_of_before": 100.0 * d / before if before != 0 else None,
            "pct_of_after": 100.0 * d / after if after != 0 else None}


def _improvements(before: Mapping[str, float | None] | None,
                  after: Mapping[str, float | None]) -> dict[str, dict[str, float | None]]:
    return {m: improvement(None if before is None else before.get(m), v)
            for m, v in after.items()}


# ---- replay ---------------------------------------------------------------------------------
def _log_name(log: ServoLog, k: int = 0) -> str:
    return os.path.basename(log.source_path) if log.source_path else f"log{k}"


def _check_inputs(log: ServoLog, profile: MachineProfile, name: str) -> tuple[str, ...]:
    if not isinstance(log, ServoLog):
        raise SimulationError("replay needs a ServoLog (dbbkit.read_log)", field="log")
    if not isinstance(profile, MachineProfile):
        raise SimulationError("replay needs a MachineProfile (dbbkit.load_profile or "
                              "dbbkit.identify)", field="profile")
    cmd_axes = tuple(a for a in AXES if f"{a}_cmd" in log.columns)
    if not cmd_axes:
        raise SimulationError("the log has no commanded positions (x_cmd, y_cmd...): replay "
                              "needs the command trajectory; record the command signals or map "
                              "them with --map", path=name, field="x_cmd")
    moving = [a for a in cmd_axes if np.ptp(log[f"{a}_cmd"]) > 0]
    if not moving:
        raise SimulationError("the commanded positions never move: nothing to replay; give a "
                              "log of a circle, line or path test", path=name, field="x_cmd")
    ts, tp = log.sample_period_s, profile.sample_period_s
    if not math.isclose(ts, tp, rel_tol=1e-6):
        raise SimulationError(f"the log is sampled every {ts:g} s but the profile "
                              f"'{profile.machine}' at {tp:g} s: resample the log to {tp:g} s "
                              f"(or record at that period), or identify the machine from logs "
                              f"sampled at {ts:g} s", path=name, field="sample_period_s")
    lead = log.metadata.lead_mm
    if lead is not None and not math.isclose(lead, profile.lead_mm, rel_tol=1e-6):
        raise SimulationError(f"the log's lead_mm {lead:g} differs from the profile's "
                              f"{profile.lead_mm:g}: replay the log with the profile of its "
                              f"machine", path=name, field="lead_mm")
    return cmd_axes


def _recorded_configuration(log: ServoLog, notes: list[str]) -> tuple[str | None, frozenset]:
    ctrl = log.metadata.controller
    if not ctrl:
        notes.append("the log's metadata has no 'controller': the recorded configuration "
                     "cannot be replayed, so the model is not validated (set the metadata "
                     "'controller', e.g. P+VFF)")
        return None, frozenset()
    try:
        return parse_controller(ctrl)
    except DbbkitError:
        notes.append(f"the recorded controller {ctrl!r} is not a configuration dbbkit can "
                     f"simulate (blocks P, VFF, ZPETC, DDOB, CCC, NC): the model is not "
                     f"validated; predictions are compared with the measured recording only")
        return ctrl, frozenset()


def _plant(profile: MachineProfile, log: ServoLog, axes: Sequence[str]):
    from dbbkit.sim.machine import PlantModel
    qs = [command_quantum_mm(log[f"{a}_fb"]) for a in axes if f"{a}_fb" in log.columns]
    quantum = max((q for q in qs if q is not None), default=0.0)
    fbk = log.metadata.feedback if log.metadata.feedback in ("encoder", "linear_scale") \
        else "encoder"
    return PlantModel.from_profile(profile, encoder_resolution_mm=quantum, feedback=fbk), \
        (quantum or None)


def _nrmse(e_sim: np.ndarray, e_rec: np.ndarray) -> float:
    den = float(np.linalg.norm(e_rec - np.mean(e_rec)))
    num = float(np.linalg.norm(e_sim - e_rec))
    return num / den if den > 0 else (0.0 if num == 0 else math.inf)


def _sub(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else float(a) - float(b)


def replay(log: ServoLog, profile: MachineProfile, controllers: Sequence[str] | None = None, *,
           design: ControllerDesign | str | None = None, seed: int = 0,
           smooth_hz: float | None = None, validate: bool = True,
           n_draws: int = 0) -> ReplayResult:
    """Replay a recorded log's commands through controller configurations (module docstring).

    Parameters
    ----------
    log : ServoLog
        A recorded test with ``a_cmd`` (and, for the recorded analysis and the
        validation, ``a_fb``) of the contouring axes.
    profile : MachineProfile
        The identified machine (:func:`dbbkit.identify`), at the log's sample period.
    controllers : sequence of str, optional
        Configurations to predict (default :data:`~dbbkit.sim.simulate.CONFIGURATIONS`).
    design : ControllerDesign, ``'recorded-gains'`` or None
        None: ``dbbkit.design(profile)``; ``'recorded-gains'``: the same with the position
        gains estimated from the recorded P/P+VFF log (:func:`design_with_gains`); or a
        design as is.
    seed : int
        Measurement-noise seed of the simulations (the identified plant has no noise).
    smooth_hz : float, optional
        Reference smoothing (:func:`prepare_reference`).
    validate : bool
        Replay the recorded configuration and compare (default True).
    n_draws : int
        Plant draws for the prediction intervals (:func:`prediction_intervals`; 0 = none).

    Returns
    -------
    ReplayResult

    Raises
    ------
    SimulationError
        No commands, commands that never move, a sample period or lead different from the
        profile's, unknown controllers.
    DesignError
        The profile's models are unstable or the DDOB inverse is not realisable.
    """
    from dbbkit.dbb.analyze import analyze

    name = _log_name(log)
    cmd_axes = _check_inputs(log, profile, name)
    notes: list[str] = []
    names = [parse_controller(c)[0] for c in (controllers or CONFIGURATIONS)]
    names = list(dict.fromkeys(names))
    rec_name, rec_blocks = _recorded_configuration(log, notes)

    fb_axes = [a for a in cmd_axes if f"{a}_fb" in log.columns]
    # design first: its errors (unstable model, DDOB) are the ones that say what to do
    if isinstance(design, ControllerDesign):
        des, des_kind = design, "given"
    elif design in (None, "auto"):
        des, des_kind = _cached_design(profile), "design(profile)"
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
    if rec_blocks and all(a in fb_axes for a in axes):
        fitted = fit_recorded_gains(log, reference, rec_blocks)
    if des is None:
        if fitted is None:
            raise SimulationError("design='recorded-gains' needs a recorded P or P+VFF log "
                                  "with velocity commands (a_vcmd) whose gains can be fitted",
                                  path=name, field="design")
        des = _cached_design(profile, {a: g["kp_rpm_per_mm"] for a, g in fitted.items()})
    plant, fb_quantum = _plant(profile, log, axes)
    ref_info["feedback_quantum_mm"] = fb_quantum
    if ref_info["smoothed"]:
        notes.append(f"the command is quantised ({ref_info['quantum_mm'] * 1e3:g} um): it was "
                     f"smoothed by a zero-phase {ref_info['smooth_hz']:g} Hz low-pass before "
                     f"the replay (the ZPETC would amplify the steps); replayed errors are "
                     f"against the smoothed command")
    md = {k: v for k, v in log.metadata.to_mapping().items()
          if k not in ("controller", "source", "seed")}
    md.update({"source": "dbbkit-replay", "replay_of": name,
               "replay_profile": profile.machine})
    md.pop("sample_period_s", None)

    def run(controller: str, d: ControllerDesign) -> ConfigurationRun:
        sim = run_closed_loop(plant, d, controller, reference,
                              metadata={**md, "controller": controller}, seed=seed)
        res = analyze(sim, paths=[f"{name} [{controller} replayed]"])
        return ConfigurationRun(controller, sim, res, metrics_of(res))

    recorded = recorded_metrics = None
    if fb_axes:
        recorded = analyze(log, paths=[name])
        recorded_metrics = metrics_of(recorded)
    else:
        notes.append("the log has no feedback (a_fb): no recorded analysis and no validation")
    runs = {c: run(c, des) for c in names}

    validation = None
    if validate and rec_blocks and recorded is not None:
        vdes, gains = des, "design"
        if fitted is not None:
            vdes = replace(des, axes={a: replace(des.axes[a], kp_rpm_per_mm=g["kp_rpm_per_mm"],
                                                 vff_gain=g["vff_rpm_per_mm_s"])
                                      for a, g in fitted.items()})
            gains = "recorded"
        else:
            notes.append(f"validation replays {rec_name} with the designed gains (the recorded "
                         f"gains cannot be estimated from this log)")
        vrun = run(rec_name, vdes)
    intervals: dict[str, Any] = {}
    vci = heldout = None
    if n_draws > 0:
        vpair = (rec_name, vdes) if (validate and rec_blocks and recorded is not None) else None
        try:
            intervals, vci, heldout = prediction_intervals(
                log, profile, des, names, n_draws=n_draws, seed=seed, validation=vpair,
                recorded=recorded_metrics, nominal={c: r.metrics for c, r in runs.items()},
                nominal_validation=vrun.metrics if vpair is not None else None,
                smooth_hz=smooth_hz)
        except DbbkitError as exc:
            notes.append(f"no prediction intervals: {exc.message}")
    if validate and rec_blocks and recorded is not None:
        validation = _validate(log, vrun, recorded_metrics, fitted, gains, axes, ci95=vci)
        if not validation.ok:
            notes.append("MODEL NOT VALIDATED: " + "; ".join(validation.reasons) +
                         ": do not trust these predictions; re-identify the machine")
    return ReplayResult(name=name, source=log, recorded_controller=rec_name, recorded=recorded,
                        recorded_metrics=recorded_metrics, runs=runs, validation=validation,
                        design=des, reference={**ref_info, "design": des_kind},
                        notes=tuple(notes), intervals=intervals, validation_interval=vci,
                        heldout_error=heldout)


def prediction_intervals(log: ServoLog, profile: MachineProfile, des: ControllerDesign,
                         controllers: Sequence[str], *, n_draws: int = 12, seed: int = 0,
                         validation: tuple[str, ControllerDesign] | None = None,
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

    Returns
    -------
    intervals : dict controller -> metric -> [lo, hi] or None
    validation_interval : dict metric -> [lo, hi] or None, or None
    heldout_error : dict metric -> replayed - recorded [unit of the metric], or None
    """
    from dbbkit.sim import prediction as tu
    case = replay_case(log, profile, paper=des, controller=controllers[0]
                        if controllers else "P", smooth_hz=smooth_hz)
    plants = tu.draw_plants(profile, case.plant, n_draws, seed=seed)
    names = metric_names(case.axes)
    vci = heldout = None
    rel: dict[str, float] = {}
    if validation is not None:
        vname, vdes = validation
        _, ci = tu.predict_intervals(case, vdes, profile, controller=vname, plants=plants,
                                     seed=seed)
        vci = {m: ci.get(m) for m in names}
        if recorded is not None and nominal_validation is not None:
            heldout = {m: _sub(nominal_validation.get(m), recorded.get(m)) for m in names}
            for m in names:
                r, d = recorded.get(m), heldout.get(m)
                if r and d is not None:
                    rel[m] = abs(d) / abs(r)
    out: dict[str, dict[str, list[float] | None]] = {}
    for c in controllers:
        nom, ci = tu.predict_intervals(case, des, profile, controller=c, plants=plants,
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


def _validate(log: ServoLog, vrun: ConfigurationRun, recorded: Mapping[str, float | None],
              fitted, gains: str, axes: Sequence[str], *,
              ci95: Mapping[str, list[float] | None] | None = None) -> Validation:
    sim = vrun.log
    nrmse = {}
    for a in axes:
        e_sim = sim[f"{a}_cmd"] - sim[f"{a}_fb"]
        e_rec = log[f"{a}_cmd"] - log[f"{a}_fb"]
        nrmse[a] = _nrmse(e_sim, e_rec)
    mc_rec, mc_sim = recorded.get("contour_max_um"), vrun.metrics.get("contour_max_um")
    dmax = _sub(mc_sim, mc_rec)
    drms = _sub(vrun.metrics.get("contour_rms_um"), recorded.get("contour_rms_um"))
    reasons = [f"tracking-error NRMSE on {a.upper()} is {v:.3f} > {NRMSE_MAX:g}"
               for a, v in nrmse.items() if not v <= NRMSE_MAX]
    inside = None
    iv = None if ci95 is None else ci95.get("contour_max_um")
    if dmax is not None and mc_rec is not None:
        lim = max(CONTOUR_DIFF_ABS_UM, CONTOUR_DIFF_REL * abs(mc_rec))
        # with an interval, the difference counts from its nearer end (0 inside it)
        if iv is not None:
            inside = bool(iv[0] <= mc_rec <= iv[1])
            excess = 0.0 if inside else min(abs(mc_rec - iv[0]), abs(mc_rec - iv[1]))
            if excess > lim:
                reasons.append(f"max contour error recorded {mc_rec:.2f} um lies "
                               f"{excess:.2f} um outside the replay's 95 % interval "
                               f"[{iv[0]:.2f}, {iv[1]:.2f}] um (> {lim:.2f} um)")
        elif abs(dmax) > lim:
            reasons.append(f"max contour error replayed {mc_sim:.2f} um vs recorded "
                           f"{mc_rec:.2f} um (difference {dmax:+.2f} um > {lim:.2f} um)")
    return Validation(controller=vrun.controller, gains=gains, fitted_gains=fitted,
                      nrmse=nrmse, max_contour_recorded_um=mc_rec,
                      max_contour_replayed_um=mc_sim, max_contour_diff_um=dmax,
                      rms_contour_diff_um=drms, ok=not reasons, reasons=tuple(reasons),
                      run=vrun, metrics_ci95=None if ci95 is None else dict(ci95),
                      recorded_within_ci95=inside)


# ---- comparison.json ----------------------------------------------------------------------
def slug(controller: str) -> str:
    """File-name form of a configuration (``P+ZPETC`` -> ``P-ZPETC``)."""
    return controller.replace("+", "-")


def comparison_entry(result: ReplayResult, files: Mapping[str, Mapping[str, str]] | None = None
                     ) -> dict[str, Any]:
    """The ``logs[]`` entry of comparison.json for one replay (module docstring)."""
    files = files or {}
    base = result.recorded_metrics
    vbase = result.validation.run.metrics if result.validation is not None else None
    confs = {}
    for c, r in result.runs.items():
        confs[c] = {"metrics": dict(r.metrics),
                    "metrics_ci95": {m: (result.intervals.get(c) or {}).get(m)
                                     for m in r.metrics} if result.intervals else None,
                    "improvement_percent": _improvements(base, r.metrics),
                    "improvement_vs_replayed_percent": _improvements(vbase, r.metrics)
                    if vbase is not None else None,
                    "files": dict(files.get(c, {}))}
    val = None
    if result.validation is not None:
        val = {**result.validation.to_json(), "files": dict(files.get("__validation__", {}))}
    src = result.source
    return {"name": result.name, "path": src.source_path,
            "sha256": src.sha256 or sha256_file(src.source_path),
            "samples": src.n_samples, "metadata": src.metadata.to_mapping(),
            "recorded_controller": result.recorded_controller,
            "reference": dict(result.reference), "recorded": base, "validation": val,
            "heldout_error": None if result.heldout_error is None else
            dict(result.heldout_error),
            "configurations": confs, "notes": list(result.notes)}


def build_comparison(results: Sequence[ReplayResult], profile: MachineProfile, *,
                     files: Sequence[Mapping[str, Mapping[str, str]]] | None = None,
                     design_kind: str | None = None) -> dict[str, Any]:
    """The whole comparison.json object for a set of replays (module docstring)."""
    from dbbkit import __version__
    from dbbkit.sim.tables import paper_tables
    axes = sorted({a for r in results for a in r.source.axes if a in r.design.axes},
                  key=AXES.index)
    controllers = list(dict.fromkeys(c for r in results for c in r.runs))
    entries = [comparison_entry(r, None if files is None else files[i])
               for i, r in enumerate(results)]
    out = {"dbbkit_replay": REPLAY_VERSION, "dbbkit_version": __version__,
           "profile": {"machine": profile.machine, "sample_period_s": profile.sample_period_s,
                       "lead_mm": profile.lead_mm},
           "design": design_kind or (results[0].reference.get("design") if results else None),
           "controllers": controllers, "metrics": metric_names(axes or ("x", "y")),
           "baseline": "recorded", "conventions": dict(CONVENTIONS),
           "validation_thresholds": {"nrmse_max": NRMSE_MAX,
                                     "contour_diff_abs_um": CONTOUR_DIFF_ABS_UM,
                                     "contour_diff_rel": CONTOUR_DIFF_REL},
           "logs": entries}
    out["tables"] = paper_tables(out)
    return json_safe(out)


# ---- folder output --------------------------------------------------------------------------
def _stems(logs: Sequence[ServoLog]) -> list[str]:
    stems, seen = [], {}
    for k, lg in enumerate(logs):
        s = Path(lg.source_path).stem if lg.source_path else f"log{k}"
        n = seen.get(s, 0)
        seen[s] = n + 1
        stems.append(s if n == 0 else f"{s}_{n + 1}")
    return stems


def _replay_one(args: tuple) -> "ReplayResult":
    log, profile, controllers, kwargs = args
    return replay(log, profile, controllers, **kwargs)


def _replay_in_worker(args: tuple) -> "ReplayResult":
    from dbbkit._blas import single_threaded_blas
    with single_threaded_blas():
        return _replay_one(args)


def _replay_all(logs: Sequence[ServoLog], profile: MachineProfile,
                controllers: Sequence[str] | None, *, jobs: int | None,
                **kwargs: Any) -> list["ReplayResult"]:
    """:func:`replay` of every log, in ``jobs`` worker processes when that is > 1."""
    n = (os.cpu_count() or 1) if jobs is None else max(1, int(jobs))
    n = min(n, len(logs))
    tasks = [(lg, profile, controllers, kwargs) for lg in logs]
    if n <= 1:
        return [_replay_one(t) for t in tasks]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    with ProcessPoolExecutor(max_workers=n,
                             mp_context=multiprocessing.get_context("fork")) as pool:
        return list(pool.map(_replay_in_worker, tasks))


def replay_to_folder(logs: ServoLog | Sequence[ServoLog], profile: MachineProfile,
                     outdir: str | os.PathLike, *, controllers: Sequence[str] | None = None,
                     force: bool = False, design: ControllerDesign | str | None = None,
                     seed: int = 0, smooth_hz: float | None = None,
                     jobs: int | None = 1, n_draws: int = 12,
                     written: dict[Path, tuple[Any, str | None]] | None = None
                     ) -> dict[str, Any]:
    """Replay every log and write the outputs into ``outdir`` (what ``dbbkit replay`` does).

    Parameters
    ----------
    logs : ServoLog or sequence of ServoLog
        Recorded tests with commands (``a_cmd``).
    profile : MachineProfile
        The identified machine.
    outdir : str or path-like
        The folder to write (created if absent).
    controllers : sequence of str, optional
        Configurations to replay (default: the six of DESIGN.md).
    force : bool
        Overwrite existing outputs.
    design : ControllerDesign or str, optional
        As :func:`replay`.
    seed : int
        Noise seed of the simulated plant.
    smooth_hz : float, optional
        Low-pass cut-off for a quantised command [Hz] (default: automatic).
    jobs : int or None
        Worker processes (see below).
    written : dict, optional
        Receives what was written (see below).

    ``jobs`` replays that many logs at once in worker processes (``None``: one per core);
    the results are the same as with ``jobs=1``. ``n_draws`` plant draws give every metric
    its 95 % prediction interval (:func:`prediction_intervals`; 0 = none).

    Writes per log (``<stem>/``) and configuration the simulated log (``<slug>.mcap``) and
    its analysis (``<slug>.json``, DESIGN.md keys), the validation run
    (``recorded-<slug>.*``), and ``OUTDIR/comparison.json`` (module docstring), every file
    atomically (:mod:`dbbkit._io`).

    ``written``, when given, receives for every file written ``path -> (object, sha256)``:
    the simulated :class:`ServoLog` (sha256 None), the run's analysis object, and the
    comparison dict (sha256 of the JSON text), so that a caller (the main job's report)
    uses them without reading the folder back.

    Returns
    -------
    dict
        The comparison.json object.

    Raises
    ------
    OutputError
        An output exists and ``force`` is False (checked for every file before anything is
        written), or the folder cannot be created.
    SimulationError, DesignError
        As :func:`replay`.
    """
    from dbbkit._io import check_writable, sha256_text, write_text
    from dbbkit.errors import OutputError
    from dbbkit.log.registry import write_log

    if isinstance(logs, ServoLog):
        logs = [logs]
    logs = list(logs)
    if not logs:
        raise SimulationError("no logs to replay", field="logs")
    out = Path(outdir)
    if out.exists() and not out.is_dir():
        raise OutputError("output must be a folder", path=out)
    if not force:   # fail before the (slow) replays when the planned outputs exist
        names = [parse_controller(c)[0] for c in (controllers or CONFIGURATIONS)]
        planned = [out / "comparison.json"]
        for stem, lg in zip(_stems(logs), logs):
            try:
                rec = [parse_controller(lg.metadata.controller or "")[0]]
            except DbbkitError:
                rec = []
            for base in [slug(c) for c in names] + [f"recorded-{slug(c)}" for c in rec]:
                planned += [out / stem / f"{base}.mcap", out / stem / f"{base}.json"]
        for p in planned:
            if p.exists():
                raise OutputError("output already exists; pass --force (force=True) to "
                                  "overwrite", path=p)
    results = _replay_all(logs, profile, controllers, design=design, seed=seed,
                          smooth_hz=smooth_hz, jobs=jobs, n_draws=n_draws)
    plan: list[tuple[Path, Any]] = []          # (path, ServoLog or text)
    objects: dict[Path, Any] = {}               # what a JSON text of the plan encodes
    files: list[dict[str, dict[str, str]]] = []
    for stem, r in zip(_stems(logs), results):
        fmap: dict[str, dict[str, str]] = {}
        runs = list(r.runs.values())
        keys = list(r.runs)
        if r.validation is not None:
            runs.append(r.validation.run)
            keys.append("__validation__")
        for key, run in zip(keys, runs):
            base = ("recorded-" if key == "__validation__" else "") + slug(run.controller)
            rel_log, rel_json = f"{stem}/{base}.mcap", f"{stem}/{base}.json"
            fmap[key] = {"log": rel_log, "analysis": rel_json}
            plan.append((out / rel_log, run.log))
            objects[out / rel_json] = run.analysis
            plan.append((out / rel_json, json.dumps(run.analysis.to_json(), indent=1,
                                                    allow_nan=False) + "\n"))
        files.append(fmap)
    comparison = build_comparison(results, profile, files=files)
    plan.append((out / "comparison.json", json.dumps(comparison, indent=1, allow_nan=False)
                 + "\n"))
    objects[out / "comparison.json"] = comparison
    if not force:
        for p, _ in plan:
            if p.exists():
                raise OutputError("output already exists; pass --force (force=True) to "
                                  "overwrite", path=p)
    try:
        for d in sorted({p.parent for p, _ in plan}):
            d.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create the folder: {exc.strerror or exc}", path=out) from None
    for p, what in plan:
        check_writable(p, force=force)
        if isinstance(what, ServoLog):
            write_log(what, p, force=force)
        else:
            write_text(p, what, force=force)
        if written is not None:
            written[p] = ((what, None) if isinstance(what, ServoLog)
                          else (objects.get(p), sha256_text(what)))
    return comparison


# ---- fast replays (tuner, prediction intervals) -----------------------------------------
def noise_levels(log: ServoLog, axes: Sequence[str], quantum_mm: float
                 ) -> tuple[dict[str, float], dict[str, float]]:
    """Feedback [mm] and velocity [rpm] measurement noise of a recording per axis.

    The spread at standstill (samples where the command holds still for the first
    dwell, at least 20 of them), floored by the quantisation noise ``q / sqrt(12)`` of the
    signal's quantum (the encoder count; the recorder's velocity step).
    """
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


def replay_case(log: ServoLog, profile: MachineProfile, *, paper: ControllerDesign | None = None,
              controller: str = FULL, smooth_hz: float | None = None) -> ReplayCase:
    """Prepare one recorded test for fast replays (module docstring).

    Raises
    ------
    SimulationError
        As :func:`dbbkit.sim.replay.replay` (no commands, sample period or lead mismatch).
    """
    from dbbkit.dbb.analyze import analyze_details
    from dbbkit.sim import trajectories as tr
    from dbbkit.sim.prediction import ReplayCase

    name = _log_name(log)
    cmd_axes = _check_inputs(log, profile, name)
    axes = tuple(a for a in cmd_axes if a in profile.axes)
    if len(axes) < 2:
        raise SimulationError("tuning needs a test in a plane (two axes of the profile)",
                              path=name, field="axes")
    reference, _ = prepare_reference(log, axes, smooth_hz=smooth_hz)
    plant, quantum = _plant(profile, log, axes)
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
    if path is None:
        raise SimulationError("fast replays need a circle, line or path test", path=name)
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
