"""``dbbkit analyze``: tracking and contour error, ISO 230-4 circular test, diagnosis.

Public API
----------
``analyze(logs, *, paths=None, path_kind=None, allow_partial_arc=False)``
    A :class:`~dbbkit.dbb.result.CircleAnalysis` or
    :class:`~dbbkit.dbb.result.PathAnalysis`, whose ``to_json()`` has the keys of
    DESIGN.md "JSON results" (plus extra keys: ``iso230_4``, ``notes``, ``details``). One call is one analysis: a single
    log, or two logs of the **same circle in opposite directions** (or one log that
    holds both directions), analysed together so that G(b), H, D, squareness and
    servo mismatch are defined. :func:`group_logs` pairs a list of logs into such
    analyses.
``analyze_details(...) -> AnalysisDetails``
    The same analysis with the per-sample arrays behind it, for plots.

:class:`AnalysisDetails` (for the report and batch code)
    ``result``: the result object above; ``path``: the commanded path (:mod:`dbbkit.geometry`
    ``CirclePath``/``LinePath``/``PolylinePath`` or ``None`` for single-axis logs);
    ``plane``: the two axis names (e.g. ``('x', 'y')``); ``logs``: the input logs;
    ``runs``: one :class:`RunDetails` per (log, direction) -- for a non-circle log one
    run with ``direction=None`` -- each holding arrays **over all samples of its log**
    (so they index like the log's signals):

    ============================== ==============================================
    ``log_index``, ``direction``    which log and which direction (``'ccw'``/``'cw'``)
    ``t_s``                         time [s]
    ``window``                      bool mask of the evaluation window
    ``start``, ``stop``             the window as a slice of the log
    ``angle_rad``                   circle: polar angle of the feedback point about
                                    the nominal centre, [0, 2 pi); else ``None``
    ``path_length_mm``              commanded path length travelled since sample 0
    ``radial_deviation_um``         circle: distance from the nominal centre minus
                                    the nominal radius (= contour error); else None
    ``radial_deviation_lsc_um``     circle: distance from this direction's LSC
                                    centre minus the LSC radius; else None
    ``contour_error_um``            signed distance to the commanded path
    ``tracking_error_um``           {axis: command - feedback} for every axis
    ``model_um``                    circle: the fitted diagnosis model of the radial
                                    deviation inside the window (NaN outside)
    ``smooth_model_um``             the same without reversal steps (harmonics only)
    ============================== ==============================================

    ``diagnosis``: the :class:`~dbbkit.dbb.diagnosis.Diagnosis` (spectra, spikes) or
    ``None``.

Evaluation window: circles use the ISO 230-4 evaluation arc found by
:mod:`dbbkit.dbb.arc` (feed ramps and overshoot arcs dropped); other paths use every
sample. Max and RMS of tracking and contour error are taken over the window(s) of
all runs together.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dbbkit._io import json_safe, sha256_file
from dbbkit import __version__
from dbbkit.dbb import _threads
from dbbkit.dbb import arc as arcmod
from dbbkit.dbb import glitches
from dbbkit.dbb import iso230_4 as iso
from dbbkit.dbb.diagnosis import Diagnosis, DirectionData, diagnose
from dbbkit.dbb.result import CircleAnalysis, PathAnalysis
from dbbkit.errors import AnalysisError
from dbbkit.geometry import (CirclePath, LinePath, PolylinePath, _nominal_circle,
                             non_circle_path, on_circle_tolerance_mm, path_length_mm, plane_axes,
                             requested_path_kind)
from dbbkit.log.model import ServoLog
from dbbkit.log.testkey import pair_directions
from dbbkit.metrics import MM_TO_UM, max_rms_um

MIN_SAMPLES = 36
RADIUS_MATCH_REL = 1e-4
FEED_MATCH_REL = 0.02

__all__ = ["analyze", "analyze_details", "group_logs", "AnalysisDetails",
           "RunDetails", "Evaluation", "evaluation_of"]


@dataclass(frozen=True, eq=False)
class RunDetails:
    """Per-sample arrays of one (log, direction), over all samples of its log.

    Attributes
    ----------
    log_index : int
        Which log of the analysis.
    direction : str or None
        ``'ccw'`` or ``'cw'``; None for a path that is not a circle.
    t_s : ndarray
        Time [s].
    window : ndarray of bool
        The evaluation window.
    start, stop : int
        The window as a slice of the log.
    angle_rad : ndarray or None
        Circle: polar angle of the feedback point about the nominal centre, [0, 2 pi)
        [rad]; else None.
    path_length_mm : ndarray
        Commanded path length travelled since sample 0 [mm].
    radial_deviation_um : ndarray or None
        Circle: distance from the nominal centre minus the nominal radius [µm]; else None.
    radial_deviation_lsc_um : ndarray or None
        Circle: distance from this direction's LSC centre minus the LSC radius [µm].
    contour_error_um : ndarray
        Signed distance to the commanded path [µm].
    tracking_error_um : dict of str to ndarray
        Command - feedback per axis [µm].
    model_um : ndarray or None
        Circle: the fitted diagnosis model of the radial deviation in the window (NaN
        outside) [µm].
    smooth_model_um : ndarray or None
        The same without the reversal steps (harmonics only) [µm].
    """

    log_index: int
    direction: str | None
    t_s: np.ndarray
    window: np.ndarray
    start: int
    stop: int
    angle_rad: np.ndarray | None
    path_length_mm: np.ndarray
    radial_deviation_um: np.ndarray | None
    radial_deviation_lsc_um: np.ndarray | None
    contour_error_um: np.ndarray
    tracking_error_um: dict[str, np.ndarray]
    model_um: np.ndarray | None = None
    smooth_model_um: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class AnalysisDetails:
    """An analysis with the arrays behind it (module docstring).

    Attributes
    ----------
    result : CircleAnalysis or PathAnalysis
        The result :func:`analyze` returns.
    path : CirclePath, LinePath, PolylinePath or None
        The commanded path [mm] (None for a one-axis log).
    plane : tuple of str
        The axes of the path, e.g. ``('x', 'y')``.
    logs : tuple of ServoLog
        The logs analysed (command glitches re-timed).
    runs : tuple of RunDetails
        One per (log, direction); one for a path that is not a circle.
    diagnosis : Diagnosis or None
        The circle's diagnosis (spectra, spikes); None for other paths.
    notes : tuple of str
        What the analysis noticed.
    """

    result: CircleAnalysis | PathAnalysis
    path: CirclePath | LinePath | PolylinePath | None
    plane: tuple[str, ...]
    logs: tuple[ServoLog, ...]
    runs: tuple[RunDetails, ...]
    diagnosis: Diagnosis | None = None
    notes: tuple[str, ...] = field(default=())


# ---- helpers --------------------------------------------------------------------------
class _Clock:
    """Accumulates wall time per stage into a dict (or does nothing)."""

    def __init__(self, sink: dict[str, float] | None):
        import time
        self._now = time.perf_counter
        self.sink = sink
        self.t = self._now()

    def lap(self, stage: str) -> None:
        if self.sink is not None:
            now = self._now()
            self.sink[stage] = self.sink.get(stage, 0.0) + now - self.t
            self.t = now



def _name(log: ServoLog, i: int) -> str:
    return log.source_path or f"log {i + 1}"


def group_logs(logs: Sequence[ServoLog]) -> list[list[int]]:
    """Indices of logs to analyse together: circles of the same test in opposite directions.

    The groups of :func:`dbbkit.log.testkey.pair_directions` (equal
    :class:`~dbbkit.log.testkey.TestKey`, one log per direction; ambiguous sets stay
    single); every other log is an analysis on its own. Order follows the input.

    Parameters
    ----------
    logs : sequence of ServoLog

    Returns
    -------
    list of list of int
        Indices into ``logs``, one list per analysis.
    """
    return pair_directions([lg.metadata for lg in logs],
                           names=[_name(lg, i) for i, lg in enumerate(logs)]).groups


# ---- the analysis -----------------------------------------------------------------------
def analyze(logs: ServoLog | Sequence[ServoLog], *, paths: Sequence[str] | None = None,
            path_kind: str | None = None, allow_partial_arc: bool = False
            ) -> CircleAnalysis | PathAnalysis:
    """Analyse one test (one log, or both directions of one circle).

    Parameters
    ----------
    logs : ServoLog or sequence of ServoLog
    paths : sequence of str, optional
        Names to report in ``logs[].path`` instead of each log's ``source_path``
        (the SHA-256 is always of the file at ``source_path``).
    path_kind : {'circle', 'line', 'polyline'}, optional
        Force the commanded-path model; default from metadata ``test`` (circle, line,
        path) or detected from the commands.
    allow_partial_arc : bool
        Evaluate circles with less than one revolution at constant feed (flagged).

    Returns
    -------
    CircleAnalysis or PathAnalysis
        The result (:mod:`dbbkit.dbb.result`); ``.to_json()`` is DESIGN.md's analysis
        object, ``.to_dataframe()`` a pandas table.

    Raises
    ------
    AnalysisError
        Not a circle when circle metrics are asked for, too few samples, less than
        one revolution, both directions but different radii or feeds, several logs
        that are not one circle test.
    """
    # only the result is wanted: the per-sample arrays of analyze_details are not built
    return _details(logs, paths, path_kind, allow_partial_arc, None, per_sample=False).result


def analyze_details(logs: ServoLog | Sequence[ServoLog], *, paths: Sequence[str] | None = None,
                    path_kind: str | None = None, allow_partial_arc: bool = False,
                    timings: dict[str, float] | None = None) -> AnalysisDetails:
    """:func:`analyze` with the per-sample arrays behind the numbers (module docstring).

    Parameters
    ----------
    logs, paths, path_kind, allow_partial_arc
        As :func:`analyze`.
    timings : dict, optional
        Receives the seconds spent per stage (``path``, ``metrics``, ``iso230_4``,
        ``diagnosis``, ``result``), for the benchmark.

    Returns
    -------
    AnalysisDetails
        ``.result`` is :func:`analyze`'s result; the rest are the arrays behind it.
    """
    return _details(logs, paths, path_kind, allow_partial_arc, timings, per_sample=True)


def _details(logs, paths, path_kind, allow_partial_arc, timings, *, per_sample: bool
             ) -> AnalysisDetails:
    """:func:`analyze_details`; without ``per_sample`` a circle's ``runs`` are left empty
    (the result is the same: it never reads them)."""
    clock = _Clock(timings)
    if isinstance(logs, ServoLog):
        logs = [logs]
    logs = list(logs)
    if not logs:
        raise AnalysisError("no logs to analyse")
    _check_path_kind(path_kind)
    if paths is not None and len(paths) != len(logs):
        raise AnalysisError(f"{len(paths)} paths given for {len(logs)} logs", field="paths")
    names = [str(paths[i]) if paths is not None else _name(lg, i) for i, lg in enumerate(logs)]
    _check_samples(logs, names)
    planes = [plane_axes(lg) for lg in logs]
    if len(set(planes)) > 1:
        raise AnalysisError("the logs are in different planes; analyse them separately")
    plane = planes[0]
    notes: list[str] = []
    # the path and windows of the logs as read, in a thread of its own while this one
    # looks for recorder glitches, when a core is idle (dbb._threads); used when there
    # is none (the logs are then those), else taken again from the repaired logs
    ahead = None
    if len(plane) >= 2 and _threads.spare_core(sum(lg.n_samples for lg in logs)):
        ahead_notes: list[str] = []
        ahead = _threads.Job(_select, list(logs), names, plane, path_kind, allow_partial_arc,
                             ahead_notes, parallel=True)
    glitch_json = []
    try:
        for i, lg in enumerate(logs):
            notes.extend(f"{names[i]}: {w}" for w in lg.warnings)
            jitter = _jitter_note(lg)
            if jitter:
                notes.append(f"{names[i]}: {jitter}")
        if len(plane) >= 2:
            for i, lg in enumerate(logs):
                fixed, g = glitches.repair_log(lg, plane)
                if g:
                    logs[i] = fixed
                    glitch_json.append({"log": i, "path": names[i], "count": g.count,
                                        "repeated": list(g.repeated),
                                        "skipped": list(g.skipped)})
                    notes.append(f"{names[i]}: {g.count} recorder "
                                 f"glitch{'es' if g.count > 1 else ''} in the command "
                                 f"({g.describe()}); the command was re-timed at them before "
                                 f"the analysis (repeated samples dropped, skipped ones "
                                 f"interpolated on the path)")
    except BaseException:
        if ahead is not None:
            ahead.wait()
        raise
    if ahead is not None and not glitch_json:
        sel = ahead.result()  # raises what _select raised, as it would here
        notes.extend(ahead_notes)
    else:
        if ahead is not None:
            ahead.wait()
        sel = _select(logs, names, plane, path_kind, allow_partial_arc, notes)
    clock.lap("path")
    if sel.arcs:
        return _analyze_circle(logs, names, plane, sel, notes, clock, glitch_json,
                               per_sample)
    return _analyze_path(logs[0], names[0], plane, sel.path, notes, glitch_json)


# ---- the commanded path and the evaluation window(s) -------------------------------------
def _check_path_kind(path_kind: str | None) -> None:
    if path_kind not in (None, "circle", "line", "polyline"):
        raise AnalysisError(f"path_kind must be circle, line or polyline, got {path_kind!r}",
                            field="path_kind")


def _check_samples(logs: Sequence[ServoLog], names: Sequence[str]) -> None:
    for i, lg in enumerate(logs):
        if lg.n_samples < MIN_SAMPLES:
            raise AnalysisError(f"too few samples: {lg.n_samples} (at least {MIN_SAMPLES} are "
                                f"needed)", path=names[i])


@dataclass(frozen=True, eq=False)
class _Selection:
    """Where one analysis measures: the commanded path(s) and the evaluation window(s).

    A circular test has ``arcs`` (direction -> (log index, evaluation arc)) and
    ``directions`` (ccw first), its nominal circle per log in ``circles`` and the first
    one in ``path``; any other path has ``arcs`` empty (every sample is evaluated) and
    its line or polyline (None for one axis) in ``path``.
    """

    path: CirclePath | LinePath | PolylinePath | None
    circles: tuple[CirclePath | None, ...]
    arcs: dict[str, tuple[int, arcmod.EvaluationArc]]
    directions: tuple[str, ...]


def _select(logs: list[ServoLog], names: Sequence[str], plane: tuple[str, ...],
            path_kind: str | None, allow_partial_arc: bool, notes: list[str]) -> _Selection:
    """The path and evaluation window(s) of an analysis, from the commands and metadata.

    The one source of :func:`analyze_details` and :func:`evaluation_of`: the requested
    path model (:func:`dbbkit.geometry.requested_path_kind`), the nominal circle
    (:func:`dbbkit.geometry.nominal_circle`), the ISO 230-4 evaluation arcs of a circle
    (:func:`_circle_arcs`), a detected circle of less than one revolution measured as a
    polyline, else the line or polyline (:func:`dbbkit.geometry.non_circle_path`).
    Appends what it notices to ``notes``.
    """
    kinds = [requested_path_kind(lg.metadata.test, path_kind) for lg in logs]
    circles: list[CirclePath | None] = []
    radii: dict[int, np.ndarray] = {}  # commands' distances from the circle's centre
    for i, lg in enumerate(logs):
        if len(plane) < 2:
            if kinds[i] == "circle":
                raise AnalysisError("not a circle: a circle needs two axes with command and "
                                    "feedback signals", path=names[i])
            circles.append(None)
            continue
        if kinds[i] in ("circle", None):
            circle, found, dist = _nominal_circle(lg, plane, required=kinds[i] == "circle",
                                                  name=_name(lg, i))
            notes.extend(found)
            if dist is not None:
                radii[i] = dist
            circles.append(circle)
        else:
            circles.append(None)
    is_circle = [c is not None for c in circles]
    if len(logs) > 1 and not all(is_circle):
        bad = names[is_circle.index(False)]
        raise AnalysisError(f"several logs are analysed together only as the two directions of "
                            f"one circle test, and {bad} is not a circle; analyse it on its own")
    if all(is_circle):
        try:
            arcs = _circle_arcs(logs, names, plane, circles, notes, allow_partial_arc, radii)
        except AnalysisError as exc:
            # a path that was only *detected* as circular (no test metadata) and is not a
            # full circular test is measured as a path instead
            if len(logs) > 1 or kinds[0] is not None or "revolution" not in str(exc):
                raise
            notes.append(f"{names[0]}: the commands lie on a circle but cover less than one "
                         f"revolution at constant feed; measured as a polyline path (set "
                         f"metadata 'test: circle', and --allow-partial-arc, for ISO 230-4)")
            kinds[0] = "polyline"
        else:
            return _Selection(circles[0], tuple(circles), arcs,
                              tuple(d for d in ("ccw", "cw") if d in arcs))
    path = non_circle_path(logs[0], plane, kinds[0]) if len(plane) >= 2 else None
    return _Selection(path, (None,) * len(logs), {}, ())


def _circle_arcs(logs, names, plane, circles, notes, allow_partial, radii=None
                 ) -> dict[str, tuple[int, arcmod.EvaluationArc]]:
    """The evaluation arc of each direction of a circular test: direction -> (log, arc).

    Checks that the logs are one circle (same radius and centre) at one feed.
    """
    ref = circles[0]
    for i, c in enumerate(circles[1:], start=1):
        tol = max(RADIUS_MATCH_REL * ref.radius_mm, 2 * on_circle_tolerance_mm(ref.radius_mm))
        if abs(c.radius_mm - ref.radius_mm) > tol:
            raise AnalysisError(f"both directions but different radii: {names[0]} has R "
                                f"{ref.radius_mm:g} mm, {names[i]} has R {c.radius_mm:g} mm; "
                                f"analyse them separately")
        if math.hypot(c.center_x_mm - ref.center_x_mm, c.center_y_mm - ref.center_y_mm) > tol:
            raise AnalysisError(f"the circles of {names[0]} and {names[i]} have different "
                                f"centres; analyse them separately")
    arcs: dict[str, tuple[int, arcmod.EvaluationArc]] = {}
    for i, lg in enumerate(logs):
        found = arcmod.find_evaluation_arcs(
            lg.t, np.asarray(lg[f"{plane[0]}_cmd"]), np.asarray(lg[f"{plane[1]}_cmd"]),
            (circles[i].center_x_mm, circles[i].center_y_mm), circles[i].radius_mm,
            feed_mm_min=lg.metadata.feed_mm_min, allow_partial=allow_partial,
            source=names[i], command_radius_mm=(radii or {}).get(i))
        for a in found:
            if a.direction in arcs:
                j = arcs[a.direction][0]
                raise AnalysisError(f"two {a.direction} circles given ({names[j]} and "
                                    f"{names[i]}); one analysis takes one circle test in each "
                                    f"direction: analyse them separately")
            md_dir = lg.metadata.direction
            if md_dir is not None and len(found) == 1 and md_dir != a.direction:
                notes.append(f"{names[i]}: metadata says direction {md_dir} but the commands run "
                             f"{a.direction}; the commands were followed")
            arcs[a.direction] = (i, a)
            notes.extend(f"{names[i]} ({a.direction}): {t}" for t in a.notes)
    feeds = [a.feed_mm_min for _, a in arcs.values()]
    if len(feeds) == 2 and abs(feeds[0] - feeds[1]) > FEED_MATCH_REL * max(feeds):
        raise AnalysisError(f"both directions but different feeds ({feeds[0]:.6g} and "
                            f"{feeds[1]:.6g} mm/min); analyse them separately")
    return arcs


def _jitter_note(log: ServoLog) -> str | None:
    """How the analysis treats an irregular time base (None when the steps are regular).

    The reader's validation warns about jitter; a log built in memory is checked here,
    so that a jittered log always carries a warning.
    """
    from dbbkit.log.validate import JITTER_WARN, timing
    if log.n_samples < 3:
        return None
    dt = np.diff(np.asarray(log.t, dtype=np.float64))
    lo, hi = float(dt.min()), float(dt.max())
    if lo > 0 and hi - lo <= JITTER_WARN * lo:
        # every step within the tolerance of the smallest: the jitter about the median
        # step (which lies between them) is below it too, so no median is needed
        return None
    tb = timing(log.t, dt=dt)
    if tb.jitter_max_s <= JITTER_WARN * tb.period_s:
        return None
    seen = any("jitter" in w for w in log.warnings)
    head = "" if seen else (f"sample-time jitter up to {tb.jitter_max_s * 1e6:.3g} us "
                            f"({100 * tb.jitter_max_s / tb.period_s:.2g} % of the median step "
                            f"{tb.period_s * 1e3:.6g} ms); ")
    return (f"{head}analysed on the log's own time stamps (path speed and arc from the "
            f"recorded times, vibration spectrum on a uniform grid interpolated from them)")


def _programmed_feed(logs, measured: float) -> float:
    """The metadata feed when the commands run at it (within 1 %), else the measured one."""
    meta = logs[0].metadata.feed_mm_min
    if meta is not None and abs(meta - measured) <= arcmod.FEED_TOLERANCE * meta:
        return float(meta)
    return measured


def _log_entries(logs, names) -> list[dict[str, Any]]:
    return [{"path": names[i], "sha256": lg.sha256 or sha256_file(lg.source_path),
             "samples": lg.n_samples,
             "metadata": lg.metadata.to_mapping()} for i, lg in enumerate(logs)]


def _tracking(logs, windows) -> tuple[dict[str, Any], dict[int, dict[str, np.ndarray]]]:
    axes = [a for a in ("x", "y", "z") if all(a in lg.axes for lg in logs)]
    per_log = {i: {a: (lg[f"{a}_cmd"] - lg[f"{a}_fb"]) * MM_TO_UM for a in lg.axes}
               for i, lg in enumerate(logs)}
    out = {}
    for a in axes:
        vals = np.concatenate([per_log[i][a][w] for i, w in windows])
        out[a] = max_rms_um(vals)
    return out, per_log


def _tracking_windows(logs, windows) -> dict[str, Any]:
    """The ``tracking_um`` of :func:`_tracking`, from the windows (slices) only."""
    axes = [a for a in ("x", "y", "z") if all(a in lg.axes for lg in logs)]
    out = {}
    for a in axes:
        vals = np.concatenate([(logs[i][f"{a}_cmd"][w] - logs[i][f"{a}_fb"][w]) * MM_TO_UM
                               for i, w in windows])
        out[a] = max_rms_um(vals)
    return out


def _analyze_path(log: ServoLog, name: str, plane, path, notes, glitch_json
                  ) -> AnalysisDetails:
    n = log.n_samples
    window = np.ones(n, dtype=bool)
    tracking, per_log = _tracking([log], [(0, window)])
    if len(plane) < 2:
        notes.append(f"{name}: one axis only; contour error needs a path in a plane")
        contour = {"max": None, "rms": None, "path": None}
        ce = np.full(n, np.nan)
        s = np.abs(np.concatenate([[0.0], np.cumsum(np.abs(np.diff(log[f"{plane[0]}_cmd"])))]))
    else:
        u_fb, v_fb = log[f"{plane[0]}_fb"], log[f"{plane[1]}_fb"]
        ce = path.contour_error_mm(u_fb, v_fb) * MM_TO_UM
        contour = {**max_rms_um(ce), "path": path.kind}
        s = path_length_mm(log[f"{plane[0]}_cmd"], log[f"{plane[1]}_cmd"])
    result = {
        "dbbkit_version": __version__,
        "logs": _log_entries([log], [name]),
        "tracking_um": tracking,
        "contour_um": contour,
        "circle": None,
        "diagnosis": None,
        "plane": "".join(plane),
        "evaluation_window": {"start": 0, "stop": n, "samples": n,
                              "rule": "every sample (not a circular test)"},
        "notes": list(notes),
        "command_glitches": glitch_json,
    }
    run = RunDetails(log_index=0, direction=None, t_s=log.t, window=window, start=0, stop=n,
                     angle_rad=None, path_length_mm=s, radial_deviation_um=None,
                     radial_deviation_lsc_um=None, contour_error_um=ce,
                     tracking_error_um=per_log[0])
    return AnalysisDetails(result=PathAnalysis.from_json(json_safe(result)), path=path,
                           plane=tuple(plane), logs=(log,),
                           runs=(run,), diagnosis=None, notes=tuple(notes))


def _analyze_circle(logs, names, plane, sel: _Selection, notes, clock, glitch_json,
                    per_sample: bool = True) -> AnalysisDetails:
    circles, arcs, directions = sel.circles, sel.arcs, list(sel.directions)
    ref = circles[0]
    feeds = [a.feed_mm_min for _, a in arcs.values()]
    # a second thread for the diagnosis (below) when a core is idle (dbb._threads)
    parallel = _threads.spare_core(sum(arcs[d][1].n_samples for d in directions))

    def take_tracking():
        if per_sample:
            windows = [(i, a.mask(logs[i].n_samples)) for d, (i, a) in
                       ((d, arcs[d]) for d in directions)]
            return _tracking(logs, windows)
        # only the evaluation windows are read (the same values: element by element)
        return _tracking_windows(logs, [(arcs[d][0], slice(arcs[d][1].start, arcs[d][1].stop))
                                        for d in directions]), {}
    if not parallel:  # else taken while the diagnosis runs (the same values)
        tracking, per_log = take_tracking()
    # contour error (= radial deviation from the nominal circle) and polar angle: per
    # log with per_sample, else over each evaluation window only (the values the
    # analysis reads, computed element by element as over the whole log)
    ce_log, ang_log, s_log = {}, {}, {}
    if per_sample:
        for i, lg in enumerate(logs):
            c = circles[i]
            u, v = lg[f"{plane[0]}_fb"], lg[f"{plane[1]}_fb"]
            ce_log[i] = c.contour_error_mm(u, v) * MM_TO_UM
            ang_log[i] = np.mod(np.arctan2(v - c.center_y_mm, u - c.center_x_mm), 2 * np.pi)
            s_log[i] = path_length_mm(lg[f"{plane[0]}_cmd"], lg[f"{plane[1]}_cmd"])
    ce_win, ang_win = {}, {}
    for d in directions:
        i, a = arcs[d]
        sl = slice(a.start, a.stop)
        if per_sample:
            ce_win[d], ang_win[d] = ce_log[i][sl], ang_log[i][sl]
            continue
        c, lg = circles[i], logs[i]
        u, v = lg[f"{plane[0]}_fb"][sl], lg[f"{plane[1]}_fb"][sl]
        ce_win[d] = c.contour_error_mm(u, v) * MM_TO_UM
        ang_win[d] = np.mod(np.arctan2(v - c.center_y_mm, u - c.center_x_mm), 2 * np.pi)
    ce_all = np.concatenate([ce_win[d] for d in directions])
    contour = {**max_rms_um(ce_all), "path": "circle"}
    clock.lap("metrics")
    # the diagnosis' data per direction; the diagnosis then runs in a thread of its own
    # while this one takes the ISO 230-4 figures, when a core is idle (dbb._threads: the
    # same work and the same bits as one after the other)
    pts: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    ddata: list[DirectionData] = []
    for d in directions:
        i, a = arcs[d]
        lg = logs[i]
        sl = slice(a.start, a.stop)
        pts[d] = (np.asarray(lg[f"{plane[0]}_fb"][sl]), np.asarray(lg[f"{plane[1]}_fb"][sl]))
        uc, vc = lg[f"{plane[0]}_cmd"][sl], lg[f"{plane[1]}_cmd"][sl]
        ddata.append(DirectionData(
            direction=d, t_s=np.asarray(lg.t[sl]), angle_rad=ang_win[d],
            cmd_angle_rad=np.arctan2(vc - ref.center_y_mm, uc - ref.center_x_mm),
            radial_um=ce_win[d], u_cmd_mm=np.asarray(uc), v_cmd_mm=np.asarray(vc),
            feed_mm_min=a.feed_mm_min))
    md0 = logs[arcs[directions[0]][0]].metadata
    feedback = md0.feedback
    diag_job = _threads.Job(diagnose, ddata, radius_mm=ref.radius_mm, feedback=feedback,
                            lead_mm=md0.lead_mm, axes=plane, parallel=parallel)
    try:
        # ISO 230-4 per direction
        figs: dict[str, iso.DirectionFigures] = {}
        for d in directions:
            i = arcs[d][0]
            # F about the nominal circle is the window's contour error when its log's
            # circle is the reference one (the same arithmetic on the same samples)
            figs[d] = iso.direction_figures(d, *pts[d], (ref.center_x_mm, ref.center_y_mm),
                                            ref.radius_mm,
                                            radial_deviation_um=ce_win[d]
                                            if circles[i] == ref else None)
        bi = None
        if len(directions) == 2:
            bi = iso.bidirectional_figures(pts["ccw"], pts["cw"], ref.radius_mm)
        # what the intervals need of the observed data alone, while the diagnosis runs
        geometry = None
        if parallel:
            geometry = iso.interval_geometry(ang_win, ce_win, figs, bi)
            clock.lap("iso230_4")
            tracking, per_log = take_tracking()
            clock.lap("metrics")
    except BaseException:
        diag_job.wait()
        raise
    clock.lap("iso230_4")
    diag = diag_job.result()
    clock.lap("diagnosis")
    # 95 % intervals of the ISO figures: AR-sieve bootstrap on the diagnosis residual
    by_dir = {dd.direction: dd for dd in ddata}
    iso_unc = None
    if diag.noise is not None:
        iso_unc = iso.figure_intervals(
            {d: by_dir[d].angle_rad for d in directions},
            {d: by_dir[d].radial_um for d in directions},
            {d: np.where(diag.exclude[d], 0.0, diag.residual_um[d]) for d in directions},
            diag.noise, figs, bi, geometry=geometry)
    clock.lap("iso230_4")
    partial = any(a.partial for _, a in arcs.values())
    if partial:
        where = "; ".join(
            f"{d}: {names[arcs[d][0]]} samples {arcs[d][1].start}-{arcs[d][1].stop - 1}, "
            f"{arcs[d][1].sweep_deg:.1f} deg from {arcs[d][1].start_angle_deg:.1f} deg"
            for d in directions)
        notes.append(f"partial arc: every figure -- tracking error, contour error, ISO 230-4 "
                     f"and diagnosis -- is taken over the evaluation window only ({where}); "
                     f"harmonic terms are less certain on a partial arc")
    per_dir = lambda attr: {d: getattr(figs[d], attr) for d in directions}  # noqa: E731
    circle = {
        "radius_mm": ref.radius_mm,
        "center_mm": [ref.center_x_mm, ref.center_y_mm],
        "feed_mm_min": _programmed_feed(logs, float(np.mean(feeds))),
        "measured_feed_mm_min": float(np.mean(feeds)),
        "directions": directions,
        "G_lsc_um": per_dir("G_lsc_um"),
        "G_mz_um": per_dir("G_mz_um"),
        "F_max_um": per_dir("F_max_um"),
        "F_min_um": per_dir("F_min_um"),
        "G_b_um": None if bi is None else bi.G_b_um,
        "H_um": None if bi is None else bi.H_um,
        "D_um": None if bi is None else bi.D_um,
        "plane": "".join(plane),
        "lsc_center_mm": {d: list(figs[d].lsc_center_mm) for d in directions},
        "lsc_radius_mm": per_dir("lsc_radius_mm"),
        "mz_center_mm": {d: list(figs[d].mz_center_mm) for d in directions},
        "bidirectional_lsc_center_mm": None if bi is None else list(bi.lsc_center_mm),
        "partial_arc": partial,
        "uncertainty": iso_unc,
    }
    evaluation = {}
    for d in directions:
        i, a = arcs[d]
        evaluation[d] = {"log": i, "path": names[i], "start": a.start, "stop": a.stop,
                         "samples": a.n_samples, "sweep_deg": a.sweep_deg, "partial": a.partial,
                         "feed_mm_min": a.feed_mm_min, "start_angle_deg": a.start_angle_deg,
                         "dropped_overshoot_deg": list(a.dropped_deg),
                         "constant_feed_run_deg": a.run_sweep_deg}
    annex_e = feedback != "ballbar"
    iso_block = {
        "edition": iso.EDITION,
        "centre": {"G_lsc_um": "least-squares", "G_mz_um": "minimum-zone",
                   "F_max_um": "nominal", "F_min_um": "nominal",
                   "G_b_um": "least-squares (both directions)", "H_um":
                   "least-squares (both directions)", "D_um": "least-squares (both directions)"},
        "terms": {"F": "radial deviation from the nominal circle about the nominal centre",
                  "G": "circular deviation (radial zone of one direction)",
                  "G(b)": "bi-directional circular deviation", "H": "circular hysteresis",
                  "D": "mean bi-directional radial deviation (LSC radius - nominal)"},
        "feedback": feedback or "unknown",
        "annex_e_feedback_test": annex_e,
        "test_kind": ("feedback-signal circular test, ISO 230-4:2022 Annex E" if annex_e else
                      "circular test with an external instrument (ballbar)"),
        "evaluation": evaluation,
        "partial_arc": partial,
    }
    if feedback == "ballbar":
        notes.append("ballbar trace: the 'command' is the nominal circle point, so the "
                     "tracking error is the radial deviation resolved on the axes")
    if feedback is None:
        notes.append("feedback topology not stated (metadata 'feedback'); treated as the "
                     "machine's own encoder signals (ISO 230-4 Annex E)")
    result = {
        "dbbkit_version": __version__,
        "logs": _log_entries(logs, names),
        "tracking_um": tracking,
        "contour_um": contour,
        "circle": circle,
        "diagnosis": diag.to_json(),
        "iso230_4": iso_block,
        "details": {"windows": {**{d: [arcs[d][1].start, arcs[d][1].stop] for d in directions},
                                **{names[arcs[d][0]]: [arcs[d][1].start, arcs[d][1].stop]
                                   for d in directions
                                   if sum(1 for e in directions
                                          if arcs[e][0] == arcs[d][0]) == 1}}},
        "notes": list(notes),
        "command_glitches": glitch_json,
    }
    runs = []
    for d in directions if per_sample else ():
        i, a = arcs[d]
        lg = logs[i]
        n = lg.n_samples
        cx, cy = figs[d].lsc_center_mm
        u, v = lg[f"{plane[0]}_fb"], lg[f"{plane[1]}_fb"]
        lsc = (np.hypot(u - cx, v - cy) - figs[d].lsc_radius_mm) * MM_TO_UM
        model = np.full(n, np.nan)
        smooth = np.full(n, np.nan)
        mdl = diag.model_um.get(d)
        if mdl is not None:
            model[a.start:a.stop] = mdl
            smooth[a.start:a.stop] = diag.smooth_model_um[d]
        runs.append(RunDetails(log_index=i, direction=d, t_s=lg.t, window=a.mask(n),
                               start=a.start, stop=a.stop, angle_rad=ang_log[i],
                               path_length_mm=s_log[i], radial_deviation_um=ce_log[i],
                               radial_deviation_lsc_um=lsc, contour_error_um=ce_log[i],
                               tracking_error_um=per_log[i], model_um=model,
                               smooth_model_um=smooth))
    out = AnalysisDetails(result=CircleAnalysis.from_json(json_safe(result)), path=ref,
                          plane=tuple(plane),
                          logs=tuple(logs), runs=tuple(runs), diagnosis=diag,
                          notes=tuple(notes))
    clock.lap("result")
    return out


# ---- the evaluation geometry alone ------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Evaluation:
    """Where :func:`analyze` measures one log: the commanded path and the window(s).

    Attributes
    ----------
    path : CirclePath, LinePath, PolylinePath or None
        The commanded path (None for a single-axis log: no contour error).
    plane : tuple of str
        The two axes of the path.
    windows : tuple of ndarray of bool
        The evaluation windows over the log's samples, in the analysis' order (a circle:
        one per direction found, ``ccw`` first; other paths: every sample). Max and RMS
        are taken over the windows' samples concatenated in this order, as
        :func:`analyze` does.
    tracking_axes : tuple of str
        The axes whose tracking error :func:`analyze` reports.
    """

    path: CirclePath | LinePath | PolylinePath | None
    plane: tuple[str, ...]
    windows: tuple[np.ndarray, ...]
    tracking_axes: tuple[str, ...]


def evaluation_of(log: ServoLog, *, path_kind: str | None = None,
                  allow_partial_arc: bool = False) -> Evaluation:
    """The path and evaluation window(s) :func:`analyze` uses for one log, without the
    analysis (for objective-only replays, :mod:`dbbkit.sim.objective`).

    They depend only on the commands and the metadata, never on the feedback, and come
    from the same code as :func:`analyze_details`' (nominal circle from the metadata or
    the commands, ISO 230-4 evaluation arcs, a detected circle of less than one
    revolution measured as a polyline); ``tests/sim/test_objective.py`` checks that max
    and RMS over these windows equal the analysis' numbers.

    Parameters
    ----------
    log : ServoLog
    path_kind : {'circle', 'line', 'polyline'}, optional
        As :func:`analyze`.
    allow_partial_arc : bool
        As :func:`analyze`.

    Returns
    -------
    Evaluation
        The commanded path [mm], its plane, the windows and the tracked axes.

    Raises
    ------
    AnalysisError
        As :func:`analyze` for this log; also when the command has recorder glitches
        (:mod:`dbbkit.dbb.glitches`: the analysis re-times such a log, so no window over
        its own samples describes it).
    """
    name = _name(log, 0)
    _check_samples([log], [name])
    _check_path_kind(path_kind)
    plane = plane_axes(log)
    if len(plane) >= 2 and glitches.find_command_glitches(np.asarray(log[f"{plane[0]}_cmd"]),
                                                          np.asarray(log[f"{plane[1]}_cmd"])):
        raise AnalysisError("the command has recorder glitches, which the analysis re-times "
                            "(changing the samples): no fixed window for it", path=name)
    sel = _select([log], [name], plane, path_kind, allow_partial_arc, [])
    n = log.n_samples
    windows = tuple(sel.arcs[d][1].mask(n) for d in sel.directions) or (
        np.ones(n, dtype=bool),)
    tracking_axes = tuple(a for a in ("x", "y", "z") if a in log.axes)
    return Evaluation(sel.path, tuple(plane), windows, tracking_axes)
