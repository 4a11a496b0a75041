"""The metric registry: every figure dbbkit compares between analyses, in one table.

A :class:`Metric` is one quantity of an analysis result (a
:class:`~dbbkit.dbb.result.CircleAnalysis` / :class:`~dbbkit.dbb.result.PathAnalysis`
or the JSON object ``dbbkit analyze --json`` writes, DESIGN.md "JSON results"): its
names, its unit, how to read it, whether it exists once per axis or once per direction,
its default tolerance in the batch regression check, which way is better, and which
tables use it. :data:`METRICS` is the table; the replay's comparison
(``comparison.json`` ``metrics``), the batch checks (:mod:`dbbkit.batch.checks`, the
baseline files) and the report's per-direction rows read through it.

Names
-----
Every metric has two keys, both in use in files written by dbbkit:

``name``
    The flat name, as in ``comparison.json`` and in the columns of
    ``to_dataframe()``: ``contour_max_um``, ``tracking_x_max_um``, ``G_um``. A metric
    per axis or per direction holds the placeholder ``{axis}`` or ``{direction}``
    (``tracking_{axis}_max_um``, ``G_lsc_{direction}_um``).
``path``
    The dotted path of the value in the analysis JSON, the key of the batch checks and
    of the baseline: ``contour_um.max``, ``tracking_um.{axis}.max``,
    ``circle.G_lsc_um.{direction}``, ``diagnosis.backlash_um.{axis}``. ``None`` for a
    metric derived from several values (``G_um``, ``reversal_um``), which has no JSON
    leaf of its own.

Reading
-------
A path is walked segment by segment through mappings (the JSON, the ``diagnosis``
block) and attributes (the result objects: ``tracking_um`` maps axes to
:class:`~dbbkit.dbb.result.MaxRms`, whose ``max`` is an attribute), so one reader serves
the object and its JSON and gives the same number from both. A placeholder segment
expands over the keys found at that point (the axes of ``tracking_um``, the directions
of ``circle.G_lsc_um``), in their order. :meth:`Metric.values` returns ``{concrete
name: value}``, :meth:`Metric.path_values` ``{concrete path: value}``; a value is
``None`` where the analysis has none (a one-axis log has no contour error, a single
direction no G(b)).

Tolerances
----------
A metric with a :class:`Tolerance` is *checked* by ``dbbkit batch`` (docs/batch.md):
with baseline ``b`` and value ``v``, ``delta = |v| - |b|`` (every checked metric is an
error magnitude, ``lower_is_better``; signed ones count by size) and ``allowed =
max(abs, rel * |b|)``. ``on_pair`` metrics are the ones checked on the entry of a
CCW/CW pair analysed together (bi-directional figures and the direction-dependent
diagnosis); per-direction figures are checked on each log.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Tolerance", "Metric", "METRICS", "metric", "label_of", "checked", "checked_values",
           "comparison_names", "comparison_values", "per_direction_circle_metrics",
           "bidirectional_circle_metrics", "circle_key", "AXIS", "DIRECTION"]

#: placeholder of a per-axis metric's name and path
AXIS = "{axis}"
#: placeholder of a per-direction metric's name and path
DIRECTION = "{direction}"


@dataclass(frozen=True)
class Tolerance:
    """Absolute and relative tolerance of one metric in the batch regression check.

    Attributes
    ----------
    abs : float
        Absolute tolerance, in the metric's unit (µm or ms).
    rel : float
        Relative tolerance, a fraction of the baseline's magnitude (0.10 = 10 %).
    """

    abs: float = 0.0
    rel: float = 0.0

    def allowed(self, baseline: float) -> float:
        """The change allowed from ``baseline`` before a regression or improvement counts.

        Parameters
        ----------
        baseline : float
            The baseline value, in the metric's unit.

        Returns
        -------
        float
            ``max(abs, rel * |baseline|)``, in the metric's unit.
        """
        return max(self.abs, self.rel * abs(baseline))

    def spec(self) -> str:
        """The tolerance as a spec string.

        Returns
        -------
        str
            ``'abs:A,rel:R%'`` (the form ``--tolerance`` reads and ``results.json``
            writes).
        """
        return f"abs:{self.abs:g},rel:{self.rel * 100:g}%"


def _numeric(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _step(obj: Any, key: str) -> Any:
    """One path segment: a mapping's item or an object's attribute (None when absent)."""
    if obj is None:
        return None
    if isinstance(obj, Mapping):
        return obj.get(key)
    return getattr(obj, key, None)


def _keys(obj: Any) -> list[str]:
    """The keys a placeholder segment expands over (a mapping's keys, in order)."""
    return [str(k) for k in obj] if isinstance(obj, Mapping) else []


@dataclass(frozen=True)
class Metric:
    """One metric of an analysis result (module docstring).

    Attributes
    ----------
    name : str
        Flat name (``comparison.json``, DataFrame columns), with ``{axis}`` or
        ``{direction}`` for a per-axis or per-direction metric.
    path : str or None
        Dotted path of the value in the analysis JSON (the batch's and the baseline's
        key), same placeholder; None for a derived metric (then ``derive`` reads it).
    unit : str
        Unit of the value: ``'µm'`` or ``'ms'``.
    label : str
        Short label for tables; ``{AXIS}`` / ``{DIRECTION}`` stand for the upper-case
        axis or direction.
    description : str
        What the number is, in one sentence.
    per : {None, 'axis', 'direction'}
        Whether the metric exists once, once per axis or once per direction.
    tolerance : Tolerance or None
        Default tolerance of the batch check; None: not checked by the batch.
    lower_is_better : bool
        A smaller magnitude is better (every error figure here).
    on_pair : bool
        Checked on the entry of a CCW/CW pair analysed together.
    comparison : bool
        One of the replay comparison's metrics (``comparison.json`` ``metrics``).
    derive : callable or None
        ``derive(analysis) -> float or None`` for a metric without a JSON path.
    """

    name: str
    path: str | None
    unit: str
    label: str
    description: str
    per: str | None = None
    tolerance: Tolerance | None = None
    lower_is_better: bool = True
    on_pair: bool = False
    comparison: bool = False
    derive: Callable[[Any], float | None] | None = field(default=None, compare=False,
                                                         repr=False)

    @property
    def placeholder(self) -> str | None:
        """``'{axis}'``, ``'{direction}'`` or None (a single value)."""
        return {"axis": AXIS, "direction": DIRECTION}.get(self.per or "")

    @property
    def glob(self) -> str | None:
        """The path as a glob, the placeholder as ``*`` (``tracking_um.*.max``).

        Returns
        -------
        str or None
            None for a derived metric.
        """
        if self.path is None:
            return None
        return self.path.replace(self.placeholder, "*") if self.placeholder else self.path

    def name_for(self, key: str | None = None) -> str:
        """The concrete flat name for one axis or direction.

        Parameters
        ----------
        key : str, optional
            The axis (``'x'``) or direction (``'ccw'``); ignored for a single value.

        Returns
        -------
        str
            E.g. ``tracking_x_max_um``.
        """
        return self.name.replace(self.placeholder, str(key)) if self.placeholder else self.name

    def path_for(self, key: str | None = None) -> str:
        """The concrete JSON path for one axis or direction (``tracking_um.x.max``).

        Parameters
        ----------
        key : str, optional
            The axis or direction; ignored for a single value.

        Returns
        -------
        str
            The dotted path.

        Raises
        ------
        ValueError
            The metric is derived (it has no path).
        """
        if self.path is None:
            raise ValueError(f"metric {self.name!r} is derived: it has no JSON path")
        return self.path.replace(self.placeholder, str(key)) if self.placeholder else self.path

    def label_for(self, key: str | None = None) -> str:
        """The table label for one axis or direction (``max tracking X``).

        Parameters
        ----------
        key : str, optional
            The axis or direction; ignored for a single value.

        Returns
        -------
        str
            The label.
        """
        out = self.label
        if key is not None:
            out = out.replace("{AXIS}", str(key).upper()).replace("{DIRECTION}",
                                                                  str(key).upper())
        return out

    def items(self, analysis: Any) -> list[tuple[str | None, Any]]:
        """``(axis or direction, value)`` of every instance of the metric in ``analysis``.

        Parameters
        ----------
        analysis : CircleAnalysis, PathAnalysis or mapping
            A result object or its JSON (any mapping with the JSON's keys).

        Returns
        -------
        list of (str or None, value)
            For a single value one item with key None (value None when absent); for a
            per-axis or per-direction metric one item per key found, in their order
            (none when the analysis has no such block). Values are as stored (a float,
            or None where the analysis has none).
        """
        if self.path is None:
            return [(None, self.derive(analysis) if self.derive is not None else None)]
        segs = self.path.split(".")
        obj = analysis
        ph = self.placeholder
        for i, seg in enumerate(segs):
            if seg == ph:
                out = []
                for k in _keys(obj):
                    v = _step(obj, k)
                    for rest in segs[i + 1:]:
                        v = _step(v, rest)
                    out.append((k, v))
                return out
            obj = _step(obj, seg)
        return [(None, obj)]

    def values(self, analysis: Any) -> dict[str, Any]:
        """``{concrete name: value}`` (:meth:`items` keyed by :meth:`name_for`).

        Parameters
        ----------
        analysis : CircleAnalysis, PathAnalysis or mapping

        Returns
        -------
        dict of str to float or None
            In the metric's unit.
        """
        return {self.name_for(k): v for k, v in self.items(analysis)}

    def path_values(self, analysis: Any) -> dict[str, Any]:
        """``{concrete JSON path: value}`` (:meth:`items` keyed by :meth:`path_for`).

        Parameters
        ----------
        analysis : CircleAnalysis, PathAnalysis or mapping

        Returns
        -------
        dict of str to float or None
            In the metric's unit; empty for a derived metric.
        """
        if self.path is None:
            return {}
        return {self.path_for(k): v for k, v in self.items(analysis)}


# ---- derived metrics ------------------------------------------------------------------------
def _largest_g_um(analysis: Any) -> float | None:
    """Largest per-direction G (least-squares centre) [µm]; None without a circle."""
    g = _step(_step(analysis, "circle"), "G_lsc_um")
    vals = [v for v in g.values() if v is not None] if isinstance(g, Mapping) else []
    return max(vals) if vals else None


def _largest_reversal_um(analysis: Any) -> float | None:
    """Largest ``|backlash| + |reversal spike|`` over the axes [µm]; None without one."""
    diag = _step(analysis, "diagnosis") or {}
    backlash = _step(diag, "backlash_um") or {}
    spike = _step(diag, "reversal_spike_um") or {}
    rev = []
    for a in backlash:
        b = backlash.get(a)
        s = spike.get(a)
        if b is not None or s is not None:
            rev.append(abs(b or 0.0) + abs(s or 0.0))
    return max(rev) if rev else None


_ERR = Tolerance(abs=0.5, rel=0.10)

#: Every metric, in the order of the tables that list them: the batch's checked metrics
#: in report order, the comparison's per-axis metrics before the single ones.
METRICS: tuple[Metric, ...] = (
    Metric("tracking_{axis}_max_um", "tracking_um.{axis}.max", "µm", "max tracking {AXIS}",
           "largest |command - feedback| of the axis over the evaluation window(s)",
           per="axis", tolerance=Tolerance(abs=1.0, rel=0.10), comparison=True),
    Metric("tracking_{axis}_rms_um", "tracking_um.{axis}.rms", "µm", "RMS tracking {AXIS}",
           "RMS of command - feedback of the axis over the evaluation window(s)",
           per="axis", tolerance=Tolerance(abs=0.5, rel=0.10), comparison=True),
    Metric("contour_max_um", "contour_um.max", "µm", "max contour",
           "largest |signed distance from the feedback point to the commanded path|",
           tolerance=Tolerance(abs=0.5, rel=0.10), comparison=True),
    Metric("contour_rms_um", "contour_um.rms", "µm", "RMS contour",
           "RMS of the signed distance from the feedback point to the commanded path",
           tolerance=Tolerance(abs=0.2, rel=0.10), comparison=True),
    Metric("G_lsc_{direction}_um", "circle.G_lsc_um.{direction}", "µm",
           "circular deviation G {DIRECTION}",
           "ISO 230-4 circular deviation G of one direction, least-squares centre",
           per="direction", tolerance=_ERR),
    Metric("G_mz_{direction}_um", "circle.G_mz_um.{direction}", "µm",
           "circular deviation G (min. zone) {DIRECTION}",
           "ISO 230-4 circular deviation G of one direction, minimum-zone centre",
           per="direction", tolerance=_ERR),
    Metric("F_max_{direction}_um", "circle.F_max_um.{direction}", "µm",
           "max radial deviation F {DIRECTION}",
           "ISO 230-4 largest radial deviation from the nominal circle (signed)",
           per="direction"),
    Metric("F_min_{direction}_um", "circle.F_min_um.{direction}", "µm",
           "min radial deviation F {DIRECTION}",
           "ISO 230-4 smallest radial deviation from the nominal circle (signed)",
           per="direction"),
    Metric("G_b_um", "circle.G_b_um", "µm", "bi-directional circular deviation G(b)",
           "ISO 230-4 bi-directional circular deviation (both directions)",
           tolerance=_ERR, on_pair=True),
    Metric("H_um", "circle.H_um", "µm", "circular hysteresis H",
           "ISO 230-4 circular hysteresis (both directions)", tolerance=_ERR, on_pair=True),
    Metric("D_um", "circle.D_um", "µm", "mean radial deviation D",
           "ISO 230-4 mean bi-directional radial deviation, LSC radius - nominal (signed)"),
    Metric("backlash_{axis}_um", "diagnosis.backlash_um.{axis}", "µm", "backlash {AXIS}",
           "lost motion at the axis' reversals (signed)", per="axis",
           tolerance=Tolerance(abs=0.3, rel=0.10), on_pair=True),
    Metric("reversal_spike_{axis}_um", "diagnosis.reversal_spike_um.{axis}", "µm",
           "reversal spike {AXIS}", "height of the spikes at the axis' reversals (signed)",
           per="axis", tolerance=_ERR, on_pair=True),
    Metric("servo_mismatch_ms", "diagnosis.servo_mismatch_ms", "ms", "servo mismatch",
           "time-constant difference between the axes' position loops (signed)",
           tolerance=Tolerance(abs=0.05, rel=0.10), on_pair=True),
    Metric("G_um", None, "µm", "circular deviation G",
           "largest per-direction circular deviation G (least-squares centre)",
           comparison=True, derive=_largest_g_um),
    Metric("reversal_um", None, "µm", "reversal error",
           "largest |backlash| + |reversal spike| over the axes", comparison=True,
           derive=_largest_reversal_um),
)

_BY_NAME = {m.name: m for m in METRICS} | {m.path: m for m in METRICS if m.path}


def metric(name: str) -> Metric:
    """The metric of a name or path, as written in the table or for one axis/direction.

    Parameters
    ----------
    name : str
        ``'contour_max_um'``, ``'tracking_{axis}_max_um'``, ``'tracking_x_max_um'``,
        ``'tracking_um.x.max'`` or ``'circle.G_lsc_um.ccw'``.

    Returns
    -------
    Metric

    Raises
    ------
    KeyError
        No metric has that name or path.
    """
    if name in _BY_NAME:
        return _BY_NAME[name]
    for m in METRICS:
        if m.placeholder is None:
            continue
        for template in (m.name, m.path):
            if template is None:
                continue
            head, _, tail = template.partition(m.placeholder)
            if (len(name) > len(head) + len(tail) and name.startswith(head)
                    and name.endswith(tail)):
                key = name[len(head):len(name) - len(tail)]
                if key and "." not in key and "_" not in key:
                    return m
    raise KeyError(f"no metric named {name!r}")


def label_of(name: str) -> str:
    """The table label of one concrete metric name or path (``'max tracking Y'``).

    Parameters
    ----------
    name : str
        As :func:`metric` takes it, for one axis or direction (``'tracking_y_max_um'``,
        ``'circle.G_lsc_um.cw'``) or a single value (``'contour_max_um'``).

    Returns
    -------
    str
        :meth:`Metric.label_for` of the axis or direction the name holds.

    Raises
    ------
    KeyError
        No metric has that name or path.
    """
    m = metric(name)
    if m.placeholder is None:
        return m.label_for()
    for template in (m.name, m.path):
        if template is None:
            continue
        head, _, tail = template.partition(m.placeholder)
        if name.startswith(head) and name.endswith(tail) and len(name) > len(head) + len(tail):
            return m.label_for(name[len(head):len(name) - len(tail)])
    return m.label


def checked(*, pair: bool = False) -> tuple[Metric, ...]:
    """The metrics the batch checks (those with a default tolerance), in table order.

    Parameters
    ----------
    pair : bool
        Only those checked on a CCW/CW pair entry (``on_pair``).

    Returns
    -------
    tuple of Metric
    """
    return tuple(m for m in METRICS if m.tolerance is not None and (m.on_pair or not pair))


def checked_values(analysis: Any, *, pair: bool = False) -> dict[str, float]:
    """The checked metrics present in ``analysis`` as ``{JSON path: value}``, sorted.

    Parameters
    ----------
    analysis : CircleAnalysis, PathAnalysis or mapping
        A result or its JSON (or any mapping with those keys).
    pair : bool
        Only the metrics checked on a pair entry (:func:`checked`).

    Returns
    -------
    dict of str to float
        Finite numbers only (None, NaN, infinity and booleans are left out), in the
        metrics' units, sorted by path.
    """
    out: dict[str, float] = {}
    for m in checked(pair=pair):
        for p, v in m.path_values(analysis).items():
            if _numeric(v) and math.isfinite(float(v)):
                out[p] = float(v)
    return dict(sorted(out.items()))


def comparison_names(axes: Sequence[str]) -> list[str]:
    """The flat names of the replay comparison's metrics for these axes.

    Parameters
    ----------
    axes : sequence of str
        The tracked axes, e.g. ``('x', 'y')``.

    Returns
    -------
    list of str
        The per-axis metrics for each axis in turn (``tracking_x_max_um``,
        ``tracking_x_rms_um``, ``tracking_y_max_um``, ...), then the single ones
        (``contour_max_um``, ``contour_rms_um``, ``G_um``, ``reversal_um``).
    """
    per_axis = [m for m in METRICS if m.comparison and m.per == "axis"]
    single = [m for m in METRICS if m.comparison and m.per is None]
    return [m.name_for(a) for a in axes for m in per_axis] + [m.name for m in single]


def comparison_values(analysis: Any) -> dict[str, float | None]:
    """The replay comparison's metrics of an analysis (``comparison.json`` ``metrics``).

    Parameters
    ----------
    analysis : CircleAnalysis, PathAnalysis or mapping
        The analysis of one (replayed or recorded) log, or its JSON.

    Returns
    -------
    dict of str to float or None
        :func:`comparison_names` of the axes in ``tracking_um`` (in their order):
        tracking max and RMS per axis, ``contour_max_um``, ``contour_rms_um``, ``G_um``
        (largest per-direction G, LSC centre) and ``reversal_um`` (largest
        ``|backlash| + |reversal spike|``), all in µm, None where undefined.
    """
    per_axis = [m for m in METRICS if m.comparison and m.per == "axis"]
    single = [m for m in METRICS if m.comparison and m.per is None]
    found = {m.name: dict(m.items(analysis)) for m in per_axis}
    axes = list(dict.fromkeys(k for m in per_axis for k in found[m.name]))
    out: dict[str, float | None] = {}
    for a in axes:
        for m in per_axis:
            out[m.name_for(a)] = found[m.name].get(a)
    for m in single:
        out[m.name] = m.items(analysis)[0][1]
    return out


def per_direction_circle_metrics() -> tuple[Metric, ...]:
    """The ISO 230-4 figures defined for each direction of a circle (``circle.<X>.{direction}``).

    Returns
    -------
    tuple of Metric
        ``G_lsc``, ``G_mz``, ``F_max``, ``F_min`` in table order: the figures a
        single-direction analysis of either log of a pair shares with the pair's.
    """
    return tuple(m for m in METRICS if m.per == "direction" and m.path is not None
                 and m.path.startswith("circle."))


def bidirectional_circle_metrics() -> tuple[Metric, ...]:
    """The ISO 230-4 figures that need both directions of a circle (``circle.<X>``).

    Returns
    -------
    tuple of Metric
        ``G_b``, ``H``, ``D`` in table order: None in a single-direction analysis.
    """
    return tuple(m for m in METRICS if m.per is None and m.path is not None
                 and m.path.startswith("circle."))


def circle_key(m: Metric) -> str:
    """The key of a circle figure in the ``circle`` block (``G_lsc_um`` of
    ``circle.G_lsc_um.{direction}``).

    Parameters
    ----------
    m : Metric
        A metric whose path starts with ``circle.``.

    Returns
    -------
    str
        The second segment of its path.

    Raises
    ------
    ValueError
        The metric is not a figure of the ``circle`` block.
    """
    if m.path is None or not m.path.startswith("circle."):
        raise ValueError(f"metric {m.name!r} is not a figure of the circle block")
    return m.path.split(".")[1]
