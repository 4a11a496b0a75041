"""Per-sample traces of a circle test for the report's figures.

The ISO 230-4 numbers and the diagnosis come from the analysis
(:func:`dbbkit.dbb.analyze.analyze`); the figures need the per-sample arrays
behind them: polar angle, radial deviation (= contour error for a circle:
the signed distance from the feedback point to the commanded circle, outward
positive, DESIGN.md), tracking error per axis, and the evaluation window.

:func:`circle_trace` takes the centre, radius and window from the analysis
result when it provides them (``circle.center_mm``, ``circle.radius_mm`` and,
when the analysis exposes it, ``details``) and otherwise from the log's
metadata, and computes the arrays directly from the signals: for a circle the
distance to the path is exact, ``hypot(x - xc, y - yc) - R``.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from dbbkit.errors import AnalysisError
from dbbkit.log.model import ServoLog
from dbbkit.log.testkey import DEFAULT_PLANE, PLANE_AXES



@dataclass(frozen=True)
class CircleTrace:
    """Arrays of one circle-test log (all of the same length, the evaluation window).

    Attributes
    ----------
    angle_deg : polar angle of the feedback point about the centre [deg, 0..360),
        over the evaluation window
    radial_um : radial deviation from the nominal radius [µm] (= contour error),
        over the evaluation window
    t_s : time of the whole record [s], from 0
    tracking_um : tracking error per axis over the whole record, command − feedback [µm]
    direction : 'ccw' or 'cw'
    window_s : (start, end) of the evaluation window on ``t_s``, or None when the
        arrays cover the whole record (no window known)
    """

    angle_deg: np.ndarray
    radial_um: np.ndarray
    t_s: np.ndarray
    tracking_um: Mapping[str, np.ndarray]
    direction: str
    window_s: tuple[float, float] | None

    @property
    def windowed(self) -> bool:
        """True when the arrays cover the evaluation window only."""
        return self.window_s is not None


def traces_from_details(details: Any) -> list[CircleTrace]:
    """The traces of an analysis, from its per-sample arrays.

    Parameters
    ----------
    details : AnalysisDetails
        :class:`dbbkit.dbb.analyze.AnalysisDetails`.

    Returns
    -------
    list of CircleTrace
        One per circle run (direction).
    """
    out = []
    for run in getattr(details, "runs", ()):
        if run.angle_rad is None or run.radial_deviation_um is None:
            continue
        w = np.asarray(run.window, dtype=bool)
        t = np.asarray(run.t_s, dtype=float)
        t0 = t[0] if t.size else 0.0
        win = (float(t[w][0] - t0), float(t[w][-1] - t0)) if w.any() else None
        out.append(CircleTrace(angle_deg=np.degrees(np.asarray(run.angle_rad)[w]) % 360.0,
                               radial_um=np.asarray(run.radial_deviation_um)[w],
                               t_s=t - t0,
                               tracking_um={a: np.asarray(v) for a, v in
                                            run.tracking_error_um.items()},
                               direction=str(run.direction or "ccw"), window_s=win))
    return out


def _circle_params(log: ServoLog, analysis: Mapping[str, Any] | None) -> tuple[float, float, float]:
    circ = (analysis or {}).get("circle") or {}
    md = log.metadata
    radius = circ.get("radius_mm", md.radius_mm)
    centre = circ.get("center_mm") or [md.center_x_mm, md.center_y_mm]
    if radius is None:
        raise AnalysisError("circle radius unknown: no 'radius_mm' metadata and no analysis "
                            "result", path=log.source_path, field="radius_mm")
    cx = 0.0 if centre[0] is None else float(centre[0])
    cy = 0.0 if centre[1] is None else float(centre[1])
    return float(radius), cx, cy


def _window(log: ServoLog, analysis: Mapping[str, Any] | None) -> slice | None:
    """The evaluation window of ``log`` from the analysis details, when present."""
    details = (analysis or {}).get("details")
    if not isinstance(details, Mapping):
        return None
    windows = details.get("windows") or details.get("evaluation_window")
    if isinstance(windows, Mapping):
        w = windows.get(log.source_path) or windows.get(log.metadata.direction or "")
    else:
        w = windows
    if isinstance(w, (list, tuple)) and len(w) == 2:
        return slice(int(w[0]), int(w[1]))
    return None


def circle_trace(log: ServoLog, analysis: Mapping[str, Any] | None = None) -> CircleTrace:
    """Per-sample polar angle, radial deviation and tracking error of a circle log.

    Parameters
    ----------
    log : ServoLog
        A circle test with ``radius_mm`` metadata (and centre, default 0, 0).
    analysis : dict, optional
        The analysis result (DESIGN.md JSON); its fitted circle parameters and
        evaluation window take precedence over the metadata.

    Returns
    -------
    CircleTrace

    Raises
    ------
    AnalysisError
        No radius known, or the log lacks the plane's two axes.
    """
    a1, a2 = PLANE_AXES.get(log.metadata.plane or DEFAULT_PLANE, PLANE_AXES[DEFAULT_PLANE])
    if a1 not in log.axes or a2 not in log.axes:
        raise AnalysisError(f"circle plot needs '{a1}' and '{a2}' command and feedback signals",
                            path=log.source_path)
    radius, cx, cy = _circle_params(log, analysis)
    win = _window(log, analysis)
    sl = win if win is not None else slice(None)
    u = log[f"{a1}_fb"][sl] - cx
    v = log[f"{a2}_fb"][sl] - cy
    radial = (np.hypot(u, v) - radius) * 1e3
    angle = np.mod(np.degrees(np.arctan2(v, u)), 360.0)
    tracking = {a: log.tracking_error_mm(a) * 1e3 for a in log.axes}
    t = log.t - log.t[0]
    window_s = None if win is None else (float(t[sl][0]), float(t[sl][-1]))
    return CircleTrace(angle_deg=angle, radial_um=radial, t_s=t, tracking_um=tracking,
                       direction=log.metadata.direction or "ccw", window_s=window_s)
