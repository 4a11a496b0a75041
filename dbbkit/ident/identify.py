"""Identify a machine from logs: ARX velocity models, friction, drive -> machine profile.

:func:`identify` is ``dbbkit identify`` as a library call. Each log is classified by its
``test`` metadata (``sweep`` -> friction; ``prbs``/``chirp`` -> ARX; ``circle``, ``line``,
``path`` -> not used, noted), or, without one, by its signals (a velocity command that
holds >= 4 steady plateaus -> sweep; one with >= 10 % of its variance above 5 Hz -> ARX).
Per axis (axes whose ``a_vcmd`` moves in the log) it fits:

* the ARX velocity model ``vcmd [rpm] -> vel [rpm]`` over all ARX logs of the axis
  (one experiment each), orders chosen by :func:`dbbkit.ident.arx.select_order` (BIC with
  the parsimony rule) unless given, means removed per experiment (``detrend=True``: a
  one-directional PRBS carries a constant Coulomb offset);
* the friction model from the plateaus of all sweep logs of the axis
  (:func:`dbbkit.ident.friction.fit_friction`);
* the drive model (inertia from current vs acceleration, P-type loop fitted to the ARX
  model; :mod:`dbbkit.ident.drive`) when the logs carry current.

Velocity is ``a_vel`` or, without it, the backward difference of ``a_fb`` scaled by the
lead (:meth:`dbbkit.log.model.ServoLog.velocity_rpm`). The lead is the ``lead_mm``
argument, else the logs' ``lead_mm`` metadata, else estimated from logs that carry both
``a_vel`` and ``a_fb`` (least squares of ``dx/dt * 60`` on ``vel``: the profile's
convention ``x[n] = x[n-1] + vel[n] lead / 60 Ts``).

Result: :func:`identify` returns an :class:`IdentificationResult` holding the
``profile`` and what the report plots, per axis :class:`AxisReport`:

* ``arx`` (:class:`ArxReport`): ``selection`` (chosen orders, ``reason``, the criteria
  table as ``candidates``: na, nb, nk, n_params, loss, fpe, aic, bic), ``model`` (the
  fitted :class:`~dbbkit.ident.arx.ArxModel`), ``fit_percent_prediction``,
  ``fit_percent_simulation``; the series of the first ARX log ``t_s``, ``measured_rpm``,
  ``simulated_rpm`` (free run from measured initial conditions); the Bode data ``f_hz``,
  ``model_mag_db``, ``model_phase_deg``, ``h1_mag_db``, ``h1_phase_deg``, ``coherence``
  (Welch H1 on the same frequencies); ``residuals`` (:class:`ResidualTest`: ``lags``,
  ``acf``, ``ccf_lags``, ``ccf``, ``bound``, verdicts);
* ``friction`` (:class:`FrictionReport`): ``plateaus`` (tuple of
  :class:`~dbbkit.ident.friction.Plateau`: ``v_mean_rpm``, ``cur_mean``, ``cur_std``...),
  ``v_curve_rpm`` and ``curves`` (model name -> torque on that grid: ``piecewise``,
  ``coulomb+viscous``, ``coulomb+viscous+stribeck``) for the paper's Fig. 8, ``fit``
  (:class:`~dbbkit.ident.friction.FrictionFit` with the comparison table);
* ``drive`` (:class:`~dbbkit.ident.profile.DriveModel` or None) and ``notes``.

:func:`dbbkit.report.text.format_identification` renders it as the CLI's summary.
"""
from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dbbkit.errors import DbbkitError, IdentificationError
from dbbkit.ident import arx as arxmod
from dbbkit.ident.arx import ArxModel, H1Estimate, OrderSelection, ResidualTest
from dbbkit.ident.drive import estimate_inertia, fit_p_loop, drive_model
from dbbkit.ident.friction import (PAPER_BOUNDS_RPM, PAPER_ORDERS, FrictionFit, Plateau,
                                   PlateauCriteria, detect_plateaus, fit_friction)
from dbbkit.ident.profile import (AxisProfile, CoulombViscousFit, CoulombViscousSide,
                                  DriveModel, FrictionCorrectionCheck, MachineProfile,
                                  VelocityModel)
from dbbkit.log.model import AXES, ServoLog

ARX_TESTS = ("prbs", "chirp")
SWEEP_TESTS = ("sweep",)
VALIDATION_TESTS = ("circle", "line", "path")
#: Signal-based classification thresholds (documented in docs/identification.md).
MIN_SWEEP_PLATEAUS = 4
MIN_HF_VARIANCE_FRACTION = 0.10
HF_SPLIT_HZ = 5.0


@dataclass(frozen=True)
class LogUse:
    """How one input log was used.

    Attributes
    ----------
    path : str
        The log's name.
    test : str or None
        Its ``test`` metadata.
    role : {'arx', 'sweep', 'unused'}
        What it was used for.
    axes : tuple of str
        The axes it was used for.
    reason : str
        Why (metadata, or what its signals showed).
    """

    path: str
    test: str | None
    role: str  # "arx", "sweep" or "unused"
    axes: tuple[str, ...]
    reason: str


@dataclass(frozen=True)
class ArxReport:
    """ARX results of one axis (see the module docstring).

    Attributes
    ----------
    selection : OrderSelection or None
        The order search (None with fixed orders).
    model : ArxModel
        The fitted velocity model ``vcmd [rpm] -> vel [rpm]``.
    na, nb, nk : int
        Its orders and delay [samples].
    reason : str
        Why these orders.
    fit_percent_prediction, fit_percent_simulation : float
        NRMSE fits of the one-step prediction and the free run [%].
    t_s : numpy.ndarray
        Time of the first ARX log [s].
    measured_rpm, simulated_rpm : numpy.ndarray
        Its measured and free-run simulated velocity [rpm].
    f_hz : numpy.ndarray
        Frequencies of the Bode data [Hz].
    model_mag_db, model_phase_deg : numpy.ndarray
        The model's magnitude [dB] and phase [deg].
    h1_mag_db, h1_phase_deg : numpy.ndarray
        The Welch H1 estimate's magnitude [dB] and phase [deg] on the same frequencies.
    coherence : numpy.ndarray
        Magnitude-squared coherence on the same frequencies.
    h1 : H1Estimate
        The H1 estimate on its own grid.
    residuals : ResidualTest
        Whiteness and independence of the residuals.
    n_experiments : int
        ARX logs fitted together.
    band : FrequencyBand or None
        95 % band of the model's response from its parameter covariance.
    """

    selection: OrderSelection | None
    model: ArxModel
    na: int
    nb: int
    nk: int
    reason: str
    fit_percent_prediction: float
    fit_percent_simulation: float
    t_s: np.ndarray
    measured_rpm: np.ndarray
    simulated_rpm: np.ndarray
    f_hz: np.ndarray
    model_mag_db: np.ndarray
    model_phase_deg: np.ndarray
    h1_mag_db: np.ndarray
    h1_phase_deg: np.ndarray
    coherence: np.ndarray
    h1: H1Estimate
    residuals: ResidualTest
    n_experiments: int
    #: 95 % band of the model's frequency response (parameter covariance), on ``f_hz``
    band: "arxmod.FrequencyBand | None" = None


@dataclass(frozen=True)
class FrictionReport:
    """Friction results of one axis (Fig. 8 data and the fits).

    Attributes
    ----------
    plateaus : tuple of Plateau
        Every plateau found (standstill ones flagged).
    v_curve_rpm : numpy.ndarray
        Velocity grid of the model curves [rpm].
    curves : mapping of str to numpy.ndarray
        Model name -> its torque on that grid (``piecewise``, ``coulomb+viscous``,
        ``coulomb+viscous+stribeck``) [torque unit].
    fit : FrictionFit
        The fits and their comparison.
    torque_unit : str
        Unit of the currents (``"A"``).
    """

    plateaus: tuple[Plateau, ...]
    v_curve_rpm: np.ndarray
    curves: Mapping[str, np.ndarray]
    fit: FrictionFit
    torque_unit: str


@dataclass(frozen=True)
class AxisReport:
    """Everything identified for one axis.

    Attributes
    ----------
    axis : str
        ``"x"``, ``"y"`` or ``"z"``.
    arx : ArxReport or None
        The velocity model (None without ARX logs).
    friction : FrictionReport or None
        The friction model (None without sweeps).
    drive : DriveModel or None
        The drive model (None without current).
    notes : tuple of str
        What the identification noticed for the axis.
    arx_apparent : ArxReport or None
        The uncorrected ARX fit when the friction-feedback correction was applied
        (:func:`validate_friction_correction`); None otherwise.
    """

    axis: str
    arx: ArxReport | None
    friction: FrictionReport | None
    drive: DriveModel | None
    notes: tuple[str, ...] = ()
    arx_apparent: ArxReport | None = None


@dataclass(frozen=True)
class IdentificationResult:
    """What :func:`identify` found (:attr:`profile`) and how (the rest, for the report).

    Attributes
    ----------
    profile : MachineProfile
        The identified machine (``profile.save(path)`` writes ``dbbkit identify``'s JSON).
    machine : str
        The profile's machine name.
    sample_period_s : float
        Common sample period of the logs [s].
    lead_mm : float
        Table travel per motor revolution [mm].
    lead_source : str
        Where the lead came from (argument, metadata...).
    logs : tuple of LogUse
        How each input log was used.
    axes : mapping of axis to AxisReport
        Fits, curves and spectra per axis (what the HTML report plots).
    notes : tuple of str
        What the identification noticed (unused logs, estimated lead...).
    """

    profile: MachineProfile
    machine: str
    sample_period_s: float
    lead_mm: float
    lead_source: str
    logs: tuple[LogUse, ...]
    axes: Mapping[str, AxisReport]
    notes: tuple[str, ...] = field(default=())


# ---- helpers ---------------------------------------------------------------------------
def _name(log: ServoLog, k: int) -> str:
    return log.source_path or f"<log {k}>"


def _moving_axes(log: ServoLog) -> tuple[str, ...]:
    return tuple(a for a in AXES if f"{a}_vcmd" in log and np.ptp(log[f"{a}_vcmd"]) > 0)


def _hf_fraction(x: np.ndarray, ts: float) -> float:
    x = x - np.mean(x)
    if x.size < 16 or not np.any(x):
        return 0.0
    p = np.abs(np.fft.rfft(x)) ** 2
    f = np.fft.rfftfreq(x.size, ts)
    return float(p[f > HF_SPLIT_HZ].sum() / max(p.sum(), 1e-300))


def _classify(log: ServoLog, k: int, criteria: PlateauCriteria) -> LogUse:
    test = log.metadata.test
    name = _name(log, k)
    axes = _moving_axes(log)
    if test in VALIDATION_TESTS:
        return LogUse(name, test, "unused", axes, f"test '{test}' is validation data, not "
                      "identification data")
    if not axes:
        return LogUse(name, test, "unused", (), "no axis has a moving velocity command "
                      "('a_vcmd')")
    if test in SWEEP_TESTS:
        return LogUse(name, test, "sweep", axes, "metadata test=sweep")
    if test in ARX_TESTS:
        return LogUse(name, test, "arx", axes, f"metadata test={test}")
    ts = log.sample_period_s
    for a in axes:
        vc = log[f"{a}_vcmd"]
        cur = log.get(f"{a}_cur")
        if cur is not None:
            try:
                v = log.velocity_rpm(a)
            except DbbkitError:
                v = None
            if v is not None:
                pl = detect_plateaus(v, cur, sample_period_s=ts, vcmd_rpm=vc, criteria=criteria)
                if sum(not p.standstill for p in pl) >= MIN_SWEEP_PLATEAUS:
                    return LogUse(name, test, "sweep", axes,
                                  f"signals: {len(pl)} steady plateaus on axis {a}")
    frac = max(_hf_fraction(log[f"{a}_vcmd"], ts) for a in axes)
    if frac >= MIN_HF_VARIANCE_FRACTION:
        return LogUse(name, test, "arx", axes, f"signals: {frac:.0%} of the velocity-command "
                      f"variance above {HF_SPLIT_HZ:g} Hz")
    return LogUse(name, test, "unused", axes, "signals: neither a sweep (plateaus) nor a "
                  f"broadband command ({frac:.0%} of the variance above {HF_SPLIT_HZ:g} Hz)")


def _common_ts(logs: Sequence[ServoLog]) -> float:
    ts = [lg.sample_period_s for lg in logs]
    if max(ts) - min(ts) > 1e-6 * min(ts):
        raise IdentificationError(
            "logs have different sample periods (" + ", ".join(f"{t * 1e3:g} ms" for t in ts)
            + "): identify one machine from logs of one sampling rate")
    return float(np.median(ts))


def _lead(logs: Sequence[ServoLog], lead_mm: float | None) -> tuple[float, str]:
    if lead_mm is not None:
        if not lead_mm > 0:
            raise IdentificationError(f"lead_mm must be > 0, got {lead_mm!r}", field="lead_mm")
        return float(lead_mm), "argument"
    leads = {float(lg.metadata.lead_mm) for lg in logs if lg.metadata.lead_mm is not None}
    if len(leads) > 1:
        raise IdentificationError(f"logs disagree on lead_mm ({sorted(leads)}); pass lead_mm",
                                  field="lead_mm")
    if leads:
        return leads.pop(), "metadata"
    num = den = 0.0
    n = 0
    for lg in logs:
        ts = lg.sample_period_s
        for a in AXES:
            if f"{a}_vel" in lg and f"{a}_fb" in lg:
                v = lg[f"{a}_vel"][1:]
                dx = np.diff(lg[f"{a}_fb"]) / ts * 60.0
                num += float(v @ dx)
                den += float(v @ v)
                n += v.size
    if den > 0 and n > 100:
        lead = num / den
        if lead > 0:
            return float(lead), f"estimated from a_fb and a_vel ({n} samples)"
    raise IdentificationError("the lead (table travel per motor revolution) is unknown: add "
                              "'lead_mm' metadata to the logs, pass lead_mm=, or record both "
                              "a_vel and a_fb", field="lead_mm")


def _velocity(log: ServoLog, axis: str, lead: float) -> np.ndarray:
    return np.asarray(log.velocity_rpm(axis, lead_mm=lead), dtype=float)


#: ARX data are cut into one-directional runs faster than this (friction is smooth there).
ARX_MIN_SPEED_RPM = 5.0
#: ... and each run must last at least this long to be used.
ARX_MIN_RUN_S = 1.0
#: Passes of the friction correction (estimate V, then G_d, then V again...).
FRICTION_CORRECTION_PASSES = 3


def _motion_runs(v: np.ndarray, ts: float) -> list[tuple[int, int]]:
    """One-directional stretches with ``|v| > ARX_MIN_SPEED_RPM`` of at least ``ARX_MIN_RUN_S``.

    Coulomb friction switches sign at a reversal and sticks at standstill, which no
    linear model explains; inside such a run it is a constant (removed by detrending)
    plus the viscous part (a linear feedback, corrected by :func:`_friction_corrected`).
    """
    sign = np.where(v > ARX_MIN_SPEED_RPM, 1, np.where(v < -ARX_MIN_SPEED_RPM, -1, 0))
    edges = np.flatnonzero(np.diff(sign)) + 1
    starts = np.concatenate([[0], edges])
    stops = np.concatenate([edges, [v.size]])
    need = int(round(ARX_MIN_RUN_S / ts))
    return [(int(a), int(b)) for a, b in zip(starts, stops) if sign[a] != 0 and b - a >= need]


def _friction_torque(fr: "FrictionReport", v: np.ndarray) -> np.ndarray:
    """Friction at ``v``: the piecewise model for ``|v| >= 5`` rpm, Coulomb + viscous below
    (zero at standstill)."""
    tau = fr.fit.coulomb_viscous.torque(v)
    fast = np.abs(v) >= 5.0
    tp = fr.fit.model.torque(v[fast])
    tau[fast] = np.where(np.isfinite(tp), tp, tau[fast])
    return tau


def _friction_corrected(v: np.ndarray, fr: "FrictionReport", drive: DriveModel,
                        ts: float) -> np.ndarray:
    """``v + G_d tau_f(v)``: the velocity the command path ``V`` alone would give.

    The plant is ``vel = V vcmd - G_d tau_f(vel)`` (NOTES.md 3.1 (12)); adding the
    friction's contribution back removes the viscous feedback that otherwise makes the
    apparent model ``V / (1 + b G_d)`` (about 1-2 % low in DC gain on the paper machine).
    """
    import scipy.signal
    h0 = drive.h0_rpm_per_torque(ts)
    g, p = drive.loop_gain, drive.lag_pole
    num = [0.0, h0, -h0 * p]
    den = [1.0, -(1.0 + p), p + g * (1.0 - p)]
    return v + scipy.signal.lfilter(num, den, _friction_torque(fr, v))


def simulate_velocity_rpm(num, den, vcmd_rpm: np.ndarray, *, friction=None,
                          drive: DriveModel | None = None,
                          sample_period_s: float = 1e-3) -> np.ndarray:
    """Free-run velocity [rpm] of a velocity model from rest, optionally with friction.

    Without ``friction``: ``vel = V vcmd`` (the model alone, friction inside ``V`` or
    rejected by the drive). With ``friction`` (a callable ``tau(v_rpm)``) and ``drive``:
    ``vel = V vcmd - G_d tau_f(vel)`` (NOTES.md 3.1 (12)), the plant the replay
    simulates; ``G_d`` is strictly proper, so ``tau_f`` at sample n acts from n + 1 on.

    Parameters
    ----------
    num, den : array_like
        Velocity model ``V``, ascending powers of z^-1.
    vcmd_rpm : numpy.ndarray
        Velocity command [rpm].
    friction : callable, optional
        ``tau_f(v_rpm)`` [A].
    drive : DriveModel, optional
        The drive model giving ``G_d`` (needed with ``friction``).
    sample_period_s : float
        Sample period [s].

    Returns
    -------
    numpy.ndarray
        Velocity [rpm], ``vcmd_rpm``'s length.
    """
    import scipy.signal
    u = np.asarray(vcmd_rpm, float)
    yv = scipy.signal.lfilter(np.asarray(num, float), np.asarray(den, float), u)
    if friction is None:
        return yv
    h0 = drive.h0_rpm_per_torque(sample_period_s)
    g, p = drive.loop_gain, drive.lag_pole
    b1, b2 = h0, -h0 * p
    a1, a2 = -(1.0 + p), p + g * (1.0 - p)
    # friction on a fine table (the recursion evaluates it once per sample)
    vmax = float(np.max(np.abs(yv))) * 1.5 + 10.0
    grid = np.linspace(-vmax, vmax, 40001)
    table = np.asarray(friction(grid), float).tolist()
    dv = grid[1] - grid[0]
    lo = float(grid[0])
    last = len(table) - 2
    out = np.empty(u.size)
    yvl = yv.tolist()
    t1 = t2 = g1 = g2 = 0.0
    for n in range(u.size):
        gn = b1 * t1 + b2 * t2 - a1 * g1 - a2 * g2
        v = yvl[n] - gn
        out[n] = v
        if v == 0.0:
            tau = 0.0
        else:
            x = (v - lo) / dv
            i = min(max(int(x), 0), last)
            fr = x - i
            tau = table[i] + fr * (table[i + 1] - table[i])
        t2, t1 = t1, tau
        g2, g1 = g1, gn
    return out


def validate_friction_correction(apparent: ArxModel, corrected: ArxModel, fr: "FrictionReport",
                                 drive: DriveModel, runs, sample_period_s: float) -> dict:
    """Keep the friction-feedback correction only if it explains the recording better.

    Both candidate plants are simulated from rest over every identification log of the axis
    (``runs``: pairs of velocity command and measured velocity, rpm): the uncorrected one,
    ``vel = V_apparent vcmd`` (friction inside the identified loop or rejected by it), and
    the corrected one, ``vel = V_corrected vcmd - G_d tau_f(vel)`` (a P-type velocity loop
    with the friction inside it, :func:`simulate_velocity_rpm`). The errors are compared as
    NRMSE ``||v_sim - v|| / ||v - mean v||`` over all logs together (a sweep's plateaus
    show the Coulomb offset ``G_d(1) F_c`` that only a loop with friction inside has).

    Parameters
    ----------
    apparent : ArxModel
        The ARX model fitted to the recording as it is.
    corrected : ArxModel
        The model fitted with the friction fed back through the drive.
    fr : FrictionReport
        The axis' friction model.
    drive : DriveModel
        The axis' drive model.
    runs : sequence of (numpy.ndarray, numpy.ndarray)
        Velocity command and measured velocity [rpm] of each identification log.
    sample_period_s : float
        Sample period [s].

    Returns
    -------
    dict
        ``applied`` (bool), ``nrmse_uncorrected``, ``nrmse_corrected``, ``reason``.
    """
    ss = {"uncorrected": 0.0, "corrected": 0.0}
    den = 0.0
    fric = lambda v: _friction_torque(fr, v)  # noqa: E731
    for u, v in runs:
        v = np.asarray(v, float)
        den += float(np.sum((v - np.mean(v)) ** 2))
        s0 = simulate_velocity_rpm(apparent.num_, apparent.den_, u)
        s1 = simulate_velocity_rpm(corrected.num_, corrected.den_, u, friction=fric,
                                   drive=drive, sample_period_s=sample_period_s)
        ss["uncorrected"] += float(np.sum((s0 - v) ** 2))
        ss["corrected"] += float(np.sum((s1 - v) ** 2))
    den = max(den, 1e-300)
    e0, e1 = float(np.sqrt(ss["uncorrected"] / den)), float(np.sqrt(ss["corrected"] / den))
    applied = e1 < e0
    verdict = ("the corrected plant (friction fed back through the drive model) simulates "
               if applied else "the uncorrected model simulates ")
    reason = (verdict + f"the {len(runs)} identification log(s) better: velocity NRMSE "
              f"{min(e0, e1):.4f} against {max(e0, e1):.4f} "
              + ("(corrected vs uncorrected)" if applied else
                 "(uncorrected vs corrected; the velocity loop does not behave like a P-type "
                 "loop with the friction inside it)"))
    return {"applied": bool(applied), "nrmse_uncorrected": e0, "nrmse_corrected": e1,
            "reason": reason}


def _arx_covariance(model: ArxModel) -> dict:
    """The ARX parameter covariance for the profile: ``coef_cov`` of ``[a_1..a_na,
    b_1..b_nb]`` (``den[1:]`` and ``num[nk:nk+nb]``), ``coef_cov_order``."""
    cov = np.asarray(model.coef_cov_, float)
    return {"coef_cov": [[float(c) for c in row] for row in cov],
            "coef_cov_order": [f"a{i + 1}" for i in range(model.na)]
            + [f"b{i + 1}" for i in range(model.nb)]}


def _side(params: Mapping[str, Any]) -> CoulombViscousSide:
    """One side of a Coulomb + viscous fit as the profile's record."""
    cov = params.get("cov")
    return CoulombViscousSide(float(params["coulomb"]), float(params["viscous_per_rpm"]),
                              None if cov is None else tuple(tuple(r) for r in cov))


def _dc(model: ArxModel) -> float:
    return float(np.sum(model.num_) / np.sum(model.den_))


def _db(h: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return 20.0 * np.log10(np.abs(h))


def _arx_axis(axis: str, exps: list[tuple[np.ndarray, np.ndarray, np.ndarray]], ts: float,
              orders, criterion: str) -> ArxReport:
    us = [u for _, u, _ in exps]
    ys = [y for _, _, y in exps]
    selection = None
    if orders is None:
        selection = arxmod.select_order(us, ys, sample_time_s=ts, criterion=criterion,
                                        detrend=True)
        model = selection.model
        reason = selection.reason
    else:
        na, nb, nk = (int(o) for o in orders)
        model = ArxModel(na=na, nb=nb, nk=nk, detrend=True).fit(us, ys, sample_time_s=ts)
        reason = f"na={na}, nb={nb}, nk={nk} given by the caller"
    poles = np.roots(model.den_) if model.na else np.array([])
    if poles.size and np.max(np.abs(poles)) >= 1.0:
        raise IdentificationError(
            f"axis {axis}: the identified velocity model is unstable (pole magnitude "
            f"{np.max(np.abs(poles)):.3f}); the data do not describe a stable velocity loop "
            "(check that a_vcmd and a_vel belong to the same axis and the loop was closed)")
    h1 = arxmod.h1_estimate(us, ys, sample_time_s=ts)
    keep = h1.f_hz > 0
    f = h1.f_hz[keep]
    hm = model.freqresp(f)
    t0, u0, y0 = exps[0]
    ysim = model.simulate(u0, y0)
    band = arxmod.frequency_band(model.num_, model.den_, model.nk, model.coef_cov_, f, ts)
    return ArxReport(selection, model, model.na, model.nb, model.nk, reason,
                     model.fit_percent_prediction_, model.fit_percent_simulation_,
                     np.asarray(t0, float), y0, ysim, f, _db(hm),
                     np.degrees(np.unwrap(np.angle(hm))), _db(h1.h[keep]),
                     np.degrees(np.unwrap(np.angle(h1.h[keep]))), h1.coherence[keep], h1,
                     model.residual_test(), len(exps), band)


def _friction_axis(axis: str, sweeps: list[ServoLog], ts: float, lead: float, *, bounds,
                   orders, continuous, criteria) -> FrictionReport:
    plateaus: list[Plateau] = []
    unit = "A"
    for lg in sweeps:
        name = f"{axis}_cur"
        if name not in lg:
            raise IdentificationError(f"sweep log has no motor current '{name}': friction "
                                      "identification needs the current (torque command) on "
                                      "each plateau", path=lg.source_path, field=name)
        unit = lg.units.get(name, "A")
        v = _velocity(lg, axis, lead)
        plateaus += detect_plateaus(v, lg[name], sample_period_s=ts, vcmd_rpm=lg[f"{axis}_vcmd"],
                                    t=lg.t, criteria=criteria)
    fit = fit_friction(plateaus, bounds=bounds, orders=orders, continuous=continuous,
                       torque_unit=unit)
    vs = [p.v_mean_rpm for p in plateaus if not p.standstill]
    lo, hi = min(min(vs), -5.0), max(max(vs), 5.0)
    grid = np.unique(np.concatenate([np.linspace(lo, hi, 801), [-5.0, 5.0]]))
    grid = grid[grid != 0.0]
    curves = {"piecewise": fit.model.torque(grid),
              "coulomb+viscous": fit.coulomb_viscous.torque(grid)}
    if fit.stribeck is not None:
        curves["coulomb+viscous+stribeck"] = fit.stribeck.torque(grid)
    return FrictionReport(tuple(plateaus), grid, curves, fit, unit)


def _as_logs(logs) -> list[ServoLog]:
    if isinstance(logs, (ServoLog, str, os.PathLike)):
        logs = [logs]
    out = []
    for lg in logs:
        if isinstance(lg, ServoLog):
            out.append(lg)
        else:
            from dbbkit.log.registry import read_log
            out.append(read_log(lg))
    if not out:
        raise IdentificationError("no logs given: identification needs at least one PRBS or "
                                  "chirp log per axis (and a sweep for friction)")
    return out


# ---- main entry --------------------------------------------------------------------------
def identify(logs, *, machine: str | None = None,
             lead_mm: float | None = None, orders=None, criterion: str = "bic",
             friction_bounds: Sequence[float] = PAPER_BOUNDS_RPM,
             friction_orders: Sequence[int] = PAPER_ORDERS, continuous: bool = False,
             plateau_criteria: PlateauCriteria = PlateauCriteria()) -> IdentificationResult:
    """Identify a machine profile from identification logs (module docstring).

    Parameters
    ----------
    logs : ServoLog, path, or sequence of them
        Identification logs (sweeps, PRBS, chirps); others are noted and not used.
    machine : str, optional
        Profile name; default the logs' ``machine`` metadata, else ``'unknown'``.
    lead_mm : float, optional
        Table travel per motor revolution [mm]; overrides metadata.
    orders : (na, nb, nk) or mapping axis -> (na, nb, nk), optional
        Fixed ARX orders instead of automatic selection.
    criterion : {'bic', 'aic', 'fpe'}
        Information criterion of the ARX order selection.
    friction_bounds, friction_orders, continuous, plateau_criteria
        Passed to :func:`dbbkit.ident.friction.fit_friction` / ``detect_plateaus``.

    Returns
    -------
    IdentificationResult
        ``.profile`` is the :class:`~dbbkit.ident.profile.MachineProfile`; the other
        fields say how it was found.

    Raises
    ------
    IdentificationError
        No usable identification log, an axis with a sweep but no ARX data, poor
        excitation, no plateaus, mismatched sample periods, unknown lead.
    """
    logs = _as_logs(logs)
    ts = _common_ts(logs)
    lead, lead_source = _lead(logs, lead_mm)
    uses = [_classify(lg, k, plateau_criteria) for k, lg in enumerate(logs)]
    notes: list[str] = []
    arx_logs: dict[str, list[ServoLog]] = {}
    sweep_logs: dict[str, list[ServoLog]] = {}
    for lg, use in zip(logs, uses):
        for a in use.axes:
            if use.role == "arx":
                arx_logs.setdefault(a, []).append(lg)
            elif use.role == "sweep":
                sweep_logs.setdefault(a, []).append(lg)
        if use.role == "unused":
            notes.append(f"{use.path}: not used ({use.reason})")
    if not arx_logs:
        raise IdentificationError(
            "no PRBS or chirp log among the inputs: the velocity models need a broadband "
            "velocity-command run per axis (metadata test: prbs or chirp)")
    missing = sorted(set(sweep_logs) - set(arx_logs))
    if missing:
        raise IdentificationError(
            f"axis {', '.join(missing)} has sweep data but no PRBS/chirp log: every profile "
            "axis needs a velocity model; add a prbs or chirp run of that axis")
    axes: dict[str, AxisProfile] = {}
    reports: dict[str, AxisReport] = {}
    for a in sorted(arx_logs, key=AXES.index):
        ax_notes: list[str] = []
        fr = None
        if a in sweep_logs:
            try:
                fr = _friction_axis(a, sweep_logs[a], ts, lead, bounds=friction_bounds,
                                    orders=friction_orders, continuous=continuous,
                                    criteria=plateau_criteria)
            except IdentificationError as exc:
                paths = ", ".join(_name(lg, 0) for lg in sweep_logs[a])
                raise IdentificationError(f"axis {a}: {exc.message}",
                                          path=exc.path or paths, field=exc.field) from None
            ax_notes += list(fr.fit.notes)
        else:
            ax_notes.append(f"axis {a}: no sweep log, so no friction model")
        full = []  # (t, u, v, runs) per ARX log
        for lg in arx_logs[a]:
            v = _velocity(lg, a, lead)
            runs = _motion_runs(v, ts)
            if not runs:
                runs = [(0, v.size)]
                ax_notes.append(f"{_name(lg, 0)}: no one-directional run faster than "
                                f"{ARX_MIN_SPEED_RPM:g} rpm for {ARX_MIN_RUN_S:g} s; the whole "
                                "log is used (Coulomb friction at reversals is not linear)")
            full.append((np.asarray(lg.t, float) - float(lg.t[0]),
                         np.asarray(lg[f"{a}_vcmd"], float), v, runs))

        def experiments(vs):
            return [(t[i:j], u[i:j], vv[i:j]) for (t, u, _, runs), vv in zip(full, vs)
                    for i, j in runs]

        ax_orders = orders.get(a) if isinstance(orders, Mapping) else orders

        def fit_arx(vs):
            try:
                return _arx_axis(a, experiments(vs), ts, ax_orders, criterion)
            except IdentificationError as exc:
                paths = ", ".join(_name(lg, 0) for lg in arx_logs[a])
                raise IdentificationError(f"axis {a}: {exc.message}", path=paths) from None

        ar = fit_arx([f[2] for f in full])
        apparent = None
        drive = None
        correction = None
        if fr is not None:
            vel_list, cur_list = [], []
            for lg in arx_logs[a] + sweep_logs.get(a, []):
                if f"{a}_cur" in lg:
                    vel_list.append(_velocity(lg, a, lead))
                    cur_list.append(np.asarray(lg[f"{a}_cur"], float))
            try:
                inertia = estimate_inertia(vel_list, cur_list, fr.fit.model.torque,
                                           sample_period_s=ts)
                loop = fit_p_loop(ar.model.num_, ar.model.den_, sample_period_s=ts)
                drive = drive_model(inertia, loop)
                apparent, apparent_drive = ar, drive
                for _ in range(FRICTION_CORRECTION_PASSES):
                    ar = fit_arx([_friction_corrected(f[2], fr, drive, ts) for f in full])
                    loop = fit_p_loop(ar.model.num_, ar.model.den_, sample_period_s=ts)
                    drive = drive_model(inertia, loop)
                check = validate_friction_correction(
                    apparent.model, ar.model, fr, drive,
                    [(np.asarray(lg[f"{a}_vcmd"], float), _velocity(lg, a, lead))
                     for lg in arx_logs[a] + sweep_logs.get(a, [])], ts)
                correction = check
                if check["applied"]:
                    ax_notes.append(
                        f"axis {a}: velocity model corrected for the viscous friction feedback "
                        f"(apparent ARX DC gain {_dc(apparent.model):.4f}, corrected "
                        f"{_dc(ar.model):.4f}): {check['reason']}")
                else:
                    ar, drive = apparent, apparent_drive
                    loop = fit_p_loop(ar.model.num_, ar.model.den_, sample_period_s=ts)
                    apparent = None
                    ax_notes.append(f"axis {a}: velocity model NOT corrected for friction "
                                    f"feedback: {check['reason']}")
                if loop.max_error > 0.05:
                    ax_notes.append(f"axis {a}: the P-type drive loop explains the velocity "
                                    f"model only to {loop.max_error:.3f} below "
                                    f"{loop.f_max_hz:g} Hz")
            except IdentificationError as exc:
                ax_notes.append(f"axis {a}: no drive model and no friction correction of the "
                                f"velocity model ({exc.message})")
        else:
            ax_notes.append(f"axis {a}: no drive model (needs the friction model and current); "
                            "the velocity model includes the friction's viscous feedback")
        rt = ar.residuals
        cov = _arx_covariance(ar.model)
        vm = VelocityModel(tuple(float(c) for c in ar.model.num_),
                           tuple(float(c) for c in ar.model.den_), int(ar.nk),
                           float(round(ar.fit_percent_simulation, 4)), "vcmd", "vel",
                           na=ar.na, nb=ar.nb, nk=ar.nk,
                           fit_percent_prediction=float(round(ar.fit_percent_prediction, 4)),
                           order_selection=ar.reason, residuals_white=rt.white,
                           residuals_independent_of_input=rt.independent,
                           friction_corrected=apparent is not None,
                           friction_correction=(None if correction is None else
                                                FrictionCorrectionCheck(**correction)),
                           coef_cov=tuple(tuple(r) for r in cov["coef_cov"]),
                           coef_cov_order=tuple(cov["coef_cov_order"]))
        cvfit = None
        if fr is not None:
            cv = fr.fit.coulomb_viscous
            cvfit = CoulombViscousFit(_side(cv.positive), _side(cv.negative), cv.rms_residual)
        axes[a] = AxisProfile(vm, None if fr is None else fr.fit.model, drive,
                              friction_coulomb_viscous=cvfit)
        reports[a] = AxisReport(a, ar, fr, drive, tuple(ax_notes), apparent)
    names = {lg.metadata.machine for lg in logs if lg.metadata.machine}
    mname = machine or (names.pop() if len(names) == 1 else "unknown")
    profile = MachineProfile(mname, ts, lead, axes, identified_from=tuple(
        u.path for u in uses if u.role != "unused"))
    return IdentificationResult(profile, mname, ts, lead, lead_source, tuple(uses), reports,
                                tuple(notes))
