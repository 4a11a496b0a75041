"""The plain-text summaries the command line prints, one function per result.

Every ``dbbkit`` command that prints a table builds it here, from the result object or its
JSON form, so the domain modules compute and this module only presents:

===============================  ====================================================
:func:`format_info`              what a file holds (``dbbkit info``)
:func:`format_summary`           an analysis: tracking, contour, ISO 230-4, diagnosis
:func:`format_feed_sweep`        the feed-sweep separation of geometry and servo
:func:`format_fusion`            the ballbar + encoder fusion section
:func:`format_identification`    the identified machine (``dbbkit identify``)
:func:`format_design`            a controller design, as the paper prints it
:func:`format_comparison`        recorded vs replayed controllers (``dbbkit replay``)
:func:`format_tuning`            a tuned design against the paper's (``dbbkit tune``)
:func:`format_batch`             a batch run (``dbbkit batch``)
===============================  ====================================================

Errors are printed in µm, times in ms or s and feeds in mm/min, as the column heads say.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from dbbkit.control.ddob import DdobFilter
from dbbkit.control.design import ControllerDesign
from dbbkit.dbb.feed_sweep import is_significant
from dbbkit.errors import excerpt
from dbbkit.ident.arx import ArxModel
from dbbkit.ident.identify import IdentificationResult

__all__ = ["format_info", "format_summary", "format_feed_sweep", "format_fusion",
           "format_identification", "format_poly", "format_design", "format_comparison",
           "format_tuning", "format_batch"]


def _dc_gain(model: ArxModel) -> float:
    return float(np.sum(model.num_) / np.sum(model.den_))


# ---- file contents (dbbkit info) -----------------------------------------------------
def format_info(info: dict[str, Any]) -> str:
    """Human-readable form of :func:`dbbkit.log.info.file_info`.

    Parameters
    ----------
    info : dict
        What ``file_info`` returned: a log's summary (samples, period, signals with units
        and ranges, timing, metadata), or what a foreign file holds (a dSPACE capture's
        signals, a MATLAB file's variables, a text file's columns).

    Returns
    -------
    str
        Lines of text; periods in ms, jitter in µs.
    """
    if isinstance(info.get("signals"), list):
        return _format_contents(info)
    if "variables" in info:
        return _format_variables(info)
    if "columns" in info:
        return _format_columns(info)
    lines = [f"{info['path']}  ({info['format']})",
             f"  samples      {info['samples']}",
             f"  period       {info['sample_period_s'] * 1e3:.6g} ms",
             f"  duration     {info['duration_s']:.6g} s",
             f"  axes         {', '.join(info['axes'])}"]
    tb = info.get("timing")
    if tb:
        lines.append(f"  jitter       max {tb['jitter_max_s'] * 1e6:.3g} us, "
                     f"RMS {tb['jitter_rms_s'] * 1e6:.3g} us; {tb['jumps']} jump(s), "
                     f"{tb['dropped_samples']} dropped sample(s)")
    lines.append("  signals")
    for name, s in info["signals"].items():
        lines.append(f"    {name:<7} [{s['unit']}]  {s['min']:.6g} .. {s['max']:.6g}")
    if info["metadata"]:
        lines.append("  metadata")
        for k, v in info["metadata"].items():
            lines.append(f"    {k:<16} {v}")
    for w in info["warnings"]:
        lines.append(f"  warning: {w}")
    return "\n".join(lines)


def _g6(v: Any) -> str:
    return "-" if v is None else f"{v:.6g}"


def _format_contents(info: dict[str, Any]) -> str:
    name = Path(info["path"]).name
    lines = [f"{info['path']}  ({info['format']}: struct '{info['variable']}', "
             f"{len(info['signals'])} signals)"]
    if info.get("sample_period_s"):
        lines.append(f"  samples      {info['samples']}, period "
                     f"{info['sample_period_s'] * 1e3:.6g} ms, duration "
                     f"{info['duration_s']:.6g} s (X.Data)")
    width = max([len(s["name"]) for s in info["signals"]] + [6])
    lines.append(f"  {'signal':<{width}}  {'unit':<6} {'samples':>8} {'min':>12} {'max':>12}")
    for s in info["signals"]:
        lines.append(f"  {s['name']:<{width}}  {s['unit'] or '-':<6} {s['samples']:>8} "
                     f"{_g6(s['min']):>12} {_g6(s['max']):>12}")
    lines.append(f"  read {name} through a map with format = \"dspace\" naming these signals "
                 f"(dbbkit info {name} --suggest-map prints a starter map)")
    return "\n".join(lines)


def _format_variables(info: dict[str, Any]) -> str:
    lines = [f"{info['path']}  (MATLAB file, not a log: {len(info['variables'])} value(s))"]
    width = max([len(v["path"]) for v in info["variables"]] + [4])
    for v in info["variables"]:
        first = ""
        if "first" in v:
            vals = ", ".join(f"{x:.6g}" for x in v["first"][:5])
            first = f"  first: {vals}" + (" (row 1)" if len(v["shape"]) == 2
                                          and min(v["shape"]) > 1 else "")
        lines.append(f"  {v['path']:<{width}}  {v['what']}{first}")
    return "\n".join(lines)


def _format_columns(info: dict[str, Any]) -> str:
    lay = info["layout"]
    delim = {"\t": "tab", "whitespace": "whitespace"}.get(lay["delimiter"],
                                                          repr(lay["delimiter"]))
    bits = [f"delimiter {delim}", f"decimal {lay['decimal']!r}",
            "header row" if lay["header"] else "no header"]
    if lay["comment"]:
        bits.append(f"comments {lay['comment']!r}")
    if lay["skip_rows"]:
        bits.append(f"{lay['skip_rows']} line(s) before the "
                    f"{'header' if lay['header'] else 'data'}")
    lines = [f"{info['path']}  (text, not a log: {len(info['columns'])} columns, "
             f"{info['rows']} rows; {', '.join(bits)}; data from line "
             f"{lay['first_data_line']})"]
    for c in info["columns"]:
        name = excerpt(c["name"], 30) if c["name"] is not None else "-"
        vals = ", ".join(f"{x:.6g}" for x in c["first"][:5])
        lines.append(f"  column {c['column']:<3} {name:<24} {vals}"
                     f"{'  (increasing)' if c['increasing'] else ''}")
    return "\n".join(lines)


# ---- an analysis (dbbkit analyze) ----------------------------------------------------
def _f(v: Any, fmt: str = "{:.3f}") -> str:
    return "-" if v is None else fmt.format(v)


def format_summary(result: Any) -> str:
    """A compact table of one analysis result (or a list of them) for stdout.

    Parameters
    ----------
    result : CircleAnalysis, PathAnalysis, their JSON dict, or a list of these

    Returns
    -------
    str
        Lines of text, errors in µm.
    """
    if isinstance(result, list):
        return "\n\n".join(format_summary(r) for r in result)
    if hasattr(result, "to_json"):
        result = result.to_json()
    lines = []
    for e in result["logs"]:
        md = e.get("metadata", {})
        bits = [f"{k}={md[k]}" for k in ("machine", "controller", "test", "feed_mm_min",
                                         "radius_mm", "direction") if k in md]
        lines.append(f"log {e['path']}: {e['samples']} samples" + (f" ({', '.join(bits)})"
                                                                    if bits else ""))
    lines.append(f"{'metric':<28}{'max um':>12}{'rms um':>12}")
    for a, v in result["tracking_um"].items():
        lines.append(f"{'tracking error ' + a:<28}{_f(v['max']):>12}{_f(v['rms']):>12}")
    c = result["contour_um"]
    lines.append(f"{'contour error (' + (c['path'] or 'n/a') + ')':<28}{_f(c['max']):>12}"
                 f"{_f(c['rms']):>12}")
    circ = result.get("circle")
    if circ:
        iso_b = result.get("iso230_4", {})
        lines.append(f"{iso_b.get('edition', 'ISO 230-4')} circle R {circ['radius_mm']:g} mm, "
                     f"F {circ['feed_mm_min']:.6g} mm/min"
                     + (" [partial arc]" if circ.get("partial_arc") else "")
                     + (" [Annex E feedback test]" if iso_b.get("annex_e_feedback_test") else ""))
        ds = circ["directions"]
        lines.append(f"{'':<28}" + "".join(f"{d:>12}" for d in ds))
        for key, label in (("G_lsc_um", "G (LSC) um"), ("G_mz_um", "G (min zone) um"),
                           ("F_max_um", "F max um"), ("F_min_um", "F min um")):
            lines.append(f"{label:<28}" + "".join(f"{_f(circ[key][d]):>12}" for d in ds))
        for key, label in (("G_b_um", "G(b) um"), ("H_um", "H um"), ("D_um", "D um")):
            lines.append(f"{label:<28}{_f(circ[key]):>12}")
        cu = circ.get("uncertainty") or {}
        if cu:
            lines.append("95 % intervals (AR-sieve bootstrap: repeat tests under this noise)")
            for key, label in (("G_lsc_um", "G (LSC)"), ("G_mz_um", "G (min zone)"),
                               ("F_max_um", "F max"), ("F_min_um", "F min")):
                per = cu.get(key) or {}
                lines.append(f"  {label:<26}" + "".join(
                    f"{_ci(per.get(d)):>20}" for d in ds))
            for key, label in (("G_b_um", "G(b)"), ("H_um", "H"), ("D_um", "D")):
                if cu.get(key):
                    lines.append(f"  {label:<26}{_ci(cu[key]):>20}")
    dg = result.get("diagnosis")
    if dg:
        lines.append("diagnosis (95 % intervals; * = significant, family-wise 5 %)")
        lines.extend(_diagnosis_lines(dg))
    for note in result.get("notes", []):
        lines.append(f"note: {note}")
    return "\n".join(lines)


def _ci(unc: Any) -> str:
    """'[lo, hi]' of an uncertainty entry, or '-'."""
    if not isinstance(unc, dict) or not unc.get("ci95"):
        return "-"
    lo, hi = unc["ci95"]
    return f"[{lo:.3f}, {hi:.3f}]"


def _pm(value: Any, unc: Any, fmt: str) -> str:
    """'v +- h *' (h the 95 % half-width, * when significant) or 'v' or '-'."""
    if value is None:
        return "-"
    text = fmt.format(value)
    if isinstance(unc, dict) and unc.get("ci95"):
        lo, hi = unc["ci95"]
        text += " +- " + fmt.format((hi - lo) / 2)
    if isinstance(unc, dict) and "significant" in unc:
        text += " *" if unc["significant"] else "  "
    return text


def _diagnosis_lines(dg: dict[str, Any]) -> list[str]:
    """Diagnosis rows of :func:`format_summary`: value +- half-width, significance,
    "not observable (why)" for the sources the log cannot see."""
    u = dg.get("uncertainty") or {}
    why = dg.get("not_observable") or {}
    obs = dg.get("observable", {})
    out = []

    def row(label: str, key: str, fmt: str = "{:.3f}", src: str | None = None,
            axes=("x", "y")) -> None:
        src = src or key.rsplit("_", 1)[0]
        val, unc = dg.get(key), u.get(key)
        if isinstance(val, dict):
            cells = []
            for a in axes:
                reason = why.get(f"{src}_{a}") or why.get(src)
                cells.append(f"not observable ({reason})" if val.get(a) is None and reason
                             else _pm(val.get(a), (unc or {}).get(a), fmt))
            out.append(f"  {label:<26}" + "".join(f"{c:>22}" for c in cells))
        else:
            reason = why.get(src)
            cell = (f"not observable ({reason})" if val is None and reason
                    else _pm(val, unc, fmt))
            out.append(f"  {label:<26}{cell:>22}")
    row("backlash x / y um", "backlash_um", src="backlash")
    if not obs.get("backlash", True):
        out[-1] += "  (servo lost motion: the encoder cannot see mechanical backlash)"
    row("reversal spike x / y um", "reversal_spike_um", src="reversal_spike")
    row("centre offset x / y um", "center_offset_um", src="center_offset")
    if dg.get("sin2theta_um") is not None:
        row("sin 2theta (one dir.) um", "sin2theta_um", src="squareness_or_servo_mismatch")
    else:
        row("servo mismatch ms", "servo_mismatch_ms", "{:.4f}", src="servo_mismatch")
        row("squareness urad", "squareness_urad", "{:.2f}", src="squareness")
    row("scale mismatch ppm", "scale_mismatch_ppm", "{:.2f}", src="scale_mismatch")
    row("cyclic error x / y um", "cyclic_error_um", src="cyclic_error")
    vib = dg.get("vibration") or {}
    vu = (u.get("vibration") or {})
    if vib.get("frequency_hz") is not None:
        f = _pm(vib["frequency_hz"], {"ci95": (vu.get("frequency_hz") or {}).get("ci95")},
                "{:.3f}")
        a = _pm(vib.get("amplitude_um"), vu.get("amplitude_um"), "{:.3f}")
        kind = vib.get("kind") or "vibration"
        out.append(f"  {'vibration Hz / um':<26}{f:>22}{a:>22}  ({kind})")
    else:
        out.append(f"  {'vibration':<26}{'none found':>22}")
    if dg.get("periodic_residual") and dg["periodic_residual"] not in ("vibration",):
        out.append(f"  periodic residual: {dg['periodic_residual']}")
    contrib = dg.get("contributions") or []
    if contrib:
        out.append("  contributions to G (G after removing the source):")
        for c_ in contrib[:6]:
            out.append(f"    {c_['source']:<24}{_f(c_['percent'], '{:.1f}'):>8} %"
                       f"{_f(c_['G_after_um']):>12} um")
    return out


# ---- a feed sweep --------------------------------------------------------------------
def format_feed_sweep(sweep: Mapping[str, Any]) -> str:
    """A compact text table of a feed sweep.

    Parameters
    ----------
    sweep : mapping
        The ``feed_sweep`` JSON section (:func:`dbbkit.dbb.feed_sweep.feed_sweep`).

    Returns
    -------
    str
        Static and dynamic figures with 95 % half-widths (``*`` = significant), one line
        per feed, the geometry-vs-servo verdict.
    """
    def cell(fig) -> str:
        if not fig:
            return "-"
        if not fig.get("ci95"):
            return f"{fig['value']:.4g}"
        half = (fig["ci95"][1] - fig["ci95"][0]) / 2
        sig = fig["significant"] if "significant" in fig else is_significant(fig)
        return f"{fig['value']:.4g} +- {half:.2g}" + (" *" if sig else "")
    lines = ["feed sweep: F " + ", ".join(f"{f:g}" for f in sweep["feeds_mm_min"])
             + " mm/min (95 % intervals; * = significant: per feed as diagnosed, joint "
             "figures when the interval excludes 0)"]
    st, dy = sweep["static"], sweep["dynamic"]
    for key, label in (("center_offset_um", "centre offset x / y um"),
                       ("backlash_um", "backlash x / y um"),
                       ("cyclic_error_um", "cyclic error x / y um")):
        v = st.get(key) or {}
        lines.append(f"  static {label:<28}{cell(v.get('x')):>22} {cell(v.get('y')):>22}")
    for key, label in (("squareness_urad", "squareness urad"),
                       ("scale_mismatch_ppm", "scale mismatch ppm"),
                       ("radius_change_um", "radius change (F->0) um")):
        lines.append(f"  static {label:<28}{cell(st.get(key)):>22}")
    lines.append(f"  dynamic {'servo mismatch ms':<27}{cell(dy.get('servo_mismatch_ms')):>22}")
    lines.append(f"  dynamic {'radius change um/(m/min)^2':<27}"
                 f"{cell(dy.get('radius_change_um_per_mpm2')):>22}")
    for p in sweep["per_feed"]:
        vib = p.get("vibration") or {}
        sp = p.get("reversal_spike_um") or {}
        vtxt = (f"vibration {cell(vib.get('frequency_hz'))} Hz {cell(vib.get('amplitude_um'))}"
                f" um" if vib.get("frequency_hz") else "no vibration")
        lines.append(f"  F {p['feed_mm_min']:>7g}: spikes x {cell(sp.get('x'))}, "
                     f"y {cell(sp.get('y'))} um; {vtxt}")
    per = sweep.get("periodic_residual")
    if per:
        lines.append(f"  periodic residual across feeds: {per['kind']}")
    lines.append("  " + sweep["verdict"])
    return "\n".join(lines)


# ---- ballbar + encoder fusion --------------------------------------------------------
def format_fusion(fusion: dict[str, Any]) -> str:
    """A compact table of the ``fusion`` JSON section for stdout.

    Parameters
    ----------
    fusion : dict
        The ``fusion`` section of a fused analysis (:mod:`dbbkit.dbb.fusion`).

    Returns
    -------
    str
        The clock offset of each encoder log [s] with its 95 % interval, the RMS
        ballbar-encoder agreement [µm], and each source with the loop it is seen in.
    """
    lines = ["fusion (ballbar + encoder log)"]
    for a in fusion["alignment"]:
        lo, hi = a["ci95"]
        lines.append(f"  clock offset {a['path'] or 'log ' + str(a['log'] + 1)} "
                     f"({','.join(a['directions'])}): {a['time_offset_s']:.6f} s "
                     f"(95 % {lo:.6f} .. {hi:.6f})")
    lines.append(f"  agreement (RMS ballbar - encoder): {_f(fusion['agreement'])} um")
    lines.append(f"  {'source':<44}{'loop':>8}{'value':>18}  unit")
    for row in fusion["sources"]:
        v = row["value"]
        text = (" / ".join(_f(x, "{:.3f}") for x in v) if isinstance(v, list)
                else _f(v, "{:.3f}"))
        lines.append(f"  {row['source']:<44}{row['loop']:>8}{text:>18}  {row['unit']}")
    return "\n".join(lines)


# ---- an identification (dbbkit identify) ---------------------------------------------
def format_identification(report: IdentificationResult) -> str:
    """Plain-text summary of an identification.

    Parameters
    ----------
    report : IdentificationResult
        What :func:`dbbkit.ident.identify.identify` returned.

    Returns
    -------
    str
        Logs used and why, ARX orders and fit %, the frequency-response band, residual
        verdicts, friction levels [the drive's torque unit] and the drive model.
    """
    lines = [f"machine {report.machine}: Ts = {report.sample_period_s * 1e3:g} ms, lead = "
             f"{report.lead_mm:g} mm ({report.lead_source})"]
    for u in report.logs:
        lines.append(f"  {u.path}: {u.role} ({u.reason})")
    for a, ar in report.axes.items():
        lines.append(f"axis {a}:")
        x = ar.arx
        if x is not None:
            lines.append(f"  velocity model ARX na={x.na} nb={x.nb} nk={x.nk} from "
                         f"{x.n_experiments} log(s): fit {x.fit_percent_simulation:.2f} % "
                         f"(simulation), {x.fit_percent_prediction:.2f} % (one-step); "
                         f"DC gain {_dc_gain(x.model):.4f}")
            lines.append(f"    order choice: {x.reason}")
            if x.band is not None and x.band.n_draws:
                b = x.band
                pts = [fq for fq in (1.0, 10.0, 50.0, 100.0) if b.f_hz[0] <= fq <= b.f_hz[-1]]
                txt = ", ".join(
                    f"{fq:g} Hz +-{100 * float(np.interp(fq, b.f_hz, b.rel_halfwidth)):.2g} % / "
                    f"+-{0.5 * float(np.interp(fq, b.f_hz, b.phase_deg_hi - b.phase_deg_lo)):.2g}"
                    " deg" for fq in pts)
                lines.append(f"    95 % band of the frequency response (parameter covariance, "
                             f"{b.n_draws} draws): {txt}")
            lines.append(f"    {x.residuals.verdict}")
        f = ar.friction
        if f is not None:
            fit = f.fit
            moving = [p for p in f.plateaus if not p.standstill]
            lines.append(f"  friction from {len(moving)} plateaus "
                         f"({min(p.v_mean_rpm for p in moving):.1f} .. "
                         f"{max(p.v_mean_rpm for p in moving):.1f} rpm, "
                         f"{len(f.plateaus) - len(moving)} standstill dropped)")
            cv = fit.coulomb_viscous
            lines.append(f"    Coulomb + viscous: +{cv.positive['coulomb']:.4f} "
                         f"{f.torque_unit} + {cv.positive['viscous_per_rpm']:.3e}/rpm v "
                         f"(v > 0), {-cv.negative['coulomb']:.4f} {f.torque_unit} + "
                         f"{cv.negative['viscous_per_rpm']:.3e}/rpm v (v < 0)")
            for r in fit.comparison:
                lines.append(f"    {r['model']:<26s} {r['n_params']:3d} params  rms "
                             f"{r['rms_residual']:.4f} {f.torque_unit}  AICc {r['aicc']:.1f}")
            lines.append(f"    lowest AICc: {fit.recommended} (the profile stores the "
                         "piecewise model)")
        if ar.drive is not None:
            d = ar.drive
            lines.append(f"  drive: J = {d.inertia_A_s2_per_rad:.3e} {f.torque_unit if f else 'A'}"
                         f"/(rad/s^2) (R^2 {_or_nan(d.inertia_r2):.2f}), "
                         f"P loop g = {d.loop_gain:.3f}, p = {d.lag_pole:.3f} (max error "
                         f"{_or_nan(d.loop_fit_max_error):.3f})")
        for n in ar.notes:
            lines.append(f"  note: {n}")
    for n in report.notes:
        lines.append(f"note: {n}")
    return "\n".join(lines)


def _or_nan(v: float | None) -> float:
    return float("nan") if v is None else float(v)


# ---- a controller design in the paper's printed form (Sect. 4.1) ---------------------
def _g(c: float, sig: int = 8) -> str:
    return f"{c:.{sig}g}"


def format_poly(c, *, start_power: int = 0, sig: int = 8, var: str = "z",
                step: int = -1) -> str:
    """A polynomial as the paper prints it: ``c[i] var^(start_power + step i)``, zeros skipped.

    Parameters
    ----------
    c : array_like
        Coefficients, in ascending powers of z^-1 by default.
    start_power : int
        The power of the first coefficient (``-3`` for ``z^-3`` ...).
    sig : int
        Significant digits.
    var : str
        The variable's name.
    step : int
        ``-1`` for polynomials in z^-1 (printed as powers of z); ``+1`` for ordinary
        polynomials ``c0 + c1 v + c2 v^2``.

    Returns
    -------
    str
        e.g. ``"0.0123 z^-1 - 0.011 z^-2"``; ``"0"`` when every coefficient is zero.
    """
    terms = []
    for i, ci in enumerate(np.asarray(c, float)):
        if ci == 0.0:
            continue
        pw = start_power + step * i
        mono = "" if pw == 0 else (var if pw == 1 else f"{var}^{pw}")
        mag = abs(ci)
        body = _g(mag, sig) if (mono == "" or mag != 1.0) else ""
        t = (body + (" " if body and mono else "") + mono) or "1"
        terms.append(("-" if ci < 0 else "+", t))
    if not terms:
        return "0"
    s = ("-" if terms[0][0] == "-" else "") + terms[0][1]
    for sign, t in terms[1:]:
        s += f" {sign} {t}"
    return s


def _ratio(num, den, sig=8) -> str:
    return f"[{format_poly(num, sig=sig)}] / [{format_poly(den, sig=sig)}]"


def format_design(d: ControllerDesign) -> str:
    """Human-readable design in the paper's Sect. 4.1 order: V, Kp, P, Z, LPF, Q, C, friction.

    Polynomials print in powers of z as the paper does (``z^-3`` ...), so a reader can
    compare line by line with the paper (NOTES.md 1 lists the printed values and fixes).

    Parameters
    ----------
    d : ControllerDesign
        What :func:`dbbkit.control.design.design` returned.

    Returns
    -------
    str
        Gains in rpm/mm and 1/s, polynomials in z^-1, cut-offs in Hz, the friction
        compensation in the drive's torque unit over the reference velocity [rpm].
    """
    L: list[str] = []
    L.append(f"dbbkit design for machine '{d.machine}' (Ts = {d.sample_period_s * 1e3:g} ms, "
             f"lead = {d.lead_mm:g} mm; ZPETC from {d.zpetc_source or '?'})")
    for name, ax in d.axes.items():
        A = name.upper()
        L.append("")
        L.append(f"--- {A} axis ---")
        pl = ax.position_loop
        L.append(f"Kp{name} = {ax.kp_rpm_per_mm:.6g} rpm/mm   (Kv = {_or_nan(ax.kv_per_s):.4f}"
                 f" 1/s; {ax.kp_rule or ''})")
        if ax.kp_paper_rpm_per_mm is not None:
            L.append(f"         paper: Kp = 0.035 vu/um = {ax.kp_paper_rpm_per_mm:.6g} rpm/mm")
        inv = ax.zpetc_inverted_loop
        if inv is not None:
            L.append(f"P{name}(z^-1) = {_ratio(inv.num, inv.den)}")
            if pl is not None:
                L.append(f"         (closed loop kp V g/(1 - z^-1 + kp V g): lag "
                         f"{pl.lag_ms:.2f} ms, largest pole {pl.max_pole_radius:.4f})")
        z = ax.zpetc
        L.append(f"ZPETC (preview {z.preview}, unacceptable zeros {z.n_unacceptable_zeros}, "
                 f"{len(z.coef)} taps, sum = {float(np.sum(z.coef)):.12g}):")
        if len(z.coef) <= 12:
            L.append(f"Z{name}(z^-1) = {format_poly(z.coef, start_power=z.preview)}")
        else:
            L.append(f"Z{name}(z^-1) = z^{z.preview} {_ratio(z.num, z.den)}")
            L.append(f"         first taps: {format_poly(z.coef[:6], start_power=z.preview)} ...")
        q = ax.ddob
        b0 = "b0 unknown" if not q.b0 else f"b0 = {q.b0:.6g}, 1/b0 = {1 / q.b0:.6g}"
        L.append(f"DDOB (cut-off {q.cutoff_hz:g} Hz, order {q.order}, {b0}, "
                 f"all-pass zeros {q.n_mirrored_zeros}):")
        L.append(f"LPF(z^-1) = {_ratio(q.lpf_num, q.lpf_den)}")
        if q.q_den is not None and q.b0:
            nbar = _nbar_of(q)
            L.append(f"Q{name}(z^-1) = (1/{q.b0:.6g}) LPF(z^-1) / [{format_poly(nbar, sig=8)}]")
            L.append("         (the paper prints Q without the 1/b0 factor, NOTES.md 1.3)")
        fc = ax.friction_comp
        if fc is not None:
            L.append(f"friction compensation [{fc.torque_unit}] on the reference velocity v "
                     f"[rpm] (joints blended over {fc.blend_rpm:g} rpm, zero below "
                     f"{fc.standstill_rpm:g} rpm):")
            for s in reversed(fc.segments):
                lo = "" if s.lo is None else f"{_g(s.lo, 6)} {'<=' if s.lo_incl else '<'} "
                hi = "" if s.hi is None else f" {'<=' if s.hi_incl else '<'} {_g(s.hi, 6)}"
                L.append(f"  tau(v) = {format_poly(s.coef, sig=6, var='v', step=1)}"
                         f",   {lo}v{hi}")
        L.append(f"VFF gain (P+VFF) = {ax.vff_gain:.6g} rpm per mm/s")
    L.append("")
    m = d.ccc_margins
    L.append(f"CCC: C = {d.ccc_gain:g} at position-error level (u = Kp (e + C Cx,y eps), "
             f"NOTES.md 1.6)")
    if m is not None:
        def num(v, spec):   # inf: no crossover
            return "inf" if v is None or v == math.inf else format(v, spec)
        L.append(f"     CETF gain margin on C {num(m.gain_margin, '.2f')} (on the normal "
                 f"gain Kp(1+C): {num(m.normal_gain_margin, '.2f')}), phase margin "
                 f"{num(m.phase_margin_deg, '.1f')} deg, low-frequency contour error x "
                 f"{num(m.lf_attenuation, '.3f')}")
    if d.kv_mismatch_percent is not None:
        L.append(f"Kv mismatch between axes: {d.kv_mismatch_percent:.2f} %")
    return "\n".join(L)


def _nbar_of(q: DdobFilter) -> np.ndarray:
    """The normalised numerator factor of Q's denominator (q_den / lpf_den), for printing."""
    from scipy.signal import deconvolve
    quot, _ = deconvolve(np.asarray(q.q_den) * (q.b0 or 1.0), np.asarray(q.lpf_den))
    return quot / quot[0]


# ---- a replay comparison (dbbkit replay) ---------------------------------------------
def _fmt(v: Any, spec: str = "{:.2f}") -> str:
    return "-" if v is None else spec.format(v)


def format_comparison(comparison: Mapping[str, Any]) -> str:
    """A compact table of a replay comparison.

    Parameters
    ----------
    comparison : mapping
        The ``comparison.json`` document of :func:`dbbkit.sim.replay.replay_to_folder`.

    Returns
    -------
    str
        Per log the recorded and predicted errors [µm], the max-contour improvement in
        both conventions ((before-after)/before and (before-after)/after), and the
        validation verdict.
    """
    lines = []
    for e in comparison.get("logs", []):
        lines.append(f"{e['name']}  (recorded: {e.get('recorded_controller') or 'unknown'})")
        v = e.get("validation")
        if v is not None:
            nr = ", ".join(f"{a.upper()} {x:.3f}" for a, x in v["nrmse"].items())
            lines.append(f"  validation ({v['controller']}, {v['gains']} gains): NRMSE {nr}; "
                         f"max contour {_fmt(v['max_contour_replayed_um'])} vs recorded "
                         f"{_fmt(v['max_contour_recorded_um'])} um -> "
                         f"{'ok' if v['ok'] else 'NOT VALIDATED'}")
        lines.append(f"  {'controller':<22}{'trk max x':>10}{'trk max y':>10}"
                     f"{'cont max':>10}{'cont rms':>10}{'G':>9}{'dmax %bef':>11}"
                     f"{'dmax %aft':>11}")
        rec = e.get("recorded") or {}
        lines.append(f"  {'recorded':<22}{_fmt(rec.get('tracking_x_max_um')):>10}"
                     f"{_fmt(rec.get('tracking_y_max_um')):>10}"
                     f"{_fmt(rec.get('contour_max_um')):>10}{_fmt(rec.get('contour_rms_um')):>10}"
                     f"{_fmt(rec.get('G_um')):>9}")
        for c, d in e["configurations"].items():
            m, imp = d["metrics"], d["improvement_percent"].get("contour_max_um", {})
            lines.append(f"  {c:<22}{_fmt(m.get('tracking_x_max_um')):>10}"
                         f"{_fmt(m.get('tracking_y_max_um')):>10}"
                         f"{_fmt(m.get('contour_max_um')):>10}{_fmt(m.get('contour_rms_um')):>10}"
                         f"{_fmt(m.get('G_um')):>9}{_fmt(imp.get('pct_of_before'), '{:.0f}'):>11}"
                         f"{_fmt(imp.get('pct_of_after'), '{:.0f}'):>11}")
        for n in e.get("notes", []):
            lines.append(f"  note: {n}")
    lines.append("errors in um; dmax = max contour improvement over the recorded test: "
                 "%bef = (before-after)/before, %aft = (before-after)/after")
    return "\n".join(lines)


# ---- a tuning record (dbbkit tune) ---------------------------------------------------
def format_tuning(record: Mapping[str, Any]) -> str:
    """Plain-text summary of a ``tuning`` record (what ``dbbkit tune`` prints).

    Parameters
    ----------
    record : mapping
        The ``tuning`` record of :func:`dbbkit.sim.tuning.tune` (``TuneResult.record``).

    Returns
    -------
    str
        Paper against tuned parameters, loop margins [dB, deg], per-test max contour
        error [µm] with its 95 % interval, and the optimiser's effort.
    """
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


# ---- a batch run (dbbkit batch) ------------------------------------------------------
def _v(x: float | None) -> str:
    return "-" if x is None else f"{x:.4g}"


def format_batch(result: Any, *, limit: int = 20) -> str:
    """A few lines for the terminal: counts, regressions, bad inputs, outputs, exit code.

    Parameters
    ----------
    result : dbbkit.batch.BatchResult
        What :func:`dbbkit.batch.run_batch` returned.
    limit : int
        At most this many regressions, improvements, bad inputs... are listed each.

    Returns
    -------
    str
        The summary; the last line is the exit code and its meaning.
    """
    n_logs = len(result.logs)
    n_pairs = len(result.entries) - n_logs
    lines = [f"dbbkit batch {result.root}: {n_logs} log(s), {n_pairs} direction pair(s), "
             f"{len(result.errors)} bad, {len(result.skipped)} other file(s) skipped"]
    if result.comparisons or result.new or result.missing:
        lines.append(f"  baseline {result.baseline_path}: {len(result.regressions)} regression(s), "
                     f"{len(result.improvements)} improvement(s), {len(result.new)} new, "
                     f"{len(result.missing)} missing")
    for title, items in (("regressions", result.regressions),
                         ("improvements", result.improvements)):
        if items:
            lines.append(f"  {title}:")
            for c in items[:limit]:
                lines.append(f"    {c.name} [{c.entry}]: {c.metric} {_v(c.baseline)} -> "
                             f"{_v(c.value)} ({'+' if c.delta >= 0 else ''}{_v(c.delta)}, "
                             f"allowed {_v(c.allowed)})")
            if len(items) > limit:
                lines.append(f"    ... and {len(items) - limit} more (see results.json)")
    if result.errors:
        lines.append("  bad inputs:")
        for e in result.errors[:limit]:
            lines.append(f"    {e['message']} [{e['stage']}]")
    for name in result.new[:limit]:
        lines.append(f"  new (not in baseline): {name}")
    for name in result.missing[:limit]:
        lines.append(f"  missing (in baseline, not found): {name}")
    for w in result.warnings[:limit]:
        lines.append(f"  warning: {w}")
    if result.baseline_updated:
        lines.append(f"  baseline written: {result.baseline_path}")
    for key in ("results", "index", "junit"):
        if key in result.outputs:
            lines.append(f"  wrote {result.outputs[key]}")
    verdict = {0: "ok", 1: "regression(s) beyond tolerance", 2: "bad input(s)"}[result.exit_code]
    lines.append(f"  exit {result.exit_code}: {verdict}")
    return "\n".join(lines)
