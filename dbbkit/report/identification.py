"""Identification section: friction (paper Fig. 8), ARX fit, Bode beside H1, residual tests.

From identification logs in the inputs (``test`` = sweep, prbs, chirp) the
section runs :func:`dbbkit.ident.identify.identify` and plots its
:class:`~dbbkit.ident.identify.IdentificationResult`. Without
such logs but with a machine profile, it shows the profile's models: the
friction curve and the velocity model's frequency response.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from dbbkit.errors import DbbkitError
from dbbkit.report import plots
from dbbkit.report.records import Cell, FigureBlock, Paragraph, Section, Table, fmt_num


def _friction_panel(axis: str, fr: Any) -> plots.FrictionPanel:
    pl = [p for p in fr.plateaus if not getattr(p, "standstill", False)]
    curves = dict(fr.curves)
    main = curves.pop("piecewise", None)
    if main is None and curves:
        main = curves.pop(next(iter(curves)))
    return plots.FrictionPanel(
        axis=axis, plateau_rpm=np.array([p.v_mean_rpm for p in pl]),
        plateau_torque=np.array([p.cur_mean for p in pl]),
        plateau_spread=np.array([p.cur_std for p in pl]),
        model_rpm=np.asarray(fr.v_curve_rpm), model_torque=np.asarray(main),
        torque_unit=getattr(fr, "torque_unit", "A"),
        other_models={k: (np.asarray(fr.v_curve_rpm), np.asarray(v)) for k, v in curves.items()})


def _poly(coef) -> str:
    """A polynomial in ascending powers of z^-1 as text ('1 − 0.33 z^-1 + ...')."""
    terms = []
    for k, c in enumerate(coef):
        c = float(c)
        if c == 0.0:
            continue
        body = f"{abs(c):.6g}" + ("" if k == 0 else f" z^-{k}")
        terms.append(("−" if c < 0 else "+", body))
    if not terms:
        return "0"
    sign, body = terms[0]
    text = ("−" if sign == "−" else "") + body
    return " ".join([text] + [f"{sg} {b}" for sg, b in terms[1:]])


def _arx_blocks(axis: str, arx: Any) -> list[Any]:
    blocks: list[Any] = []
    series = [plots.Series("measured", arx.t_s, arx.measured_rpm, "#9ca3af"),
              plots.Series(f"simulated (fit {arx.fit_percent_simulation:.1f} %)", arx.t_s,
                           arx.simulated_rpm, "#2563eb")]
    t = np.asarray(arx.t_s)
    if t.size > 4000:  # show the first 2 s in detail: the whole run is a blur at this scale
        keep = t <= t[0] + 2.0
        series = [plots.Series(s.label, np.asarray(s.x)[keep], np.asarray(s.y)[keep], s.color)
                  for s in series]
    blocks.append(FigureBlock(plots.signals_vs_time(
        {"velocity": series}, ylabel="[rpm]",
        title=f"{axis.upper()} axis: ARX free-run simulation against measurement",
        panel_height_in=1.8),
        caption=f"ARX(na={arx.na}, nb={arx.nb}, nk={arx.nk}); fit (NRMSE) "
                f"{arx.fit_percent_simulation:.1f} % free run, "
                f"{arx.fit_percent_prediction:.1f} % one-step prediction. {arx.reason}",
        width="full"))
    f = np.asarray(arx.f_hz)
    model = 10 ** (np.asarray(arx.model_mag_db) / 20) * np.exp(1j * np.radians(arx.model_phase_deg))
    h1 = 10 ** (np.asarray(arx.h1_mag_db) / 20) * np.exp(1j * np.radians(arx.h1_phase_deg))
    blocks.append(FigureBlock(plots.bode_with_h1(
        f, model, f_h1_hz=f, h1=h1, coherence=np.asarray(arx.coherence),
        title=f"{axis.upper()} axis: velocity loop, model and H1",
        band=getattr(arx, "band", None)),
        caption="Bode magnitude and phase of the ARX model with its 95 % band (Gaussian "
                "draws of the parameters from their covariance) beside the nonparametric H1 "
                "estimate (Welch), with the coherence." + _band_text(arx), width="half"))
    r = arx.residuals
    blocks.append(FigureBlock(plots.correlation_test(
        np.asarray(r.lags), {"residual ACF": (np.asarray(r.acf), float(r.bound)),
                             "residual–input CCF": (np.asarray(r.ccf), float(r.bound))},
        title=f"{axis.upper()} axis: residual tests"),
        caption=f"{r.verdict or ''} Ljung–Box p = {r.ljung_box_p:.3g}.".strip(),
        width="half"))
    return blocks


def _band_text(arx: Any) -> str:
    b = getattr(arx, "band", None)
    if b is None or not getattr(b, "n_draws", 0):
        return ""
    f = np.asarray(b.f_hz)
    parts = [f"{fq:g} Hz ±{100 * float(np.interp(fq, f, b.rel_halfwidth)):.2g} %"
             for fq in (10.0, 100.0) if f[0] <= fq <= f[-1]]
    return (" Band half-width: " + ", ".join(parts) + ".") if parts else ""


def _report_sections(report: Any) -> list[Section]:
    sec = Section("Identification")
    uses = [[Cell(u.path), Cell(u.test or "—"), Cell(u.role), Cell(", ".join(u.axes)),
             Cell(u.reason)] for u in report.logs]
    sec.blocks.append(Table(["log", "test", "used for", "axes", "why"], uses,
                            caption=f"Identification logs · lead {report.lead_mm:g} mm "
                                    f"({report.lead_source}), Ts {report.sample_period_s:g} s"))
    panels = [_friction_panel(a, ax.friction) for a, ax in report.axes.items()
              if ax.friction is not None]
    if panels:
        sec.blocks.append(FigureBlock(plots.friction_fit(
            panels, title="Friction: steady-state plateaus and fitted models"
                          + (" (paper Fig. 8)" if report.machine == "paper-vmc" else "")),
            caption="Mean motor current on each steady constant-velocity plateau (± its "
                    "standard deviation) with the fitted piecewise polynomial model and the "
                    "Coulomb + viscous (+ Stribeck) alternatives.", width="full"))
    rows = []
    for a, ax in report.axes.items():
        arx = ax.arx
        if arx is not None:
            rows.append([Cell(a.upper()), Cell(f"ARX({arx.na},{arx.nb},{arx.nk})"),
                         Cell(fmt_num(arx.fit_percent_simulation), numeric=True),
                         Cell(fmt_num(arx.fit_percent_prediction), numeric=True),
                         Cell(getattr(arx.residuals, "verdict", "") or "")])
    if rows:
        sec.blocks.append(Table(["axis", "model", "free-run fit [%]", "prediction fit [%]",
                                 "residual tests"], rows, caption="Velocity-loop models"))
    for a, ax in report.axes.items():
        if ax.arx is not None:
            sec.blocks.extend(_arx_blocks(a, ax.arx))
        for note in ax.notes:
            sec.blocks.append(Paragraph(f"{a.upper()}: {note}", kind="note"))
    for note in report.notes:
        sec.blocks.append(Paragraph(str(note), kind="note"))
    return [sec]


def _profile_sections(path, profile: Any) -> list[Section]:
    from dbbkit.ident.arx import freqresp
    sec = Section(f"Machine profile · {profile.machine}")
    name = path.name if path is not None else "the profile passed in"
    sec.blocks.append(Paragraph(f"From {name}: the identified models (no identification "
                                "logs among the inputs, so no measured data is shown).",
                                kind="note"))
    panels = []
    for a, axp in profile.axes.items():
        fr = getattr(axp, "friction", None)
        if fr is not None:
            v = np.linspace(-800, 800, 801)
            panels.append(plots.FrictionPanel(a, np.array([]), np.array([]), None, v,
                                              np.asarray(fr.torque(v)),
                                              getattr(fr, "torque_unit", "A")))
    if panels:
        sec.blocks.append(FigureBlock(plots.friction_fit(panels, title="Friction models"),
                                      width="full"))
    ts = profile.sample_period_s
    f = np.logspace(-1, np.log10(0.5 / ts), 300)
    rows = []
    for a, axp in profile.axes.items():
        vm = axp.velocity_model
        sec.blocks.append(FigureBlock(plots.bode_with_h1(
            f, freqresp(vm.num, vm.den, f, ts), title=f"{a.upper()} velocity model"),
            width="half"))
        rows.append([Cell(a.upper()), Cell(_poly(vm.num)), Cell(_poly(vm.den)),
                     Cell(fmt_num(vm.fit_percent), numeric=True)])
    sec.blocks.append(Table(["axis", "numerator", "denominator", "fit [%]"], rows,
                            caption="Velocity models V(z^-1), velocity command [rpm] → "
                                    "velocity [rpm]"))
    return [sec]


def identified_sections(logs: list) -> list[Section]:
    """Identify the machine from identification logs and build the section.

    Parameters
    ----------
    logs : list of ServoLog
        Identification runs (sweep, prbs, chirp).

    Returns
    -------
    list of Section
        The identification section (a warning section when identification fails).
    """
    from dbbkit.ident.identify import identify
    try:
        report = identify(list(logs))
    except DbbkitError as exc:
        sec = Section("Identification")
        sec.blocks.append(Paragraph(f"Identification failed: {exc}", kind="warning"))
        return [sec]
    return _report_sections(report)


def identification_sections(inp: Any, ident_logs: list, executor: Any = None) -> list:
    """The identification section of a report.

    Parameters
    ----------
    inp : Inputs
        ``inp.identification`` (an IdentificationResult, shown as it is) and
        ``inp.profiles`` (shown when there is neither an identification nor
        identification logs).
    ident_logs : list of ServoLog
        The identification runs among the report's logs: identified here when no
        identification was given.
    executor : concurrent.futures.Executor, optional
        The identification then runs as one of its tasks and the list holds a
        :class:`~concurrent.futures.Future` of the sections
        (:func:`dbbkit.report.parallel.resolve`).

    Returns
    -------
    list
        Sections (or futures of lists of sections).
    """
    from dbbkit.report.parallel import Inline
    ex = executor if executor is not None else Inline()
    if getattr(inp, "identification", None) is not None:
        # the caller identified the machine already
        return [ex.submit(_report_sections, inp.identification)]
    if ident_logs:
        return [ex.submit(identified_sections, list(ident_logs))]
    out = []
    for path, profile in inp.profiles:
        out.extend(_profile_sections(path, profile))
    return out
