"""Cross-coupled control (CCC), the paper's Eqs. 7-15 (Koren's variable gains, CETF design).

Variable gains (Koren 1980; paper Eqs. 7-10), with ``theta`` the *tangent* angle of the
reference (direction of travel against the X axis) and ``E = r - x`` the tracking error
against the nominal reference (not the ZPETC output, NOTES.md pitfall 2)::

    lines:    C_x = sin(theta),                 C_y = cos(theta)
    circles:  C_x = sin(theta) - s E_x / (2R),  C_y = cos(theta) + s E_y / (2R)
    eps       = -E_x C_x + E_y C_y

``s = +1`` for counter-clockwise circles (the paper's case), ``-1`` for clockwise ones.
For a CCW circle ``eps = -E_r + |E|^2/(2R)`` with ``E_r`` the outward component of E,
i.e. ``|x| - R`` (outward positive) exactly to first order, the second-order term off by
``E_r^2/(2R)`` (0.02 um for a 50 um radial error at R50); for a CW circle
``eps = R - |x|`` likewise; for a line ``eps`` is the deviation to the right of the
direction of travel. In every case the correction below drives ``eps`` to zero.

Where C acts (NOTES.md 1.6, pitfall 7): the paper's ``C = 1.3`` is only stable when the
correction is added to the *position error* before the position gain::

    u_x = kp_x (e_x + dx),  dx = -C C_x eps;     u_y = kp_y (e_y + dy),  dy = +C C_y eps

(added straight to the velocity command it would be 38 x Kp, an unstable loop). Then in
Eqs. 11-14 the compensator seen by axis ``i`` is ``C kp_i``; with ``T_i`` the closed
position loops the contouring-error transfer function (Eq. 15) for a frozen tangent
angle ``theta`` is::

    CETF(theta) = 1 / (1 + C (sin^2(theta) T_x + cos^2(theta) T_y))

so the low-frequency contouring error is cut by ``1/(1 + C)`` (0.43 for C = 1.3).
:func:`cetf` builds it, :func:`cetf_margins` gives the stability margins over
``theta`` (the gain margin is the factor by which C may grow before the frozen-angle
loop goes unstable).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dbbkit._record import JsonRecord
from dbbkit.control.lti import DiscreteTF, poly_add

__all__ = ["ccc_gains", "contour_error_estimate", "ccc_correction", "cetf", "cetf_margins",
           "CccMargins"]

#: an unlimited margin (no crossover) is infinite; a file writes it as null
_INF = {"null": math.inf}


@dataclass(frozen=True)
class CccMargins(JsonRecord):
    """Stability of the cross-coupled (contouring) loop over frozen tangent angles
    (:func:`cetf_margins`); ``ccc_margins`` of a design file.

    Attributes
    ----------
    gain_margin : float
        Factor on C at which a CETF pole reaches the unit circle (smallest over the
        angles) [-]; ``inf`` without C.
    normal_gain_margin : float
        The same limit as a factor on the normal-direction gain ``kp (1 + C)`` [-].
    phase_margin_deg : float
        Smallest phase margin at ``|C T(theta)| = 1`` [deg]; ``inf`` if never crossed.
    max_pole_radius : float
        Largest CETF pole magnitude at the design C [-].
    lf_attenuation : float
        Low-frequency contour error factor ``1/(1 + C)`` [-].
    """

    gain_margin: float = field(metadata=_INF)
    normal_gain_margin: float = field(metadata=_INF)
    phase_margin_deg: float = field(metadata=_INF)
    max_pole_radius: float
    lf_attenuation: float


def ccc_gains(ex, ey, theta_tangent, radius=math.inf, *, ccw: bool = True):
    """Koren's cross-coupling gains ``(C_x, C_y)`` (paper Eqs. 7-10).

    Parameters
    ----------
    ex, ey : float or ndarray
        Tracking errors ``r - x`` [mm].
    theta_tangent : float or ndarray
        Tangent angle of the reference path [rad].
    radius : float
        Circle radius [mm]; ``inf`` for a line (Eqs. 7-8).
    ccw : bool
        Circle direction (ignored for lines).

    Returns
    -------
    (float or numpy.ndarray, float or numpy.ndarray)
        ``C_x = sin theta - s E_x / 2R`` and ``C_y = cos theta + s E_y / 2R`` (``s = +1``
        ccw), dimensionless; ``sin theta``, ``cos theta`` for a line.
    """
    s = math.sin if np.isscalar(theta_tangent) else np.sin
    c = math.cos if np.isscalar(theta_tangent) else np.cos
    cx, cy = s(theta_tangent), c(theta_tangent)
    if math.isfinite(radius):
        k = (1.0 if ccw else -1.0) / (2.0 * radius)
        cx = cx - k * ex
        cy = cy + k * ey
    return cx, cy


def contour_error_estimate(ex, ey, cx, cy):
    """``eps = -E_x C_x + E_y C_y`` [mm] (module docstring for its sign).

    Parameters
    ----------
    ex, ey : float or numpy.ndarray
        Tracking errors ``r - x`` [mm].
    cx, cy : float or numpy.ndarray
        Cross-coupling gains from :func:`ccc_gains`.

    Returns
    -------
    float or numpy.ndarray
        The estimated contour error [mm].
    """
    return -ex * cx + ey * cy


def ccc_correction(ex, ey, theta_tangent, radius, C, *, ccw: bool = True):
    """Position-error-level CCC correction ``(dx, dy)`` [mm].

    The kernel adds ``dx``, ``dy`` to the position errors before the position gains
    (``u = kp (e + d)``). Pure and vectorised; a numba mirror must reproduce it.

    Parameters
    ----------
    ex, ey : float or ndarray
        Tracking errors ``r - x`` against the nominal reference [mm].
    theta_tangent : float or ndarray
        Tangent angle of the reference [rad] (CCW circle: polar angle + pi/2).
    radius : float
        Circle radius [mm], ``math.inf`` for lines.
    C : float
        CCC gain (paper: 1.3).
    ccw : bool
        Direction of a circle.

    Returns
    -------
    (dx, dy)
        ``dx = -C C_x eps``, ``dy = C C_y eps``.
    """
    cx, cy = ccc_gains(ex, ey, theta_tangent, radius, ccw=ccw)
    eps = contour_error_estimate(ex, ey, cx, cy)
    return -C * cx * eps, C * cy * eps


def cetf(loop_x: DiscreteTF, loop_y: DiscreteTF, C: float, theta: float) -> DiscreteTF:
    """Contouring-error transfer function (Eq. 15) at a frozen tangent angle ``theta``.

    ``1 / (1 + C (sin^2 theta T_x + cos^2 theta T_y))`` with ``T_i`` the closed position
    loops (the correction acting at position-error level).

    Parameters
    ----------
    loop_x, loop_y : DiscreteTF
        Closed position loops of the two axes (reference -> position).
    C : float
        CCC gain (paper: 1.3).
    theta : float
        Tangent angle of the path [rad].

    Returns
    -------
    DiscreteTF
        The CETF at ``theta``.
    """
    sx, sy = math.sin(theta) ** 2, math.cos(theta) ** 2
    ax, bx = loop_x.den, loop_x.num
    ay, by = loop_y.den, loop_y.num
    aa = np.convolve(ax, ay)
    mix = poly_add(sx * np.convolve(bx, ay), sy * np.convolve(by, ax))
    return DiscreteTF(aa, poly_add(aa, C * mix), loop_x.ts)


def _stable(loop_x, loop_y, C, theta) -> bool:
    return cetf(loop_x, loop_y, C, theta).is_stable()


def cetf_margins(loop_x: DiscreteTF, loop_y: DiscreteTF, C: float, *, n_theta: int = 7,
                 n_freq: int = 4000) -> CccMargins:
    """Stability of the CCC loop over frozen tangent angles in [0, 90] degrees.

    Parameters
    ----------
    loop_x, loop_y : DiscreteTF
        The closed position loops of the two axes (reference [mm] -> position [mm]).
    C : float
        Cross-coupled gain at position-error level [-].
    n_theta : int
        Number of frozen tangent angles in [0, 90] deg.
    n_freq : int
        Frequency grid size of the phase-margin search.

    Returns
    -------
    CccMargins
        ``gain_margin`` (smallest over theta: factor on C at which a CETF pole reaches
        the unit circle, by bisection on the pole radius), ``normal_gain_margin`` (the
        same limit as a factor on the total normal-direction gain ``kp (1 + C)``, the
        figure NOTES.md 1.6 quotes as 4.0-4.9), ``phase_margin_deg`` (smallest,
        at ``|C T(theta)| = 1``; ``inf`` if never crossed), ``max_pole_radius`` (largest
        CETF pole magnitude at the design C) and ``lf_attenuation`` ``= 1/(1 + C)``.
    """
    thetas = np.linspace(0.0, math.pi / 2, n_theta)
    gm = math.inf
    pm = math.inf
    rmax = 0.0
    w = np.linspace(1e-4, math.pi, n_freq)
    for th in thetas:
        tf = cetf(loop_x, loop_y, C, th)
        rmax = max(rmax, tf.max_pole_radius())
        if C > 0:
            lo, hi = 0.0, 1.0
            while _stable(loop_x, loop_y, C * hi, th) and hi < 1e4:
                lo, hi = hi, hi * 2.0
            if hi < 1e4:
                for _ in range(30):
                    mid = 0.5 * (lo + hi)
                    if _stable(loop_x, loop_y, C * mid, th):
                        lo = mid
                    else:
                        hi = mid
                gm = min(gm, lo)
            sx, sy = math.sin(th) ** 2, math.cos(th) ** 2
            lw = C * (sx * loop_x.freqresp(w) + sy * loop_y.freqresp(w))
            mag = np.abs(lw)
            idx = np.flatnonzero((mag[:-1] >= 1.0) & (mag[1:] < 1.0))
            for i in idx:
                pm = min(pm, 180.0 - abs(math.degrees(float(np.angle(lw[i + 1])))))
    return CccMargins(gain_margin=float(gm),
                      normal_gain_margin=(float((1.0 + C * gm) / (1.0 + C)) if C > 0
                                          else math.inf),
                      phase_margin_deg=float(pm), max_pole_radius=float(rmax),
                      lf_attenuation=1.0 / (1.0 + C))
