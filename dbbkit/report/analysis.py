"""Which analyses a report shows, and running the ones that are missing.

- Analysis results added to the report (:meth:`dbbkit.report.report.Report.add_analysis`,
  from the caller or from JSON inputs) are used as they are, paired with the logs they
  name (by SHA-256 or path); an :class:`~dbbkit.dbb.analyze.AnalysisDetails` brings its
  logs and per-sample arrays, so its circle page is drawn without analysing again.
- Every other test log (circle, line, path) is analysed with
  :func:`dbbkit.dbb.analyze.analyze_details`, logs of the same circle in
  opposite directions together (:func:`dbbkit.log.testkey.pair_directions`), for the
  bi-directional ISO 230-4 numbers (G(b), H, D) and the diagnosis terms that
  need both directions. The controller comparison tabulates one result per log
  and direction: for a pair they are recomputed per direction from the pair's
  per-sample arrays (:func:`direction_runs`), with the same metric functions.
- Identification runs (``test`` = sweep, prbs, chirp) go to the identification
  section instead.

A log that cannot be analysed (say a line asked for circle metrics) does not
stop the report: it is listed as a warning with the reason.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dbbkit.errors import DbbkitError
from dbbkit.log.model import ServoLog
from dbbkit.log.testkey import pair_directions
from dbbkit.report.inputs import Inputs
from dbbkit.report.runs import Run

IDENT_TESTS = ("sweep", "prbs", "chirp")


@dataclass
class Plan:
    """What the report shows: runs for the comparison, runs for the circle pages.

    Attributes
    ----------
    summary_runs : list of Run
        One per log and direction, for the controller comparison.
    circle_runs : list of Run
        One per circle test (both directions together), with its page.
    ident_logs : list of ServoLog
        Identification runs (not analysed).
    notes : list of str
        Warnings shown in the report's Notes.
    failed : list of (str, str)
        (log path, reason) of each log that could not be analysed.
    """

    summary_runs: list[Run] = field(default_factory=list)
    circle_runs: list[Run] = field(default_factory=list)
    ident_logs: list[ServoLog] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    failed: list[tuple[str, str]] = field(default_factory=list)


def _analyze(logs: Sequence[ServoLog], allow_partial_arc: bool = False
             ) -> tuple[dict[str, Any], Any]:
    """(result dict, :class:`~dbbkit.dbb.analyze.AnalysisDetails`) of one analysis."""
    from dbbkit.dbb.analyze import analyze_details
    paths = [lg.source_path for lg in logs]
    details = analyze_details(list(logs), paths=paths if all(paths) else None,
                              allow_partial_arc=allow_partial_arc)
    return details.result.to_json(), details


def _matches(entry: Mapping[str, Any], log: ServoLog, sha: str | None) -> bool:
    if sha and entry.get("sha256") == sha:
        return True
    p = entry.get("path")
    return bool(p and log.source_path and Path(p).resolve() == Path(log.source_path).resolve())


def build_runs(inp: Inputs, *, executor: Any = None, allow_partial_arc: bool = False) -> Plan:
    """Pair the given analyses with their logs, analyse the rest (module docstring).

    Parameters
    ----------
    inp : Inputs
        The report's logs and analyses (CircleAnalysis / PathAnalysis objects, paired
        with the logs they name by SHA-256 or path; AnalysisDetails, which hold their
        logs and arrays).
    executor : concurrent.futures.Executor, optional
        Each group of logs is analysed, and its circle page drawn, as one task
        (:mod:`dbbkit.report.parallel`; default in this process).
    allow_partial_arc : bool
        Evaluate circles with less than 360 deg at constant feed (flagged).

    Returns
    -------
    Plan
        ``Plan.failed`` lists ``(log path, reason)`` of every log not analysed.
    """
    from dbbkit.dbb.analyze import AnalysisDetails
    plan = Plan()
    test_logs = []
    for lg in inp.logs:
        if lg.metadata.test in IDENT_TESTS:
            plan.ident_logs.append(lg)
        else:
            test_logs.append(lg)
    covered: set[int] = set()
    for a in inp.analyses:
        if isinstance(a, AnalysisDetails):  # analysed by the caller, arrays included
            covered.update(id(lg) for lg in a.logs)
            group = list(a.logs)
            summary, circles = _runs_of(group, a.result.to_json(), a)
            for r in summary + circles:
                r.logs = [group[i] for i in r.log_indices]
            plan.summary_runs.extend(summary)
            plan.circle_runs.extend(circles)
            continue
        a = a.to_json()
        entries = a.get("logs") or []
        mine = [lg for lg in test_logs
                if any(_matches(e, lg, lg.sha256) for e in entries)]
        covered.update(id(lg) for lg in mine)
        run = Run(a, mine)
        plan.summary_runs.append(run)
        if run.is_circle:
            plan.circle_runs.append(run)
    rest = [lg for lg in test_logs if id(lg) not in covered]
    from dbbkit.report.parallel import Inline
    ex = executor if executor is not None else Inline()
    pairing = pair_directions([lg.metadata for lg in rest],
                              names=[lg.source_path or f"log {i + 1}"
                                     for i, lg in enumerate(rest)])
    plan.notes.extend(f"Bi-directional analysis: {w}" for w in pairing.warnings)
    groups = [[rest[i] for i in g] for g in pairing.groups]
    futures = [ex.submit(_process_group, list(g), allow_partial_arc) for g in groups]
    for group, fut in zip(groups, futures):
        outcome = fut.result()
        summary, circles, notes, failed = outcome
        for r in summary + circles:  # workers return runs without their logs
            r.logs = [group[i] for i in r.log_indices] if r.log_indices is not None else r.logs
        plan.summary_runs.extend(summary)
        plan.circle_runs.extend(circles)
        plan.notes.extend(notes)
        plan.failed.extend(failed)
    return plan


def _finish(run: Run, idx: list[int]) -> Run:
    """Draw a circle run's page, and drop what a worker should not send back."""
    from dbbkit.report.circle import circle_section, circle_title
    if run.is_circle:
        run.section = circle_section(run, circle_title(run))
    run.details = None
    run.logs = []
    run.log_indices = idx
    return run


def _runs_of(group: list[ServoLog], result: dict[str, Any], details: Any
             ) -> tuple[list[Run], list[Run]]:
    """(summary runs, circle runs) of one analysis of ``group`` with its details: one
    summary run per direction of a pair, the circle page drawn."""
    summary: list[Run] = []
    circles: list[Run] = []
    run = Run(result, list(group), details)
    if len(group) == 1:
        summary.append(run)
    elif details is not None:
        for dr in direction_runs(details):
            dr.logs = []
            summary.append(dr)
    _finish(run, list(range(len(group))))
    if run.is_circle:
        circles.append(run)
    return summary, circles


def _process_group(group: list[ServoLog], allow_partial_arc: bool = False
                   ) -> tuple[list[Run], list[Run], list[str], list[tuple[str, str]]]:
    """Analyse one group (a log, or a circle in both directions) and build its circle page.

    Returns (summary runs, circle runs, notes, (path, reason) of the logs not analysed).
    The circle page (figures included) is built here, so that a worker process sends back
    only the page and the result dicts: the runs carry ``log_indices`` into ``group``
    instead of the logs, and no arrays.
    """
    summary: list[Run] = []
    circles: list[Run] = []
    notes: list[str] = []
    failed: list[tuple[str, str]] = []

    def reason(exc: DbbkitError, lg: ServoLog) -> tuple[str, str]:
        name = str(lg.source_path or "log")
        msg = str(exc)
        return name, msg[len(name) + 2:] if msg.startswith(f"{name}: ") else msg

    try:
        result, details = _analyze(group, allow_partial_arc)
    except DbbkitError as exc:
        if len(group) == 1:
            return [], [], [f"Not analysed: {exc}"], [reason(exc, group[0])]
        notes.append(f"Bi-directional analysis failed, directions analysed separately: {exc}")
        for i, lg in enumerate(group):
            try:
                r, d = _analyze([lg], allow_partial_arc)
            except DbbkitError as exc1:
                notes.append(f"Not analysed: {exc1}")
                failed.append(reason(exc1, lg))
                continue
            run = _finish(Run(r, [lg], d), [i])
            summary.append(run)
            if run.is_circle:
                circles.append(run)
        return summary, circles, notes, failed
    if len(group) > 1 and details is None:
        # no per-sample arrays to split by direction: analyse each log alone
        for i, lg in enumerate(group):
            r, d = _analyze([lg], allow_partial_arc)
            summary.append(_finish(Run(r, [lg], d), [i]))
        run = _finish(Run(result, list(group), details), list(range(len(group))))
        return summary, [run] if run.is_circle else [], notes, failed
    s, c = _runs_of(group, result, details)
    return s, c, notes, failed


def direction_runs(details: Any) -> list[Run]:
    """One summary :class:`Run` per direction of a bi-directional analysis.

    Max and RMS of the tracking and contour error are recomputed over that
    direction's evaluation window (:func:`dbbkit.metrics.max_rms_um`, the same
    function the analysis uses), and the per-direction ISO numbers (the metric
    registry's :func:`~dbbkit.dbb.metric_registry.per_direction_circle_metrics`,
    read through it) are copied and the bi-directional ones left None, so the result
    equals a single-direction analysis of that log without running the evaluation twice.

    Parameters
    ----------
    details : AnalysisDetails
        A bi-directional analysis with its per-sample arrays
        (:func:`dbbkit.dbb.analyze.analyze_details`).

    Returns
    -------
    list of Run
        One per (log, direction) of ``details.runs``, flagged
        ``split_from_bidirectional``.
    """
    from dbbkit.dbb.metric_registry import (bidirectional_circle_metrics, circle_key,
                                            per_direction_circle_metrics)
    from dbbkit.metrics import max_rms_um
    result = details.result
    res = result.to_json()
    circ = res.get("circle") or {}
    figures = [(circle_key(m), dict(m.items(result))) for m in per_direction_circle_metrics()]
    out = []
    for rd in details.runs:
        w = rd.window
        d = rd.direction
        one = {"dbbkit_version": res.get("dbbkit_version"),
               "logs": [res["logs"][rd.log_index]],
               "tracking_um": {a: max_rms_um(v, w) for a, v in rd.tracking_error_um.items()},
               "contour_um": {**max_rms_um(rd.contour_error_um, w),
                              "path": (res.get("contour_um") or {}).get("path", "circle")},
               "circle": {**{k: circ.get(k) for k in ("radius_mm", "center_mm", "feed_mm_min")},
                          "directions": [d],
                          **{key: {d: values.get(d)} for key, values in figures},
                          **{circle_key(m): None for m in bidirectional_circle_metrics()}},
               "split_from_bidirectional": True}
        out.append(Run(one, [details.logs[rd.log_index]], None, log_indices=[rd.log_index]))
    return out
