"""The metrics a replay compares, read from an analysis (comparison.json ``metrics``).

Metric values are in the unit their name ends in: ``tracking_<axis>_max_um`` and
``_rms_um`` per axis, ``contour_max_um``, ``contour_rms_um``, ``G_um`` (the ISO 230-4
circular deviation with the least-squares centre, the larger over the directions;
``None`` for paths that are not circles) and ``reversal_um`` (the friction signature at the
axis reversals, the larger over the axes of ``|diagnosis.backlash_um| +
|diagnosis.reversal_spike_um|``; ``None`` without a diagnosis).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from dbbkit.dbb.result import analysis_from_json

__all__ = ["METRICS", "METRICS_BASE", "metric_names", "metrics_of"]

#: the metrics that are not per axis, in comparison.json's order
METRICS_BASE = ("contour_max_um", "contour_rms_um", "G_um", "reversal_um")


def metric_names(axes: Sequence[str]) -> list[str]:
    """Flat metric names of comparison.json, tracking per axis first.

    Parameters
    ----------
    axes : sequence of str
        The replayed axes, in order (``('x', 'y')``).

    Returns
    -------
    list of str
        ``tracking_<axis>_max_um``, ``tracking_<axis>_rms_um`` per axis, then
        :data:`METRICS_BASE`.
    """
    out = []
    for a in axes:
        out += [f"tracking_{a}_max_um", f"tracking_{a}_rms_um"]
    return out + list(METRICS_BASE)


#: the metric names of an XY test
METRICS = tuple(metric_names(("x", "y")))


def metrics_of(analysis: Any) -> dict[str, float | None]:
    """The comparison metrics of an analysis.

    Parameters
    ----------
    analysis : CircleAnalysis, PathAnalysis or their JSON mapping
        The analysis of one (replayed or recorded) log.

    Returns
    -------
    dict
        ``tracking_<axis>_max_um``/``_rms_um`` per axis, ``contour_max_um``,
        ``contour_rms_um``, ``G_um`` (largest per-direction G, LSC centre) and
        ``reversal_um`` (largest ``|backlash| + |reversal spike|``), all in µm, None
        where undefined.
    """
    if isinstance(analysis, Mapping):
        analysis = analysis_from_json(analysis)
    out: dict[str, float | None] = {}
    for a, v in analysis.tracking_um.items():
        out[f"tracking_{a}_max_um"] = v.max
        out[f"tracking_{a}_rms_um"] = v.rms
    out["contour_max_um"] = analysis.contour_um.max
    out["contour_rms_um"] = analysis.contour_um.rms
    g = None
    circ = analysis.circle
    if circ is not None and circ.G_lsc_um:
        vals = [v for v in circ.G_lsc_um.values() if v is not None]
        g = max(vals) if vals else None
    out["G_um"] = g
    diag = analysis.diagnosis or {}
    rev = []
    for a in (diag.get("backlash_um") or {}):
        b = (diag.get("backlash_um") or {}).get(a)
        s = (diag.get("reversal_spike_um") or {}).get(a)
        if b is not None or s is not None:
            rev.append(abs(b or 0.0) + abs(s or 0.0))
    out["reversal_um"] = max(rev) if rev else None
    return out
