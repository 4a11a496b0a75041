"""ISO 230-4:2022 circular-test figures: G (LSC and minimum zone), F, G(b), H, D.

Terms (ISO 230-4:2022, clause 3, "Terms and definitions"; dbbkit's reading where the
standard leaves the computation open is stated):

* **radial deviation F**: deviation of the actual path from the nominal circle,
  measured from the **nominal centre** (positive outward); ``F_max``, ``F_min``.
* **circular deviation G**: minimum radial separation of two concentric circles
  enveloping the actual path of one direction. dbbkit reports it about the
  least-squares centre (``G_lsc``: max - min of the radial distances about the LSC
  centre) and about the minimum-zone centre (``G_mz``, the smallest such separation
  over all centres). ``G_mz <= G_lsc`` always (asserted).
* **bi-directional circular deviation G(b)**: the same over the paths of **both**
  directions together, about their common least-squares centre.
* **circular hysteresis H**: maximum radial difference between the clockwise and
  counter-clockwise paths at the same angle; dbbkit takes the radial distances of
  both paths about their common LSC centre, interpolated onto a common angle grid.
* **mean bi-directional radial deviation D**: radius of the least-squares circle
  of both paths together minus the nominal radius (positive = larger than nominal).

When the positions are the machine's own feedback signals (encoder or linear
scale) the test is the **feedback-signal circular test of ISO 230-4:2022 Annex E**:
the figures then describe the servo behaviour seen by the position measuring
system, not the geometry of the machine at the tool.

The minimum-zone centre is computed exactly (to a certified tolerance) as follows:
the radial distance ``r_i(c) = |p_i - c|`` is linearised about the current centre,
``r_i(c + d) ~ r_i - u_i . d`` (``u_i`` the unit radial vector; error
``<= |d|^2 / r_min``), and the linear minimax problem ``min b - a`` subject to
``a <= r_i - u_i . d <= b`` is solved as a linear programme (a 4-row revised simplex on
its dual, :func:`_zone_lp`, certified optimal by primal and dual feasibility; HiGHS via
:func:`scipy.optimize.linprog` as the fallback); the centre moves by ``d`` and the step is repeated
until ``|d| < 1e-9`` µm or the linearisation error of the step, ``|d|^2 / r_min``, is below
half of that (Newton-like convergence: the next step would be no larger; the zone found
then exceeds the minimum by at most 1e-9 µm, and one programme is saved). To keep the programme small it is solved on an active set
(exact, finitely convergent): it starts with the points of largest and smallest radius
about the starting centre and the extreme points of a few angular bins; after every
step the zone is checked against **every** point at the new centre and the worst
violators are added, until a step is below the tolerance with no violator left, so the
result is the minimum zone of the full data set (the zone of a subset is a lower
bound, and the found centre attains it).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dbbkit.dbb import _threads
from dbbkit.errors import AnalysisError
from dbbkit.geometry import fit_circle_lsq

EDITION = "ISO 230-4:2022"
MM_TO_UM = 1000.0


@dataclass(frozen=True)
class MinimumZone:
    """Minimum-zone circle pair of a point set (ISO 230-4:2022, clause 3, circular deviation).

    Attributes
    ----------
    center_x_mm, center_y_mm : float
        Centre of the two concentric circles [mm].
    r_inner_mm, r_outer_mm : float
        Radii of the inscribed and circumscribed circles about that centre [mm]; every
        point lies between them.
    iterations : int
        Linear programmes solved (one per centre step).
    linearisation_bound_um : float
        Linearisation error of the last step, ``|d|^2 / r_min`` [µm]: the zone found
        exceeds the true minimum by at most about twice this.
    """

    center_x_mm: float
    center_y_mm: float
    r_inner_mm: float
    r_outer_mm: float
    iterations: int
    linearisation_bound_um: float

    @property
    def zone_um(self) -> float:
        """Radial separation of the two circles, ``r_outer - r_inner`` [µm] (``G_mz``)."""
        return (self.r_outer_mm - self.r_inner_mm) * MM_TO_UM


@dataclass(frozen=True)
class DirectionFigures:
    """ISO 230-4:2022 figures of one direction (clause 3; µm unless the name says otherwise).

    Attributes
    ----------
    direction : str
        ``"ccw"`` or ``"cw"``.
    G_lsc_um : float
        Circular deviation G about the least-squares centre [µm].
    G_mz_um : float
        Circular deviation G about the minimum-zone centre [µm]; never above ``G_lsc_um``.
    F_max_um, F_min_um : float
        Largest and smallest radial deviation F from the nominal circle, measured from the
        nominal centre, positive outward [µm].
    lsc_center_mm : (float, float)
        Least-squares centre (x, y) [mm].
    lsc_radius_mm : float
        Least-squares radius [mm].
    mz_center_mm : (float, float)
        Minimum-zone centre (x, y) [mm].
    n_samples : int
        Samples in the evaluation arc.
    """

    direction: str
    G_lsc_um: float
    G_mz_um: float
    F_max_um: float
    F_min_um: float
    lsc_center_mm: tuple[float, float]
    lsc_radius_mm: float
    mz_center_mm: tuple[float, float]
    n_samples: int


def _candidates(x: np.ndarray, y: np.ndarray, cx: float, cy: float, r: np.ndarray,
                bins: int, extremes: int) -> np.ndarray:
    """Starting candidate set of :func:`minimum_zone`: the ``extremes`` points of largest
    and of smallest radius about ``(cx, cy)`` and the extreme points of ``bins`` angular
    bins (for spread around the arc). Any set is exact after the full check; a good one
    only saves re-solves."""
    n = x.size
    m = min(extremes, n)
    order_r = np.argpartition(r, (m - 1, n - m)) if n > 2 * m else np.arange(n)
    top = np.concatenate([order_r[:m], order_r[n - m:]])
    ang = np.arctan2(y - cy, x - cx)
    # bins are taken over runs of consecutive samples with the same bin index (the
    # samples of an arc are in angular order), which is O(n)
    nb = int(min(bins, max(4, n // 2)))
    b = np.clip(((ang + np.pi) / (2 * np.pi) * nb).astype(np.int64), 0, nb - 1)
    starts = np.concatenate([[0], np.flatnonzero(np.diff(b)) + 1])
    if starts.size <= 4 * nb:
        # the last sample of each run at its run's largest and at its smallest radius
        # (what the reductions below give): on a short arc by reductions over the runs,
        # else a run at a time (fewer passes over a long arc)
        ends = np.append(starts[1:], n)
        if n <= _SHORT_ARC:
            hi_v, lo_v, i_hi, i_lo = _last_extremes(r, starts, ends)
            if not (np.isnan(hi_v).any() or np.isnan(lo_v).any()):  # (argmax picks a NaN)
                return _unique(np.concatenate([top, i_hi, i_lo]))
        ext = []
        for a, e in zip(starts.tolist(), ends.tolist()):
            rev = r[a:e][::-1]
            ext.append(e - 1 - int(np.argmax(rev)))
            ext.append(e - 1 - int(np.argmin(rev)))
        return _unique(np.concatenate([top, np.asarray(ext, dtype=top.dtype)]))
    # unordered points: sorted by bin
    order = np.argsort(b, kind="stable")
    rr, bb = r[order], b[order]
    starts = np.concatenate([[0], np.flatnonzero(np.diff(bb)) + 1])
    _, _, i_hi, i_lo = _last_extremes(rr, starts, np.append(starts[1:], rr.size))
    return _unique(np.concatenate([top, order[np.concatenate([i_hi, i_lo])]]))


def _last_extremes(r: np.ndarray, starts: np.ndarray, ends: np.ndarray):
    """Per run ``r[starts[k]:ends[k]]`` (consecutive, non-empty, covering ``r``): its
    largest and smallest value and the index of the last sample at each, by reductions
    over the runs (no loop)."""
    hi_v = np.maximum.reduceat(r, starts)
    lo_v = np.minimum.reduceat(r, starts)
    seg = np.repeat(np.arange(starts.size), ends - starts)
    idx = np.arange(r.size)
    i_hi = np.maximum.reduceat(np.where(r == hi_v[seg], idx, -1), starts)
    i_lo = np.maximum.reduceat(np.where(r == lo_v[seg], idx, -1), starts)
    return hi_v, lo_v, i_hi, i_lo


#: arcs of at most this many points take :func:`_candidates`' bins by reductions
_SHORT_ARC = 50_000

try:  # the gufunc behind numpy.linalg.solve for one right-hand side
    from numpy.linalg import _umath_linalg
    _SOLVE1 = _umath_linalg.solve1
except (ImportError, AttributeError):  # pragma: no cover - another numpy layout
    _SOLVE1 = None


def _solve(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``numpy.linalg.solve(m, v)`` of a float64 square matrix and vector: the same LAPACK
    call (``gesv``, numpy's own gufunc) without the wrapper's type checks, which cost more
    than a 4 x 4 solve (the simplex of :func:`_zone_lp` solves two per pivot). Raises
    :class:`numpy.linalg.LinAlgError` for a singular matrix, as numpy does."""
    if _SOLVE1 is None:  # pragma: no cover
        return np.linalg.solve(m, v)
    with np.errstate(invalid="raise", over="ignore", divide="ignore", under="ignore"):
        try:
            return _SOLVE1(m, v, signature="dd->d")
        except FloatingPointError:
            raise np.linalg.LinAlgError("Singular matrix") from None


def _unique(idx: np.ndarray) -> np.ndarray:
    """``numpy.unique`` of an integer array (its sorted distinct values), without the
    import of :mod:`numpy.ma` that ``numpy.unique`` makes on first use."""
    s = np.sort(idx)
    keep = np.empty(s.size, bool)
    keep[:1] = True
    np.not_equal(s[1:], s[:-1], out=keep[1:])
    return s[keep]


def _zone_lp(ux: np.ndarray, uy: np.ndarray, dev_um: np.ndarray, *, max_pivots: int = 500,
             tol: float = 1e-9) -> tuple[float, float] | None:
    """The step ``d`` [µm] minimising ``max(dev - u.d) - min(dev - u.d)``, or None.

    The linearised minimum-zone programme of :func:`minimum_zone` (variables ``d``, the
    zone's mid level ``c`` and half width ``w``; two constraints per point) solved through
    its dual in standard form, ``min cost.z`` subject to ``A z = (0, 0, 0, 1)``, ``z >= 0``
    (four rows, one column per primal constraint), by a revised simplex with a 4 x 4
    basis: phase 1 from artificial variables, then phase 2; Dantzig's rule, and Bland's
    rule (no cycling) after 100 pivots. At the end the basis is primal and dual feasible
    (every reduced cost >= 0, every basic value >= 0), which certifies the optimum; the
    step is read from the basis' simplex multipliers. Returns None (the caller then uses
    HiGHS) on a singular basis or when the pivot budget is exhausted.
    """
    k = dev_um.size
    n = 2 * k
    a = np.empty((4, n + 4))
    a[0, :k], a[1, :k], a[2, :k], a[3, :k] = -ux, -uy, -1.0, 1.0   # outer: dev - u.d - c <= w
    a[0, k:n], a[1, k:n], a[2, k:n], a[3, k:n] = ux, uy, 1.0, 1.0  # inner: c - (dev - u.d) <= w
    a[:, n:] = np.eye(4)                                           # artificials
    cost = np.concatenate([-dev_um, dev_um, np.zeros(4)])
    basis = np.arange(n, n + 4)
    # the basis and the basic values also as Python lists: the ratio test and the update
    # below work on four numbers each, where numpy's per-call cost dominates (the same
    # float operations, one at a time)
    basis_l = basis.tolist()
    x_b = [0.0, 0.0, 0.0, 1.0]
    scale = max(1.0, float(np.abs(dev_um).max()))
    y = np.zeros(4)
    inf = math.inf
    for phase in (1, 2):
        c_all = np.concatenate([np.zeros(n), np.ones(4)]) if phase == 1 else cost
        ncols = n + 4 if phase == 1 else n  # artificials never re-enter in phase 2
        for it in range(max_pivots):
            bmat = a[:, basis]
            try:
                y = _solve(bmat.T, c_all[basis])
                red = c_all[:ncols] - y @ a[:, :ncols]
            except np.linalg.LinAlgError:
                return None
            for j in basis_l:
                if j < ncols:
                    red[j] = 0.0
            if it < 100:
                e = int(np.argmin(red))
                if red[e] >= -tol * scale:
                    break
            else:
                neg = np.flatnonzero(red < -tol * scale)
                if neg.size == 0:
                    break
                e = int(neg[0])
            try:
                dirn = _solve(bmat, a[:, e]).tolist()
            except np.linalg.LinAlgError:
                return None
            ratios = [x_b[i] / dirn[i] if dirn[i] > 1e-12 else inf for i in range(4)]
            if phase == 2:  # an artificial left in the basis at zero must stay at zero
                for i in range(4):
                    if basis_l[i] >= n and abs(dirn[i]) > 1e-12:
                        ratios[i] = 0.0
            if not any(map(math.isfinite, ratios)):
                return None  # unbounded: impossible for a zone (>= 0); numerical trouble
            step = min(ratios)
            # the tie of the smallest variable index leaves (Bland)
            leave = min((i for i in range(4) if ratios[i] <= step + 1e-15),
                        key=basis_l.__getitem__)
            x_b = [x_b[i] - step * dirn[i] for i in range(4)]
            x_b[leave] = step
            basis[leave] = basis_l[leave] = e
        else:
            return None
        if phase == 1 and sum(x_b[i] for i in range(4) if basis_l[i] >= n) > 1e-9:
            return None
    if min(x_b) < -1e-9:
        return None
    # the multipliers are the primal solution (dx, dy, c, -w)
    return float(y[0]), float(y[1])


def _zone_highs(ux: np.ndarray, uy: np.ndarray, dev_um: np.ndarray, span: float
                ) -> tuple[float, float]:
    """:func:`_zone_lp` by HiGHS (:func:`scipy.optimize.linprog`), the step bounded to
    ``+-span`` µm per axis (a trust region); the fallback of the simplex above."""
    from scipy.optimize import linprog
    k = dev_um.size
    # variables: dx_um, dy_um, a_um, b_um; minimise b - a
    a_ub = np.zeros((2 * k, 4))
    a_ub[:k, 0], a_ub[:k, 1], a_ub[:k, 3] = -ux, -uy, -1.0   # dev - u.d <= b
    a_ub[k:, 0], a_ub[k:, 1], a_ub[k:, 2] = ux, uy, 1.0      # dev - u.d >= a
    b_ub = np.concatenate([-dev_um, dev_um])
    res = linprog([0.0, 0.0, -1.0, 1.0], A_ub=a_ub, b_ub=b_ub,
                  bounds=[(-span, span), (-span, span), (None, None), (None, None)],
                  method="highs")
    if res.status != 0:
        raise AnalysisError(f"minimum-zone linear programme failed: {res.message}")
    return float(res.x[0]), float(res.x[1])


def minimum_zone(x_mm: np.ndarray, y_mm: np.ndarray, start_center_mm: tuple[float, float],
                 *, bins: int = 36, extremes: int = 24, add: int = 64, tol_um: float = 1e-9,
                 max_iter: int = 60, start_radii_mm: np.ndarray | None = None) -> MinimumZone:
    """Minimum-zone (minimax) centre of points on an arc (method in the module docstring).

    Parameters
    ----------
    x_mm, y_mm : array_like
        Points [mm] (e.g. the feedback of one evaluation arc), of equal length.
    start_center_mm : (float, float)
        Starting centre [mm], e.g. the least-squares centre.
    bins : int
        Angular bins whose extreme points seed the active set.
    extremes : int
        Points of largest and of smallest radius about the start that seed the active set.
    add : int
        Most violating points added to the active set after each step.
    tol_um : float
        Convergence tolerance on the centre step and on its linearisation error [µm].
    max_iter : int
        Iteration budget (the loop allows ``50 * max_iter`` steps in all).
    start_radii_mm : array_like, optional
        ``hypot(x - cx, y - cy)`` about the starting centre [mm] when the caller has it.

    Returns
    -------
    MinimumZone
        The centre, the two radii and the convergence record.

    Raises
    ------
    AnalysisError
        If the linear programme fails or the centre does not converge.
    """
    x = np.asarray(x_mm, float)
    y = np.asarray(y_mm, float)
    cx, cy = map(float, start_center_mm)
    r = np.hypot(x - cx, y - cy) if start_radii_mm is None else np.asarray(start_radii_mm)
    r0 = float(r.mean())
    cand = _candidates(x, y, cx, cy, r, bins, extremes)
    total_iter = 0
    bound = 0.0
    step_um = np.inf
    # the radii at the last centre where every point was evaluated (rb about (bx, by)):
    # a point moves by at most the centre's displacement since, so only the points within
    # that of the zone's edges are evaluated again at a new centre (the others can be
    # neither violators nor extremes there)
    bx, by, rb = cx, cy, r
    for _ in range(50 * max_iter):
        px, py = x[cand] - cx, y[cand] - cy
        ri = np.hypot(px, py)
        ux, uy = px / ri, py / ri
        dev_um = (ri - r0) * MM_TO_UM
        span = max(float(dev_um.max() - dev_um.min()), 1e-6)
        step = _zone_lp(ux, uy, dev_um)
        if step is None or max(abs(step[0]), abs(step[1])) > span:
            step = _zone_highs(ux, uy, dev_um, span)
        dx_um, dy_um = step
        cx, cy = cx + dx_um / MM_TO_UM, cy + dy_um / MM_TO_UM
        step_um = float(np.hypot(dx_um, dy_um))
        bound = step_um ** 2 / (float(ri.min()) * MM_TO_UM)
        total_iter += 1
        # check every point against the zone of the candidates at the new centre
        r_c = np.hypot(x[cand] - cx, y[cand] - cy)
        lo, hi = float(r_c.min()), float(r_c.max())
        moved = float(np.hypot(cx - bx, cy - by)) * (1 + 1e-12) + 1e-12
        near = np.flatnonzero((rb > hi - 2 * moved - 1e-12) | (rb < lo + 2 * moved + 1e-12))
        if near.size > x.size // 4:  # evaluate them all (and start again from here)
            bx, by = cx, cy
            rb = np.hypot(x - cx, y - cy)
            near = np.arange(x.size)
            r_near = rb
        else:
            r_near = np.hypot(x[near] - cx, y[near] - cy)
        bad = (r_near - hi > 1e-12) | (lo - r_near > 1e-12)
        viol = near[bad]
        if viol.size == 0:
            # converged when the step is below the tolerance, or when its linearisation
            # error is: the zone found then exceeds the minimum by at most about twice
            # that bound (the next step would be of its size: quadratic convergence)
            if step_um <= tol_um or 2.0 * bound <= tol_um:
                return MinimumZone(cx, cy, min(lo, float(r_near.min())),
                                   max(hi, float(r_near.max())), total_iter, bound)
            continue
        r_v = r_near[bad]
        excess = np.maximum(r_v - hi, lo - r_v)
        worst = viol[np.argsort(-excess)[:add]]
        cand = _unique(np.concatenate([cand, worst]))
    raise AnalysisError("minimum-zone centre did not converge")  # pragma: no cover


def direction_figures(direction: str, x_fb_mm: np.ndarray, y_fb_mm: np.ndarray,
                      nominal_center_mm: tuple[float, float], nominal_radius_mm: float,
                      *, radial_deviation_um: np.ndarray | None = None) -> DirectionFigures:
    """G (least-squares and minimum-zone centre) and F of one direction's evaluation arc.

    ISO 230-4:2022, clause 3: the circular deviation G is the zone of the radial distances
    about a centre, the radial deviation F is measured from the nominal centre. The points
    are the feedback positions inside the evaluation window.

    Parameters
    ----------
    direction : str
        ``"ccw"`` or ``"cw"``, stored in the result.
    x_fb_mm, y_fb_mm : numpy.ndarray
        Feedback positions of the evaluation arc [mm].
    nominal_center_mm : (float, float)
        Programmed circle centre [mm].
    nominal_radius_mm : float
        Programmed circle radius [mm].
    radial_deviation_um : numpy.ndarray, optional
        ``(hypot(x - x0, y - y0) - R) * 1000`` about the nominal circle [µm] (F) when the
        caller has it (the contour error of a circle); computed otherwise.

    Returns
    -------
    DirectionFigures
        G_lsc, G_mz, F_max, F_min [µm] with the centres used.

    Raises
    ------
    AnalysisError
        If the minimum-zone programme fails, or (an internal inconsistency) its zone exceeds
        the least-squares one by more than 1e-6 µm.
    """
    cx, cy, rl = fit_circle_lsq(x_fb_mm, y_fb_mm)
    r_lsc = np.hypot(x_fb_mm - cx, y_fb_mm - cy)
    g_lsc = float(r_lsc.max() - r_lsc.min()) * MM_TO_UM
    mz = minimum_zone(x_fb_mm, y_fb_mm, (cx, cy), start_radii_mm=r_lsc)
    g_mz = mz.zone_um
    if g_mz > g_lsc:  # the LSC centre is a feasible zone centre: the minimum is never larger
        if g_mz - g_lsc > 1e-6:
            raise AnalysisError(f"internal: minimum zone {g_mz} um exceeds LSC zone {g_lsc} um")
        g_mz = g_lsc
    assert g_mz <= g_lsc
    if radial_deviation_um is None:
        f = (np.hypot(x_fb_mm - nominal_center_mm[0], y_fb_mm - nominal_center_mm[1])
             - nominal_radius_mm) * MM_TO_UM
    else:
        f = np.asarray(radial_deviation_um)
    return DirectionFigures(direction=direction, G_lsc_um=g_lsc, G_mz_um=g_mz,
                            F_max_um=float(f.max()), F_min_um=float(f.min()),
                            lsc_center_mm=(cx, cy), lsc_radius_mm=rl,
                            mz_center_mm=(mz.center_x_mm, mz.center_y_mm),
                            n_samples=int(x_fb_mm.size))


@dataclass(frozen=True)
class BidirectionalFigures:
    """G(b), H and D of ISO 230-4:2022 (clause 3) from both directions together.

    Attributes
    ----------
    G_b_um : float
        Bi-directional circular deviation G(b): the zone of both paths about their common
        least-squares centre [µm].
    H_um : float
        Circular hysteresis H: largest radial difference of the two paths at the same angle
        [µm].
    D_um : float
        Mean bi-directional radial deviation D: common least-squares radius minus the
        nominal radius [µm].
    lsc_center_mm : (float, float)
        Common least-squares centre [mm].
    lsc_radius_mm : float
        Common least-squares radius [mm].
    overlap_deg : float
        Angle over which both paths exist and H is evaluated [deg] (360 for full circles).
    """

    G_b_um: float
    H_um: float
    D_um: float
    lsc_center_mm: tuple[float, float]
    lsc_radius_mm: float
    overlap_deg: float


def bidirectional_figures(ccw_xy: tuple[np.ndarray, np.ndarray],
                          cw_xy: tuple[np.ndarray, np.ndarray],
                          nominal_radius_mm: float, *, grid_points: int = 3600
                          ) -> BidirectionalFigures:
    """G(b), H and D of the two directions' evaluation arcs (terms in the module docstring).

    Both paths are taken about their common least-squares centre; H compares their radial
    distances interpolated onto a common angle grid, restricted to the angles both arcs
    cover (a gap above 5 degrees marks a partial arc).

    Parameters
    ----------
    ccw_xy, cw_xy : (numpy.ndarray, numpy.ndarray)
        Feedback positions (x, y) [mm] of the counter-clockwise and clockwise evaluation arcs.
    nominal_radius_mm : float
        Programmed circle radius [mm].
    grid_points : int
        Points of the common angle grid on which H is evaluated.

    Returns
    -------
    BidirectionalFigures
        G(b), H, D [µm] with the common centre and the angle overlap.

    Raises
    ------
    AnalysisError
        If the two arcs do not overlap in angle.
    """
    x = np.concatenate([ccw_xy[0], cw_xy[0]])
    y = np.concatenate([ccw_xy[1], cw_xy[1]])
    cx, cy, rb = fit_circle_lsq(x, y)
    r = np.hypot(x - cx, y - cy)
    g_b = float(r.max() - r.min()) * MM_TO_UM
    traces = []
    for px, py in (ccw_xy, cw_xy):
        a = np.mod(np.arctan2(py - cy, px - cx), 2 * np.pi)
        rr = np.hypot(px - cx, py - cy)
        o = np.argsort(a)
        traces.append((a[o], rr[o]))
    # common angle range (full circle unless a partial arc)
    grid = (np.arange(grid_points) + 0.5) * (2 * np.pi / grid_points)
    cover = np.ones(grid_points, dtype=bool)
    vals = []
    for a, rr in traces:
        gaps = np.diff(np.concatenate([a, [a[0] + 2 * np.pi]]))
        big = np.max(gaps)
        if big > np.radians(5.0):  # partial arc: restrict to the covered angles
            j = int(np.argmax(gaps))
            start, stop = a[(j + 1) % a.size], a[j]
            inside = ((grid - start) % (2 * np.pi)) <= ((stop - start) % (2 * np.pi))
            cover &= inside
        vals.append(np.interp(grid, a, rr, period=2 * np.pi))
    if not cover.any():
        raise AnalysisError("the two directions' evaluation arcs do not overlap in angle")
    h = float(np.max(np.abs(vals[0][cover] - vals[1][cover]))) * MM_TO_UM
    return BidirectionalFigures(G_b_um=g_b, H_um=h, D_um=(rb - nominal_radius_mm) * MM_TO_UM,
                                lsc_center_mm=(cx, cy), lsc_radius_mm=rb,
                                overlap_deg=float(cover.mean() * 360.0))


# ---- intervals ------------------------------------------------------------------------
#: bootstrap replicates: at most this many, and at most ``BOOT_BUDGET`` samples in all
BOOT_REPLICATES = 32
BOOT_BUDGET = 2_000_000


@dataclass(frozen=True, eq=False)
class IntervalGeometry:
    """What :func:`figure_intervals` needs of the observed data alone (not of the noise).

    Attributes
    ----------
    observed_um : dict of str to numpy.ndarray
        Direction -> the radial deviation [µm] (float).
    design : dict of str to numpy.ndarray
        Direction -> the rows ``[1, cos t, sin t]`` (3 x n) of the linearised LSC.
    gram : dict of str to numpy.ndarray
        Direction -> ``design @ design.T`` (3 x 3).
    g_obs_um : dict of str to float
        Direction -> the zone of the observed deviation about its linearised LSC [µm].
    coef_obs : numpy.ndarray or None
        Both directions: the joint linearised LSC coefficients of the observed data [µm];
        else None.
    gb_obs_um : float or None
        Both directions: the zone about the joint fit [µm].
    h_grid : dict of str to tuple
        Both directions: direction -> ``(at0, at1, weight)``, the samples a 0.5 deg angle
        grid interpolates between and the weight of the second one.
    h_obs_um : float or None
        Both directions: H of the observed traces about the joint fit on that grid [µm].
    """

    observed_um: dict[str, np.ndarray]
    design: dict[str, np.ndarray]
    gram: dict[str, np.ndarray]
    g_obs_um: dict[str, float]
    coef_obs: np.ndarray | None = None
    gb_obs_um: float | None = None
    h_grid: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=dict)
    h_obs_um: float | None = None


def interval_geometry(angle_rad: dict[str, np.ndarray], radial_um: dict[str, np.ndarray],
                      figures: dict[str, DirectionFigures],
                      bidirectional: BidirectionalFigures | None) -> IntervalGeometry:
    """The part of :func:`figure_intervals` that depends on the observed data only (the
    designs of the linearised LSC, the observed zones and H's angle grid), which a caller
    may take before the noise model is known.

    Parameters
    ----------
    angle_rad, radial_um, figures, bidirectional
        As :func:`figure_intervals`.

    Returns
    -------
    IntervalGeometry
        Designs, Gram matrices and the observed figures' linearised counterparts.
    """
    dirs = list(figures)
    obs: dict[str, np.ndarray] = {}
    xs: dict[str, np.ndarray] = {}
    grams: dict[str, np.ndarray] = {}
    g_obs: dict[str, float] = {}
    for d in dirs:
        obs[d] = np.asarray(radial_um[d], float)
        x = _design(angle_rad[d])
        xs[d], grams[d] = x, x @ x.T
        res_obs = obs[d] - np.linalg.solve(grams[d], x @ obs[d]) @ x
        g_obs[d] = float(res_obs.max() - res_obs.min())
    if bidirectional is None or len(dirs) != 2:
        return IntervalGeometry(obs, xs, grams, g_obs)
    gram_j = grams[dirs[0]] + grams[dirs[1]]
    coef_obs = np.linalg.solve(gram_j, sum(xs[d] @ obs[d] for d in dirs))
    res_obs_j = [obs[d] - coef_obs @ xs[d] for d in dirs]
    gb_obs = float(max(v.max() for v in res_obs_j) - min(v.min() for v in res_obs_j))
    grid = (np.arange(720) + 0.5) * (2 * np.pi / 720)
    h_grid = {}
    centred_obs = []
    for d, c_obs in zip(dirs, res_obs_j):
        a = np.mod(angle_rad[d], 2 * np.pi)
        order = np.argsort(a)
        a_s = a[order]
        ext = np.concatenate([a_s[-1:] - 2 * np.pi, a_s, a_s[:1] + 2 * np.pi])
        j = np.clip(np.searchsorted(ext, grid) - 1, 0, ext.size - 2)
        w = (grid - ext[j]) / np.maximum(ext[j + 1] - ext[j], 1e-12)
        idx = np.concatenate([order[-1:], order, order[:1]])
        at0, at1 = idx[j], idx[j + 1]
        h_grid[d] = (at0, at1, w)
        centred_obs.append(c_obs[at0] * (1 - w) + c_obs[at1] * w)
    h_obs = float(np.abs(centred_obs[0] - centred_obs[1]).max())
    return IntervalGeometry(obs, xs, grams, g_obs, coef_obs, gb_obs, h_grid, h_obs)


def figure_intervals(angle_rad: dict[str, np.ndarray], radial_um: dict[str, np.ndarray],
                     noise_um: dict[str, np.ndarray], noise_model, figures:
                     dict[str, DirectionFigures], bidirectional: BidirectionalFigures | None,
                     *, seed: int = 0, replicates: int | None = None,
                     geometry: IntervalGeometry | None = None) -> dict:
    """95 % intervals of the ISO 230-4 figures by an AR-sieve residual bootstrap.

    The radial deviation of each direction is split into signal ``s = r - e`` and noise
    ``e`` (the diagnosis residual, reversal spikes kept in the signal); replicates
    ``r* = s + e*`` draw ``e*`` from the fitted AR model with resampled innovations
    (:meth:`dbbkit.dbb.noise.NoiseModel.simulate`; Buehlmann 1997, the sieve form of the
    block bootstrap of Kuensch 1989), independently per direction. Each figure is
    recomputed on every replicate (two passes over blocks of samples of all replicates:
    the extremes and the least-squares products, then the zones, exactly, on the blocks
    that can hold an extreme: :func:`_residual_extremes`) (``F``: extremes about the
    nominal centre; ``G``: the zone after removing the least-squares ``[1, cos, sin]``
    part, i.e. the linearised LSC; ``G(b)``, ``D``: the same over both directions; ``H``:
    the largest difference of the two centred traces on a common angle grid); the
    interval is the 2.5-97.5 % range of ``figure + (replicate - linearised observed)``.
    It is the range of the values a repeat of the test would give under the same noise
    (a Type A evaluation, GUM 4.2). ``G_mz`` takes the replicate spread of ``G_lsc``
    (the minimum-zone centre moves little; an LP per replicate is not worth its cost).

    Parameters
    ----------
    angle_rad : dict of str to numpy.ndarray
        Direction -> angle of each evaluation sample about the centre [rad].
    radial_um : dict of str to numpy.ndarray
        Direction -> radial deviation from the nominal circle [µm].
    noise_um : dict of str to numpy.ndarray
        Direction -> the noise part of ``radial_um`` (the diagnosis residual) [µm].
    noise_model : dbbkit.dbb.noise.NoiseModel
        Fitted AR noise model whose ``simulate`` draws the replicate noise.
    figures : dict of str to DirectionFigures
        The observed figures per direction.
    bidirectional : BidirectionalFigures or None
        The observed bi-directional figures; None (or one direction) skips G(b), H and D.
    seed : int
        Seed of the random generator (the intervals are reproducible).
    replicates : int, optional
        Bootstrap replicates; by default at most ``BOOT_REPLICATES`` (at least 16) within
        ``BOOT_BUDGET`` samples in all.
    geometry : IntervalGeometry, optional
        :func:`interval_geometry` of the same angles, deviations and figures, when the
        caller took it already (it does not depend on the noise); computed otherwise.

    Returns
    -------
    dict
        ``{"G_lsc_um": {dir: {"ci95": [lo, hi]}}, "G_mz_um": ..., "F_max_um": ...,
        "F_min_um": ..., "G_b_um": {"ci95": ...} or None, "H_um": ..., "D_um": ...,
        "method": str}``, bounds in µm.
    """
    dirs = list(figures)
    n_tot = sum(radial_um[d].size for d in dirs)
    b = replicates or int(max(16, min(BOOT_REPLICATES, BOOT_BUDGET // max(n_tot, 1))))
    rng = np.random.default_rng(seed)
    out: dict = {k: {} for k in ("G_lsc_um", "G_mz_um", "F_max_um", "F_min_um")}
    sig: dict[str, np.ndarray] = {}
    projs: dict[str, np.ndarray] = {}
    blk_ext: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    kept: dict[str, list[np.ndarray] | None] = {}
    # the resampling draws (one generator, in the directions' order) in a thread of its
    # own while this one takes the observed geometry, when a core is idle (dbb._threads)
    parallel = _threads.spare_core(n_tot)
    draws = _threads.Job(lambda: [noise_model.replicate_noise(rng, radial_um[d].size, b)
                                  for d in dirs], parallel=parallel)
    try:
        if geometry is None:
            geometry = interval_geometry(angle_rad, radial_um, figures, bidirectional)
        geo = geometry
        for d in dirs:
            sig[d] = geo.observed_um[d] - np.asarray(noise_um[d], float)
    except BaseException:
        draws.wait()
        raise
    noise = dict(zip(dirs, draws.result()))
    obs, xs, grams = geo.observed_um, geo.design, geo.gram
    # pass 1 per direction, a block of samples of every replicate at a time: each
    # block's extremes (F, and the bounds that spare pass 2 most blocks) and the
    # replicate's products with the design (the LSC coefficients); a long arc in two
    # halves of blocks (their products summed at the end), which two threads take
    # when a core is idle: the same values either way
    # (a short arc keeps its blocks for pass 2: no second gather; by the size alone)
    keep = {d: noise[d].shape[0] * noise[d].shape[1] <= KEEP_ELEMENTS for d in dirs}
    parts = [(d, j0, j1) for d in dirs for j0, j1 in _pass1_spans(noise[d].shape)]
    other = _threads.Job(lambda: [_pass1(noise[d], sig[d], xs[d], j0, j1, keep[d])
                                  for d, j0, j1 in parts[1::2]], parallel=parallel)
    try:
        mine = [_pass1(noise[d], sig[d], xs[d], j0, j1, keep[d])
                for d, j0, j1 in parts[0::2]]
    except BaseException:
        other.wait()
        raise
    done = other.result()
    results = [mine[k // 2] if k % 2 == 0 else done[k // 2] for k in range(len(parts))]
    for d in dirs:
        mine_d = [res for (dd, _, _), res in zip(parts, results) if dd == d]
        proj = mine_d[0][0]
        for res in mine_d[1:]:
            proj = proj + res[0]
        projs[d] = proj
        blk_ext[d] = (np.column_stack([lo for res in mine_d for lo in res[2]]),
                      np.column_stack([hi for res in mine_d for hi in res[1]]))
        kept[d] = [blk for res in mine_d for blk in res[3]] if keep[d] else None
    joint = geo.coef_obs is not None
    if joint:
        gram_j = grams[dirs[0]] + grams[dirs[1]]
        coef_rep = np.linalg.solve(gram_j, (projs[dirs[0]] + projs[dirs[1]]).T)  # (3, b)
        coef_obs = geo.coef_obs
    # pass 2: the zones after removing the fitted [1, cos, sin] part (own, and joint),
    # exactly, over the blocks that can hold an extreme
    jlo = np.full(b, np.inf)
    jhi = np.full(b, -np.inf)
    for d in dirs:
        x = xs[d]
        coef = np.linalg.solve(grams[d], projs[d].T).T  # (b, 3)
        coefs = [coef, coef_rep.T] if joint else [coef]
        zones = _residual_extremes(noise[d], sig[d], x, *blk_ext[d], coefs, kept=kept[d])
        (zlo, zhi) = zones[0]
        if joint:
            np.minimum(jlo, zones[1][0], out=jlo)
            np.maximum(jhi, zones[1][1], out=jhi)
        fig = figures[d]
        shift = (zhi - zlo) - geo.g_obs_um[d]
        out["G_lsc_um"][d] = _pct(fig.G_lsc_um + shift)
        out["G_mz_um"][d] = _pct(fig.G_mz_um + shift)
        out["F_max_um"][d] = _pct(blk_ext[d][1].max(axis=1))
        out["F_min_um"][d] = _pct(blk_ext[d][0].min(axis=1))
    out["G_b_um"] = out["H_um"] = out["D_um"] = None
    if joint:
        # the joint fit over both arcs without joining the replicates: its products are
        # the sum of the arcs', the zone the extremes over both
        out["G_b_um"] = _pct(bidirectional.G_b_um + (jhi - jlo) - geo.gb_obs_um)
        # D: the constant of the joint [1, cos, sin] fit (the LSC radius, linearised)
        out["D_um"] = _pct(bidirectional.D_um + coef_rep[0] - coef_obs[0])
        # H: both traces about the joint centre on a common grid (linear interpolation),
        # the centred replicates at the samples the grid interpolates between only
        centred_rep = []
        for d in dirs:
            at0, at1, w = geo.h_grid[d]
            c0 = noise[d].columns(at0) + sig[d][at0] - coef_rep.T @ xs[d][:, at0]
            c1 = noise[d].columns(at1) + sig[d][at1] - coef_rep.T @ xs[d][:, at1]
            centred_rep.append(c0 * (1 - w) + c1 * w)
        h_rep = np.abs(centred_rep[0] - centred_rep[1]).max(axis=1)
        out["H_um"] = _pct(bidirectional.H_um + h_rep - geo.h_obs_um)
    out["method"] = (f"AR-sieve residual bootstrap, {b} replicates, 2.5-97.5 % range of "
                     f"repeated tests under the fitted noise")
    return out


#: samples of all replicates together in one block of :func:`_replicate_blocks`
BLOCK_ELEMENTS = 1 << 16


def _design(angle_rad: np.ndarray) -> np.ndarray:
    """The rows ``[1, cos t, sin t]`` (3 x n) of the linearised least-squares circle."""
    th = np.asarray(angle_rad, float)
    x = np.empty((3, th.size))
    x[0] = 1.0
    np.cos(th, out=x[1])
    np.sin(th, out=x[2])
    return x


def _block_width(replicates: int) -> int:
    return max(1, BLOCK_ELEMENTS // replicates)


#: a replicate set of at least this many blocks is passed in two halves (:func:`_pass1_spans`)
SPLIT_BLOCKS = 16


def _pass1_spans(shape: tuple[int, int]) -> list[tuple[int, int]]:
    """The sample ranges pass 1 of :func:`figure_intervals` takes one by one: all samples,
    or two halves of whole blocks when there are :data:`SPLIT_BLOCKS` blocks or more
    (decided by the size alone, never by the machine: the same sums on every run)."""
    b, n = shape
    width = _block_width(b)
    blocks = -(-n // width)
    if blocks < SPLIT_BLOCKS:
        return [(0, n)]
    mid = (blocks // 2) * width
    return [(0, mid), (mid, n)]


#: a replicate set of at most this many samples in all keeps its blocks from pass 1 to
#: pass 2 of :func:`figure_intervals` (8 bytes each)
KEEP_ELEMENTS = 1 << 19


def _pass1(noise, signal: np.ndarray, x: np.ndarray, start: int, stop: int,
           keep: bool = False
           ) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """Pass 1 of :func:`figure_intervals` over samples ``start:stop``: the replicates'
    products with the design ``(b, 3)``, each block's maxima and minima, and with
    ``keep`` the blocks themselves (signal + noise)."""
    b = noise.shape[0]
    proj = np.zeros((b, 3))
    hi, lo, blocks = [], [], []
    for j0, j1, blk in _replicate_blocks(noise, signal, start, stop, fresh=keep):
        proj += blk @ x[:, j0:j1].T
        hi.append(blk.max(axis=1))
        lo.append(blk.min(axis=1))
        if keep:
            blocks.append(blk)
    return proj, hi, lo, blocks


def _replicate_blocks(noise, signal: np.ndarray, start: int = 0, stop: int | None = None,
                      *, fresh: bool = False):
    """``(start, stop, signal + noise)`` of every replicate over consecutive sample blocks
    of :func:`_block_width` from ``start`` to ``stop`` (one buffer, reused: it stays in
    the processor's cache; a new array per block with ``fresh``)."""
    b, n = noise.shape
    n = n if stop is None else stop
    width = _block_width(b)
    buf = None if fresh else np.empty((b, max(0, min(width, n - start))))
    for j0 in range(start, n, width):
        j1 = min(n, j0 + width)
        blk = noise.block(j0, j1, out=buf if buf is not None and j1 - j0 == buf.shape[1]
                          else None)
        blk += signal[j0:j1]
        yield j0, j1, blk


def _residual_extremes(noise, signal: np.ndarray, x: np.ndarray, blk_min: np.ndarray,
                       blk_max: np.ndarray, coefs: list[np.ndarray], *,
                       kept: list[np.ndarray] | None = None
                       ) -> list[tuple[np.ndarray, np.ndarray]]:
    """(min, max) per replicate of ``signal + noise - coef @ x`` for each ``coef`` (b x 3).

    Exact, but computed only on the blocks of :func:`_replicate_blocks` that can hold an
    extreme: on a block the fitted part ``coef @ x`` lies in an interval (interval
    arithmetic on the block's ranges of ``cos`` and ``sin``), so the residual's maximum
    there lies between ``blk_max - fit_hi`` and ``blk_max - fit_lo``; a block whose upper
    bound is below the largest lower bound of the replicate (less a rounding margin)
    cannot hold the maximum (the minimum likewise). The blocks left are recomputed in
    full, sample by sample, as a full pass would. Given the blocks pass 1 kept
    (``kept``, a short arc), every block is taken from them, no bound needed.
    """
    b, n = noise.shape
    width = _block_width(b)
    out = [(np.full(b, np.inf), np.full(b, -np.inf)) for _ in coefs]
    if kept is not None:
        for j, blk in enumerate(kept):
            xb = x[:, j * width:j * width + blk.shape[1]]
            for c, (lo, hi) in zip(coefs, out):
                t = c @ xb
                np.subtract(blk, t, out=t)
                np.minimum(lo, t.min(axis=1), out=lo)
                np.maximum(hi, t.max(axis=1), out=hi)
        return out
    starts = np.arange(0, n, width)
    ranges = [(np.minimum.reduceat(x[i], starts), np.maximum.reduceat(x[i], starts))
              for i in (1, 2)]
    need = np.zeros(blk_max.shape, bool)
    for c in coefs:
        f_lo = c[:, :1].copy()
        f_hi = f_lo.copy()
        for i, (r_lo, r_hi) in zip((1, 2), ranges):
            u, v = c[:, i:i + 1] * r_lo, c[:, i:i + 1] * r_hi
            f_lo = f_lo + np.minimum(u, v)
            f_hi = f_hi + np.maximum(u, v)
        margin = 1e-9 * (1.0 + np.abs(blk_max).max() + np.abs(blk_min).max()
                         + np.abs(c).sum(axis=1, keepdims=True))
        top = (blk_max - f_hi).max(axis=1, keepdims=True)   # the maximum is at least this
        need |= blk_max - f_lo >= top - margin
        bottom = (blk_min - f_lo).min(axis=1, keepdims=True)  # the minimum at most this
        need |= blk_min - f_hi <= bottom + margin
    for j in np.flatnonzero(need.any(axis=0)):
        rows = np.flatnonzero(need[:, j])
        j0, j1 = int(starts[j]), int(min(n, starts[j] + width))
        blk = noise.block(j0, j1)[rows] if rows.size == b else noise.rows_block(rows, j0, j1)
        blk += signal[j0:j1]
        xb = x[:, j0:j1]
        for c, (lo, hi) in zip(coefs, out):
            t = c[rows] @ xb
            np.subtract(blk, t, out=t)
            lo[rows] = np.minimum(lo[rows], t.min(axis=1))
            hi[rows] = np.maximum(hi[rows], t.max(axis=1))
    return out


#: the interval's quantiles, as :func:`numpy.percentile` forms them from 2.5 and 97.5
_QUANTILES = tuple(float(q) for q in np.true_divide(np.array([2.5, 97.5]), 100))


def _pct(x: np.ndarray) -> dict:
    """The 2.5 and 97.5 % points of ``x``: :func:`numpy.percentile`'s (method ``linear``)
    value for value, from one sort of the few replicates (numpy's own call costs more
    than the sort; NaNs and arrays of fewer than two values go to numpy)."""
    x = np.asarray(x, float).ravel()
    n = x.size
    if n < 2 or not np.isfinite(x).all():
        lo, hi = np.percentile(x, [2.5, 97.5])
        return {"ci95": [float(lo), float(hi)]}
    s = np.sort(x)
    out = []
    for q in _QUANTILES:
        v = (n - 1) * q  # numpy's virtual index, its floor and weight, and its lerp
        if v >= n - 1:
            out.append(float(s[-1]))
            continue
        i = math.floor(v)
        a, b, g = float(s[i]), float(s[i + 1]), v - i
        diff = b - a
        out.append(b - diff * (1 - g) if g >= 0.5 else a + diff * g)
    return {"ci95": out}
