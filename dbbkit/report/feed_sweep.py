"""Feed sweeps in the report: each error source against feed, with its 95 % interval,
and the one-line verdict of :func:`dbbkit.dbb.feed_sweep.verdict` (which errors are
geometry, fixed by compensation, and which are servo, fixed by tuning)."""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from dbbkit.dbb.feed_sweep import feed_sweep, group_sweeps
from dbbkit.errors import DbbkitError
from dbbkit.report.records import Cell, FigureBlock, Paragraph, Section, Table, fmt_num
from dbbkit.report.runs import Run
from dbbkit.report.svg import figure_to_svg, new_figure, style

#: (per_feed key, axis or None, label, unit, sweep location ('static'|'dynamic', key))
PANELS: tuple[tuple[str, str | None, str, str], ...] = (
    ("backlash_um", "x", "backlash X", "µm"),
    ("backlash_um", "y", "backlash Y", "µm"),
    ("center_offset_um", "x", "centre offset X", "µm"),
    ("center_offset_um", "y", "centre offset Y", "µm"),
    ("squareness_urad", None, "squareness", "µrad"),
    ("scale_mismatch_ppm", None, "scale mismatch", "ppm"),
    ("servo_mismatch_ms", None, "servo mismatch", "ms"),
    ("radius_change_um", None, "radius change", "µm"),
    ("reversal_spike_um", "x", "reversal spike X", "µm"),
    ("reversal_spike_um", "y", "reversal spike Y", "µm"),
)


def _get(p: Mapping[str, Any], key: str, axis: str | None):
    e = p.get(key)
    if axis is not None:
        e = (e or {}).get(axis) if isinstance(e, Mapping) else None
    return e if isinstance(e, Mapping) and "value" in e else None


def _fit_curve(sweep: Mapping[str, Any], key: str, axis: str | None, feeds: np.ndarray):
    """The joint model's line for a panel (None when the source is per feed only)."""
    st, dy = sweep["static"], sweep["dynamic"]
    if key == "radius_change_um":
        a, k = st.get("radius_change_um"), dy.get("radius_change_um_per_mpm2")
        if a and k:
            return a["value"] + k["value"] * (feeds / 1000.0) ** 2
        return None
    if key == "servo_mismatch_ms":
        fig = dy.get(key)
    else:
        fig = st.get(key)
        if axis is not None:
            fig = (fig or {}).get(axis) if isinstance(fig, Mapping) else None
    if isinstance(fig, Mapping) and "value" in fig:
        return np.full(feeds.size, fig["value"])
    return None


def sweep_figure(sweep: Mapping[str, Any], title: str) -> str:
    """Small multiples: each source against feed, error bars = 95 % intervals, and the
    joint model (constant for geometry, a time constant, static + k F^2 for radius).

    Parameters
    ----------
    sweep : mapping
        A ``feed_sweep`` block of an analysis (:mod:`dbbkit.dbb.feed_sweep`).
    title : str
        Figure title.

    Returns
    -------
    str
        Inline SVG.
    """
    per = sweep["per_feed"]
    panels = [pn for pn in PANELS if any(_get(p, pn[0], pn[1]) for p in per)]
    if not panels:
        return ""
    ncol = 3
    nrow = -(-len(panels) // ncol)
    with style():
        w, h = 7.2, 1.7 * nrow + 0.5
        fig = new_figure(w, h, top=0.45)
        grid = np.linspace(min(sweep["feeds_mm_min"]), max(sweep["feeds_mm_min"]), 50)
        for i, (key, axis, label, unit) in enumerate(panels):
            ax = fig.add_subplot(nrow, ncol, i + 1)
            f, v, lo, hi = [], [], [], []
            for p in per:
                e = _get(p, key, axis)
                if e is None:
                    continue
                f.append(p["feed_mm_min"])
                v.append(e["value"])
                ci = e.get("ci95") or [e["value"], e["value"]]
                lo.append(e["value"] - ci[0])
                hi.append(ci[1] - e["value"])
            ax.errorbar(f, v, yerr=[lo, hi], fmt="o", ms=3, capsize=2, color="#1d4ed8",
                        lw=0.9)
            curve = _fit_curve(sweep, key, axis, grid)
            if curve is not None:
                ax.plot(grid, curve, color="#b91c1c", lw=0.9)
            ax.axhline(0.0, color="#9ca3af", lw=0.5)
            ax.set_title(f"{label} [{unit}]", fontsize=7.5)
            ax.tick_params(labelsize=6.5)
            if i >= len(panels) - ncol:
                ax.set_xlabel("feed [mm/min]", fontsize=7)
        fig.text(0.1 / w, 1 - 0.08 / h, title, ha="left", va="top", fontsize=10,
                 fontweight="bold")
        fig.subplots_adjust(hspace=0.75, wspace=0.35)
        return figure_to_svg(fig)


def _txt(fig: Any) -> tuple[str, bool]:
    if not isinstance(fig, Mapping) or "value" not in fig:
        return "—", False
    if not fig.get("ci95"):
        return fmt_num(fig["value"]), False
    lo, hi = fig["ci95"]
    return f"{fmt_num(fig['value'])} ± {fmt_num((hi - lo) / 2)}", not (lo > 0 or hi < 0)


def sweep_table(sweep: Mapping[str, Any]) -> Table:
    """The joint figures: static (feed-invariant) and dynamic parts.

    Parameters
    ----------
    sweep : mapping
        A ``feed_sweep`` block of an analysis.

    Returns
    -------
    Table
    """
    rows = []
    st, dy = sweep["static"], sweep["dynamic"]
    items = [("static", "centre offset X [µm]", (st.get("center_offset_um") or {}).get("x")),
             ("static", "centre offset Y [µm]", (st.get("center_offset_um") or {}).get("y")),
             ("static", "backlash X [µm]", (st.get("backlash_um") or {}).get("x")),
             ("static", "backlash Y [µm]", (st.get("backlash_um") or {}).get("y")),
             ("static", "cyclic error X [µm]", (st.get("cyclic_error_um") or {}).get("x")),
             ("static", "cyclic error Y [µm]", (st.get("cyclic_error_um") or {}).get("y")),
             ("static", "squareness [µrad]", st.get("squareness_urad")),
             ("static", "scale mismatch [ppm]", st.get("scale_mismatch_ppm")),
             ("static", "radius change at F → 0 [µm]", st.get("radius_change_um")),
             ("dynamic", "servo mismatch [ms]", dy.get("servo_mismatch_ms")),
             ("dynamic", "radius change k [µm/(m/min)²]", dy.get("radius_change_um_per_mpm2"))]
    for part, label, fig in items:
        text, muted = _txt(fig)
        rows.append([Cell(label), Cell(part), Cell(text, numeric=True, muted=muted)])
    return Table(columns=["source", "part", "value ± 95 % half-width"], rows=rows,
                 caption="Feed sweep: joint fit over " + ", ".join(
                     f"F{f:g}" for f in sweep["feeds_mm_min"]),
                 notes=["Geometry does not depend on feed (weighted mean over the feeds); "
                        "servo mismatch is one time constant; radius change = static + k F² "
                        "(F in m/min). Grey: the interval includes zero."])


def feed_sweep_sections(runs: Sequence[Run]) -> list[Section]:
    """One section per circle tested at two or more feeds (none when there is no sweep).

    Parameters
    ----------
    runs : sequence of Run
        The report's circle runs.

    Returns
    -------
    list of Section
    """
    circ = [r for r in runs if r.is_circle and isinstance(r.analysis, Mapping)]
    results = [r.analysis for r in circ]
    groups = group_sweeps(results)
    if not groups:
        return []
    top = Section("Feed sweeps: geometry or servo")
    top.blocks.append(Paragraph(
        "Circles of the same machine, controller, radius and centre at several feeds, "
        "fitted jointly: each source against feed with its 95 % interval and the joint "
        "model (red).", kind="note"))
    out = [top]
    for idx in groups:
        try:
            sweep = feed_sweep([results[i] for i in idx])
        except DbbkitError as exc:
            top.blocks.append(Paragraph(f"Feed sweep not fitted: {exc}", kind="warning"))
            continue
        k = circ[idx[0]].key
        title = (f"R{k.radius_mm:g} · {circ[idx[0]].controller}"
                 + (f" · {k.machine}" if k.machine else ""))
        sec = Section(title, level=3)
        sec.blocks.append(Paragraph(sweep["verdict"], kind="text"))
        svg = sweep_figure(sweep, f"Error sources against feed · {title}")
        if svg:
            sec.blocks.append(FigureBlock(svg, caption="Single-feed values with their 95 % "
                                          "intervals; red: the joint feed model.",
                                          width="full"))
        sec.blocks.append(sweep_table(sweep))
        out.append(sec)
    return out
