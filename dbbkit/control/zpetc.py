"""Zero-phase-error tracking control (ZPETC), the paper's Eqs. 1-6 (after Tomizuka 1987).

The closed position loop
------------------------
Per axis the plant seen by the position controller is the identified velocity loop
``V = Vn/Vd`` (velocity command [rpm] -> motor velocity [rpm], delay ``d`` in ``Vn``)
followed by the position integrator of the profile convention::

    x[n] = x[n-1] + vel[n] * lead_mm / 60 * Ts          [mm]

i.e. ``X = g/(1 - z^-1) * vel`` with ``g = lead_mm * Ts / 60`` mm per rpm per sample
(backward difference: the velocity is the backward difference of position, which keeps
the loop delay equal to V's delay, NOTES.md pitfall 10). With the proportional position
gain ``u = kp (r - x)`` [rpm/mm] the closed loop is::

    T = kp g Vn / (Vd (1 - z^-1) + kp g Vn)                       (position_loop)

T is type 1, so ``T(1) = 1`` exactly; its zeros are the zeros of ``Vn`` and its delay
is ``d``. The velocity constant is ``Kv = kp V(1) lead_mm / 60`` [1/s].

The feedforward filter
----------------------
Write ``T = z^-d B(z^-1)/A(z^-1)`` (Eq. 1), ``B = b0 B_a B_u`` with ``B_a`` (monic) the
acceptable and ``B_u`` (monic, degree p) the unacceptable zeros. Eq. 6::

    Z = [B_u(z) / B_u(1)^2] * z^d A(z^-1) / (b0 B_a(z^-1))
      = z^(d+p) * A(z^-1) B_u*(z^-1) / (b0 B_u(1)^2 B_a(z^-1))

where ``B_u*(z^-1) = z^-p B_u(z)`` is ``B_u`` with its coefficients reversed (the
digital prefilter DPF of Eq. 4, realised with p extra samples of preview). Then
``Z T = B_u(z) B_u(z^-1) / B_u(1)^2`` (Eq. 5): zero phase at every frequency, unity gain
at DC, and exactly 1 when there are no unacceptable zeros. The preview is ``d + p``.

Unacceptable zeros (documented threshold): a zero ``q`` of ``B`` is unacceptable when
``|q| >= max_zero_radius`` (default 0.95: unstable, on the unit circle, or so lightly
damped that its inverse rings for more than ~60 samples) or when it lies near -1,
``|q + 1| < minus_one_distance`` (default 0.3: its inverse rings at the Nyquist
frequency and amplifies quantisation by ``1/|1+q|``).

Realisation: ``1/B_a`` is an IIR factor. The kernel applies ZPETC as an FIR on the
command buffer (``r_z[n] = sum_i coef[i] r[n + preview - i]``), so :func:`zpetc` expands
``z^-(d+p) Z`` into its impulse response until the tail is below ``tol`` (relative) and
then renormalises ``sum(coef) = 1/T(1)`` (= 1 for a position loop) exactly (NOTES.md
pitfall 3). The exact rational form is kept in ``ZpetcFilter.num/den``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dbbkit._record import JsonRecord
from dbbkit.control.lti import DiscreteTF, trim
from dbbkit.errors import DesignError

__all__ = ["ZpetcFilter", "position_loop", "open_position_plant", "unacceptable_zeros",
           "zpetc",
           "zpetc_response", "MAX_ZERO_RADIUS", "MINUS_ONE_DISTANCE"]

MAX_ZERO_RADIUS = 0.95
MINUS_ONE_DISTANCE = 0.3


@dataclass(frozen=True)
class ZpetcFilter(JsonRecord):
    """Zero-phase-error tracking feedforward (paper Eqs. 1-6).

    ``coef[i]`` multiplies ``r[n + preview - i]``; ``sum(coef) == 1`` (unity DC gain of
    the tracking loop) to floating-point rounding, ``|sum - 1| < 1e-13``. Its JSON object
    (``zpetc`` of a design file) has the same keys as the attributes, complex zeros as
    ``[re, im]`` pairs.

    Attributes
    ----------
    coef : ndarray
        FIR taps on the command buffer [-].
    preview : int
        Samples of preview ``d + p`` [samples].
    n_unacceptable_zeros : int
        Zeros cancelled by the digital prefilter instead of inverted.
    num, den : ndarray or None
        Exact rational form ``Z = z^preview num(z^-1)/den(z^-1)``.
    zeros, unacceptable : tuple of complex
        Zeros of the loop numerator (delay excluded) and the unacceptable subset.
    source : str
        What the filter inverts: ``'velocity-model'`` or ``'printed'``.
    """

    coef: np.ndarray
    preview: int
    n_unacceptable_zeros: int = 0
    #: exact rational form ``Z = z^preview num(z^-1)/den(z^-1)``; ``coef`` is its FIR expansion
    num: np.ndarray | None = None
    den: np.ndarray | None = None
    #: zeros of the loop numerator (delay excluded) and the unacceptable subset
    zeros: tuple[complex, ...] = ()
    unacceptable: tuple[complex, ...] = ()
    #: what the filter inverts: 'velocity-model' (Kp V integrator loop) or 'printed' (paper P)
    source: str = ""


def mm_per_rpm_sample(lead_mm: float, sample_period_s: float) -> float:
    """Position advance per sample of 1 rpm: ``lead_mm / 60 * Ts`` [mm].

    Parameters
    ----------
    lead_mm : float
        Table travel per motor revolution [mm].
    sample_period_s : float
        Sample period ``Ts`` [s].

    Returns
    -------
    float
        ``g`` [mm per rpm per sample].
    """
    return float(lead_mm) / 60.0 * float(sample_period_s)


def open_position_plant(v: DiscreteTF, lead_mm: float) -> DiscreteTF:
    """Velocity command [rpm] -> position [mm]: ``g V / (1 - z^-1)``, ``g = lead Ts/60``.

    Parameters
    ----------
    v : DiscreteTF
        Velocity model, rpm -> rpm.
    lead_mm : float
        Table travel per motor revolution [mm].

    Returns
    -------
    DiscreteTF
        Velocity command [rpm] -> position [mm].
    """
    g = mm_per_rpm_sample(lead_mm, v.ts)
    return DiscreteTF(g * v.num, np.convolve(v.den, [1.0, -1.0]), v.ts)


def position_loop(v: DiscreteTF, kp_rpm_per_mm: float, lead_mm: float) -> DiscreteTF:
    """Closed position loop ``T = kp g V / (1 - z^-1 + kp g V)`` (module docstring).

    Parameters
    ----------
    v : DiscreteTF
        Velocity model, rpm -> rpm, delay zeros in ``num``.
    kp_rpm_per_mm : float
        Proportional position gain.
    lead_mm : float
        Table travel per motor revolution.

    Returns
    -------
    DiscreteTF
        Reference [mm] -> position [mm].
    """
    return open_position_plant(v, lead_mm).scaled(kp_rpm_per_mm).feedback()


def unacceptable_zeros(zeros: np.ndarray, *, max_zero_radius: float = MAX_ZERO_RADIUS,
                       minus_one_distance: float = MINUS_ONE_DISTANCE) -> np.ndarray:
    """Boolean mask of the zeros that ZPETC must not cancel (see module docstring).

    Parameters
    ----------
    zeros : numpy.ndarray
        Zeros of the loop's numerator (complex).
    max_zero_radius : float
        Zeros at or beyond this magnitude are unacceptable.
    minus_one_distance : float
        Zeros closer than this to -1 are unacceptable.

    Returns
    -------
    numpy.ndarray of bool
        True for each unacceptable zero.
    """
    z = np.asarray(zeros, dtype=complex)
    return (np.abs(z) >= max_zero_radius) | (np.abs(z + 1.0) < minus_one_distance)


def _monic_from_roots(roots: np.ndarray) -> np.ndarray:
    """``prod(1 - q z^-1)`` as ascending z^-1 coefficients (real)."""
    c = np.poly(roots) if len(roots) else np.array([1.0])
    return np.real_if_close(c, tol=1e6).real.astype(float)


def zpetc(loop: DiscreteTF, *, max_zero_radius: float = MAX_ZERO_RADIUS,
          minus_one_distance: float = MINUS_ONE_DISTANCE, tol: float = 1e-13,
          max_len: int = 20000, source: str = "") -> ZpetcFilter:
    """ZPETC feedforward of a closed position loop (paper Eqs. 1-6).

    Parameters
    ----------
    loop : DiscreteTF
        Closed position loop ``T = z^-d B / A`` (stable; reference -> position).
    max_zero_radius, minus_one_distance : float
        Thresholds for unacceptable zeros (module docstring).
    tol : float
        Relative size of the neglected impulse-response tail of ``1/B_a``.
    max_len : int
        Longest FIR accepted.
    source : str
        Recorded in the result (e.g. ``'velocity-model'``, ``'printed'``).

    Returns
    -------
    ZpetcFilter
        ``coef`` (FIR, ``coef[i]`` multiplies ``r[n + preview - i]``, ``sum = 1/T(1)``),
        ``preview = d + p``, the exact rational form ``num/den`` and the zeros.

    Raises
    ------
    DesignError
        Unstable loop, zero numerator, or an FIR that does not converge in ``max_len``.
    """
    if not loop.is_stable():
        raise DesignError(f"the closed position loop is unstable (largest pole "
                          f"{loop.max_pole_radius():.4f}): lower the position gain")
    d = loop.delay
    b = trim(loop.num[d:])
    if b.size == 0 or b[0] == 0.0:
        raise DesignError("the closed position loop has a zero numerator")
    b0 = float(b[0])
    zs = np.roots(b)
    bad = unacceptable_zeros(zs, max_zero_radius=max_zero_radius,
                             minus_one_distance=minus_one_distance)
    b_u = _monic_from_roots(zs[bad])
    b_a = _monic_from_roots(zs[~bad])
    p = len(b_u) - 1
    bu1 = float(np.sum(b_u))
    num = np.convolve(loop.den, b_u[::-1]) / (b0 * bu1 * bu1)
    den = b_a
    # exact unity DC gain of Z T: Z(1) T(1) = 1
    target = 1.0 / loop.dc_gain()
    num = num * (target / (np.sum(num) / np.sum(den)))
    if len(den) == 1:
        coef = num / den[0]
    else:
        r = float(np.max(np.abs(np.roots(den))))
        n_tail = math.ceil(math.log(tol) / math.log(r)) if r > 0 else 0
        n = len(num) + n_tail + len(den)
        if n > max_len:
            raise DesignError(f"ZPETC needs {n} FIR taps (acceptable zero at radius {r:.4f}); "
                              f"lower max_zero_radius so that this zero is treated as "
                              f"unacceptable")
        x = np.zeros(n)
        x[0] = 1.0
        coef = DiscreteTF(num, den).lfilter(x)
        coef = trim(coef, tol * float(np.max(np.abs(coef))))
    coef = coef * (target / math.fsum(coef))
    k = int(np.argmin(np.where(coef == 0.0, np.inf, np.abs(coef))))
    for _ in range(3):                            # absorb the rounding in the smallest tap
        coef[k] += target - math.fsum(coef)
    return ZpetcFilter(coef=coef, preview=d + p, n_unacceptable_zeros=int(p),
                       num=num, den=den, zeros=tuple(complex(q) for q in zs),
                       unacceptable=tuple(complex(q) for q in zs[bad]), source=source)


def zpetc_response(z: ZpetcFilter, w_rad_per_sample: np.ndarray) -> np.ndarray:
    """Frequency response of the FIR ZPETC including its preview ``z^preview``.

    Parameters
    ----------
    z : ZpetcFilter
        The feedforward.
    w_rad_per_sample : numpy.ndarray
        Angular frequencies [rad/sample].

    Returns
    -------
    numpy.ndarray of complex
        ``z^preview sum_i coef[i] z^-i`` at ``z = e^{jw}``.
    """
    w = np.asarray(w_rad_per_sample, dtype=float)
    k = np.arange(len(z.coef))
    return np.exp(1j * np.outer(w, z.preview - k)) @ z.coef
