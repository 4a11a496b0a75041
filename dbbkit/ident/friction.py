"""Friction identification from constant-velocity sweeps (paper Sect. 3.1, Eq. 19; Sect. 4.2).

In a steady state ``J dw/dt = 0``, so Eq. 19 gives ``tau_friction = tau_cmd``: the mean
motor current on a constant-velocity plateau *is* the friction torque at that velocity
(in the current's unit). This module

1. finds the steady plateaus of a sweep log automatically (:func:`detect_plateaus`,
   criteria in :class:`PlateauCriteria`),
2. fits the paper's piecewise polynomial model by least squares (:func:`fit_piecewise`;
   default the paper's five ranges and orders 1/5/5/5/1, velocity scaled per segment so
   the fit is well conditioned, optional continuity at the joints), and
3. fits Coulomb + viscous and Coulomb + viscous + Stribeck models per direction
   (:func:`fit_coulomb_viscous`, :func:`fit_stribeck`, ``scipy.optimize.least_squares``)
   and compares all three by RMS residual, AIC and AICc (:func:`fit_friction`).

Low speed: a sweep rarely holds a steady plateau inside +-5 rpm (stick-slip, or the
velocity loop cannot hold such speeds), and a plateau at standstill says nothing about
friction (any current inside the static band holds the axis). Plateaus with
``|v| < standstill_rpm`` are therefore excluded. A segment with fewer plateaus than its
order needs is *data-poor*: it is forced to be continuous with its neighbours and its
order is lowered to what its points plus those joint conditions determine; an empty
+-5 rpm segment thus becomes the straight line joining the neighbours' values at -5 and
+5 rpm (an interpolation across zero, not a measurement; the fit's notes say so).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.optimize

from dbbkit.errors import IdentificationError
from dbbkit.ident.profile import FrictionModel, FrictionSegment

#: The paper's segment bounds [rpm] (ascending) and polynomial orders per segment, from
#: the most negative segment (v < -300) to the most positive (v > 300).
PAPER_BOUNDS_RPM: tuple[float, ...] = (-300.0, -5.0, 5.0, 300.0)
PAPER_ORDERS: tuple[int, ...] = (1, 5, 5, 5, 1)


@dataclass(frozen=True)
class PlateauCriteria:
    """When a stretch of a sweep counts as a steady constant-velocity plateau.

    Candidate runs are the stretches of constant velocity command (``vcmd`` changes by
    at most ``vcmd_tol_rpm`` per sample) when the command is piecewise constant (at least
    half of its samples unchanged), else the stretches where the ``window_s`` moving mean
    of the velocity moves by less than ``max(v_abs_tol_rpm, 4 sigma sqrt(2/w),
    v_rel_tol |v|)`` over one window (``sigma``: the velocity noise, from the median
    absolute first difference). In each run the reference is the mean of its last
    half; the settling transient is every sample up to the last one whose trailing
    ``window_s`` mean of velocity or current lies outside its band around the reference,
    and at least ``settle_min_s`` is always dropped. Bands: velocity
    ``max(v_abs_tol_rpm, v_rel_tol |v|, 4 sigma_v / sqrt(w))``, current
    ``max(cur_rel_tol |i|, 4 sigma_i / sqrt(w))`` (sigma from the last half, ``w`` window
    samples). A plateau needs ``min_steady_s`` of steady data; one with
    ``|v| < standstill_rpm`` is flagged standstill and not used for fitting.

    Attributes
    ----------
    min_steady_s : float
        Steady data a plateau needs [s].
    settle_min_s : float
        Settling time always dropped at a run's start [s].
    window_s : float
        Moving-mean window [s].
    v_abs_tol_rpm : float
        Absolute velocity band [rpm].
    v_rel_tol : float
        Relative velocity band (fraction of ``|v|``).
    cur_rel_tol : float
        Relative current band (fraction of ``|i|``).
    standstill_rpm : float
        Plateaus slower than this are standstill [rpm].
    vcmd_tol_rpm : float
        Largest per-sample change of a constant velocity command [rpm].
    """

    min_steady_s: float = 0.2
    settle_min_s: float = 0.05
    window_s: float = 0.05
    v_abs_tol_rpm: float = 0.5
    v_rel_tol: float = 0.01
    cur_rel_tol: float = 0.01
    standstill_rpm: float = 0.5
    vcmd_tol_rpm: float = 1e-6


@dataclass(frozen=True)
class Plateau:
    """A steady constant-velocity stretch: samples ``start:stop`` and its statistics.

    Attributes
    ----------
    start, stop : int
        Sample slice of the steady part.
    t_start_s, t_stop_s : float
        Its first and last time [s].
    v_mean_rpm, v_std_rpm : float
        Mean and standard deviation of the velocity [rpm].
    cur_mean, cur_std : float
        Mean and standard deviation of the current (torque command) [A, or the log's
        current unit].
    n : int
        Samples.
    vcmd_rpm : float
        The constant velocity command [rpm] (NaN without a command).
    standstill : bool
        ``|v| < standstill_rpm``: not used for fitting.
    """

    start: int
    stop: int
    t_start_s: float
    t_stop_s: float
    v_mean_rpm: float
    v_std_rpm: float
    cur_mean: float
    cur_std: float
    n: int
    vcmd_rpm: float = float("nan")
    standstill: bool = False


def _moving_mean(x: np.ndarray, w: int) -> np.ndarray:
    """Trailing mean over ``w`` samples (shorter at the start)."""
    c = np.concatenate([[0.0], np.cumsum(x)])
    idx = np.arange(1, x.size + 1)
    lo = np.maximum(idx - w, 0)
    return (c[idx] - c[lo]) / (idx - lo)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[start, stop)`` of the True runs of ``mask``."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def detect_plateaus(v_rpm, cur, *, sample_period_s: float, vcmd_rpm=None, t=None,
                    criteria: PlateauCriteria = PlateauCriteria()) -> list[Plateau]:
    """Steady constant-velocity plateaus of a sweep (criteria: :class:`PlateauCriteria`).

    Parameters
    ----------
    v_rpm, cur : array_like
        Motor velocity [rpm] and current (torque command) [A] per sample.
    sample_period_s : float
        Sample period [s].
    vcmd_rpm : array_like, optional
        Velocity command [rpm]; used to cut runs when it is piecewise constant.
    t : array_like, optional
        Time [s] for the plateau times (default ``n * sample_period_s``).
    criteria : PlateauCriteria
        The thresholds.

    Returns
    -------
    list of Plateau
        In time order, standstill plateaus included (flagged).

    Raises
    ------
    IdentificationError
        ``v_rpm`` and ``cur`` are not 1-D arrays of equal length.
    """
    v = np.asarray(v_rpm, dtype=float)
    i = np.asarray(cur, dtype=float)
    if v.shape != i.shape or v.ndim != 1:
        raise IdentificationError("velocity and current must be 1-D arrays of equal length")
    n = v.size
    t = np.arange(n) * sample_period_s if t is None else np.asarray(t, dtype=float)
    c = criteria
    w = max(2, int(round(c.window_s / sample_period_s)))
    min_steady = max(2, int(round(c.min_steady_s / sample_period_s)))
    settle_min = int(round(c.settle_min_s / sample_period_s))
    guard = 0
    runs: list[tuple[int, int]] = []
    if vcmd_rpm is not None and n > 1:
        vc = np.asarray(vcmd_rpm, dtype=float)
        same = np.abs(np.diff(vc)) <= c.vcmd_tol_rpm
        if same.mean() > 0.5:
            runs = [(a, b + 1) for a, b in _runs(same)]
    if not runs:
        mv = _moving_mean(v, w)
        change = np.full(n, np.inf)
        change[w:] = np.abs(mv[w:] - mv[:-w])
        # noise level from the first differences (robust: MAD), so quantised or noisy
        # velocity does not break runs: the change of a w-mean has std sigma sqrt(2/w)
        sigma = float(np.median(np.abs(np.diff(v))) / 0.6745 / np.sqrt(2)) if n > 2 else 0.0
        band = np.maximum(max(c.v_abs_tol_rpm, 4 * sigma * np.sqrt(2.0 / w)),
                          c.v_rel_tol * np.abs(mv))
        runs = _runs(change <= band)
        guard = w
    plateaus = []
    for a, b in runs:
        b = b - guard
        if b - a < min_steady + settle_min:
            continue
        mid = a + (b - a) // 2
        ref_v, ref_i = float(np.mean(v[mid:b])), float(np.mean(i[mid:b]))  # not median: quantised
        sv, si = float(np.std(v[mid:b])), float(np.std(i[mid:b]))
        band_v = max(c.v_abs_tol_rpm, c.v_rel_tol * abs(ref_v), 4 * sv / np.sqrt(w))
        band_i = max(c.cur_rel_tol * abs(ref_i), 4 * si / np.sqrt(w), 1e-12)
        mv = _moving_mean(v[a:b], w)
        mi = _moving_mean(i[a:b], w)
        bad = (np.abs(mv - ref_v) > band_v) | (np.abs(mi - ref_i) > band_i)
        bad[:min(w, bad.size)] = True  # trailing means not yet full
        last_bad = int(np.flatnonzero(bad)[-1]) if bad.any() else -1
        k = a + max(last_bad + 1, settle_min)
        if b - k < min_steady:
            continue
        vs, is_ = v[k:b], i[k:b]
        vm = float(np.mean(vs))
        plateaus.append(Plateau(int(k), int(b), float(t[k]), float(t[b - 1]), vm,
                                float(np.std(vs)), float(np.mean(is_)), float(np.std(is_)),
                                int(b - k),
                                float(np.median(vcmd_rpm[k:b])) if vcmd_rpm is not None
                                else float("nan"),
                                abs(vm) < c.standstill_rpm))
    return plateaus


# ---- piecewise polynomial --------------------------------------------------------------
@dataclass(frozen=True)
class SegmentFit:
    """How one segment was fitted: its points, the order used and any note.

    Attributes
    ----------
    lo, hi : float or None
        Segment bounds [rpm] (None: unbounded on that side).
    n_points : int
        Plateaus in the segment.
    order_requested, order_used : int
        Polynomial order asked for and fitted (lower for a data-poor segment).
    scale_rpm : float
        ``s``, the largest ``|v|`` of the segment used to scale ``x = v / s`` [rpm].
    data_poor : bool
        Fewer points than ``order + 1``.
    note : str
        What was done about it.
    """

    lo: float | None
    hi: float | None
    n_points: int
    order_requested: int
    order_used: int
    scale_rpm: float
    data_poor: bool
    note: str = ""


@dataclass(frozen=True)
class PiecewiseFit:
    """Least-squares piecewise polynomial friction model and its statistics.

    Attributes
    ----------
    model : FrictionModel
        The fitted model (coefficients per segment, ascending powers of v [rpm]).
    segments : tuple of SegmentFit
        How each segment was fitted.
    n_points : int
        Plateaus fitted.
    n_params : int
        Coefficients estimated (less the continuity constraints).
    rss : float
        Residual sum of squares [A^2].
    rms_residual : float
        RMS residual [A].
    aic, aicc : float
        Akaike criterion and its small-sample correction.
    continuous : bool
        Whether equal values were forced at the joints.
    notes : tuple of str
        What the fit noticed.
    """

    model: FrictionModel
    segments: tuple[SegmentFit, ...]
    n_points: int
    n_params: int
    rss: float
    rms_residual: float
    aic: float
    aicc: float
    continuous: bool
    notes: tuple[str, ...] = ()


def _incl(b: float, side: str) -> bool:
    """A boundary belongs to the segment nearer zero (the paper's convention)."""
    return (b < 0) if side == "lo" else (b > 0)


def _segment_masks(v: np.ndarray, bounds: Sequence[float]) -> list[np.ndarray]:
    edges = [None, *bounds, None]
    masks = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        seg = FrictionSegment(lo, hi, (0.0,), lo is not None and _incl(lo, "lo"),
                              hi is not None and _incl(hi, "hi"))
        masks.append(seg.contains(v))
    return masks


def fit_piecewise(v_rpm, tau, *, bounds: Sequence[float] = PAPER_BOUNDS_RPM,
                  orders: Sequence[int] = PAPER_ORDERS, continuous: bool = False,
                  torque_unit: str = "A") -> PiecewiseFit:
    """Fit ``tau = sum_k c_k v^k`` per velocity segment (paper Sect. 3.2) by least squares.

    Each segment is fitted in ``x = v / s`` with ``s`` its largest ``|v|`` (bound or data)
    so the Vandermonde matrix is well conditioned, and the coefficients are converted
    back to ``v``. Data-poor segments (fewer points than ``order + 1``) are handled as the
    module docstring says.

    Parameters
    ----------
    v_rpm, tau : array_like
        Plateau velocities [rpm] and friction torques (mean currents) [A].
    bounds : sequence of float
        Ascending segment bounds [rpm]; ``len(bounds) + 1`` segments. A bound belongs to
        the segment nearer zero (the paper's ``-300 <= v < -5``, ``5 < v <= 300``).
    orders : sequence of int
        Polynomial order per segment, most negative segment first.
    continuous : bool
        Force equal values at every joint (equality-constrained least squares, solved in
        the null space of the constraints).
    torque_unit : str
        Unit of ``tau``, recorded in the model (``"A"`` for motor current).

    Returns
    -------
    PiecewiseFit
        The model and its statistics.

    Raises
    ------
    IdentificationError
        Bad bounds/orders, or data that cannot determine the model.
    """
    v = np.asarray(v_rpm, dtype=float)
    y = np.asarray(tau, dtype=float)
    bounds = [float(b) for b in bounds]
    orders = [int(o) for o in orders]
    if any(b2 <= b1 for b1, b2 in zip(bounds[:-1], bounds[1:])):
        raise IdentificationError(f"friction segment bounds must ascend, got {bounds}",
                                  field="bounds")
    if len(orders) != len(bounds) + 1 or min(orders) < 0:
        raise IdentificationError(f"need {len(bounds) + 1} non-negative orders for "
                                  f"{len(bounds)} bounds, got {orders}", field="orders")
    if v.size == 0:
        raise IdentificationError("no friction plateaus to fit: record a sweep of constant "
                                  "velocity commands (e.g. +-10..800 rpm, >= 0.5 s each)")
    masks = _segment_masks(v, bounds)
    edges = [None, *bounds, None]
    nseg = len(masks)
    npts = [int(m.sum()) for m in masks]
    scales = []
    for k in range(nseg):
        cand = [abs(e) for e in (edges[k], edges[k + 1]) if e is not None]
        cand += list(np.abs(v[masks[k]]))
        scales.append(max(cand) if cand and max(cand) > 0 else 1.0)
    poor = [npts[k] < orders[k] + 1 for k in range(nseg)]
    # joints: (left segment, right segment, velocity, derivative order)
    joints: list[tuple[int, int, float, int]] = []
    used = list(orders)
    notes = []
    for k in range(nseg - 1):
        if continuous or poor[k] or poor[k + 1]:
            joints.append((k, k + 1, bounds[k], 0))
    for k in range(nseg):
        if not poor[k]:
            continue
        nj = sum(1 for j in joints if k in j[:2])
        if npts[k] + nj < 2 and nseg > 1:
            # one joint, at most no point: continue the neighbour's tangent (C1)
            for j in [jj for jj in joints if k in jj[:2] and jj[3] == 0]:
                joints.append((j[0], j[1], j[2], 1))
            nj = sum(1 for j in joints if k in j[:2])
        used[k] = max(0, min(orders[k], npts[k] + nj - 1))
        lo, hi = edges[k], edges[k + 1]
        rng = f"{'-inf' if lo is None else f'{lo:g}'}..{'inf' if hi is None else f'{hi:g}'}"
        notes.append(f"segment {rng} rpm has {npts[k]} plateau(s), fewer than the "
                     f"{orders[k] + 1} its order {orders[k]} needs: fitted with order "
                     f"{used[k]} continuous with its neighbours (interpolated, not measured)")
    offs = np.concatenate([[0], np.cumsum([u + 1 for u in used])]).astype(int)
    npar = int(offs[-1])
    a = np.zeros((v.size, npar))
    for k in range(nseg):
        x = v[masks[k]] / scales[k]
        a[np.flatnonzero(masks[k]), offs[k]:offs[k + 1]] = np.vander(x, used[k] + 1,
                                                                     increasing=True)

    def basis(k: int, vv: float, der: int) -> np.ndarray:
        x = vv / scales[k]
        p = np.arange(used[k] + 1)
        if der == 0:
            return x ** p
        out = np.zeros(p.size)
        out[1:] = p[1:] * x ** (p[1:] - 1) / scales[k]
        return out

    cons = []
    for left, right, vv, der in joints:
        row = np.zeros(npar)
        row[offs[left]:offs[left + 1]] = basis(left, vv, der)
        row[offs[right]:offs[right + 1]] -= basis(right, vv, der)
        cons.append(row)
    if cons:
        nsp = scipy.linalg.null_space(np.array(cons))
    else:
        nsp = np.eye(npar)
    an = a @ nsp
    z, _, rank, sv = np.linalg.lstsq(an, y, rcond=None)
    if rank < an.shape[1] or (sv.size and sv[-1] < 1e-10 * sv[0]):
        raise IdentificationError(
            f"the friction plateaus ({v.size}, velocities {np.min(v):.1f}..{np.max(v):.1f} "
            f"rpm) cannot determine the piecewise model: record plateaus in every segment "
            f"(bounds {bounds} rpm) or lower the orders")
    theta = nsp @ z
    resid = y - a @ theta
    dof = max(int(v.size) - int(nsp.shape[1]), 1)
    # parameter covariance sigma^2 N (An' An)^-1 N' in the scaled variables, then in v
    cov_theta = (float(resid @ resid) / dof) * (nsp @ np.linalg.pinv(an.T @ an) @ nsp.T)
    unscale = np.concatenate([1.0 / scales[k] ** np.arange(used[k] + 1) for k in range(nseg)])
    coef_cov = cov_theta * np.outer(unscale, unscale)
    segs = []
    fits = []
    for k in range(nseg):
        cs = theta[offs[k]:offs[k + 1]] / scales[k] ** np.arange(used[k] + 1)
        lo, hi = edges[k], edges[k + 1]
        segs.append(FrictionSegment(lo, hi, tuple(float(c) for c in cs),
                                    lo is not None and _incl(lo, "lo"),
                                    hi is not None and _incl(hi, "hi")))
        fits.append(SegmentFit(lo, hi, npts[k], orders[k], used[k], float(scales[k]), poor[k],
                               next((nt for nt in notes if nt.startswith(
                                   f"segment {'-inf' if lo is None else f'{lo:g}'}")), "")))
    rss = float(resid @ resid)
    kpar = int(nsp.shape[1])
    n = int(v.size)
    aic, aicc = _aic(rss, n, kpar)
    # covariance in the stored (paper) segment order: v > hi first
    order = np.concatenate([np.arange(offs[k], offs[k + 1]) for k in reversed(range(nseg))])
    coef_cov = coef_cov[np.ix_(order, order)]
    model = FrictionModel(tuple(reversed(segs)), "rpm", torque_unit,
                          tuple(tuple(float(c) for c in row) for row in coef_cov))
    return PiecewiseFit(model, tuple(fits), n, kpar, rss, float(np.sqrt(rss / n)), aic, aicc,
                        bool(continuous), tuple(notes))


def _aic(rss: float, n: int, k: int) -> tuple[float, float]:
    """Gaussian AIC ``n log(RSS/n) + 2k`` and the small-sample AICc."""
    if n <= 0:
        return float("nan"), float("nan")
    aic = n * np.log(max(rss, 1e-300) / n) + 2 * k
    aicc = aic + (2 * k * (k + 1) / (n - k - 1) if n - k - 1 > 0 else np.inf)
    return float(aic), float(aicc)


# ---- physical models -------------------------------------------------------------------
@dataclass(frozen=True)
class SidedFit:
    """A per-direction physical friction model: parameters by name, per side.

    Attributes
    ----------
    name : str
        ``"coulomb+viscous"`` or ``"coulomb+viscous+stribeck"``.
    positive, negative : dict
        Parameter name -> value for ``v > 0`` and ``v < 0`` (torques in A, velocities in
        rpm, viscous slopes in A/rpm).
    n_params : int
        Parameters estimated.
    rss : float
        Residual sum of squares [A^2].
    rms_residual : float
        RMS residual [A].
    aic, aicc : float
        Akaike criterion and its small-sample correction.
    n_points : int
        Plateaus fitted.
    """

    name: str
    positive: dict
    negative: dict
    n_params: int
    rss: float
    rms_residual: float
    aic: float
    aicc: float
    n_points: int

    def torque(self, v_rpm) -> np.ndarray:
        """Model torque at ``v_rpm`` (zero at exactly 0 rpm).

        Parameters
        ----------
        v_rpm : array_like
            Velocities [rpm].

        Returns
        -------
        numpy.ndarray
            Friction torque [A].
        """
        v = np.asarray(v_rpm, dtype=float)
        out = np.zeros(v.shape)
        for side, sgn in ((self.positive, 1.0), (self.negative, -1.0)):
            m = (v > 0) if sgn > 0 else (v < 0)
            out[m] = _stribeck(np.abs(v[m]), sgn, side)
        return out


def _stribeck(av: np.ndarray, sgn: float, p: dict) -> np.ndarray:
    fc = p["coulomb"]
    fs = p.get("static", fc)
    vs = p.get("stribeck_rpm", 1.0)
    return sgn * (fc + (fs - fc) * np.exp(-(av / vs) ** 2)) + p["viscous_per_rpm"] * sgn * av


def _sides(v, min_points: int):
    pos, neg = v > 0, v < 0
    for name, m in (("positive", pos), ("negative", neg)):
        if m.sum() < min_points:
            raise IdentificationError(
                f"only {int(m.sum())} friction plateau(s) at {name} velocity; need at least "
                f"{min_points} per direction (sweep both directions)")
    return pos, neg


def fit_coulomb_viscous(v_rpm, tau) -> SidedFit:
    """``tau = s Fc_s + b_s v`` per direction ``s`` (linear least squares).

    Parameters
    ----------
    v_rpm, tau : array_like
        Plateau velocities [rpm] and friction torques [A].

    Returns
    -------
    SidedFit
        ``Fc`` [A] and ``b`` [A/rpm] per side.

    Raises
    ------
    IdentificationError
        Fewer than two plateaus on a side.
    """
    v, y = np.asarray(v_rpm, float), np.asarray(tau, float)
    pos, neg = _sides(v, 2)
    params = {}
    rss = 0.0
    for name, m, sgn in (("positive", pos, 1.0), ("negative", neg, -1.0)):
        a = np.column_stack([np.full(m.sum(), sgn), v[m]])
        (fc, b), *_ = np.linalg.lstsq(a, y[m], rcond=None)
        r = y[m] - a @ [fc, b]
        # covariance of (Fc, b): sigma^2 (A'A)^-1, sigma^2 = RSS / (n - 2); with only two
        # plateaus on a side the fit is exact and the covariance is unknown (NaN)
        s2 = float(r @ r) / (m.sum() - 2) if m.sum() > 2 else float("nan")
        cov = s2 * np.linalg.pinv(a.T @ a)
        params[name] = {"coulomb": float(fc), "viscous_per_rpm": float(b),
                        "cov": [[float(c) for c in row] for row in cov]}
        rss += float(r @ r)
    n = int(pos.sum() + neg.sum())
    aic, aicc = _aic(rss, n, 4)
    return SidedFit("coulomb+viscous", params["positive"], params["negative"], 4, rss,
                    float(np.sqrt(rss / n)), aic, aicc, n)


def fit_stribeck(v_rpm, tau, *, start: SidedFit | None = None) -> SidedFit:
    """``tau = s (Fc + (Fs - Fc) exp(-(|v|/vs)^2)) + b v`` per direction (Armstrong-Helouvry
    et al. 1994, Eq. 2; Gaussian Stribeck shape), by ``scipy.optimize.least_squares``
    with ``0 <= Fc <= Fs`` and ``vs`` in ``[0.01, max|v|]`` rpm.

    Parameters
    ----------
    v_rpm, tau : array_like
        Plateau velocities [rpm] and friction torques [A].
    start : SidedFit, optional
        Coulomb + viscous fit to start from (default: fitted here).

    Returns
    -------
    SidedFit
        ``Fc``, ``Fs`` [A], ``vs`` [rpm] and ``b`` [A/rpm] per side.

    Raises
    ------
    IdentificationError
        Fewer than four plateaus on a side.
    """
    v, y = np.asarray(v_rpm, float), np.asarray(tau, float)
    pos, neg = _sides(v, 4)
    start = start or fit_coulomb_viscous(v, y)
    params = {}
    rss = 0.0
    for name, m, sgn in (("positive", pos, 1.0), ("negative", neg, -1.0)):
        av, ym = np.abs(v[m]), y[m]
        p0 = getattr(start, name)
        vmax = float(av.max())
        x0 = [max(p0["coulomb"], 1e-6), 0.1 * max(p0["coulomb"], 1e-6),
              min(max(float(av.min()), 0.02), vmax), p0["viscous_per_rpm"]]

        def res(x, av=av, ym=ym, sgn=sgn):
            return _stribeck(av, sgn, {"coulomb": x[0], "static": x[0] + x[1],
                                       "stribeck_rpm": x[2], "viscous_per_rpm": x[3]}) - ym

        sol = scipy.optimize.least_squares(res, x0, bounds=([0, 0, 0.01, -np.inf],
                                                            [np.inf, np.inf, vmax, np.inf]),
                                           x_scale="jac")
        fc, ds, vs, b = (float(t) for t in sol.x)
        fs = fc + ds
        params[name] = {"coulomb": fc, "static": fs, "stribeck_rpm": vs, "viscous_per_rpm": b}
        rss += float(np.sum(sol.fun ** 2))
    n = int(pos.sum() + neg.sum())
    aic, aicc = _aic(rss, n, 8)
    return SidedFit("coulomb+viscous+stribeck", params["positive"], params["negative"], 8,
                    rss, float(np.sqrt(rss / n)), aic, aicc, n)


# ---- all together ----------------------------------------------------------------------
@dataclass(frozen=True)
class FrictionFit:
    """Result of :func:`fit_friction`: the models, the comparison table and the data.

    Attributes
    ----------
    piecewise : PiecewiseFit
        The paper's piecewise polynomial model (the profile's).
    coulomb_viscous : SidedFit
        Coulomb + viscous per side.
    stribeck : SidedFit or None
        Stribeck per side (None when it could not be fitted).
    plateaus : tuple of Plateau
        The moving plateaus used.
    comparison : tuple of dict
        One row per model: ``model``, ``n_params``, ``rms_residual`` [A], ``aic``, ``aicc``.
    recommended : str
        The model with the lowest AICc.
    notes : tuple of str
        What the fits noticed.
    """

    piecewise: PiecewiseFit
    coulomb_viscous: SidedFit
    stribeck: SidedFit | None
    plateaus: tuple[Plateau, ...]
    comparison: tuple[dict, ...]
    recommended: str
    notes: tuple[str, ...] = field(default=())

    @property
    def model(self) -> FrictionModel:
        """The piecewise model (the profile's friction model)."""
        return self.piecewise.model


def fit_friction(plateaus: Sequence[Plateau], *, bounds: Sequence[float] = PAPER_BOUNDS_RPM,
                 orders: Sequence[int] = PAPER_ORDERS, continuous: bool = False,
                 torque_unit: str = "A", min_plateaus: int = 4) -> FrictionFit:
    """Fit the piecewise, Coulomb + viscous and Stribeck models to plateaus and compare.

    Standstill plateaus are dropped. The comparison rows carry ``model``, ``n_params``,
    ``rms_residual``, ``aic`` and ``aicc``; ``recommended`` is the lowest AICc.

    Parameters
    ----------
    plateaus : sequence of Plateau
        From :func:`detect_plateaus`.
    bounds : sequence of float
        Segment bounds of the piecewise model [rpm] (default the paper's).
    orders : sequence of int
        Polynomial orders per segment (default the paper's).
    continuous : bool
        Force the piecewise model continuous at the joints.
    torque_unit : str
        Unit of the plateau currents (``"A"``).
    min_plateaus : int
        Moving plateaus needed.

    Returns
    -------
    FrictionFit
        The three models and their comparison.

    Raises
    ------
    IdentificationError
        Fewer than ``min_plateaus`` moving plateaus, or fewer than two per direction.
    """
    moving = [p for p in plateaus if not p.standstill]
    if len(moving) < min_plateaus:
        raise IdentificationError(
            f"found {len(moving)} steady moving plateau(s) (need >= {min_plateaus}): a "
            "friction sweep must hold constant velocity commands long enough to settle "
            "(>= 0.3 s each) at several speeds in both directions")
    v = np.array([p.v_mean_rpm for p in moving])
    y = np.array([p.cur_mean for p in moving])
    cv = fit_coulomb_viscous(v, y)
    pw = fit_piecewise(v, y, bounds=bounds, orders=orders, continuous=continuous,
                       torque_unit=torque_unit)
    notes = list(pw.notes)
    try:
        st = fit_stribeck(v, y, start=cv)
    except IdentificationError as exc:
        st = None
        notes.append(f"Stribeck model not fitted: {exc.message}")
    rows = []
    for name, f in (("piecewise", pw), ("coulomb+viscous", cv), ("coulomb+viscous+stribeck", st)):
        if f is None:
            continue
        rows.append({"model": name, "n_params": int(f.n_params), "n_points": int(f.n_points),
                     "rms_residual": float(f.rms_residual), "aic": float(f.aic),
                     "aicc": float(f.aicc)})
    best = min(rows, key=lambda r: (r["aicc"], r["n_params"]))["model"]
    if min(abs(v)) > 5.0:
        notes.append(f"no plateau below {min(abs(v)):.1f} rpm: the low-speed friction "
                     "(Stribeck, stiction) is not observed by this sweep")
    return FrictionFit(pw, cv, st, tuple(plateaus), tuple(rows), best, tuple(notes))
