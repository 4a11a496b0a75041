"""The method paper's summary table and bar-chart data, computed from replays.

Input is the comparison object of :mod:`dbbkit.sim.replay` (``comparison.json`` without
its ``tables``), so the tables can be recomputed from the file alone. Output
(``comparison["tables"]``)::

    {"table1": {"rows": [{"block": str, "before": str, "after": str,
                          "columns": {"tracking" | "contouring" | "friction": {
                              "metric": str, "mark": "••"|"•"|""|"worse",
                              "median_pct_of_before": float|null,
                              "median_pct_of_after": float|null,
                              "per_log": [{"name", "feed_mm_min", "radius_mm", "direction",
                                           "before", "after", "pct_of_before",
                                           "pct_of_after"}]}},
                          "paper": {column: mark}}],
                "marks": {...the thresholds...}, "columns": {...metric definitions...}},
     "contour_by_feed": [{"radius_mm": float, "direction": str|null, "test": str|null,
                          "feeds_mm_min": [...], "paper_figures": str|null,
                          "series": {name: {"max_um": [...], "rms_um": [...],
                                            "max_um_ci95": [[lo, hi] | null, ...],
                                            "rms_um_ci95": [...]}}}],
     "figures": {"15_16": index into contour_by_feed | null, "19_20": ... | null}}

Table 1 of Yeh, Tsai & Hsu (2009) marks which block improves tracking, contouring and
friction effects. Here each block's effect is measured as the change it makes when
added to the stack of the paper's Sect. 4 (P -> +ZPETC -> +DDOB -> +CCC -> +NC; the
integrated structure against P alone and against the recorded controller), per replayed
log, on the predicted metrics:

* tracking: the larger of the axes' max tracking errors [um];
* contouring: the max contour error [um];
* friction: the reversal error at the axis reversals [um], the larger over the axes of
  ``|backlash_um| + |reversal_spike_um|`` of the analysis' diagnosis (on encoder feedback a
  mechanical backlash is invisible, so this lost-motion step plus spike is the friction
  signature, the quadrant glitch of the paper's Figs. 9 and 13).

The mark is set by the median over the logs of ``pct_of_before`` (NOTES.md pitfall 11):
``"••"`` (significant) at >= :data:`SIGNIFICANT_PCT`, ``"•"`` at >= :data:`IMPROVEMENT_PCT`,
``"worse"`` at <= -:data:`IMPROVEMENT_PCT`, else ``""``. These thresholds are dbbkit's
reading of the paper's "improvement" and "significant improvement".

``contour_by_feed`` is the data behind the paper's Figs. 15/16 (R50 circles: max and RMS
contour error per configuration and feed; ``figures["15_16"]``) and Figs. 19/20 (the
R150 DBB tests, existing against proposed controller; ``figures["19_20"]``): one group per
(test, radius, direction), the recorded controller as the series ``"recorded (<name>)"``.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from dbbkit.log.configuration import FULL as _FULL

__all__ = ["paper_tables", "table1", "contour_by_feed", "STACK", "SIGNIFICANT_PCT",
           "IMPROVEMENT_PCT", "PAPER_TABLE1"]

#: the full integrated controller's name (:data:`dbbkit.log.configuration.FULL`)
FULL = _FULL.name
#: (block, before, after): the stack of the paper's Sect. 4, in the order of its Table 1
STACK: tuple[tuple[str, str, str], ...] = (
    ("ZPETC", "P", "P+ZPETC"),
    ("CCC", "P+ZPETC+DDOB", "P+ZPETC+DDOB+CCC"),
    ("DDOB", "P+ZPETC", "P+ZPETC+DDOB"),
    ("Nonlinear compensation", "P+ZPETC+DDOB+CCC", FULL),
    ("The integrated motion control structure", "P", FULL),
    ("The integrated motion control structure vs the recorded controller", "recorded", FULL),
)
SIGNIFICANT_PCT = 50.0
IMPROVEMENT_PCT = 15.0
#: the printed Table 1 ("•" improvement, "••" significant). The ZPETC row is blank in the
#: extracted text; its tracking mark is taken from Sect. 4.3 ("reduced to 1/17th").
PAPER_TABLE1 = {
    "ZPETC": {"tracking": "••", "contouring": "", "friction": ""},
    "CCC": {"tracking": "", "contouring": "••", "friction": ""},
    "DDOB": {"tracking": "", "contouring": "•", "friction": "•"},
    "Nonlinear compensation": {"tracking": "", "contouring": "", "friction": "••"},
    "The integrated motion control structure": {"tracking": "••", "contouring": "••",
                                                "friction": "••"},
}
COLUMNS = {
    "tracking": "max over axes of the max tracking error [um]",
    "contouring": "max contour error [um]",
    "friction": "max over axes of |backlash_um| + |reversal_spike_um| (diagnosis) [um]",
}


def _tracking(m: Mapping[str, Any] | None) -> float | None:
    if not m:
        return None
    vals = [v for k, v in m.items() if k.startswith("tracking_") and k.endswith("_max_um")
            and v is not None]
    return max(vals) if vals else None


def _value(m: Mapping[str, Any] | None, column: str) -> float | None:
    if not m:
        return None
    if column == "tracking":
        return _tracking(m)
    if column == "contouring":
        return m.get("contour_max_um")
    return m.get("reversal_um")


def _pct(before: float | None, after: float | None) -> tuple[float | None, float | None]:
    if before is None or after is None:
        return None, None
    d = before - after
    return (100.0 * d / before if before else None), (100.0 * d / after if after else None)


def _mark(pct: float | None) -> str | None:
    if pct is None:
        return None
    if pct >= SIGNIFICANT_PCT:
        return "••"
    if pct >= IMPROVEMENT_PCT:
        return "•"
    if pct <= -IMPROVEMENT_PCT:
        return "worse"
    return ""


def _median(vals: Sequence[float | None]) -> float | None:
    v = [x for x in vals if x is not None]
    return float(np.median(v)) if v else None


def _metrics_of(entry: Mapping[str, Any], name: str) -> Mapping[str, Any] | None:
    if name == "recorded":
        return entry.get("recorded")
    c = (entry.get("configurations") or {}).get(name)
    return None if c is None else c.get("metrics")


def table1(comparison: Mapping[str, Any]) -> dict[str, Any]:
    """The paper's Table 1 computed from a comparison object (module docstring).

    Parameters
    ----------
    comparison : mapping
        The comparison object of :mod:`dbbkit.sim.replay` (``comparison.json``).

    Returns
    -------
    dict
        ``{"rows", "marks", "columns"}`` (module docstring; errors in µm, changes in %).
    """
    rows = []
    for block, before, after in STACK:
        cols = {}
        for col in COLUMNS:
            per_log = []
            for e in comparison.get("logs", []):
                mb, ma = _metrics_of(e, before), _metrics_of(e, after)
                if mb is None or ma is None:
                    continue
                b, a = _value(mb, col), _value(ma, col)
                pb, pa = _pct(b, a)
                md = e.get("metadata") or {}
                per_log.append({"name": e.get("name"), "feed_mm_min": md.get("feed_mm_min"),
                                "radius_mm": md.get("radius_mm"),
                                "direction": md.get("direction"), "before": b, "after": a,
                                "pct_of_before": pb, "pct_of_after": pa})
            med_b = _median([p["pct_of_before"] for p in per_log])
            cols[col] = {"metric": COLUMNS[col], "mark": _mark(med_b),
                         "median_pct_of_before": med_b,
                         "median_pct_of_after": _median([p["pct_of_after"] for p in per_log]),
                         "n_logs": len(per_log), "per_log": per_log}
        rows.append({"block": block, "before": before, "after": after, "columns": cols,
                     "paper": PAPER_TABLE1.get(block)})
    return {"rows": rows, "columns": dict(COLUMNS),
            "marks": {"••": f"median pct_of_before >= {SIGNIFICANT_PCT:g} %",
                      "•": f"median pct_of_before >= {IMPROVEMENT_PCT:g} %",
                      "worse": f"median pct_of_before <= -{IMPROVEMENT_PCT:g} %",
                      "": "otherwise (no clear effect)", "null": "no data"},
            "basis": "predicted metrics of each replay (recorded = the measured log)"}


def contour_by_feed(comparison: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Max and RMS contour error per configuration and feed, grouped by (test, radius,
    direction) (module docstring).

    Parameters
    ----------
    comparison : mapping
        The comparison object of :mod:`dbbkit.sim.replay`.

    Returns
    -------
    list of dict
        One entry per (test, radius, direction): ``radius_mm``, ``direction``, ``test``,
        ``feeds_mm_min``, ``paper_figures`` and ``series`` (configuration -> ``max_um``,
        ``rms_um`` and their 95 % intervals per feed, µm).
    """
    groups: dict[tuple, dict[str, Any]] = {}
    for e in comparison.get("logs", []):
        md = e.get("metadata") or {}
        feed = md.get("feed_mm_min")
        if feed is None:
            continue
        key = (md.get("test"), md.get("radius_mm"), md.get("direction"))
        g = groups.setdefault(key, {"feeds": {}, "order": []})
        entries = {}
        rec = e.get("recorded")
        if rec is not None:
            entries[f"recorded ({e.get('recorded_controller') or 'unknown'})"] = rec
        for c, d in (e.get("configurations") or {}).items():
            m = dict(d.get("metrics") or {})
            ci = d.get("metrics_ci95") or {}
            m["__ci95__"] = {"max": ci.get("contour_max_um"), "rms": ci.get("contour_rms_um")}
            entries[c] = m
        slot = g["feeds"].setdefault(float(feed), {})
        for name, m in entries.items():
            slot.setdefault(name, m)
            if name not in g["order"]:
                g["order"].append(name)
    out = []
    for (test, radius, direction), g in sorted(
            groups.items(), key=lambda kv: (str(kv[0][0]), kv[0][1] or 0, str(kv[0][2]))):
        feeds = sorted(g["feeds"])
        series = {}
        for name in g["order"]:
            ms = [g["feeds"][f].get(name) for f in feeds]
            series[name] = {"max_um": [None if m is None else m.get("contour_max_um")
                                       for m in ms],
                            "rms_um": [None if m is None else m.get("contour_rms_um")
                                       for m in ms],
                            "max_um_ci95": [None if m is None else
                                            (m.get("__ci95__") or {}).get("max") for m in ms],
                            "rms_um_ci95": [None if m is None else
                                            (m.get("__ci95__") or {}).get("rms") for m in ms]}
        figs = {50.0: "Figs. 15, 16", 150.0: "Figs. 19, 20"}.get(float(radius or 0))
        out.append({"test": test, "radius_mm": radius, "direction": direction,
                    "feeds_mm_min": feeds, "paper_figures": figs, "series": series})
    return out


def _pick(groups: list[dict[str, Any]], radius: float) -> int | None:
    cands = [i for i, g in enumerate(groups) if g["radius_mm"] is not None
             and abs(float(g["radius_mm"]) - radius) < 1e-9]
    for i in cands:
        if groups[i].get("direction") == "ccw":
            return i
    return cands[0] if cands else None


def paper_tables(comparison: Mapping[str, Any]) -> dict[str, Any]:
    """``{"table1", "contour_by_feed", "figures"}`` of a comparison object.

    Parameters
    ----------
    comparison : mapping
        The comparison object of :mod:`dbbkit.sim.replay`.

    Returns
    -------
    dict
        ``comparison["tables"]`` (module docstring).
    """
    groups = contour_by_feed(comparison)
    return {"table1": table1(comparison), "contour_by_feed": groups,
            "figures": {"15_16": _pick(groups, 50.0), "19_20": _pick(groups, 150.0)}}
