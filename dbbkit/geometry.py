"""Commanded paths (circle, line, polyline) and the signed contour error.

Contour error is the signed shortest distance from each feedback point to the
commanded path (DESIGN.md, "Units and sign conventions"); it is never the
Euclidean norm of the tracking error.

Sign conventions
----------------
* Circle: positive outward (feedback point farther from the centre than the radius).
* Line and polyline: positive to the **right** of the direction of travel. For a
  closed counter-clockwise path this is outward; for a closed clockwise polyline
  (:attr:`PolylinePath.closed` and negative signed area) the sign is flipped so
  that outward is positive for every closed path, as for circles.

Units: every coordinate is in mm; functions named ``*_mm`` return mm.

The polyline search is exact (not an approximation on a point cloud): segments are
indexed by points on them no farther apart than ``h``; a k-nearest query on a
:class:`scipy.spatial.cKDTree` gives an upper bound of the distance, and the bound
``d(p, segment) >= d(p, index point) - h/2`` certifies the answer, else a ball query
of radius ``upper + h/2`` supplies every segment that can still be nearer.
Cost O((n + m) log m) for n points and m segments.

Path inference
--------------
What a log commanded, found from its commands and metadata alone (never from the
feedback, so servo errors cannot move the reference): :func:`plane_axes` (the two
axes of the path), :func:`requested_path_kind` (the model asked for by the caller or
the metadata ``test``), :func:`nominal_circle` (the programmed circle from the
metadata when the commands lie on it, else the commanded circle fitted robustly,
:func:`robust_circle_fit`, accepted when at least :data:`ON_CIRCLE_FRACTION` of the
command samples lie on it, :func:`on_circle_tolerance_mm`, over at least
:data:`MIN_CIRCLE_COVERAGE_DEG`, :func:`angular_coverage_deg`) and
:func:`non_circle_path` (a straight line when every command lies within
``LINE_TOLERANCE_MM + LINE_TOLERANCE_REL * length`` of the principal axis, else the
polyline of the commands).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dbbkit.errors import AnalysisError
from dbbkit.log.model import ServoLog
from dbbkit.log.testkey import PLANE_AXES
from dbbkit.metrics import median

__all__ = [
    "CirclePath", "LinePath", "PolylinePath", "CommandedPath", "fit_circle_lsq", "circle_from_points",
    "contour_error_mm", "radial_distance_mm", "polyline_from_commands",
    "on_circle_tolerance_mm", "robust_circle_fit", "angular_coverage_deg", "plane_axes",
    "requested_path_kind", "nominal_circle", "non_circle_path", "path_length_mm",
    "ON_CIRCLE_FRACTION", "MIN_CIRCLE_COVERAGE_DEG", "LINE_TOLERANCE_MM", "LINE_TOLERANCE_REL",
    "PATH_KINDS",
]

#: fraction of the command samples that must lie on a circle for it to be the commanded one
ON_CIRCLE_FRACTION = 0.5
#: angle the on-circle command samples must cover for a circle [deg]
MIN_CIRCLE_COVERAGE_DEG = 90.0
#: a path is a straight line when no command lies farther from its principal axis than
#: ``LINE_TOLERANCE_MM + LINE_TOLERANCE_REL * length`` [mm]
LINE_TOLERANCE_MM = 1e-4
LINE_TOLERANCE_REL = 1e-6
#: the commanded-path models (``path_kind``) and the metadata ``test`` naming each
PATH_KINDS = {"circle": "circle", "line": "line", "path": "polyline"}


# ---- path types --------------------------------------------------------------------------
@dataclass(frozen=True)
class CirclePath:
    """A commanded circle of radius ``radius_mm`` about (``center_x_mm``, ``center_y_mm``).

    Attributes
    ----------
    center_x_mm, center_y_mm : float
        The centre [mm].
    radius_mm : float
        The radius [mm].
    kind : str
        ``'circle'``.
    """

    center_x_mm: float
    center_y_mm: float
    radius_mm: float
    kind: str = field(default="circle", init=False)

    def contour_error_mm(self, x_mm: np.ndarray, y_mm: np.ndarray) -> np.ndarray:
        """Signed distance to the circle [mm], outward positive (exact).

        Parameters
        ----------
        x_mm, y_mm : ndarray
            Feedback points [mm].

        Returns
        -------
        ndarray
            Distance from the centre minus the radius [mm].
        """
        return radial_distance_mm(x_mm, y_mm, self.center_x_mm, self.center_y_mm) - self.radius_mm


@dataclass(frozen=True)
class LinePath:
    """A commanded straight segment from (x0, y0) to (x1, y1) [mm].

    Attributes
    ----------
    x0_mm, y0_mm : float
        Start of the segment (travel begins here) [mm].
    x1_mm, y1_mm : float
        End of the segment [mm].
    kind : str
        ``'line'``.
    """

    x0_mm: float
    y0_mm: float
    x1_mm: float
    y1_mm: float
    kind: str = field(default="line", init=False)

    def contour_error_mm(self, x_mm: np.ndarray, y_mm: np.ndarray) -> np.ndarray:
        """Signed distance to the segment [mm], positive right of travel (exact).

        Parameters
        ----------
        x_mm, y_mm : ndarray
            Feedback points [mm].

        Returns
        -------
        ndarray
            Distance to the nearest point of the segment, signed [mm].
        """
        x = np.asarray(x_mm, dtype=float)
        y = np.asarray(y_mm, dtype=float)
        d, s, _ = _segment_distance(x, y, np.full(x.shape, self.x0_mm), np.full(x.shape, self.y0_mm),
                                    np.full(x.shape, self.x1_mm), np.full(x.shape, self.y1_mm))
        return d * s


@dataclass(frozen=True, eq=False)
class PolylinePath:
    """A commanded polyline through vertices ``(x_mm[i], y_mm[i])`` (consecutive duplicates removed).

    Attributes
    ----------
    x_mm, y_mm : ndarray
        The vertices [mm].
    closed : bool
        The path ends where it starts (outward is then positive whatever the direction).
    kind : str
        ``'polyline'``.
    """

    x_mm: np.ndarray
    y_mm: np.ndarray
    closed: bool = False
    kind: str = field(default="polyline", init=False)

    def __post_init__(self) -> None:
        x = np.asarray(self.x_mm, dtype=float)
        y = np.asarray(self.y_mm, dtype=float)
        keep = np.ones(x.size, dtype=bool)
        keep[1:] = (np.diff(x) != 0) | (np.diff(y) != 0)
        x, y = x[keep], y[keep]
        if x.size < 2:
            raise AnalysisError("the commanded path does not move: a polyline needs at least two "
                                "distinct command points")
        object.__setattr__(self, "x_mm", x)
        object.__setattr__(self, "y_mm", y)

    @property
    def signed_area_mm2(self) -> float:
        """Shoelace area of the closed polygon (positive counter-clockwise)."""
        x, y = self.x_mm, self.y_mm
        return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))

    def contour_error_mm(self, x_mm: np.ndarray, y_mm: np.ndarray) -> np.ndarray:
        """Signed distance to the nearest segment [mm] (exact; see module docstring).

        Parameters
        ----------
        x_mm, y_mm : ndarray
            Feedback points [mm].

        Returns
        -------
        ndarray
            Distance to the nearest segment, positive right of travel (outward for a
            closed path) [mm].
        """
        d, s = _polyline_distance(np.asarray(x_mm, float), np.asarray(y_mm, float),
                                  self.x_mm, self.y_mm)
        if self.closed and self.signed_area_mm2 < 0:
            s = -s
        return d * s


CommandedPath = CirclePath | LinePath | PolylinePath


# ---- circles -----------------------------------------------------------------------------
def radial_distance_mm(x_mm, y_mm, center_x_mm: float, center_y_mm: float) -> np.ndarray:
    """Distance of each point from a centre.

    Parameters
    ----------
    x_mm, y_mm : array_like
        Points [mm].
    center_x_mm, center_y_mm : float
        The centre [mm].

    Returns
    -------
    ndarray
        Distances [mm].
    """
    return np.hypot(np.asarray(x_mm, float) - center_x_mm, np.asarray(y_mm, float) - center_y_mm)


def fit_circle_lsq(x_mm, y_mm, *, max_iter: int = 50, tol_mm: float = 1e-11
                   ) -> tuple[float, float, float]:
    """Least-squares circle: the centre and radius minimising sum (r_i - R)^2.

    This is the least-squares circle (LSC) of ISO 230-4 (the reference circle whose
    centre and radius minimise the sum of squared radial deviations). Start from the
    algebraic (Kasa) fit and iterate Gauss-Newton on the geometric residuals until
    the centre moves less than ``tol_mm``.

    Parameters
    ----------
    x_mm, y_mm : array_like
        Points on (or near) the circle [mm], at least 3.
    max_iter : int
        Most Gauss-Newton iterations.
    tol_mm : float
        Convergence: the centre's last step [mm].

    Returns
    -------
    center_x_mm, center_y_mm, radius_mm : float
        The least-squares circle [mm].

    Raises
    ------
    AnalysisError
        Fewer than 3 points, or points that do not determine a circle (collinear, a
        point at the centre).
    """
    x = np.asarray(x_mm, float)
    y = np.asarray(y_mm, float)
    if x.size < 3:
        raise AnalysisError(f"a circle fit needs at least 3 points, got {x.size}")
    # Kasa fit in coordinates relative to the mean (well conditioned)
    mx, my = float(x.mean()), float(y.mean())
    u, v = x - mx, y - my
    # [u v 1] (2cx, 2cy, R^2 - |c|^2) = u^2 + v^2 by its 3x3 normal equations (the columns
    # are centred, so the system is well conditioned on any arc of a few degrees; it is
    # only the Gauss-Newton start)
    q = u * u + v * v
    uu, uv, vv = float(u @ u), float(u @ v), float(v @ v)
    su, sv = float(u.sum()), float(v.sum())
    gram = np.array([[uu, uv, su], [uv, vv, sv], [su, sv, float(u.size)]])
    try:
        sol = np.linalg.solve(gram, np.array([float(u @ q), float(v @ q), float(q.sum())]))
    except np.linalg.LinAlgError:
        sol = np.full(3, np.nan)
    cx, cy = sol[0] / 2.0, sol[1] / 2.0
    r2 = sol[2] + cx * cx + cy * cy
    if not np.isfinite(r2) or r2 <= 0:
        raise AnalysisError("the points do not lie on a circle (degenerate circle fit)")
    for _ in range(max_iter):
        du, dv = u - cx, v - cy
        ri = np.hypot(du, dv)
        if np.any(ri == 0):
            raise AnalysisError("a point coincides with the fitted centre; not a circle")
        ux, uy = du / ri, dv / ri
        # the residual r_i(c + d) - R ~ r_i - ux*dx - uy*dy - R is linear in (d, R): solve
        # [ux uy 1] (dx, dy, R) = r_i by its 3x3 normal equations (O(1), well-conditioned
        # columns on any arc of more than a few degrees)
        n = float(ri.size)
        sx, sy = float(ux.sum()), float(uy.sum())
        sxy = float(ux @ uy)
        gram = np.array([[float(ux @ ux), sxy, sx],
                         [sxy, float(uy @ uy), sy],
                         [sx, sy, n]])
        rhs = np.array([float(ux @ ri), float(uy @ ri), float(ri.sum())])
        try:
            step = np.linalg.solve(gram, rhs)
        except np.linalg.LinAlgError:
            step = np.full(3, np.nan)
        if not np.all(np.isfinite(step)):
            raise AnalysisError("the points do not lie on a circle (degenerate circle fit: "
                                "collinear or too short an arc)")
        cx, cy = cx + step[0], cy + step[1]
        if np.hypot(step[0], step[1]) < tol_mm:
            break
    ri = np.hypot(u - cx, v - cy)
    return float(cx + mx), float(cy + my), float(ri.mean())


def circle_from_points(x_mm, y_mm) -> CirclePath:
    """The least-squares circle through command points as a :class:`CirclePath`.

    Parameters
    ----------
    x_mm, y_mm : array_like
        Command points [mm].

    Returns
    -------
    CirclePath
        :func:`fit_circle_lsq`'s circle.
    """
    cx, cy, r = fit_circle_lsq(x_mm, y_mm)
    return CirclePath(cx, cy, r)


# ---- polylines ---------------------------------------------------------------------------
def polyline_from_commands(x_cmd_mm, y_cmd_mm, *, close_tol_mm: float = 1e-6) -> PolylinePath:
    """The commanded path of arbitrary shape, as the polyline of the command samples.

    ``closed`` is set when the last command point is within ``close_tol_mm`` of the first.

    Parameters
    ----------
    x_cmd_mm, y_cmd_mm : array_like
        The command samples [mm].
    close_tol_mm : float
        Largest gap between the last and the first point of a closed path [mm].

    Returns
    -------
    PolylinePath
    """
    x = np.asarray(x_cmd_mm, float)
    y = np.asarray(y_cmd_mm, float)
    closed = bool(x.size > 2 and np.hypot(x[-1] - x[0], y[-1] - y[0]) <= close_tol_mm)
    return PolylinePath(x, y, closed=closed)


def _segment_distance(px, py, ax, ay, bx, by):
    """Distance from p to segment a-b, the side sign (+1 right of a->b) and parameter t."""
    dx, dy = bx - ax, by - ay
    l2 = dx * dx + dy * dy
    with np.errstate(invalid="ignore", divide="ignore"):
        t = ((px - ax) * dx + (py - ay) * dy) / l2
    t = np.where(l2 > 0, np.clip(t, 0.0, 1.0), 0.0)
    qx, qy = ax + t * dx, ay + t * dy
    d = np.hypot(px - qx, py - qy)
    cross = dx * (py - ay) - dy * (px - ax)  # > 0 left of travel
    s = np.where(cross > 0, -1.0, 1.0)
    return d, s, t


def _polyline_distance(px: np.ndarray, py: np.ndarray, vx: np.ndarray, vy: np.ndarray,
                       k: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Exact nearest-segment distance and side of each point to the polyline v."""
    from scipy.spatial import cKDTree

    ax, ay, bx, by = vx[:-1], vy[:-1], vx[1:], vy[1:]
    seg_len = np.hypot(bx - ax, by - ay)
    m = seg_len.size
    h = float(median(seg_len)) if m else 0.0
    h = max(h, 1e-12)
    # index points: each segment split into pieces no longer than h; the piece midpoints
    pieces = np.maximum(1, np.ceil(seg_len / h).astype(np.int64))
    seg_of = np.repeat(np.arange(m), pieces)
    starts = np.cumsum(pieces) - pieces
    frac = (np.arange(seg_of.size) - starts[seg_of] + 0.5) / pieces[seg_of]
    mx = ax[seg_of] + frac * (bx - ax)[seg_of]
    my = ay[seg_of] + frac * (by - ay)[seg_of]
    half = 0.5 * float(np.max(seg_len[seg_of] / pieces[seg_of]))  # max piece half length
    tree = cKDTree(np.column_stack([mx, my]))
    n_index = seg_of.size
    n = px.size
    best_d = np.full(n, np.inf)
    best_seg = np.zeros(n, dtype=np.int64)
    best_t = np.zeros(n)
    todo = np.arange(n)
    kk = min(k, n_index)
    while todo.size:
        dist_mid, idx = tree.query(np.column_stack([px[todo], py[todo]]), k=kk)
        if kk == 1:
            dist_mid, idx = dist_mid[:, None], idx[:, None]
        cand = seg_of[idx]  # (len(todo), kk) candidate segments
        d, _, t = _segment_distance(px[todo, None], py[todo, None], ax[cand], ay[cand],
                                    bx[cand], by[cand])
        j = np.argmin(d, axis=1)
        rows = np.arange(todo.size)
        better = d[rows, j] < best_d[todo]
        upd = todo[better]
        best_d[upd] = d[rows, j][better]
        best_seg[upd] = cand[rows, j][better]
        best_t[upd] = t[rows, j][better]
        if kk >= n_index:
            break
        # certified when every index point beyond the kk nearest is too far to matter:
        # d(p, segment) >= d(p, index point) - half
        sure = dist_mid[:, -1] - half >= best_d[todo]
        todo = todo[~sure]
        kk = min(kk * 8, n_index)
        if kk > 512:
            break
    # the rest (points far from a densely sampled path): every segment that can be nearer
    for i in todo:
        ball = tree.query_ball_point([px[i], py[i]], best_d[i] + half + 1e-12)
        segs = np.unique(seg_of[ball])
        dd, _, tt = _segment_distance(px[i], py[i], ax[segs], ay[segs], bx[segs], by[segs])
        jj = int(np.argmin(dd))
        if dd[jj] < best_d[i]:
            best_d[i], best_seg[i], best_t[i] = dd[jj], segs[jj], tt[jj]
    # side: segment cross product; at a shared vertex use the mean tangent of both segments
    tx = (bx - ax) / np.where(seg_len > 0, seg_len, 1.0)
    ty = (by - ay) / np.where(seg_len > 0, seg_len, 1.0)
    sx, sy = tx[best_seg].copy(), ty[best_seg].copy()
    at_end = (best_t >= 1.0) & (best_seg < m - 1)
    at_start = (best_t <= 0.0) & (best_seg > 0)
    sx[at_end] += tx[best_seg[at_end] + 1]
    sy[at_end] += ty[best_seg[at_end] + 1]
    sx[at_start] += tx[best_seg[at_start] - 1]
    sy[at_start] += ty[best_seg[at_start] - 1]
    qx = np.where(best_t <= 0.0, ax[best_seg], np.where(best_t >= 1.0, bx[best_seg], px))
    qy = np.where(best_t <= 0.0, ay[best_seg], np.where(best_t >= 1.0, by[best_seg], py))
    # for interior nearest points the cross with the segment tangent decides
    ox = np.where((best_t > 0) & (best_t < 1), ax[best_seg], qx)
    oy = np.where((best_t > 0) & (best_t < 1), ay[best_seg], qy)
    cross = sx * (py - oy) - sy * (px - ox)
    sign = np.where(cross > 0, -1.0, 1.0)
    return best_d, sign


def contour_error_mm(path: CommandedPath, x_mm, y_mm) -> np.ndarray:
    """Signed contour error of feedback points to ``path`` (see module sign conventions).

    Parameters
    ----------
    path : CirclePath, LinePath or PolylinePath
        The commanded path.
    x_mm, y_mm : array_like
        Feedback points [mm].

    Returns
    -------
    ndarray
        The signed shortest distance to the path [mm].
    """
    return path.contour_error_mm(np.asarray(x_mm, float), np.asarray(y_mm, float))


# ---- path inference from commands and metadata -------------------------------------------
def on_circle_tolerance_mm(radius_mm: float) -> float:
    """How far a command sample may lie from the nominal circle and still be on it.

    2 µm (two counts of a 1 µm encoder) plus 10 ppm of the radius.

    Parameters
    ----------
    radius_mm : float
        Radius of the circle [mm].

    Returns
    -------
    float
        The tolerance [mm].
    """
    return 2e-3 + 1e-5 * radius_mm


def robust_circle_fit(x_mm, y_mm) -> tuple[float, float, float, float]:
    """The circle through command points, trimming lead-in and lead-out points.

    Least-squares circle (:func:`fit_circle_lsq`) refitted up to four times on the points
    within ``max(on_circle_tolerance_mm(r), 3 * median residual)`` of the previous fit,
    so that lead-in lines and approach moves do not pull it.

    Parameters
    ----------
    x_mm, y_mm : array_like
        Command coordinates in the circle's plane [mm].

    Returns
    -------
    center_x_mm, center_y_mm, radius_mm : float
        The circle [mm].
    on_fraction : float
        Fraction of all the points within :func:`on_circle_tolerance_mm` of it.

    Raises
    ------
    AnalysisError
        Fewer than 3 points or a degenerate fit (collinear points).
    """
    u = np.asarray(x_mm)
    v = np.asarray(y_mm)
    keep = np.ones(u.size, dtype=bool)
    cx = cy = r = 0.0
    for _ in range(4):
        cx, cy, r = fit_circle_lsq(u[keep], v[keep])
        res = np.abs(np.hypot(u - cx, v - cy) - r)
        tol = on_circle_tolerance_mm(r)
        new = res <= max(tol, 3.0 * float(median(res)))
        if new.sum() < 3 or np.array_equal(new, keep):
            break
        keep = new
    res = np.abs(np.hypot(u - cx, v - cy) - r)
    return cx, cy, r, float(np.mean(res <= on_circle_tolerance_mm(r)))


def angular_coverage_deg(x_mm, y_mm, center_x_mm: float, center_y_mm: float,
                         on=None) -> float:
    """Angle covered by points about a centre, to 1 degree (360 one-degree bins).

    Parameters
    ----------
    x_mm, y_mm : array_like
        Point coordinates [mm].
    center_x_mm, center_y_mm : float
        The centre [mm].
    on : array_like of bool, optional
        Which points count (default all).

    Returns
    -------
    float
        360 minus the longest circular run of empty bins [deg]; 0 for fewer than two
        points.
    """
    u = np.asarray(x_mm)
    v = np.asarray(y_mm)
    if on is None:
        on = np.ones(u.shape, dtype=bool)
    a = np.mod(np.degrees(np.arctan2(v[on] - center_y_mm, u[on] - center_x_mm)), 360.0)
    if a.size < 2:
        return 0.0
    occupied = np.bincount(np.minimum(a.astype(np.int64), 359), minlength=360) > 0
    if occupied.all():
        return 360.0
    # longest circular run of empty bins
    empty = np.concatenate([~occupied, ~occupied]).astype(np.int8)
    d = np.diff(np.concatenate([[0], empty, [0]]))
    starts, stops = np.nonzero(d == 1)[0], np.nonzero(d == -1)[0]
    gap = int(min(360, (stops - starts).max()))
    return float(360 - gap)


def plane_axes(log: ServoLog) -> tuple[str, ...]:
    """The axes of a log's commanded path: the metadata ``plane``, else x-y, else its axes.

    Parameters
    ----------
    log : ServoLog

    Returns
    -------
    tuple of str
        Two axis names (``('x', 'y')``, ``('z', 'x')`` for plane ``zx``...), or the one
        axis of a one-axis log.

    Raises
    ------
    AnalysisError
        The metadata plane names an axis the log has no command and feedback of.
    """
    if log.metadata.plane:
        a1, a2 = PLANE_AXES[log.metadata.plane]
        if a1 in log.axes and a2 in log.axes:
            return (a1, a2)
        raise AnalysisError(f"plane '{log.metadata.plane}' needs '{a1}' and '{a2}' command and "
                            f"feedback signals; the log has axes {', '.join(log.axes)}",
                            path=log.source_path, field="plane")
    if "x" in log.axes and "y" in log.axes:
        return ("x", "y")
    return tuple(log.axes[:2])


def requested_path_kind(test: str | None, path_kind: str | None = None) -> str | None:
    """The commanded-path model asked for: ``path_kind``, else the one the metadata names.

    Parameters
    ----------
    test : str or None
        The log's metadata ``test`` (``circle``, ``line``, ``path``, ...).
    path_kind : {'circle', 'line', 'polyline'}, optional
        The caller's choice, which wins.

    Returns
    -------
    str or None
        ``'circle'``, ``'line'``, ``'polyline'``, or None: detect it from the commands.
    """
    return path_kind or PATH_KINDS.get(test or "", None)


def nominal_circle(log: ServoLog, plane: tuple[str, ...], *, required: bool = False,
                   name: str | None = None) -> tuple[CirclePath | None, tuple[str, ...]]:
    """The commanded circle of a log, from its metadata or its commands.

    The metadata circle (``radius_mm``, ``center_x_mm``, ``center_y_mm``) when at least
    :data:`ON_CIRCLE_FRACTION` of the command samples lie on it
    (:func:`on_circle_tolerance_mm`) over at least :data:`MIN_CIRCLE_COVERAGE_DEG`;
    else the circle fitted to the commands (:func:`robust_circle_fit`) under the same
    conditions, with the programmed radius when the metadata's agrees within the
    tolerance (a note when the metadata circle contradicts the commands).

    Parameters
    ----------
    log : ServoLog
    plane : tuple of str
        The two axes of the circle (:func:`plane_axes`).
    required : bool
        Raise when the commands are not a circle (else return None).
    name : str, optional
        The log's name in notes (default its ``source_path``).

    Returns
    -------
    circle : CirclePath or None
        The nominal circle [mm]; None when the commands are not a circle.
    notes : tuple of str
        What was noticed (metadata circle not matching the commands).

    Raises
    ------
    AnalysisError
        ``required`` and the commands are not a circle.
    """
    circle, notes, _ = _nominal_circle(log, plane, required=required, name=name)
    return circle, notes


def _nominal_circle(log: ServoLog, plane: tuple[str, ...], *, required: bool = False,
                    name: str | None = None
                    ) -> tuple[CirclePath | None, tuple[str, ...], np.ndarray | None]:
    """:func:`nominal_circle`, and the commands' distances from the circle's centre
    (``hypot(u - cx, v - cy)`` [mm]) when it is the metadata circle (else None)."""
    name = name if name is not None else (log.source_path or "log 1")
    u = np.asarray(log[f"{plane[0]}_cmd"])
    v = np.asarray(log[f"{plane[1]}_cmd"])
    md = log.metadata
    if md.radius_mm is not None and md.center_x_mm is not None and md.center_y_mm is not None:
        cx, cy, r = md.center_x_mm, md.center_y_mm, md.radius_mm
        dist = np.hypot(u - cx, v - cy)
        on = np.abs(dist - r) <= on_circle_tolerance_mm(r)
        if on.mean() >= ON_CIRCLE_FRACTION and _covers(u, v, cx, cy, on):
            circle = CirclePath(float(cx), float(cy), float(r))
            # the same differences as u - circle.center_x_mm (an integer centre included)
            same = float(cx) == cx and float(cy) == cy
            return circle, (), dist if same else None
    try:
        fx, fy, fr, frac = robust_circle_fit(u, v)
    except AnalysisError:
        fx = fy = fr = float("nan")
        frac = 0.0
    if frac >= ON_CIRCLE_FRACTION and np.isfinite(fr):
        on = np.abs(np.hypot(u - fx, v - fy) - fr) <= on_circle_tolerance_mm(fr)
        if _covers(u, v, fx, fy, on):
            tol = on_circle_tolerance_mm(fr)
            mcx = md.center_x_mm if md.center_x_mm is not None else fx
            mcy = md.center_y_mm if md.center_y_mm is not None else fy
            notes: tuple[str, ...] = ()
            if md.radius_mm is not None and (abs(md.radius_mm - fr) > tol
                                             or math.hypot(mcx - fx, mcy - fy) > tol):
                notes = (f"{name}: metadata circle (R {md.radius_mm:g} mm, centre "
                         f"{mcx:g}, {mcy:g}) does not match the commands; the commanded "
                         f"circle R {fr:.6f} mm, centre {fx:.6f}, {fy:.6f} mm is used",)
            elif md.radius_mm is not None:  # consistent: the programmed radius is nominal
                fr = float(md.radius_mm)
            return CirclePath(fx, fy, fr), notes, None
    if required:
        raise AnalysisError(
            f"not a circle: only {100 * frac:.0f} % of the command samples lie within "
            f"{on_circle_tolerance_mm(fr if np.isfinite(fr) else 0) * 1e3:.1f} um of the "
            f"best-fit circle; circle metrics need a circular command path (for other paths "
            f"analyse without path_kind='circle' / set metadata test)", path=log.source_path)
    return None, (), None


def _covers(u: np.ndarray, v: np.ndarray, cx: float, cy: float, on: np.ndarray,
            stride: int = 16) -> bool:
    """``angular_coverage_deg(u, v, cx, cy, on) >= MIN_CIRCLE_COVERAGE_DEG``, first on
    every ``stride``-th point: a subset occupies no bin the whole set leaves empty, so
    its coverage is never larger, and when it suffices the whole set's does too."""
    if u.size > 8 * stride and angular_coverage_deg(
            u[::stride], v[::stride], cx, cy, on[::stride]) >= MIN_CIRCLE_COVERAGE_DEG:
        return True
    return angular_coverage_deg(u, v, cx, cy, on) >= MIN_CIRCLE_COVERAGE_DEG


def non_circle_path(log: ServoLog, plane: tuple[str, ...], path_kind: str | None = None
                    ) -> LinePath | PolylinePath:
    """The commanded path of a log that is not a circular test: a line or a polyline.

    A :class:`LinePath` between the extreme commands along the principal axis (in the
    order of travel) when ``path_kind`` is ``'line'``, or when it is None and every
    command lies within ``LINE_TOLERANCE_MM + LINE_TOLERANCE_REL * length`` of that
    axis; else the polyline of the commands (:func:`polyline_from_commands`).

    Parameters
    ----------
    log : ServoLog
    plane : tuple of str
        The two axes of the path (:func:`plane_axes`).
    path_kind : {'line', 'polyline'}, optional
        The model asked for; None detects a line.

    Returns
    -------
    LinePath or PolylinePath
        Coordinates in mm.

    Raises
    ------
    AnalysisError
        The commanded position never moves, or ``'line'`` is asked for and the commands
        are not straight.
    """
    u = np.asarray(log[f"{plane[0]}_cmd"])
    v = np.asarray(log[f"{plane[1]}_cmd"])
    pts = np.column_stack([u, v])
    mean = pts.mean(axis=0)
    _, s, vt = np.linalg.svd(pts - mean, full_matrices=False)
    direction = vt[0]
    along = (pts - mean) @ direction
    across = (pts - mean) @ vt[1]
    length = float(along.max() - along.min())
    if length == 0:
        raise AnalysisError("the commanded position never moves; no path to measure contour "
                            "error against", path=log.source_path)
    straight_mm = LINE_TOLERANCE_MM + LINE_TOLERANCE_REL * length
    if path_kind == "line" or (path_kind is None and float(np.abs(across).max()) <= straight_mm):
        i0, i1 = int(np.argmin(along)), int(np.argmax(along))
        if i0 > i1:  # travel direction: from the extreme reached first to the one reached last
            i0, i1 = i1, i0
        if float(np.abs(across).max()) > straight_mm and path_kind == "line":
            raise AnalysisError(f"not a line: commands deviate {np.abs(across).max() * 1e3:.1f} "
                                f"um from the best straight line", path=log.source_path)
        return LinePath(float(u[i0]), float(v[i0]), float(u[i1]), float(v[i1]))
    return polyline_from_commands(u, v)


def path_length_mm(x_mm, y_mm) -> np.ndarray:
    """Path length travelled since the first point, at every point.

    Parameters
    ----------
    x_mm, y_mm : array_like
        Coordinates [mm].

    Returns
    -------
    ndarray
        Cumulative length [mm], 0 at the first point.
    """
    u = np.asarray(x_mm)
    v = np.asarray(y_mm)
    s = np.zeros(u.size)
    s[1:] = np.cumsum(np.hypot(np.diff(u), np.diff(v)))
    return s
