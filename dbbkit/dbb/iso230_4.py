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
``a <= r_i - u_i . d <= b`` is solved as a linear programme (HiGHS via
:func:`scipy.optimize.linprog`); the centre moves by ``d`` and the step is repeated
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

from dataclasses import dataclass

import numpy as np

from dbbkit.errors import AnalysisError
from dbbkit.geometry import fit_circle_lsq

EDITION = "ISO 230-4:2022"
MM_TO_UM = 1000.0


@dataclass(frozen=True)
class MinimumZone:
    """Minimum-zone circle pair of a point set."""

    center_x_mm: float
    center_y_mm: float
    r_inner_mm: float
    r_outer_mm: float
    iterations: int
    linearisation_bound_um: float

    @property
    def zone_um(self) -> float:
        return (self.r_outer_mm - self.r_inner_mm) * MM_TO_UM


@dataclass(frozen=True)
class DirectionFigures:
    """ISO 230-4 figures of one direction (µm unless the name says otherwise)."""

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
    if starts.size > 4 * nb:  # unordered points: fall back to sorting by bin
        order = np.argsort(b, kind="stable")
        rr, bb = r[order], b[order]
        starts = np.concatenate([[0], np.flatnonzero(np.diff(bb)) + 1])
    else:
        order = np.arange(n)
        rr = r
    lengths = np.diff(np.concatenate([starts, [rr.size]]))
    seg = np.repeat(np.arange(starts.size), lengths)
    idx = np.arange(rr.size)
    hi_v = np.maximum.reduceat(rr, starts)
    lo_v = np.minimum.reduceat(rr, starts)
    i_hi = np.maximum.reduceat(np.where(rr == hi_v[seg], idx, -1), starts)
    i_lo = np.maximum.reduceat(np.where(rr == lo_v[seg], idx, -1), starts)
    return np.unique(np.concatenate([top, order[np.concatenate([i_hi, i_lo])]]))


def minimum_zone(x_mm: np.ndarray, y_mm: np.ndarray, start_center_mm: tuple[float, float],
                 *, bins: int = 36, extremes: int = 24, add: int = 64, tol_um: float = 1e-9,
                 max_iter: int = 60) -> MinimumZone:
    """Minimum-zone (minimax) centre of points on an arc (method in the module docstring).

    Parameters
    ----------
    x_mm, y_mm : arrays
        Points (e.g. the feedback of one evaluation arc).
    start_center_mm : (float, float)
        Starting centre, e.g. the least-squares centre.
    """
    from scipy.optimize import linprog

    x = np.asarray(x_mm, float)
    y = np.asarray(y_mm, float)
    cx, cy = map(float, start_center_mm)
    r = np.hypot(x - cx, y - cy)
    r0 = float(r.mean())
    cand = _candidates(x, y, cx, cy, r, bins, extremes)
    total_iter = 0
    bound = 0.0
    step_um = np.inf
    for _ in range(50 * max_iter):
        px, py = x[cand] - cx, y[cand] - cy
        ri = np.hypot(px, py)
        ux, uy = px / ri, py / ri
        dev_um = (ri - r0) * MM_TO_UM
        k = cand.size
        # variables: dx_um, dy_um, a_um, b_um; minimise b - a
        a_ub = np.zeros((2 * k, 4))
        a_ub[:k, 0], a_ub[:k, 1], a_ub[:k, 3] = -ux, -uy, -1.0   # dev - u.d <= b
        a_ub[k:, 0], a_ub[k:, 1], a_ub[k:, 2] = ux, uy, 1.0      # dev - u.d >= a
        b_ub = np.concatenate([-dev_um, dev_um])
        span = max(float(dev_um.max() - dev_um.min()), 1e-6)
        res = linprog([0.0, 0.0, -1.0, 1.0], A_ub=a_ub, b_ub=b_ub,
                      bounds=[(-span, span), (-span, span), (None, None), (None, None)],
                      method="highs")
        if res.status != 0:
            raise AnalysisError(f"minimum-zone linear programme failed: {res.message}")
        cx, cy = cx + res.x[0] / MM_TO_UM, cy + res.x[1] / MM_TO_UM
        step_um = float(np.hypot(res.x[0], res.x[1]))
        bound = step_um ** 2 / (float(ri.min()) * MM_TO_UM)
        total_iter += 1
        # check every point against the zone of the candidates at the new centre
        r_all = np.hypot(x - cx, y - cy)
        r_c = r_all[cand]
        lo, hi = float(r_c.min()), float(r_c.max())
        viol = np.flatnonzero((r_all - hi > 1e-12) | (lo - r_all > 1e-12))
        if viol.size == 0:
            # converged when the step is below the tolerance, or when its linearisation
            # error is: the zone found then exceeds the minimum by at most about twice
            # that bound (the next step would be of its size: quadratic convergence)
            if step_um <= tol_um or 2.0 * bound <= tol_um:
                return MinimumZone(cx, cy, float(r_all.min()), float(r_all.max()), total_iter,
                                   bound)
            continue
        r_v = r_all[viol]
        excess = np.maximum(r_v - hi, lo - r_v)
        worst = viol[np.argsort(-excess)[:add]]
        cand = np.union1d(cand, worst)
    raise AnalysisError("minimum-zone centre did not converge")  # pragma: no cover


def direction_figures(direction: str, x_fb_mm: np.ndarray, y_fb_mm: np.ndarray,
                      nominal_center_mm: tuple[float, float], nominal_radius_mm: float
                      ) -> DirectionFigures:
    """G (LSC, minimum zone) and F of one direction's evaluation arc.

    The points are the feedback positions inside the evaluation window.
    """
    cx, cy, rl = fit_circle_lsq(x_fb_mm, y_fb_mm)
    r_lsc = np.hypot(x_fb_mm - cx, y_fb_mm - cy)
    g_lsc = float(r_lsc.max() - r_lsc.min()) * MM_TO_UM
    mz = minimum_zone(x_fb_mm, y_fb_mm, (cx, cy))
    g_mz = mz.zone_um
    if g_mz > g_lsc:  # the LSC centre is a feasible zone centre: the minimum is never larger
        if g_mz - g_lsc > 1e-6:
            raise AnalysisError(f"internal: minimum zone {g_mz} um exceeds LSC zone {g_lsc} um")
        g_mz = g_lsc
    assert g_mz <= g_lsc
    f = (np.hypot(x_fb_mm - nominal_center_mm[0], y_fb_mm - nominal_center_mm[1])
         - nominal_radius_mm) * MM_TO_UM
    return DirectionFigures(direction=direction, G_lsc_um=g_lsc, G_mz_um=g_mz,
                            F_max_um=float(f.max()), F_min_um=float(f.min()),
                            lsc_center_mm=(cx, cy), lsc_radius_mm=rl,
                            mz_center_mm=(mz.center_x_mm, mz.center_y_mm),
                            n_samples=int(x_fb_mm.size))


@dataclass(frozen=True)
class BidirectionalFigures:
    """G(b), H and D from both directions (µm)."""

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
    """G(b), H and D of the two directions' evaluation arcs (module docstring terms)."""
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
