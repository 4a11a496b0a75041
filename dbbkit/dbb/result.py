"""The result of one analysis as objects: :class:`CircleAnalysis` and :class:`PathAnalysis`.

``to_json()`` gives the object of DESIGN.md "JSON results" with the keys (and key order)
``dbbkit analyze --json`` writes; ``from_json()`` reads it back (from a file written by
any dbbkit version with these keys); ``to_dataframe()`` gives a pandas table for a
notebook. :func:`analysis_from_json` picks the class from the ``circle`` key: a circular
test has a ``circle`` block, every other path has ``"circle": null``.

Units are in the names: errors in µm, lengths in mm, feeds in mm/min.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from dbbkit._record import JsonRecord
from dbbkit.dbb.metric_registry import (bidirectional_circle_metrics, circle_key,
                                        per_direction_circle_metrics)

__all__ = ["LogEntry", "MaxRms", "CommandGlitches", "ContourStats", "CircleFigures", "CircleAnalysis",
           "PathAnalysis", "Analysis", "analysis_from_json"]

#: the per-direction ISO 230-4 figures of :class:`CircleFigures` [µm] (metric registry)
PER_DIRECTION = tuple(circle_key(m) for m in per_direction_circle_metrics())
#: the figures that need both directions [µm] (metric registry)
BIDIRECTIONAL = tuple(circle_key(m) for m in bidirectional_circle_metrics())


@dataclass(frozen=True)
class LogEntry(JsonRecord):
    """One analysed log: where it came from and what it said about itself.

    Attributes
    ----------
    path : str
        The name reported for the log (its file path, or the caller's name).
    sha256 : str or None
        SHA-256 (hex) of the file's bytes; None for a log that never was a file.
    samples : int
        Number of samples.
    metadata : mapping
        The log's metadata (DESIGN.md keys).
    """

    path: str
    sha256: str | None
    samples: int
    metadata: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class MaxRms(JsonRecord):
    """Maximum absolute value and RMS of an error signal [µm] (None: no samples).

    Attributes
    ----------
    max : float or None
        Largest absolute value [µm].
    rms : float or None
        Root mean square [µm].
    """

    max: float | None
    rms: float | None


@dataclass(frozen=True)
class ContourStats(JsonRecord):
    """Max and RMS contour error [µm] and the commanded-path model it is measured to.

    The contour error is the distance from the actual position to the commanded path
    (never the norm of the tracking error).

    Attributes
    ----------
    max : float or None
        Largest absolute contour error [µm]; None for a one-axis log.
    rms : float or None
        RMS contour error [µm]; None for a one-axis log.
    path : str or None
        ``'circle'``, ``'line'``, ``'polyline'``, or None for a one-axis log.
    """

    max: float | None
    rms: float | None
    path: str | None


@dataclass(frozen=True)
class CircleFigures(JsonRecord):
    """The ISO 230-4 figures of one circular test (DESIGN.md ``circle`` block).

    Per-direction figures map ``'ccw'``/``'cw'`` to µm; the bi-directional ones
    (``G_b_um``, ``H_um``, ``D_um``) are None unless both directions were analysed.
    Terms as in ISO 230-4:2022, clause 3 (:mod:`dbbkit.dbb.iso230_4`).

    Attributes
    ----------
    radius_mm : float
        Nominal radius [mm].
    center_mm : tuple of float
        Nominal centre in the plane [mm].
    feed_mm_min : float
        Nominal (programmed) feed [mm/min].
    measured_feed_mm_min : float or None
        Mean commanded path speed over the evaluation arcs [mm/min].
    directions : tuple of str
        The directions analysed, ccw first.
    G_lsc_um, G_mz_um : mapping of str to float
        Circular deviation G about the least-squares and the minimum-zone centre [µm].
    F_max_um, F_min_um : mapping of str to float
        Largest and smallest radial deviation F from the nominal circle [µm].
    G_b_um : float or None
        Bi-directional circular deviation G(b) [µm].
    H_um : float or None
        Circular hysteresis H [µm].
    D_um : float or None
        Mean bi-directional radial deviation D [µm].
    plane : str or None
        The circle's plane, e.g. ``'xy'`` (omitted from JSON when None).
    lsc_center_mm, mz_center_mm : mapping of str to tuple of float, or None
        Least-squares and minimum-zone centre per direction [mm].
    lsc_radius_mm : mapping of str to float, or None
        Least-squares radius per direction [mm].
    bidirectional_lsc_center_mm : tuple of float or None
        Common least-squares centre of both directions [mm].
    partial_arc : bool
        True when less than 360 degrees was evaluated (``allow_partial_arc``).
    uncertainty : mapping or None
        95 % intervals of the figures, mirroring their paths (``{"ci95": [lo, hi]}`` in
        µm), from :func:`dbbkit.dbb.iso230_4.figure_intervals`.
    """

    radius_mm: float
    center_mm: tuple[float, ...]
    feed_mm_min: float
    measured_feed_mm_min: float | None = None
    directions: tuple[str, ...] = ()
    G_lsc_um: Mapping[str, float | None] = field(default_factory=dict)
    G_mz_um: Mapping[str, float | None] = field(default_factory=dict)
    F_max_um: Mapping[str, float | None] = field(default_factory=dict)
    F_min_um: Mapping[str, float | None] = field(default_factory=dict)
    G_b_um: float | None = None
    H_um: float | None = None
    D_um: float | None = None
    plane: str | None = field(default=None, metadata={"omit_none": True})
    lsc_center_mm: Mapping[str, tuple[float, ...]] | None = field(
        default=None, metadata={"omit_none": True})
    lsc_radius_mm: Mapping[str, float | None] | None = field(
        default=None, metadata={"omit_none": True})
    mz_center_mm: Mapping[str, tuple[float, ...]] | None = field(
        default=None, metadata={"omit_none": True})
    bidirectional_lsc_center_mm: tuple[float, ...] | None = None
    partial_arc: bool = False
    #: 95 % intervals of the figures, mirroring their paths (``{"ci95": [lo, hi]}``)
    uncertainty: Mapping[str, Any] | None = field(default=None, metadata={"omit_none": True})


@dataclass(frozen=True)
class CommandGlitches(JsonRecord):
    """Recorder glitches found in one log's command and re-timed before the analysis.

    Attributes
    ----------
    log : int
        Index of the log in the analysis.
    path : str
        Its name.
    count : int
        Number of glitches.
    repeated, skipped : tuple of int
        Sample indices of repeated and of skipped command samples.
    """

    log: int
    path: str
    count: int
    repeated: tuple[int, ...] = ()
    skipped: tuple[int, ...] = ()


def _metadata_columns(logs: tuple[LogEntry, ...]) -> dict[str, Any]:
    md = logs[0].metadata if logs else {}
    return {k: md.get(k) for k in ("machine", "controller", "test", "feedback")}


@dataclass(frozen=True)
class CircleAnalysis(JsonRecord):
    """A circular test: one log, or both directions of one circle analysed together.

    Attributes
    ----------
    dbbkit_version : str
        Version of dbbkit that made the result.
    logs : tuple of LogEntry
        The analysed logs.
    tracking_um : mapping of axis to MaxRms
        Tracking error (command - feedback) over the evaluation windows [µm].
    contour_um : ContourStats
        Contour error (radial deviation from the nominal circle) [µm].
    circle : CircleFigures
        The ISO 230-4 figures.
    diagnosis : mapping
        DESIGN.md's ``diagnosis`` block (:mod:`dbbkit.dbb.diagnosis`).
    iso230_4 : mapping
        Edition, centres, terms and the evaluation arcs used.
    details : mapping
        Evaluation windows (sample ranges) per direction and per log.
    notes : tuple of str
        What the analysis noticed (partial arcs, metadata disagreements...).
    command_glitches : tuple of CommandGlitches
        Recorder glitches re-timed in the command, per log that had any.
    feed_sweep : mapping or None
        The joint feed-sweep model (:mod:`dbbkit.dbb.feed_sweep`) when this circle was
        analysed at several feeds; omitted from JSON when None.
    """

    dbbkit_version: str
    logs: tuple[LogEntry, ...]
    tracking_um: Mapping[str, MaxRms]
    contour_um: ContourStats
    circle: CircleFigures
    diagnosis: Mapping[str, Any]
    iso230_4: Mapping[str, Any] = field(default_factory=dict)
    details: Mapping[str, Any] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    command_glitches: tuple[CommandGlitches, ...] = ()
    #: the joint feed-sweep model when this circle was analysed at several feeds
    feed_sweep: Mapping[str, Any] | None = field(default=None, metadata={"omit_none": True})

    @property
    def is_circle(self) -> bool:
        """True: this is a circular test."""
        return True

    @property
    def plane(self) -> str | None:
        """The two axes of the circle's plane, e.g. ``'xy'``."""
        return self.circle.plane

    def to_dataframe(self):
        """One row per direction: the ISO 230-4 figures and the error statistics.

        Returns
        -------
        pandas.DataFrame
            Indexed by ``direction``; columns ``G_lsc_um``, ``G_mz_um``, ``F_max_um``,
            ``F_min_um`` (per direction), ``G_b_um``, ``H_um``, ``D_um`` (the pair's,
            repeated), ``contour_max_um``, ``contour_rms_um``, ``tracking_<axis>_max_um``
            and ``_rms_um`` (over all windows), ``radius_mm``, ``feed_mm_min`` and the
            first log's ``machine``, ``controller``, ``test``, ``feedback``.
        """
        import pandas as pd
        c = self.circle
        rows = []
        for d in c.directions:
            row: dict[str, Any] = {"direction": d}
            row.update({k: getattr(c, k).get(d) for k in PER_DIRECTION})
            row.update({k: getattr(c, k) for k in BIDIRECTIONAL})
            row.update(_error_columns(self.tracking_um, self.contour_um))
            row.update({"radius_mm": c.radius_mm, "feed_mm_min": c.feed_mm_min})
            row.update(_metadata_columns(self.logs))
            rows.append(row)
        return pd.DataFrame(rows).set_index("direction")


def _error_columns(tracking: Mapping[str, MaxRms], contour: ContourStats) -> dict[str, Any]:
    out: dict[str, Any] = {"contour_max_um": contour.max, "contour_rms_um": contour.rms}
    for a, v in tracking.items():
        out[f"tracking_{a}_max_um"] = v.max
        out[f"tracking_{a}_rms_um"] = v.rms
    return out


@dataclass(frozen=True)
class EvaluationWindow(JsonRecord):
    """The samples a path analysis evaluates (all of them) and why.

    Attributes
    ----------
    start, stop : int
        Sample slice ``start:stop`` of the log.
    samples : int
        Samples evaluated.
    rule : str
        Why these samples (in words).
    """

    start: int
    stop: int
    samples: int
    rule: str


@dataclass(frozen=True)
class PathAnalysis(JsonRecord):
    """A line, polyline or one-axis log: tracking and contour error over every sample.

    Attributes
    ----------
    dbbkit_version : str
        Version of dbbkit that made the result.
    logs : tuple of LogEntry
        The analysed log.
    tracking_um : mapping of axis to MaxRms
        Tracking error (command - feedback) per axis [µm].
    contour_um : ContourStats
        Distance to the commanded path [µm] (None for a one-axis log).
    circle : None
        Always None (the JSON key is kept: ``"circle": null``).
    diagnosis : None
        Always None.
    path_plane : str
        The axes of the path's plane (JSON key ``plane``), e.g. ``'xy'``.
    evaluation_window : EvaluationWindow or None
        The samples evaluated.
    notes : tuple of str
        What the analysis noticed.
    command_glitches : tuple of CommandGlitches
        Recorder glitches re-timed in the command, per log that had any.
    """

    dbbkit_version: str
    logs: tuple[LogEntry, ...]
    tracking_um: Mapping[str, MaxRms]
    contour_um: ContourStats
    circle: None = None
    diagnosis: None = None
    path_plane: str = field(default="", metadata={"json": "plane"})
    evaluation_window: EvaluationWindow | None = None
    notes: tuple[str, ...] = ()
    command_glitches: tuple[CommandGlitches, ...] = ()

    @property
    def is_circle(self) -> bool:
        """False: not a circular test."""
        return False

    @property
    def plane(self) -> str:
        """The axes of the path's plane, e.g. ``'xy'``."""
        return self.path_plane

    def to_dataframe(self):
        """One row: the error statistics and the log's metadata.

        Returns
        -------
        pandas.DataFrame
            Columns ``path``, ``contour_max_um``, ``contour_rms_um``,
            ``tracking_<axis>_max_um``/``_rms_um``, ``machine``, ``controller``,
            ``test``, ``feedback``; indexed by the log's path.
        """
        import pandas as pd
        row: dict[str, Any] = {"log": self.logs[0].path if self.logs else None,
                               "path": self.contour_um.path}
        row.update(_error_columns(self.tracking_um, self.contour_um))
        row.update(_metadata_columns(self.logs))
        return pd.DataFrame([row]).set_index("log")


#: either kind of analysis result
Analysis = CircleAnalysis | PathAnalysis


def analysis_from_json(data: Mapping[str, Any]) -> Analysis:
    """A result object from an analysis JSON object (``dbbkit analyze --json``).

    Parameters
    ----------
    data : mapping
        One analysis object.

    Returns
    -------
    CircleAnalysis or PathAnalysis
        :class:`CircleAnalysis` when ``data['circle']`` is an object, else
        :class:`PathAnalysis`.
    """
    if isinstance(data, Mapping) and isinstance(data.get("circle"), Mapping):
        return CircleAnalysis.from_json(data)
    return PathAnalysis.from_json(data)
