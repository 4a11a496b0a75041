"""The batch index page: one self-contained HTML summary of a ``dbbkit batch`` run
with links to the per-log reports.

It renders the batch's ``results.json`` document (a plain dict, see
``docs/batch.md``), so it depends on nothing from :mod:`dbbkit.batch` (the
report layer sits before the batch layer). The template is
``templates/batch_index.html.jinja`` (package data, autoescaped: metadata such
as a machine name containing ``<script>`` renders as text).

:func:`render_log_page` is a plain per-log page (metadata and every metric)
that the batch writes when the full report (:func:`dbbkit.report.html.render_report`)
is not available.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import jinja2

#: Columns of the per-log table on the index: (header, metric path, unit).
INDEX_COLUMNS: tuple[tuple[str, str], ...] = (
    ("contour max", "contour_um.max"),
    ("contour RMS", "contour_um.rms"),
    ("track. x max", "tracking_um.x.max"),
    ("track. y max", "tracking_um.y.max"),
    ("G lsc", "circle.G_lsc_um.{dir}"),
    ("backlash x", "diagnosis.backlash_um.x"),
    ("backlash y", "diagnosis.backlash_um.y"),
)

#: Values of the table of direction pairs.
PAIR_COLUMNS = ("circle.G_b_um", "circle.H_um", "diagnosis.servo_mismatch_ms")


def _env() -> jinja2.Environment:
    env = jinja2.Environment(loader=jinja2.PackageLoader("dbbkit.report", "templates"),
                             autoescape=True, undefined=jinja2.StrictUndefined,
                             trim_blocks=True, lstrip_blocks=True)
    env.filters["num"] = fmt_value
    return env


def fmt_value(value: Any, digits: int = 4) -> str:
    """A number for a table cell.

    Parameters
    ----------
    value : object
        A number (``digits`` significant figures), a bool (``true``/``false``), None or a
        non-finite number (``–``), or anything else (its text).
    digits : int
        Significant figures.

    Returns
    -------
    str
    """
    if value is None:
        return "–"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, (int, float)):
        if not math.isfinite(float(value)):
            return "–"
        return f"{value:.{digits}g}"
    return str(value)


def _get(analysis: Mapping[str, Any] | None, dotted: str) -> Any:
    node: Any = analysis
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return None
        node = node[part]
    return node


def _flat(d: Any, prefix: str = "") -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = []
    if isinstance(d, Mapping):
        for k in sorted(d):
            out.extend(_flat(d[k], f"{prefix}{k}."))
    elif isinstance(d, list) and d and all(isinstance(x, Mapping) for x in d):
        for i, x in enumerate(d):
            out.extend(_flat(x, f"{prefix}{i}."))
    else:
        out.append((prefix[:-1], d))
    return out


def _row_values(entry: Mapping[str, Any]) -> list[Any]:
    analysis = entry.get("analysis")
    md = (entry.get("metadata") or [{}])[0]
    direction = md.get("direction") or "ccw"
    return [_get(analysis, path.format(dir=direction)) for _, path in INDEX_COLUMNS]


def group_label(key: Mapping[str, Any]) -> str:
    """The label of a batch group, absent parts left out.

    Parameters
    ----------
    key : mapping
        ``machine``, ``test``, ``radius_mm``, ``feed_mm_min``, ``direction``,
        ``controller`` (any may be absent).

    Returns
    -------
    str
        E.g. ``paper-vmc · circle · R50 mm · F3000 mm/min · ccw · P+VFF``, or
        ``no metadata``.
    """
    parts = [key.get("machine"), key.get("test"),
             None if key.get("radius_mm") is None else f"R{fmt_value(key['radius_mm'])} mm",
             None if key.get("feed_mm_min") is None else f"F{fmt_value(key['feed_mm_min'])} mm/min",
             key.get("direction"), key.get("controller")]
    text = " · ".join(str(p) for p in parts if p not in (None, ""))
    return text or "no metadata"


def render_batch_index(doc: Mapping[str, Any]) -> str:
    """HTML text of the index page for a batch results document.

    Parameters
    ----------
    doc : mapping
        The batch's ``results.json`` content: ``entries`` (with ``id``, ``name``,
        ``kind``, ``status``, ``report``, ``metadata``, ``analysis``), ``groups``,
        ``errors``, ``comparisons``, ``missing``, ``skipped``, ``summary``.

    Returns
    -------
    str
        One self-contained HTML page.
    """
    entries = {e["id"]: e for e in doc.get("entries", [])}
    groups = []
    for g in doc.get("groups", []):
        rows = []
        for eid in g["entries"]:
            e = entries.get(eid)
            if e is None:
                continue
            rows.append({"entry": e, "cells": _row_values(e)})
        groups.append({"key": g["key"], "label": group_label(g["key"]), "rows": rows})
    pairs = [{"entry": e, "cells": [_get(e.get("analysis"), k) for k in PAIR_COLUMNS]}
             for e in doc.get("entries", []) if e.get("kind") == "pair"]
    comps = doc.get("comparisons") or []
    return _env().get_template("batch_index.html.jinja").render(
        doc=doc, summary=doc.get("summary", {}), groups=groups, pairs=pairs,
        columns=[c for c, _ in INDEX_COLUMNS],
        regressions=[c for c in comps if c["status"] == "regressed"],
        improvements=[c for c in comps if c["status"] == "improved"],
        errors=doc.get("errors", []), missing=doc.get("missing", []),
        new=doc.get("new", []), skipped=doc.get("skipped", []),
        warnings=doc.get("warnings", []), page="index")


def render_log_page(entry: Mapping[str, Any], *, title: str | None = None) -> str:
    """HTML text of a plain per-log page: metadata and every analysis value.

    Parameters
    ----------
    entry : mapping
        A batch entry (``metadata``, ``analysis``, ``name``/``id``).
    title : str, optional
        Default the entry's name.

    Returns
    -------
    str
        One self-contained HTML page.
    """
    md = (entry.get("metadata") or [{}])
    return _env().get_template("batch_index.html.jinja").render(
        page="log", title=title or entry.get("name", entry.get("id", "log")), entry=entry,
        metadata=md, values=_flat(entry.get("analysis") or {}), doc={}, summary={})
