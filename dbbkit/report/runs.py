"""Analysis results paired with their logs, and the identity of each test.

A :class:`Run` is one analysis result (the DESIGN.md JSON of
``dbbkit analyze``) with the logs it was computed from, when the report has
them. :class:`TestKey` is what the controller comparison groups by: machine,
test, radius and feed (rows) and controller (columns), direction apart.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from dbbkit.dbb.metric_registry import label_of, metric
from dbbkit.log.configuration import order_controllers  # noqa: F401 (the table order)
from dbbkit.log.model import ServoLog


@dataclass(frozen=True, order=True)
class TestKey:
    """Identity of a test, without the controller and the direction.

    Attributes
    ----------
    machine : str
    test : str
    radius_mm : float
        Nominal radius [mm] (0 for no circle).
    feed_mm_min : float
        Nominal feed [mm/min].
    """

    machine: str
    test: str
    radius_mm: float
    feed_mm_min: float

    @property
    def label(self) -> str:
        """The test and radius, e.g. ``'circle R50 mm'``."""
        bits = [self.test]
        if self.radius_mm:
            bits.append(f"R{self.radius_mm:g} mm")
        return " ".join(bits)


@dataclass
class Run:
    """One analysis result and the logs behind it (possibly none, for JSON inputs).

    Attributes
    ----------
    analysis : mapping
        The result's DESIGN.md JSON.
    logs : sequence of ServoLog
    details : AnalysisDetails or None
        The per-sample arrays, when analysed here.
    section : Section or None
        The prebuilt circle-test page.
    log_indices : list of int or None
        Into the analysed group, while the logs travel apart (worker processes).
    """

    analysis: Mapping[str, Any]
    logs: Sequence[ServoLog] = field(default_factory=list)
    details: Any = None  # dbbkit.dbb.analyze.AnalysisDetails when computed here
    section: Any = None  # the prebuilt circle-test page (dbbkit.report.records.Section)
    log_indices: list[int] | None = None  # into the analysed group, while logs travel apart

    def _meta(self) -> list[Mapping[str, Any]]:
        metas = [dict(e.get("metadata") or {}) for e in self.analysis.get("logs") or []]
        if not metas and self.logs:
            metas = [lg.metadata.to_mapping() for lg in self.logs]
        return metas or [{}]

    def meta(self, key: str, default: Any = None) -> Any:
        """The first non-empty metadata value ``key`` of the run's logs.

        Parameters
        ----------
        key : str
            A metadata key (``'controller'``, ``'feed_mm_min'``...).
        default : object
            When no log has it.

        Returns
        -------
        object
        """
        for m in self._meta():
            if m.get(key) not in (None, ""):
                return m[key]
        return default

    @property
    def controller(self) -> str:
        """The controller configuration (``'unknown'`` without metadata)."""
        return str(self.meta("controller", "unknown"))

    @property
    def directions(self) -> tuple[str, ...]:
        """The directions analysed (``'ccw'``, ``'cw'``)."""
        circ = self.analysis.get("circle") or {}
        dirs = circ.get("directions")
        if dirs:
            return tuple(str(d) for d in dirs)
        found = []
        for m in self._meta():
            d = m.get("direction")
            if d and d not in found:
                found.append(str(d))
        return tuple(found)

    @property
    def direction_label(self) -> str:
        """The directions for display, e.g. ``'CCW+CW'`` (``'—'`` when none)."""
        d = self.directions
        return "+".join(x.upper() for x in d) if d else "—"

    @property
    def key(self) -> TestKey:
        """The test's identity (nominal radius and feed from the metadata first)."""
        circ = self.analysis.get("circle") or {}
        # nominal values (metadata) first: the analysis may report the measured ones
        radius = self.meta("radius_mm") or circ.get("radius_mm") or 0.0
        feed = self.meta("feed_mm_min") or circ.get("feed_mm_min") or 0.0
        test = self.meta("test") or ("circle" if circ else "path")
        return TestKey(str(self.meta("machine", "")), str(test), float(radius), float(feed))

    @property
    def is_circle(self) -> bool:
        """True for a circle analysis (one with a ``circle`` block)."""
        return bool(self.analysis.get("circle"))

    def metric(self, name: str) -> float | None:
        """A summary metric by name.

        Parameters
        ----------
        name : str
            One of :data:`SUMMARY_METRICS` (``'contour_max'``, ``'G'``...).

        Returns
        -------
        float or None
            In µm; None when absent.
        """
        a = self.analysis
        try:
            if name == "G":
                circ = a.get("circle") or {}
                if circ.get("G_b_um") is not None and len(self.directions) > 1:
                    v = circ["G_b_um"]
                else:
                    vals = [x for x in (circ.get("G_lsc_um") or {}).values() if x is not None]
                    v = max(vals) if vals else None
            else:   # tracking and contour figures, read through the metric registry
                v = metric(f"{name}_um").values(a).get(f"{name}_um")
        except (KeyError, TypeError, AttributeError):
            return None
        return None if v is None else float(v)


#: (metric name, row label) for the summary table, in display order.
#: Tracking and contour rows take their labels from :mod:`dbbkit.dbb.metric_registry`; G is
#: the summary's own figure (G(b) of a direction pair, else the largest one-direction G).
SUMMARY_METRICS: tuple[tuple[str, str], ...] = (
    *((m, label_of(f"{m}_um")) for m in ("tracking_x_max", "tracking_x_rms", "tracking_y_max",
                                           "tracking_y_rms", "contour_max", "contour_rms")),
    ("G", "circular deviation G"),
)
