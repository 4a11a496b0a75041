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
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dbbkit.errors import AnalysisError

__all__ = [
    "CirclePath", "LinePath", "PolylinePath", "CommandedPath", "fit_circle_lsq", "circle_from_points",
    "contour_error_mm", "radial_distance_mm", "polyline_from_commands",
]


# ---- path types --------------------------------------------------------------------------
@dataclass(frozen=True)
class CirclePath:
    """A commanded circle of radius ``radius_mm`` about (``center_x_mm``, ``center_y_mm``)."""

    center_x_mm: float
    center_y_mm: float
    radius_mm: float
    kind: str = field(default="circle", init=False)

    def contour_error_mm(self, x_mm: np.ndarray, y_mm: np.ndarray) -> np.ndarray:
        """Signed distance to the circle [mm], outward positive (exact)."""
        return radial_distance_mm(x_mm, y_mm, self.center_x_mm, self.center_y_mm) - self.radius_mm


@dataclass(frozen=True)
class LinePath:
    """A commanded straight segment from (x0, y0) to (x1, y1) [mm]."""

    x0_mm: float
    y0_mm: float
    x1_mm: float
    y1_mm: float
    kind: str = field(default="line", init=False)

    def contour_error_mm(self, x_mm: np.ndarray, y_mm: np.ndarray) -> np.ndarray:
        """Signed distance to the segment [mm], positive right of travel (exact)."""
        x = np.asarray(x_mm, dtype=float)
        y = np.asarray(y_mm, dtype=float)
        d, s, _ = _segment_distance(x, y, np.full(x.shape, self.x0_mm), np.full(x.shape, self.y0_mm),
                                    np.full(x.shape, self.x1_mm), np.full(x.shape, self.y1_mm))
        return d * s


@dataclass(frozen=True, eq=False)
class PolylinePath:
    """A commanded polyline through vertices ``(x_mm[i], y_mm[i])`` (consecutive duplicates removed)."""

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
        """Signed distance to the nearest segment [mm] (exact; see module docstring)."""
        d, s = _polyline_distance(np.asarray(x_mm, float), np.asarray(y_mm, float),
                                  self.x_mm, self.y_mm)
        if self.closed and self.signed_area_mm2 < 0:
            s = -s
        return d * s


CommandedPath = CirclePath | LinePath | PolylinePath


# ---- circles -----------------------------------------------------------------------------
def radial_distance_mm(x_mm, y_mm, center_x_mm: float, center_y_mm: float) -> np.ndarray:
    """Distance of each point from a centre [mm]."""
    return np.hypot(np.asarray(x_mm, float) - center_x_mm, np.asarray(y_mm, float) - center_y_mm)


def fit_circle_lsq(x_mm, y_mm, *, max_iter: int = 50, tol_mm: float = 1e-11
                   ) -> tuple[float, float, float]:
    """Least-squares circle: the centre and radius minimising sum (r_i - R)^2.

    This is the least-squares circle (LSC) of ISO 230-4 (the reference circle whose
    centre and radius minimise the sum of squared radial deviations). Start from the
    algebraic (Kasa) fit and iterate Gauss-Newton on the geometric residuals until
    the centre moves less than ``tol_mm``.

    Returns
    -------
    (center_x_mm, center_y_mm, radius_mm)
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
        gram = np.array([[float(ux @ ux), float(ux @ uy), sx],
                         [float(ux @ uy), float(uy @ uy), sy],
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
    """The least-squares circle through command points as a :class:`CirclePath`."""
    cx, cy, r = fit_circle_lsq(x_mm, y_mm)
    return CirclePath(cx, cy, r)


# ---- polylines ---------------------------------------------------------------------------
def polyline_from_commands(x_cmd_mm, y_cmd_mm, *, close_tol_mm: float = 1e-6) -> PolylinePath:
    """The commanded path of arbitrary shape, as the polyline of the command samples.

    ``closed`` is set when the last command point is within ``close_tol_mm`` of the first.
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
    h = float(np.median(seg_len)) if m else 0.0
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
    """Signed contour error [mm] of feedback points to ``path`` (see module sign conventions)."""
    return path.contour_error_mm(np.asarray(x_mm, float), np.asarray(y_mm, float))
