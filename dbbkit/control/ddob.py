"""Digital disturbance observer (DDOB), the paper's Eqs. 16-18 (after Yeh and Hsu).

Nominal velocity model ``V_n = N_n / D_n`` (velocity command [rpm] -> velocity [rpm],
the identified velocity model, delay ``d >= 1`` in ``N_n``). Eq. 17 splits the numerator
``N_n = N_n^a N_n^u`` with ``N_n^a`` monic and holding the zeros that may be cancelled,
and ``N_n^u = b_1 z^-1 + ... + b_m z^-m = z^-m N^u(z)`` the rest: the delay, the gain
``b0`` and the zeros that may not be cancelled. Then (Eqs. 17, 18)::

    Q = LPF / (N_n^a [N^u(z)]^*),    [N^u(z)]^* = b_m + b_(m-1) z^-1 + ... + b_1 z^-(m-1)
    Q N_n = LPF * N_n^u / [N^u(z)]^*        (a stable all-pass times LPF)

For the paper's models no zero needs the all-pass: ``N_n^u = b0 z^-3``,
``[N^u]^* = b0`` and ``Q = LPF / (b0 N_bar)``, ``Q N_n = z^-3 LPF``. **The printed
``Qx``, ``Qy`` omit the ``1/b0`` gain** (5.736 and 5.373); implemented literally the
DDOB would cancel only ~17 % of a low-frequency disturbance (NOTES.md 1.3, pitfall 5).

Which zeros: a zero ``q`` of ``N_n`` (delay excluded) with ``|q| < 1 - unit_circle_tol``
is cancelled (it becomes a stable pole of ``F1``); one with ``|q| > 1 + unit_circle_tol``
is *not* cancelled but mirrored by Eq. 18 (the all-pass; it becomes a pole at ``1/q``).
A zero within ``unit_circle_tol`` of the unit circle can be neither cancelled nor
mirrored, and is a :class:`~dbbkit.errors.DesignError`.

Realisation without an algebraic loop (NOTES.md 1.3): with ``w = u - dhat`` the signal
entering the drive, ``v`` the measured velocity::

    dhat = F1 v - F2 w,    F1 = Q D_n,    F2 = Q N_n   (F2 has d >= 1 samples of delay)

so ``dhat[n]`` needs only ``w[n-1], w[n-2], ...``. The low-pass filter is a Butterworth
of order 3 (paper: 30 Hz, ``scipy.signal.butter(3, 30, fs=1000)``, Sect. 4.1) renormalised
to DC gain exactly 1 (the printed digits give 1.000068).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.signal

from dbbkit._record import JsonRecord
from dbbkit.control.lti import DiscreteTF, trim
from dbbkit.errors import DesignError

__all__ = ["DdobFilter", "butter_lpf", "ddob", "UNIT_CIRCLE_TOL"]

UNIT_CIRCLE_TOL = 1e-3


@dataclass(frozen=True)
class DdobFilter(JsonRecord):
    """Digital disturbance observer (paper Eqs. 16-18), realised without an algebraic loop
    (NOTES.md 1.3): ``dhat = F1 v - F2 w``; ``F2`` has at least one sample of delay.

    Its JSON object (``ddob`` of a design file) holds ``cutoff_hz``, ``order``, ``b0``,
    ``n_mirrored_zeros``, the filters ``lpf``, ``q``, ``f1``, ``f2`` as
    ``{"num": [...], "den": [...]}`` and the ``law`` in words.

    Attributes
    ----------
    f1_num, f1_den : ndarray
        ``F1 = Q D_n`` on the measured velocity, ascending z^-1.
    f2_num, f2_den : ndarray
        ``F2 = Q N_n`` on the drive input ``w`` (at least one sample of delay).
    lpf_num, lpf_den : ndarray
        The Butterworth low-pass, DC gain 1.
    cutoff_hz : float
        Its cut-off [Hz].
    q_num, q_den : ndarray or None
        ``Q = LPF / (b0 N_bar)``.
    b0 : float or None
        Leading numerator coefficient of the nominal model.
    n_mirrored_zeros : int
        Zeros outside the unit circle handled by Eq. 18's all-pass.
    order : int
        Order of the low-pass.
    law : str
        The realisation in words (a constant of the file format).
    """

    json_order = ("cutoff_hz", "order", "b0", "n_mirrored_zeros", "lpf", "q", "f1", "f2",
                  "law")

    f1_num: np.ndarray = field(metadata={"group": "f1", "json": "num"})
    f1_den: np.ndarray = field(metadata={"group": "f1", "json": "den"})
    f2_num: np.ndarray = field(metadata={"group": "f2", "json": "num"})
    f2_den: np.ndarray = field(metadata={"group": "f2", "json": "den"})
    lpf_num: np.ndarray = field(metadata={"group": "lpf", "json": "num"})
    lpf_den: np.ndarray = field(metadata={"group": "lpf", "json": "den"})
    cutoff_hz: float
    q_num: np.ndarray | None = field(default=None, metadata={"group": "q", "json": "num"})
    q_den: np.ndarray | None = field(default=None, metadata={"group": "q", "json": "den"})
    b0: float | None = None
    #: zeros of the nominal numerator outside the unit circle, handled by Eq. 18's all-pass
    n_mirrored_zeros: int = 0
    #: order of the Butterworth low-pass (paper: 3)
    order: int = 3
    #: the realisation in words (a constant of the file format)
    law: str = field(default="dhat = F1 v - F2 w; w = u - dhat", init=False, repr=False,
                     compare=False)


def butter_lpf(cutoff_hz: float, sample_period_s: float, order: int = 3
               ) -> tuple[np.ndarray, np.ndarray]:
    """Digital Butterworth low-pass (bilinear with prewarping), DC gain exactly 1.

    Parameters
    ----------
    cutoff_hz : float
        Cut-off [Hz].
    sample_period_s : float
        Sample period [s].
    order : int
        Filter order.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        Numerator and denominator, ascending powers of z^-1 (30 Hz, 1 ms, order 3 is the
        paper's LPF, ``scipy.signal.butter(3, 30, fs=1000)``).

    Raises
    ------
    DesignError
        Cut-off not in ``(0, Nyquist)``.
    """
    fs = 1.0 / float(sample_period_s)
    if not (isinstance(cutoff_hz, (int, float)) and math.isfinite(cutoff_hz)
            and 0.0 < cutoff_hz < fs / 2.0):
        raise DesignError(f"DDOB low-pass cut-off must be > 0 and below the Nyquist frequency "
                          f"{fs / 2:g} Hz, got {cutoff_hz!r}: pass e.g. ddob_cutoff_hz=30 "
                          f"(--cutoff-hz 30)", field="ddob_cutoff_hz")
    num, den = scipy.signal.butter(int(order), float(cutoff_hz), fs=fs)
    num = num * (np.sum(den) / np.sum(num))
    return np.asarray(num, float), np.asarray(den, float)


def ddob(v: DiscreteTF, *, cutoff_hz: float = 30.0, allpass: bool = True,
         unit_circle_tol: float = UNIT_CIRCLE_TOL, axis: str = "", order: int = 3
         ) -> DdobFilter:
    """DDOB of a nominal velocity model (paper Eqs. 16-18, module docstring).

    Parameters
    ----------
    v : DiscreteTF
        Nominal velocity model ``N_n/D_n``; ``N_n`` must have at least one sample of delay.
    cutoff_hz : float
        LPF cut-off (Butterworth of ``order``, paper: 3).
    allpass : bool
        Handle zeros outside the unit circle by Eq. 18 (default). With False such a zero
        is a DesignError.
    unit_circle_tol : float
        Zeros with ``| |q| - 1 | <= unit_circle_tol`` are rejected.
    axis : str
        Axis name for error messages.
    order : int
        Order of the Butterworth low-pass (1..8; paper: 3).

    Returns
    -------
    DdobFilter
        ``F1``, ``F2``, the LPF and ``Q`` (for reporting) with ``b0``.
    """
    where = f"axis {axis}: " if axis else ""
    v = v.normalized()
    if not (isinstance(order, (int, np.integer)) and 1 <= int(order) <= 8):
        raise DesignError(f"{where}DDOB low-pass order must be an integer in 1..8, got "
                          f"{order!r}", field="ddob_order")
    lpf_num, lpf_den = butter_lpf(cutoff_hz, v.ts, int(order))
    d = v.delay
    if d < 1:
        raise DesignError(f"{where}the velocity model has no delay (num[0] != 0), so the DDOB "
                          f"would need the current velocity command to estimate the disturbance "
                          f"(an algebraic loop): re-identify with an input delay nk >= 1")
    b = trim(v.num[d:])
    b0 = float(b[0])
    zs = np.roots(b)
    mag = np.abs(zs)
    on = np.abs(mag - 1.0) <= unit_circle_tol
    if on.any():
        q = zs[on][0]
        raise DesignError(f"{where}velocity-model zero at {q:.4g} lies on the unit circle: the "
                          f"DDOB can neither invert it nor mirror it (Eq. 18); re-identify the "
                          f"velocity loop with a lower numerator order or a different delay")
    outside = mag > 1.0
    if outside.any() and not allpass:
        q = zs[outside][0]
        raise DesignError(f"{where}velocity-model zero at {q:.4g} is outside the unit circle, so "
                          f"Q = LPF/(b0 N_bar) would be unstable: use the all-pass of Eq. 18 "
                          f"(allpass=True, the default) or re-identify the velocity loop")
    n_a = np.real(np.poly(zs[~outside])) if (~outside).any() else np.array([1.0])
    n_u = np.concatenate([np.zeros(d), b0 * (np.real(np.poly(zs[outside]))
                                             if outside.any() else np.array([1.0]))])
    m = len(n_u) - 1
    star = trim(n_u[1:m + 1][::-1])             # [N^u(z)]^*, Eq. 18
    q_den = np.convolve(lpf_den, np.convolve(n_a, star))
    q_num = lpf_num.copy()
    s = q_den[0]
    q_num, q_den = q_num / s, q_den / s
    f1 = DiscreteTF(np.convolve(q_num, v.den), q_den)
    f2 = DiscreteTF(np.convolve(lpf_num, n_u), np.convolve(lpf_den, star)).normalized()
    for name, f in (("F1", f1), ("F2", f2)):
        if not f.is_stable():
            raise DesignError(f"{where}DDOB filter {name} is unstable (pole radius "
                              f"{f.max_pole_radius():.4f}); re-identify the velocity loop")
    return DdobFilter(f1_num=f1.num, f1_den=f1.den, f2_num=f2.num, f2_den=f2.den,
                      lpf_num=lpf_num, lpf_den=lpf_den, cutoff_hz=float(cutoff_hz),
                      q_num=q_num, q_den=q_den, b0=b0,
                      n_mirrored_zeros=int(outside.sum()), order=int(order))
