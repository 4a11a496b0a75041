"""The controller comparison: summary tables by feed rate x controller, and bar charts.

One table per machine, test and radius; rows are grouped by feed rate and
direction, one row per metric (max/RMS tracking error per axis, max/RMS contour
error, circular deviation G), one column per controller configuration. The
best (lowest) value of each row is marked. The bar charts are the paper's
Figs. 15/16 (R50) and 19/20 (R150 DBB): max and RMS contour error by
controller and feed rate.
"""
from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence

import numpy as np

from dbbkit.report import plots
from dbbkit.report.records import Cell, FigureBlock, Paragraph, Section, Table, fmt_num
from dbbkit.report.runs import SUMMARY_METRICS, Run, order_controllers

#: The machine of the method paper: only its report names the paper's figures.
PAPER_MACHINE = "paper-vmc"

_TABLE_NOTE = ("Errors in µm. Best (lowest) value of each row highlighted ◆. G is the "
               "ISO 230-4 circular deviation about the least-squares centre (bi-directional "
               "G(b) when both directions were analysed together).")


def _group(runs: Sequence[Run]) -> dict[tuple[str, str, float], list[Run]]:
    groups: dict[tuple[str, str, float], list[Run]] = defaultdict(list)
    for r in runs:
        k = r.key
        groups[(k.machine, k.test, k.radius_mm)].append(r)
    return dict(sorted(groups.items(), key=lambda kv: (kv[0][0], kv[0][1] != "circle",
                                                       kv[0][1], kv[0][2])))


def _title(machine: str, test: str, radius: float) -> str:
    bits = [test.capitalize()]
    if radius:
        bits.append(f"R{radius:g} mm")
    if machine:
        bits.append(f"· {machine}")
    return " ".join(bits)


def best_flags(values: Sequence[float | None]) -> list[bool]:
    """True where a value is the row's minimum as displayed (:func:`fmt_num`), so that
    equal-looking numbers are marked alike; None never; nothing marked if < 2 values.

    Parameters
    ----------
    values : sequence of float or None

    Returns
    -------
    list of bool
        One per value.
    """
    finite = [v for v in values if v is not None and np.isfinite(v)]
    if len(finite) < 2:
        return [False] * len(values)
    lo = fmt_num(min(finite))
    return [v is not None and bool(np.isfinite(v)) and fmt_num(v) == lo for v in values]


def summary_table(runs: Sequence[Run], caption: str) -> tuple[Table, dict[tuple[float, str], str]]:
    """The table of one group, and the best controller per (feed, direction) for max contour.

    Parameters
    ----------
    runs : sequence of Run
        One machine, test and radius.
    caption : str

    Returns
    -------
    Table
        One row per feed, direction and metric, one column per controller.
    dict
        (feed [mm/min], direction) -> the controller with the lowest max contour error.
    """
    controllers = order_controllers([r.controller for r in runs])
    cells: dict[tuple[float, str], dict[str, Run]] = defaultdict(dict)
    for r in runs:
        cells[(r.key.feed_mm_min, r.direction_label)][r.controller] = r
    rows: list[list[Cell]] = []
    group_rows: list[int] = []
    best_contour: dict[tuple[float, str], str] = {}
    for (feed, dirn) in sorted(cells):
        by_ctrl = cells[(feed, dirn)]
        group_rows.append(len(rows))
        for i, (metric, label) in enumerate(SUMMARY_METRICS):
            vals = [by_ctrl[c].metric(metric) if c in by_ctrl else None for c in controllers]
            if all(v is None for v in vals):
                continue
            flags = best_flags(vals)
            if metric == "contour_max":
                winners = [c for c, f in zip(controllers, flags) if f]
                if winners:
                    best_contour[(feed, dirn)] = " / ".join(winners)
            head = f"F{feed:g} {dirn}" if not rows or len(rows) == group_rows[-1] else ""
            rows.append([Cell(head), Cell(label)] +
                        [Cell(fmt_num(v), best=f, numeric=True) for v, f in zip(vals, flags)])
    table = Table(columns=["feed [mm/min], dir.", "metric [µm]", *controllers], rows=rows,
                  caption=caption, notes=[_TABLE_NOTE], group_rows=group_rows, label_columns=2)
    return table, best_contour


def headline_table(runs: Sequence[Run], caption: str) -> Table:
    """Max contour error [µm]: one row per feed rate and direction, one column per controller.

    Parameters
    ----------
    runs : sequence of Run
        One machine, test and radius.
    caption : str

    Returns
    -------
    Table
    """
    controllers = order_controllers([r.controller for r in runs])
    cells: dict[tuple[float, str], dict[str, Run]] = defaultdict(dict)
    for r in runs:
        cells[(r.key.feed_mm_min, r.direction_label)][r.controller] = r
    rows = []
    for (feed, dirn) in sorted(cells):
        vals = [cells[(feed, dirn)][c].metric("contour_max") if c in cells[(feed, dirn)]
                else None for c in controllers]
        flags = best_flags(vals)
        rows.append([Cell(f"F{feed:g} {dirn}")] +
                    [Cell(fmt_num(v), best=f, numeric=True) for v, f in zip(vals, flags)])
    return Table(columns=["max contour [µm]", *controllers], rows=rows, caption=caption)


def _bar_series(runs: Sequence[Run], metric: str, direction: str
                ) -> tuple[list[str], dict[str, list[float | None]]]:
    sel = [r for r in runs if r.direction_label == direction]
    feeds = sorted({r.key.feed_mm_min for r in sel})
    series: dict[str, list[float | None]] = {}
    for c in order_controllers([r.controller for r in sel]):
        by_feed = {r.key.feed_mm_min: r.metric(metric) for r in sel if r.controller == c}
        series[c] = [by_feed.get(f) for f in feeds]
    return [f"F{f:g}" for f in feeds], series


def comparison_sections(runs: Sequence[Run]) -> list[Section]:
    """The "Summary" section (tables and findings) and the "Controller comparison" charts.

    Parameters
    ----------
    runs : sequence of Run
        One per log and direction.

    Returns
    -------
    list of Section
        Empty without runs.
    """
    if not runs:
        return []
    summary = Section("Summary by feed rate and controller")
    summary.blocks.append(Paragraph(
        "Measured results, one table per machine, test and radius: max and RMS tracking "
        "error per axis, max and RMS contour error and G, by feed rate and direction (rows) "
        "and controller configuration (columns).", kind="note"))
    charts = Section("Contour error by controller and feed rate")
    subs: list[Section] = []
    paper_charts = False  # the paper's figures are named only for the paper's machine
    for (machine, test, radius), group in _group(runs).items():
        title = _title(machine, test, radius)
        sub = Section(title, level=3)
        subs.append(sub)
        table, best = summary_table(group, title)
        if len({r.controller for r in group}) > 1:
            sub.blocks.append(headline_table(group, "Max contour error at a glance"))
        if best:
            by_winner: dict[str, list[str]] = defaultdict(list)
            for (feed, dirn), w in sorted(best.items()):
                by_winner[w].append(f"F{feed:g} {dirn}")
            text = "; ".join(f"{w} at {', '.join(where)}" for w, where in by_winner.items())
            sub.blocks.append(Paragraph(f"Lowest max contour error: {text}.", kind="note"))
        sub.blocks.append(table)
        dirs = sorted({r.direction_label for r in group})
        for d in dirs:
            for metric, what in (("contour_max", "Max"), ("contour_rms", "RMS")):
                groups, series = _bar_series(group, metric, d)
                if not any(v is not None for s in series.values() for v in s):
                    continue
                svg = plots.grouped_bars(groups, series, ylabel=f"{what} contour error [µm]",
                                         title=f"{what} contour error · {title} · {d}",
                                         width_in=4.8, height_in=3.0)
                charts.blocks.append(FigureBlock(
                    svg, caption=f"{what} contour error by feed rate [mm/min] and controller, "
                                 f"{title}, {d}.", width="half"))
                paper_charts |= machine == PAPER_MACHINE
    out = [summary, *subs]
    if charts.blocks:
        if paper_charts:
            charts.blocks.insert(0, Paragraph(
                f"The {PAPER_MACHINE} charts are laid out as the paper's Figs. 15/16 (R50 "
                f"circles) and 19/20 (R150 DBB tests).", kind="note"))
        out.append(charts)
    return out
