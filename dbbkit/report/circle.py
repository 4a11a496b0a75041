"""Per circle test: DBB polar plot, contour error against angle, tracking error
against time, the ISO 230-4 numbers and the error-source diagnosis table.

ISO 230-4 terms (the edition the analysis states, ISO 230-4:2022; a test on the
drives' own feedback is the feedback-signal test of its Annex E): G circular deviation, F radial deviation
(max/min from the nominal), G(b) bi-directional circular deviation, H circular
hysteresis, D mean bi-directional radial deviation.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from dbbkit.errors import DbbkitError
from dbbkit.report import plots
from dbbkit.report.records import (Cell, FigureBlock, Paragraph, Section, Table, fmt_num,
                                   slug)
from dbbkit.report.runs import Run
from dbbkit.report.traces import circle_trace, traces_from_details

#: diagnosis key -> (label, unit, per-axis)
DIAGNOSIS_ITEMS: tuple[tuple[str, str, str, bool], ...] = (
    ("center_offset_um", "centre offset", "µm", True),
    ("backlash_um", "backlash", "µm", True),
    ("reversal_spike_um", "reversal spike", "µm", True),
    ("servo_mismatch_ms", "servo mismatch", "ms", False),
    ("squareness_urad", "squareness", "µrad", False),
    ("scale_mismatch_ppm", "scale mismatch", "ppm", False),
    ("cyclic_error_um", "cyclic error", "µm", True),
    ("lateral_play_um", "lateral play", "µm", True),
    ("radius_change_um", "radius change", "µm", False),
)

_OBSERVABILITY = {
    "encoder": "Encoder feedback: the drives' own measurement cannot see guideway "
               "squareness, scale (pitch) error or straightness, so those terms are not "
               "observable here (ISO 230-4 Annex E, feedback-signal test). Steps at the axis "
               "reversals are servo lost motion (friction on the position loop); mechanical "
               "backlash between motor and table does not reach a motor encoder.",
    "linear_scale": "Linear-scale feedback: scale error of the scales themselves and "
                    "squareness of the guideways are not observable.",
    "ballbar": "Ballbar measurement: every geometric term in the plane is observable.",
}


def _dir_value(d: Any, direction: str) -> float | None:
    if isinstance(d, Mapping):
        v = d.get(direction)
    else:
        v = d
    return None if v is None else float(v)


def iso_table(run: Run) -> Table:
    """ISO 230-4 numbers per direction (and the bi-directional ones).

    Parameters
    ----------
    run : Run
        A circle test's analysis.

    Returns
    -------
    Table
        G (least-squares and minimum-zone centres), F max/min, G(b), H, D [µm], with
        their 95 % intervals where the analysis has them.
    """
    circ = run.analysis.get("circle") or {}
    dirs = list(run.directions) or ["ccw"]
    cu = circ.get("uncertainty") or {}

    def with_ci(v: Any, u: Any) -> str:
        text = fmt_num(v)
        if v is not None and isinstance(u, Mapping) and u.get("ci95"):
            lo, hi = u["ci95"]
            text += f" ({fmt_num(lo)} – {fmt_num(hi)})"
        return text
    rows = []
    for key, label in (("G_lsc_um", "G, least-squares centre"), ("G_mz_um", "G, minimum zone"),
                       ("F_max_um", "F max (radial, nominal centre)"),
                       ("F_min_um", "F min (radial, nominal centre)")):
        if key in circ:
            rows.append([Cell(label)] + [Cell(with_ci(_dir_value(circ[key], d),
                                                      (cu.get(key) or {}).get(d)),
                                              numeric=True) for d in dirs])
    for key, label in (("G_b_um", "G(b), bi-directional"), ("H_um", "H, hysteresis"),
                       ("D_um", "D, mean bi-directional radial")):
        if circ.get(key) is not None:
            rows.append([Cell(label), Cell(with_ci(circ[key], cu.get(key)), numeric=True)] +
                        [Cell("") for _ in dirs[1:]])
    iso_block = run.analysis.get("iso230_4") or {}
    notes = []
    if iso_block.get("test_kind") or iso_block.get("edition"):
        notes.append(" · ".join(str(iso_block[k]) for k in ("edition", "test_kind")
                                if iso_block.get(k)))
    if iso_block.get("partial_arc"):
        notes.append("Partial arc: less than a full revolution at constant feed was "
                     "available; every figure (tracking, contour, ISO 230-4, diagnosis) "
                     "covers the constant-feed arc found.")
    notes.append("G about the least-squares (LSC) or minimum-zone centre; F about the "
                 "nominal centre; G(b), H and D about the LSC centres of both directions.")
    if cu:
        notes.append("In brackets: the 95 % range of a repeated test under the fitted noise "
                     "(AR-sieve residual bootstrap).")
    return Table(columns=["ISO 230-4 [µm]", *[d.upper() for d in dirs]], rows=rows,
                 caption="ISO 230-4 evaluation", notes=notes)


def _source_key(source: str) -> str:
    """Contribution source name -> observability key ('backlash_x' -> 'backlash')."""
    key = source[:-2] if source.endswith(("_x", "_y", "_z")) else source
    return key[:-1] if key.endswith("spikes") else key


def _label(source: str) -> str:
    return source.replace("_", " ").replace(" or ", " / ")


def _obs_text(obs: Any, key: str = "", feedback: str | None = None) -> str:
    if key == "backlash" and (feedback or "encoder") == "encoder":
        # the step at a reversal is real and measured; what the motor encoder cannot
        # tell is whether it is mechanical lost motion (dbbkit.dbb.diagnosis, observability)
        return "as servo lost motion (friction); mechanical backlash not visible"
    return "—" if obs is None else ("yes" if obs else "not observable")


def diagnosis_tables(run: Run) -> list[Table]:
    """Ranked contributions to G, and the diagnosed values with their observability.

    Parameters
    ----------
    run : Run
        A circle test's analysis (its ``diagnosis`` block).

    Returns
    -------
    list of Table
        Empty when the analysis has no diagnosis.
    """
    diag = run.analysis.get("diagnosis")
    if not isinstance(diag, Mapping):
        return []
    observable = diag.get("observable") or {}
    fb = run.meta("feedback")
    out = []
    contribs = sorted((c for c in diag.get("contributions") or [] if isinstance(c, Mapping)),
                      key=lambda c: -(c.get("percent") or 0.0))
    if contribs:
        rows = [[Cell(str(i + 1), numeric=True), Cell(_label(str(c.get("source")))),
                 Cell(f"{fmt_num(c.get('percent'))} %", numeric=True),
                 Cell(fmt_num(c.get("G_after_um")), numeric=True),
                 Cell(_obs_text(observable.get(_source_key(str(c.get("source")))),
                                _source_key(str(c.get("source"))), fb))]
                for i, c in enumerate(contribs)]
        out.append(Table(columns=["rank", "source", "share of G", "G after removal [µm]",
                                  "observable"], rows=rows, label_columns=1,
                         caption="Contributions to G, ranked",
                         notes=["Share = (G − G after removal) / G: the part of the circular "
                                "deviation the source explains; negative shares mean removing "
                                "the source alone does not reduce G."]))
    rows = []
    unc = diag.get("uncertainty") or {}
    why = diag.get("not_observable") or {}
    for key, label, unit, _per_axis in DIAGNOSIS_ITEMS:
        if key not in diag:
            continue
        src = key.rsplit("_", 1)[0]
        val = diag[key]
        reasons = {k: v for k, v in why.items() if k == src or k.startswith(src + "_")}
        if val is None or (isinstance(val, Mapping) and all(v is None for v in val.values())):
            if reasons:
                rows.append([Cell(f"{label} [{unit}]"),
                             Cell("not observable (" + "; ".join(reasons.values()) + ")",
                                  muted=True),
                             Cell(_obs_text(observable.get(src), src, fb))])
            continue
        text, muted = _value_with_interval(val, unc.get(key), reasons)
        rows.append([Cell(f"{label} [{unit}]"), Cell(text, numeric=True, muted=muted,
                                                     title="not significant" if muted
                                                     else None),
                     Cell(_obs_text(observable.get(src), src, fb))])
    vib = diag.get("vibration") or {}
    if vib.get("frequency_hz") is not None:
        vu = unc.get("vibration") or {}
        f_txt, _ = _value_with_interval(vib["frequency_hz"], vu.get("frequency_hz"), {})
        a_txt, muted = _value_with_interval(vib.get("amplitude_um"), vu.get("amplitude_um"), {})
        rows.append([Cell("vibration [Hz, µm]"), Cell(f"{f_txt} Hz, {a_txt} µm", numeric=True,
                                                      muted=muted),
                     Cell(str(vib.get("kind") or "vibration"))])
    else:
        rows.append([Cell("vibration"), Cell("none found", muted=True), Cell("yes")])
    if rows:
        notes = ["Values ± the half-width of their 95 % interval; grey: not significant "
                 "(Holm over the sources of this analysis, family-wise 5 %)."]
        if fb in _OBSERVABILITY:
            notes.append(_OBSERVABILITY[fb])
        out.append(Table(columns=["quantity", "value", "observable"], rows=rows,
                         caption="Error-source diagnosis", notes=notes))
    return out


def _value_with_interval(val: Any, unc: Any, reasons: Mapping[str, str]) -> tuple[str, bool]:
    """'X 1.2 ± 0.3, Y ...' and whether every part is not significant (to grey it out)."""
    def one(v: Any, u: Any) -> tuple[str, bool | None]:
        if v is None:
            return "—", None
        text = fmt_num(v)
        if isinstance(u, Mapping) and u.get("ci95"):
            lo, hi = u["ci95"]
            text += f" ± {fmt_num((hi - lo) / 2)}"
        sig = u.get("significant") if isinstance(u, Mapping) else None
        return text, sig
    if isinstance(val, Mapping):
        parts, sigs = [], []
        for k, v in val.items():
            if isinstance(v, Mapping):
                continue
            u = unc.get(k) if isinstance(unc, Mapping) else None
            if v is None and any(r for n, r in reasons.items() if n.endswith("_" + str(k))):
                parts.append(f"{str(k).upper()} not observable")
                continue
            t, sg = one(v, u)
            parts.append(f"{str(k).upper()} {t}")
            sigs.append(sg)
        muted = bool(sigs) and all(sg is False for sg in sigs)
        return ", ".join(parts), muted
    t, sg = one(val, unc)
    return t, sg is False


def _legend_notes(run: Run) -> list[str]:
    circ = run.analysis.get("circle") or {}
    notes = []
    for d in run.directions:
        bits = []
        g = _dir_value(circ.get("G_lsc_um"), d) if "G_lsc_um" in circ else None
        if g is not None:
            bits.append(f"G {g:.2f} µm")
        fmax = _dir_value(circ.get("F_max_um"), d) if "F_max_um" in circ else None
        fmin = _dir_value(circ.get("F_min_um"), d) if "F_min_um" in circ else None
        if fmax is not None and fmin is not None:
            bits.append(f"F {fmin:+.2f}/{fmax:+.2f} µm")
        if bits:
            notes.append(f"{d.upper()}: " + ", ".join(bits))
    for key, lab in (("G_b_um", "G(b)"), ("H_um", "H"), ("D_um", "D")):
        if circ.get(key) is not None:
            notes.append(f"{lab} {float(circ[key]):.2f} µm")
    return notes


def circle_section(run: Run, title: str) -> Section:
    """The subsection of one circle test (one or both directions).

    Parameters
    ----------
    run : Run
        The test's analysis, with its details (per-sample arrays) or its logs for the
        figures.
    title : str
        The subsection's title (:func:`circle_title`).

    Returns
    -------
    Section
        Polar plot, contour error against angle, tracking error against time, the ISO
        230-4 table and the diagnosis tables.
    """
    sec = Section(title, level=3)
    traces = traces_from_details(run.details) if run.details is not None else []
    if not traces:
        for lg in run.logs:
            try:
                traces.append(circle_trace(lg, run.analysis))
            except DbbkitError as exc:
                sec.blocks.append(Paragraph(f"No figures for {lg.source_path}: {exc.message}",
                                            kind="warning"))
    radius = (run.analysis.get("circle") or {}).get("radius_mm", run.meta("radius_mm", 0.0))
    if traces:
        colors = plots.DIRECTION_COLORS
        polar = [plots.PolarTrace(tr.direction.upper(), tr.angle_deg, tr.radial_um,
                                  colors.get(tr.direction, "#1d4ed8")) for tr in traces]
        sec.blocks.append(FigureBlock(
            plots.dbb_polar(polar, radius_mm=float(radius or 0), title="Polar plot",
                            legend_notes=_legend_notes(run)),
            caption="Radial deviation from the nominal circle, magnified (scale bar in µm).",
            width="half"))
        sec.blocks.append(FigureBlock(
            plots.contour_vs_angle([plots.Series(tr.direction.upper(), tr.angle_deg,
                                                 tr.radial_um, colors.get(tr.direction))
                                    for tr in traces], title="Contour error against angle"),
            caption="Signed distance to the commanded circle, outward positive.", width="half"))
        panels = {}
        for axis in traces[0].tracking_um:
            panels[f"{axis.upper()}"] = [plots.Series(tr.direction.upper(), tr.t_s,
                                                      tr.tracking_um[axis],
                                                      colors.get(tr.direction))
                                         for tr in traces if axis in tr.tracking_um]
        sec.blocks.append(FigureBlock(
            plots.signals_vs_time(panels, ylabel="[µm]", title="Tracking error (command − "
                                  "feedback) against time",
                                  spans=[tr.window_s for tr in traces if tr.window_s]),
            caption="Whole record; the shaded span is the ISO 230-4 evaluation arc. Long records "
                    "are drawn as a per-bin min/max envelope, so every excursion stays visible.",
            width="full"))
        if not any(tr.windowed for tr in traces):
            sec.blocks.append(Paragraph("Figures show the whole record, feed ramps included; "
                                        "the ISO numbers use the evaluation arc.", kind="note"))
    else:
        sec.blocks.append(Paragraph("Only the analysis result is available (no log), so the "
                                    "figures are omitted.", kind="note"))
    sec.blocks.append(iso_table(run))
    sec.blocks.extend(diagnosis_tables(run))
    notes = [str(n) for n in run.analysis.get("notes") or [] if n]
    if notes:
        sec.blocks.append(Paragraph("Analysis notes: " + "; ".join(notes) + ".", kind="note"))
    return sec


def circle_title(run: Run) -> str:
    """The title of a circle test's page.

    Parameters
    ----------
    run : Run

    Returns
    -------
    str
        E.g. ``'R50 F3000 · P+VFF · CCW+CW · machine'``.
    """
    k = run.key
    title = f"R{k.radius_mm:g} F{k.feed_mm_min:g} · {run.controller} · {run.direction_label}"
    return title + (f" · {k.machine}" if k.machine else "")


def circle_sections(runs: Sequence[Run]) -> list[Section]:
    """One "Circle tests" section with a subsection per test.

    Parameters
    ----------
    runs : sequence of Run
        Circle runs (others are ignored), ordered here by radius, feed and controller.

    Returns
    -------
    list of Section
        The index section and one page per test (empty without circle runs).
    """
    from dbbkit.log.configuration import controller_rank
    circ = [r for r in runs if r.is_circle]
    if not circ:
        return []

    def order(r: Run):
        k = r.key
        c = r.controller
        return (k.machine, k.radius_mm, k.feed_mm_min,
                controller_rank(c), c)

    top = Section("Circle tests")
    top.blocks.append(Paragraph(f"{len(circ)} circle test(s). Each shows the DBB polar plot, "
                                "the contour error against angle and the tracking error per "
                                "axis, then the ISO 230-4 numbers and the diagnosis.",
                                kind="note"))
    out = [top]
    rows = []
    taken: set[str] = set()
    for r in sorted(circ, key=order):
        k = r.key
        title = circle_title(r)
        sec = r.section if r.section is not None else circle_section(r, title)
        sec.anchor = slug("test " + title, taken)
        out.append(sec)
        rows.append([Cell(f"R{k.radius_mm:g} F{k.feed_mm_min:g}", href=f"#{sec.anchor}"),
                     Cell(r.controller), Cell(r.direction_label),
                     Cell(fmt_num(r.metric("contour_max")), numeric=True),
                     Cell(fmt_num(r.metric("G")), numeric=True), Cell(k.machine)])
    top.blocks.append(Table(columns=["test", "controller", "directions", "max contour [µm]",
                                     "G [µm]", "machine"], rows=rows,
                            caption="Index of circle tests"))
    return out
