"""Replay section: what each controller configuration would do, from ``comparison.json``.

Reads the replay output folder of :func:`dbbkit.sim.replay.replay_to_folder`
(format in that module's docstring) and shows:

- the model validation per replayed log (tracking-error fit per axis, replayed
  against recorded max contour error, the verdict and its reasons), with a
  figure of recorded against replayed tracking error;
- predicted max and RMS contour error per configuration against the recording,
  with the improvement in both of the paper's conventions
  ((before − after)/before and (before − after)/after, NOTES.md pitfall 11);
- the predicted contour error by feed (the paper's Figs. 15/16 and 19/20) and
  the paper's Table 1 computed (:mod:`dbbkit.sim.tables`), beside the printed marks;
- per log, the contour error against angle of every configuration.

Per-sample figures need the simulated MCAP logs of the folder; when a file is
missing the figure is left out with a note, the tables still stand.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dbbkit.dbb.metric_registry import label_of
from dbbkit.errors import DbbkitError
from dbbkit.log.model import ServoLog
from dbbkit.report import plots
from dbbkit.report.records import (Cell, FigureBlock, Paragraph, Section, Table, fmt_num)
from dbbkit.report.runs import order_controllers
from dbbkit.report.summary import best_flags
from dbbkit.report.traces import circle_trace

RECORDED_COLOR = "#111827"


def _entry_label(e: Mapping[str, Any]) -> str:
    md = e.get("metadata") or {}
    bits = []
    if md.get("radius_mm"):
        bits.append(f"R{float(md['radius_mm']):g}")
    if md.get("feed_mm_min"):
        bits.append(f"F{float(md['feed_mm_min']):g}")
    if md.get("direction"):
        bits.append(str(md["direction"]).upper())
    label = " ".join(bits) or str(e.get("name", "log"))
    rec = e.get("recorded_controller")
    return f"{label} · {rec}" if rec else label


def _sort_key(e: Mapping[str, Any]):
    md = e.get("metadata") or {}
    return (float(md.get("radius_mm") or 0), float(md.get("feed_mm_min") or 0),
            str(md.get("direction") or ""), str(e.get("name")))


def _read(folder: Path | None, rel: str | None, held: Mapping[str, Any] | None = None
          ) -> ServoLog | None:
    """The replayed log ``folder/rel``: the caller's object if it holds one, else read."""
    if not rel:
        return None
    if held and rel in held:
        return held[rel]
    if folder is None:
        return None
    from dbbkit.log.registry import read_log
    p = folder / rel
    try:
        return read_log(p) if p.is_file() else None
    except DbbkitError:
        return None


def _read_json(folder: Path | None, rel: str | None, held: Mapping[str, Any] | None = None
               ) -> Mapping[str, Any] | None:
    """The analysis JSON written beside a replayed log (or the caller's object), or None."""
    if not rel:
        return None
    if held and rel in held:
        obj = held[rel]
        return obj.to_json() if hasattr(obj, "to_json") else obj
    if folder is None:
        return None
    import json
    try:
        data = json.loads((folder / rel).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, Mapping) else None


def _pct(d: Mapping[str, Any] | None, key: str) -> str:
    v = (d or {}).get(key)
    return "—" if v is None else f"{v:+.0f} %"


def validation_table(entries: Sequence[Mapping[str, Any]]) -> Table:
    """The model validation per replayed log: fit per axis, max contour recorded against
    replayed, the verdict with its reasons.

    Parameters
    ----------
    entries : sequence of mapping
        The ``logs`` entries of a ``comparison.json``.

    Returns
    -------
    Table
    """
    rows = []
    for e in entries:
        v = e.get("validation")
        if not v:
            rows.append([Cell(_entry_label(e))] + [Cell("—") for _ in range(7)] +
                        [Cell("not validated")])
            continue
        fit = v.get("fit_percent") or {}
        verdict = "ok" if v.get("ok") else \
            "FLAGGED: " + "; ".join(v.get("reasons") or ["model does not explain the recording"])
        rows.append([Cell(_entry_label(e)), Cell(str(v.get("controller"))),
                     Cell(str(v.get("gains"))),
                     Cell(fmt_num(fit.get("x")), numeric=True),
                     Cell(fmt_num(fit.get("y")), numeric=True),
                     Cell(fmt_num(v.get("max_contour_recorded_um")), numeric=True),
                     Cell(fmt_num(v.get("max_contour_replayed_um")), numeric=True),
                     Cell(f"{v['max_contour_diff_um']:+.2f}" if v.get("max_contour_diff_um")
                          is not None else "—", numeric=True),
                     Cell(verdict)])
    return Table(["log · recorded controller", "replayed as", "gains", "tracking fit X [%]",
                  "tracking fit Y [%]", "max contour recorded [µm]",
                  "max contour replayed [µm]", "difference [µm]", "verdict"], rows,
                 caption="Model validation: the recorded configuration replayed on the "
                         "identified model, against the recording")


def prediction_table(entries: Sequence[Mapping[str, Any]], controllers: Sequence[str],
                     metric: str, what: str) -> Table:
    """A metric per replayed log and configuration beside the recording (best marked).

    Parameters
    ----------
    entries : sequence of mapping
        The ``logs`` entries of a ``comparison.json``.
    controllers : sequence of str
        The columns, in order.
    metric : str
        A replay metric name (``'contour_max_um'``...).
    what : str
        Its name in the caption.

    Returns
    -------
    Table
    """
    rows = []
    for e in entries:
        rec = (e.get("recorded") or {}).get(metric)
        confs = e.get("configurations") or {}
        vals = [(confs.get(c) or {}).get("metrics", {}).get(metric) for c in controllers]
        flags = best_flags([rec, *vals])
        rows.append([Cell(_entry_label(e)),
                     Cell(fmt_num(rec), numeric=True, best=flags[0])] +
                    [Cell(fmt_num(v), numeric=True, best=f) for v, f in zip(vals, flags[1:])])
    return Table(["log", "recorded", *controllers], rows,
                 caption=f"Predicted {what} [µm] per configuration (recorded = measured)",
                 notes=["Best value of each row highlighted ◆."])


def improvement_table(entries: Sequence[Mapping[str, Any]], controllers: Sequence[str],
                      metric: str, conventions: Mapping[str, str]) -> Table:
    """The improvement of ``metric`` over the recording per log and configuration, in
    both of the paper's conventions.

    Parameters
    ----------
    entries : sequence of mapping
        The ``logs`` entries of a ``comparison.json``.
    controllers : sequence of str
        The columns, in order.
    metric : str
        A replay metric name.
    conventions : mapping of str to str
        The comparison's ``conventions`` (stated under the table).

    Returns
    -------
    Table
    """
    rows = []
    for e in entries:
        confs = e.get("configurations") or {}
        cells = [Cell(_entry_label(e))]
        for c in controllers:
            imp = ((confs.get(c) or {}).get("improvement_percent") or {}).get(metric)
            cells.append(Cell(f"{_pct(imp, 'pct_of_before')} / {_pct(imp, 'pct_of_after')}",
                              numeric=True))
        rows.append(cells)
    notes = [f"{k}: {v}" for k, v in conventions.items()]
    return Table(["log", *controllers], rows,
                 caption="Improvement of the max contour error over the recording: "
                         "(before − after)/before / (before − after)/after",
                 notes=notes)


#: (comparison metric, table label) of the held-out error table, labels from the registry
HELDOUT_METRICS = tuple((m, label_of(m)) for m in (
    "contour_max_um", "contour_rms_um", "tracking_x_max_um", "tracking_y_max_um",
    "tracking_x_rms_um", "tracking_y_rms_um"))


def heldout_blocks(entries: Sequence[Mapping[str, Any]]) -> list[Any]:
    """Held-out prediction error per feed: the replay of the recorded configuration is a
    prediction of a test not used for identification; its error (replayed - recorded) per
    metric, as a table and a plot against feed, shows how far the predictions can be
    trusted at each feed.

    Parameters
    ----------
    entries : sequence of mapping
        The ``logs`` entries of a ``comparison.json``.

    Returns
    -------
    list of Table and FigureBlock
        Empty when no entry has a held-out error.
    """
    rows = []
    by_group: dict[str, dict[str, list]] = {}
    for e in entries:
        ho = e.get("heldout_error")
        if not ho:
            continue
        rec = e.get("recorded") or {}
        cells = [Cell(_entry_label(e))]
        for m, _ in HELDOUT_METRICS:
            d, r = ho.get(m), rec.get(m)
            pct = "" if (d is None or not r) else f" ({100 * d / r:+.1f} %)"
            cells.append(Cell("—" if d is None else f"{d:+.2f}{pct}", numeric=True))
        v = e.get("validation") or {}
        cells.append(Cell("—" if v.get("recorded_within_ci95") is None else
                          ("yes" if v["recorded_within_ci95"] else "no")))
        rows.append(cells)
        md = e.get("metadata") or {}
        if md.get("feed_mm_min"):
            key = f"R{float(md.get('radius_mm') or 0):g} {str(md.get('direction') or '').upper()}"
            g = by_group.setdefault(key, {"feed": [], "max": [], "rms": []})
            g["feed"].append(float(md["feed_mm_min"]))
            g["max"].append(ho.get("contour_max_um"))
            g["rms"].append(ho.get("contour_rms_um"))
    if not rows:
        return []
    out: list[Any] = [Table(["log", *[f"{w} [µm]" for _, w in HELDOUT_METRICS],
                             "recorded max contour inside the 95 % interval"], rows,
                            caption="Held-out prediction error: the recorded configuration "
                                    "replayed on the identified model minus the recording "
                                    "(a test not used for identification)",
                            notes=["The other configurations' intervals are widened by this "
                                   "error, relative to the recorded value."])]
    series = []
    for i, (key, g) in enumerate(sorted(by_group.items())):
        order = np.argsort(g["feed"])
        f = np.asarray(g["feed"])[order]
        for what, dash in (("max", "-"), ("rms", "--")):
            y = np.array([np.nan if v is None else v for v in np.asarray(g[what],
                                                                        dtype=object)[order]],
                         dtype=float)
            series.append(plots.Series(f"{key} {what} contour", f, y,
                                       plots.controller_color(key, i), dash))
    if series:
        out.append(FigureBlock(plots.lines_xy(
            series, xlabel="feed [mm/min]", ylabel="replayed − recorded [µm]",
            title="Held-out prediction error of the contour error by feed"),
            caption="Max (solid) and RMS (dashed) contour error of the replayed recorded "
                    "configuration minus the recording, per feed.", width="half"))
    return out


def _mark_cell(col: Mapping[str, Any]) -> Cell:
    mark = col.get("mark") or "–"
    pb, pa = col.get("median_pct_of_before"), col.get("median_pct_of_after")
    text = mark if pb is None else f"{mark}  {pb:.0f} %"
    title = None if pb is None else (f"median (before − after)/before {pb:.1f} %, "
                                     f"(before − after)/after {fmt_num(pa)} %")
    return Cell(text, title=title)


def table1(tables: Mapping[str, Any]) -> Table | None:
    """The paper's Table 1 computed: marks and median improvement, the printed marks beside.

    Parameters
    ----------
    tables : mapping
        The comparison's ``tables`` (:mod:`dbbkit.sim.tables`).

    Returns
    -------
    Table or None
        None when there is no ``table1``.
    """
    t1 = (tables or {}).get("table1")
    if not t1 or not t1.get("rows"):
        return None
    cols = ("tracking", "contouring", "friction")
    rows = []
    for r in t1["rows"]:
        cells = [Cell(str(r.get("block"))), Cell(f"{r.get('before')} → {r.get('after')}")]
        cells += [_mark_cell((r.get("columns") or {}).get(c) or {}) for c in cols]
        paper = r.get("paper")
        cells.append(Cell(" / ".join((paper.get(c) or "–") for c in cols) if paper else "—"))
        rows.append(cells)
    notes = ["• improvement, •• significant improvement, – none. The percentage is the median "
             "over the replayed logs of (before − after)/before; hover a cell for "
             "(before − after)/after too (both conventions per log are in the improvement "
             "table).",
             "Tracking: max over axes of the max tracking error; contouring: max contour "
             "error; friction: reversal error |backlash| + |reversal spike| at the axis "
             "reversals."]
    marks = t1.get("marks")
    if isinstance(marks, Mapping):
        notes.append("Marks: " + ", ".join(f"{k} {v}" for k, v in marks.items()))
    return Table(["block", "change", "tracking accuracy", "contouring accuracy",
                  "friction elimination", "paper (T / C / F)"], rows, label_columns=2,
                 caption="The paper's Table 1, computed from the replays (predicted)",
                 notes=notes)


def _bars(tables: Mapping[str, Any], machine: str | None = None) -> list[FigureBlock]:
    out = []
    for g in (tables or {}).get("contour_by_feed") or []:
        feeds = [f"F{float(f):g}" for f in g.get("feeds_mm_min") or []]
        series = g.get("series") or {}
        if not feeds or not series:
            continue
        label = f"R{float(g.get('radius_mm') or 0):g} {str(g.get('direction') or '').upper()}"
        fig_ref = (f" (paper {g['paper_figures']})"
                   if g.get("paper_figures") and machine == "paper-vmc" else "")
        for key, what in (("max_um", "Max"), ("rms_um", "RMS")):
            ser = {name: s.get(key) or [] for name, s in series.items()}
            ivs = {name: s.get(key + "_ci95") for name, s in series.items()
                   if any(c is not None for c in (s.get(key + "_ci95") or []))}
            word = what if what == "RMS" else what.lower()
            out.append(FigureBlock(plots.grouped_bars(
                feeds, ser, ylabel=f"{what} contour error [µm]",
                title=f"Predicted {word} contour error · {label}", width_in=4.8,
                height_in=3.0, intervals=ivs or None),
                caption=f"{what} contour error predicted per configuration and feed, "
                        f"{label}{fig_ref}; 'recorded' is the measurement."
                        + (" Error bars: 95 % prediction intervals (parameter draws, "
                           "encoder-grid phase, widened by the held-out error)." if ivs
                           else ""), width="half"))
    return out


def _log_section(folder: Path | None, e: Mapping[str, Any], controllers: Sequence[str],
                 recorded: ServoLog | None, held: Mapping[str, Any] | None = None) -> Section:
    """One recorded log's replay page; ``held`` maps the entry's relative file names to
    objects the caller has in memory (then those files are not read)."""
    sec = Section(f"Replay · {_entry_label(e)} · {e.get('name')}", level=3)
    v = e.get("validation") or {}
    vlog = _read(folder, (v.get("files") or {}).get("log"), held)
    if recorded is not None and vlog is not None:
        panels = {}
        for axis in recorded.axes:
            if axis in vlog.axes:
                t = recorded.t - recorded.t[0]
                panels[axis.upper()] = [
                    plots.Series("recorded", t, recorded.tracking_error_mm(axis) * 1e3,
                                 RECORDED_COLOR),
                    plots.Series(f"replayed {v.get('controller')}", vlog.t - vlog.t[0],
                                 vlog.tracking_error_mm(axis) * 1e3, "#f59e0b")]
        if panels:
            fit = v.get("fit_percent") or {}
            sec.blocks.append(FigureBlock(plots.signals_vs_time(
                panels, ylabel="[µm]", title="Model validation: tracking error, recorded "
                                             "against replayed"),
                caption="Fit (NRMSE) " + ", ".join(f"{a.upper()} {fmt_num(p)} %"
                                                    for a, p in fit.items()) + ".",
                width="full"))
    series = []
    if recorded is not None and recorded.metadata.radius_mm:
        try:  # the validation replay shares the recording's samples and window
            tr = circle_trace(recorded, _read_json(folder, (v.get("files") or {}).get("analysis"),
                                                   held))
            series.append(plots.Series("recorded", tr.angle_deg, tr.radial_um, RECORDED_COLOR))
        except DbbkitError:
            pass
    missing = []
    for i, c in enumerate(controllers):
        conf = (e.get("configurations") or {}).get(c) or {}
        lg = _read(folder, (conf.get("files") or {}).get("log"), held)
        if lg is None:
            missing.append(c)
            continue
        try:
            tr = circle_trace(lg, _read_json(folder, (conf.get("files") or {}).get("analysis"),
                                             held))
        except DbbkitError:
            continue
        series.append(plots.Series(c, tr.angle_deg, tr.radial_um, plots.controller_color(c, i)))
    if series:
        sec.blocks.append(FigureBlock(plots.contour_vs_angle(
            series, title="Predicted contour error against angle", width_in=7.2,
            height_in=3.2), caption="Over the ISO 230-4 evaluation revolution of each run "
                                    "(feed ramps and overshoot arcs excluded), on the identified "
                                    "model; recorded = measured.",
            width="full"))
    if missing:
        sec.blocks.append(Paragraph("Simulated logs not found for: " + ", ".join(missing),
                                    kind="note"))
    for n in e.get("notes") or []:
        sec.blocks.append(Paragraph(str(n), kind="note"))
    return sec


def _held(e: Mapping[str, Any], files: Mapping[str, Any]) -> dict[str, Any]:
    """The entry's files (relative names) among the objects held in memory."""
    rels = [rel for part in [e.get("validation") or {},
                             *(e.get("configurations") or {}).values()]
            for rel in ((part or {}).get("files") or {}).values() if rel]
    return {rel: files[rel] for rel in rels if rel in files}


def replay_sections(replays: Sequence[tuple[Path | None, Mapping[str, Any],
                                            Mapping[str, Any]]],
                    by_sha: Mapping[str, ServoLog] | None = None,
                    executor: Any = None) -> list:
    """The replay sections of every replay (see the module docstring).

    Parameters
    ----------
    replays : sequence of (Path or None, mapping, mapping)
        Per replay: its folder (None: nothing to read from disk), the
        ``comparison.json`` object, and the simulated logs and analyses held in memory
        by their names relative to the folder (those are not read).
    by_sha : mapping of str to ServoLog, optional
        The recorded logs among the report's logs by SHA-256, so the validation
        figure shows the recording without reading it again.
    executor : concurrent.futures.Executor, optional
        Each log's page is one of its tasks (default in this process).

    Returns
    -------
    list
        Sections, and :class:`~concurrent.futures.Future` objects of the per-log pages
        (:func:`dbbkit.report.parallel.resolve`).
    """
    from dbbkit.report.parallel import Inline
    ex = executor if executor is not None else Inline()
    out: list = []
    by_sha = dict(by_sha or {})
    for folder, comp, files in replays:
        entries = sorted(comp.get("logs") or [], key=_sort_key)
        controllers = order_controllers(list(comp.get("controllers") or []))
        prof = comp.get("profile") or {}
        sec = Section(f"Replay: predicted controllers · {prof.get('machine', '')}".rstrip(" ·"))
        sec.blocks.append(Paragraph(
            f"{len(entries)} recorded log(s) replayed through {len(controllers)} "
            f"configuration(s) on the identified model of '{prof.get('machine', '?')}' "
            f"(design: {comp.get('design', '?')})"
            + (f", from {folder}" if folder is not None else "") + ". Predictions are "
            "simulations, not measurements; trust them where the model validation below "
            "passes.", kind="note"))
        flagged = [e for e in entries if (e.get("validation") or {}).get("ok") is False]
        if flagged:
            sec.blocks.append(Paragraph(
                f"{len(flagged)} log(s) flagged: the identified model does not explain the "
                "recording; their predictions should not be trusted ("
                + ", ".join(_entry_label(e) for e in flagged) + ").", kind="warning"))
        sec.blocks.append(validation_table(entries))
        sec.blocks.extend(heldout_blocks(entries))
        t1 = table1(comp.get("tables") or {})
        if t1 is not None:
            sec.blocks.append(t1)
        sec.blocks.append(prediction_table(entries, controllers, "contour_max_um",
                                           "max contour error"))
        sec.blocks.append(prediction_table(entries, controllers, "contour_rms_um",
                                           "RMS contour error"))
        sec.blocks.append(improvement_table(entries, controllers, "contour_max_um",
                                            comp.get("conventions") or {}))
        sec.blocks.extend(_bars(comp.get("tables") or {}, prof.get("machine")))
        out.append(sec)
        for e in entries:
            rec = by_sha.get(e.get("sha256"))
            if rec is None and e.get("path"):
                rec = _read(Path("."), str(e["path"]))
            out.append(ex.submit(_log_section, folder, e, controllers, rec,
                                 _held(e, files)))
    return out
