"""Tuning section: the paper design against the tuned design (``dbbkit tune``).

A design that carries a ``tuning`` record (written by ``dbbkit tune`` or ``dbbkit
pipeline --tune``; the record's layout is in :mod:`dbbkit.sim.tuning`) gets a section with

- the parameters, paper against tuned, and the bounds searched;
- the constraints with their values and limits, and the margins of every loop
  (gain margin, phase margin, robust-stability peak) for both designs;
- per recorded test, the predicted max and RMS contour error of both designs with
  their 95 % prediction intervals, as a table and as bars per feed with error bars.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from dbbkit.report import plots
from dbbkit.report.records import Cell, FigureBlock, Paragraph, Section, Table, fmt_num


def _iv(ci: Any) -> str:
    if not ci or ci[0] is None or ci[1] is None:
        return "—"
    return f"[{ci[0]:.3g}, {ci[1]:.3g}]"


def _margin(v: Any, unit: str) -> str:
    if v is None:
        return "∞ (no crossover)"
    if v <= -1e8:
        return "unstable"
    return f"{v:.1f} {unit}"


def _test_label(t: Mapping[str, Any]) -> str:
    bits = []
    if t.get("feed_mm_min"):
        bits.append(f"F{float(t['feed_mm_min']):g}")
    if t.get("direction"):
        bits.append(str(t["direction"]).upper())
    return " ".join(bits) or str(t.get("name"))


def tuning_section(path: Any, rec: Mapping[str, Any]) -> Section:
    """The section of one tuning record (module docstring).

    Parameters
    ----------
    path : Path or str
        The tuned design file (its name is quoted), or a description.
    rec : mapping
        The tuning record, in its JSON form (:func:`tuning_record`).

    Returns
    -------
    Section
        Parameters, margins, constraints and predicted contour errors, paper against
        tuned.
    """
    name = getattr(path, "name", str(path))
    prof = rec.get("profile") or {}
    sec = Section(f"Tuning · {prof.get('machine', '')}".rstrip(" ·"))
    obj = rec.get("objective") or {}
    opt = rec.get("optimizer") or {}
    sec.blocks.append(Paragraph(
        f"From {name}: {opt.get('method', 'optimiser')} over {len(rec.get('parameters') or {})} "
        f"parameters of {obj.get('controller', '?')}, {opt.get('evaluations', '?')} candidates "
        f"({opt.get('feasible_evaluations', '?')} feasible) in "
        f"{fmt_num(opt.get('seconds'))} s. Objective: the worst predicted max contour error "
        f"over the {len(rec.get('tests') or [])} recorded test(s), "
        f"{fmt_num(obj.get('paper_value_um'))} µm (paper design) → "
        f"{fmt_num(obj.get('value_um'))} µm (tuned). Predictions are simulations on the "
        "identified model; the intervals say how far to trust them.", kind="note"))
    bounds = rec.get("bounds") or {}
    pp = rec.get("paper_parameters") or {}
    rows = [[Cell(k), Cell(fmt_num(pp.get(k), 4), numeric=True),
             Cell(fmt_num(v, 4), numeric=True),
             Cell(_iv(bounds.get(k)))] for k, v in (rec.get("parameters") or {}).items()]
    sec.blocks.append(Table(["parameter", "paper design", "tuned", "bounds"], rows,
                            caption="Tuned parameters (Kv per axis [1/s], CCC gain C, DDOB "
                                    "low-pass cut-off [Hz] and order, NC joint blend [rpm]; "
                                    "ZPETC designed for each Kv)"))
    m, pm = rec.get("margins") or {}, rec.get("paper_margins") or {}
    rows = []
    for loop, v in m.items():
        q = pm.get(loop) or {}
        rows.append([Cell(loop),
                     Cell(_margin(q.get("gain_margin_db"), "dB")),
                     Cell(_margin(v.get("gain_margin_db"), "dB")),
                     Cell(_margin(q.get("phase_margin_deg"), "deg")),
                     Cell(_margin(v.get("phase_margin_deg"), "deg")),
                     Cell(fmt_num(q.get("robust_peak"), 3), numeric=True),
                     Cell(fmt_num(v.get("robust_peak"), 3), numeric=True)])
    settings = (rec.get("constraints") or {}).get("settings") or {}
    sec.blocks.append(Table(
        ["loop", "GM paper", "GM tuned", "PM paper", "PM tuned", "robust peak paper",
         "robust peak tuned"], rows,
        caption="Stability margins on the identified model (axis = position + DDOB loop "
                "broken at the drive input; ddob = the DDOB loop alone; ccc = the "
                "contouring loop, worst tangent angle)",
        notes=[f"Required: GM ≥ {settings.get('gain_margin_db', 6)} dB, PM ≥ "
               f"{settings.get('phase_margin_deg', 40)} deg; robust peak max|W T| < 1 "
               f"with W = the model's 95 % band combined with "
               f"{settings.get('extra_delay_samples', 1)} extra sample(s) of delay and a "
               f"{100 * float(settings.get('gain_error', 0.1)):g} % gain error "
               "(Skogestad & Postlethwaite, Sect. 7.5)."]))
    cons = rec.get("constraints") or {}
    vals, lims, sat = cons.get("values") or {}, cons.get("limits") or {}, \
        cons.get("satisfied") or {}
    rows = [[Cell(k), Cell(fmt_num(v, 4) if isinstance(v, (int, float)) else str(v),
                           numeric=True),
             Cell(" ".join(str(x) for x in lims.get(k, []))),
             Cell("yes" if sat.get(k) else "NO")]
            for k, v in vals.items() if not k.endswith(("gain_margin_db", "phase_margin_deg"))]
    if rows:
        sec.blocks.append(Table(["constraint", "value", "limit", "met"], rows,
                                caption="Robust stability, noise amplification and actuator "
                                        "limits of the tuned design"))
    tests = rec.get("tests") or []
    rows = []
    for t in tests:
        a, b = t.get("paper") or {}, t.get("predicted") or {}
        am, bm = a.get("metrics") or {}, b.get("metrics") or {}
        ac, bc = a.get("metrics_ci95") or {}, b.get("metrics_ci95") or {}
        rows.append([Cell(f"{_test_label(t)} · {t.get('name')}"),
                     Cell(fmt_num(am.get("contour_max_um")), numeric=True),
                     Cell(_iv(ac.get("contour_max_um"))),
                     Cell(fmt_num(bm.get("contour_max_um")), numeric=True),
                     Cell(_iv(bc.get("contour_max_um"))),
                     Cell(fmt_num(t.get("improvement_percent"), 0), numeric=True),
                     Cell(fmt_num(am.get("contour_rms_um")), numeric=True),
                     Cell(fmt_num(bm.get("contour_rms_um")), numeric=True)])
    sec.blocks.append(Table(
        ["test", "max contour paper [µm]", "95 % interval", "max contour tuned [µm]",
         "95 % interval", "improvement [%]", "RMS contour paper [µm]",
         "RMS contour tuned [µm]"], rows,
        caption="Predicted contour error per recorded test, paper design against tuned "
                "design (full controller on the identified model)"))
    groups: dict[str, list[Mapping[str, Any]]] = {}
    for t in tests:
        if t.get("feed_mm_min"):
            groups.setdefault(str(t.get("direction") or "").upper(), []).append(t)
    for d, ts in sorted(groups.items()):
        ts = sorted(ts, key=lambda t: float(t["feed_mm_min"]))
        feeds = [f"F{float(t['feed_mm_min']):g}" for t in ts]
        for key, what in (("contour_max_um", "Max"), ("contour_rms_um", "RMS")):
            ser = {"paper design": [(t["paper"]["metrics"]).get(key) for t in ts],
                   "tuned": [(t["predicted"]["metrics"]).get(key) for t in ts]}
            ivs = {"paper design": [(t["paper"].get("metrics_ci95") or {}).get(key)
                                    for t in ts],
                   "tuned": [(t["predicted"].get("metrics_ci95") or {}).get(key)
                             for t in ts]}
            sec.blocks.append(FigureBlock(plots.grouped_bars(
                feeds, ser, ylabel=f"{what} contour error [µm]",
                title=f"{what} contour error, paper vs tuned · {d}".rstrip(" ·"),
                width_in=4.8, height_in=3.0, intervals=ivs),
                caption=f"Predicted {what.lower()} contour error per feed with 95 % "
                        "prediction intervals (error bars).", width="half"))
    return sec


def tuning_record(design: Any) -> Mapping[str, Any] | None:
    """The tuning record a tuned design carries (``dbbkit tune``), in its JSON form.

    Parameters
    ----------
    design : ControllerDesign

    Returns
    -------
    mapping or None
        The record as the design JSON holds it (:func:`dbbkit._io.json_safe`: an
        unlimited margin is null), or None for a design that was not tuned.
    """
    from dbbkit._io import json_safe
    rec = getattr(design, "tuning", None)
    if not isinstance(rec, Mapping) or rec.get("tests") is None:
        return None
    return json_safe(dict(rec))


def tuning_sections(inp: Any) -> list[Section]:
    """The tuning sections of a report.

    Parameters
    ----------
    inp : Inputs
        ``inp.designs``: (file or None, ControllerDesign).

    Returns
    -------
    list of Section
        One per tuned design (one carrying a tuning record).
    """
    out = []
    for path, d in getattr(inp, "designs", []):
        rec = tuning_record(d)
        if rec is not None:
            out.append(tuning_section(path if path is not None else "the tuned design", rec))
    return out
