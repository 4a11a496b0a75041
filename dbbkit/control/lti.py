"""Discrete-time transfer functions in ascending powers of z^-1.

Convention (DESIGN.md, ``paper_models.json``): a transfer function is a pair of
coefficient arrays ``num``, ``den`` with

    H(z^-1) = (num[0] + num[1] z^-1 + ...) / (den[0] + den[1] z^-1 + ...)

and the delay's leading zeros kept in ``num`` (``0.174324 z^-3 + ...`` is
``[0, 0, 0, 0.174324, ...]``). This is exactly the convention of
:func:`scipy.signal.lfilter` and :func:`scipy.signal.freqz`, which do the numerical
work here; the class only adds bookkeeping (delay, zeros, poles, series and feedback
connection, stability).

Roots: with coefficients ascending in z^-1, ``np.roots(den)`` returns the poles in the
z-plane directly (multiply numerator and denominator by z^n). ``np.roots(num)`` drops
the leading zeros, so :meth:`DiscreteTF.zeros` returns the finite zeros *without* the
delay (which sits as poles at the origin relative to the zeros).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal

__all__ = ["DiscreteTF", "poly_add", "trim", "leading_zeros", "reverse"]


def trim(c: np.ndarray, tol: float = 0.0) -> np.ndarray:
    """Drop trailing coefficients with ``|c| <= tol`` (highest powers of z^-1); keeps one.

    Parameters
    ----------
    c : numpy.ndarray
        Polynomial coefficients, ascending powers of z^-1.
    tol : float
        Magnitude at or below which a trailing coefficient is dropped.

    Returns
    -------
    numpy.ndarray
        The coefficients, at least one.
    """
    c = np.atleast_1d(np.asarray(c, dtype=float))
    n = len(c)
    while n > 1 and abs(c[n - 1]) <= tol:
        n -= 1
    return c[:n].copy()


def leading_zeros(c: np.ndarray) -> int:
    """Number of exact leading zero coefficients (the delay of a numerator).

    Parameters
    ----------
    c : numpy.ndarray
        Polynomial coefficients, ascending powers of z^-1.

    Returns
    -------
    int
        Leading coefficients equal to 0 (``c.size`` when all are).
    """
    c = np.asarray(c, dtype=float)
    nz = np.flatnonzero(c)
    return int(nz[0]) if nz.size else len(c)


def poly_add(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Sum of two z^-1 polynomials (pads the shorter one at its high-power end).

    Parameters
    ----------
    a, b : numpy.ndarray
        Polynomial coefficients, ascending powers of z^-1.

    Returns
    -------
    numpy.ndarray
        ``a + b``, the longer one's length.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    n = max(len(a), len(b))
    return np.pad(a, (0, n - len(a))) + np.pad(b, (0, n - len(b)))


def reverse(c: np.ndarray) -> np.ndarray:
    """Coefficients of ``z^-m c(z)`` for a polynomial ``c(z^-1)`` of degree ``m``.

    This is the "[.]^*" of the paper's Eq. 18 and the ``B_u(z)`` of Eq. 4 shifted by
    ``z^-p``: the roots are mirrored, ``z_i -> 1/z_i``.

    Parameters
    ----------
    c : numpy.ndarray
        Polynomial coefficients, ascending powers of z^-1.

    Returns
    -------
    numpy.ndarray
        The coefficients of ``c`` (trailing zeros trimmed) in reverse order.
    """
    return trim(np.asarray(c, dtype=float))[::-1].copy()


@dataclass(frozen=True)
class DiscreteTF:
    """A SISO discrete transfer function ``num(z^-1)/den(z^-1)``.

    Attributes
    ----------
    num, den : numpy.ndarray
        Coefficients in ascending powers of z^-1, delay zeros included in ``num``.
    ts : float
        Sample period [s] (used by :meth:`freqresp_hz`).
    """

    num: np.ndarray
    den: np.ndarray
    ts: float = 1.0

    def __post_init__(self) -> None:
        num = np.atleast_1d(np.asarray(self.num, dtype=float))
        den = np.atleast_1d(np.asarray(self.den, dtype=float))
        if den.size == 0 or den[0] == 0.0:
            raise ValueError("den[0] must be non-zero (a causal, proper transfer function)")
        if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
            raise ValueError("coefficients must be finite")
        object.__setattr__(self, "num", num)
        object.__setattr__(self, "den", den)

    # ---- properties ---------------------------------------------------------------------
    @property
    def delay(self) -> int:
        """Pure delay in samples: leading zeros of ``num`` (``den[0] != 0``)."""
        return leading_zeros(self.num)

    def zeros(self) -> np.ndarray:
        """Finite zeros in the z-plane, the delay excluded.

        Returns
        -------
        numpy.ndarray of complex
            The roots of ``num`` in z, the delay's zeros at the origin left out.
        """
        return np.roots(trim(self.num))

    def poles(self) -> np.ndarray:
        """Poles in the z-plane (``den`` of degree n gives n poles; zeros at the origin
        for trailing-zero coefficients are not produced because :func:`trim` drops them).

        Returns
        -------
        numpy.ndarray of complex
            The roots of ``den`` in z.
        """
        return np.roots(trim(self.den))

    def dc_gain(self) -> float:
        """``num(1)/den(1)``; ``inf`` for an integrator.

        Returns
        -------
        float
            The static gain (output unit per input unit).
        """
        d = float(np.sum(self.den))
        n = float(np.sum(self.num))
        return n / d if d != 0.0 else float(np.copysign(np.inf, n))

    def max_pole_radius(self) -> float:
        """Largest pole magnitude (0 for an FIR).

        Returns
        -------
        float
            ``max |p_i|``.
        """
        p = self.poles()
        return float(np.max(np.abs(p))) if p.size else 0.0

    def is_stable(self, margin: float = 0.0) -> bool:
        """True when every pole has magnitude ``< 1 - margin``.

        Parameters
        ----------
        margin : float
            Distance from the unit circle required.

        Returns
        -------
        bool
            Whether every pole lies inside the circle of radius ``1 - margin``.
        """
        return self.max_pole_radius() < 1.0 - margin

    # ---- algebra ------------------------------------------------------------------------
    def normalized(self) -> "DiscreteTF":
        """Same transfer function with ``den[0] == 1``.

        Returns
        -------
        DiscreteTF
            ``num / den[0]`` over ``den / den[0]``.
        """
        return DiscreteTF(self.num / self.den[0], self.den / self.den[0], self.ts)

    def series(self, other: "DiscreteTF") -> "DiscreteTF":
        """``self * other`` (polynomial products).

        Parameters
        ----------
        other : DiscreteTF
            The second factor (same sample period).

        Returns
        -------
        DiscreteTF
            The product.
        """
        return DiscreteTF(np.convolve(self.num, other.num), np.convolve(self.den, other.den),
                          self.ts)

    __mul__ = series

    def scaled(self, k: float) -> "DiscreteTF":
        """``k * self``.

        Parameters
        ----------
        k : float
            The gain.

        Returns
        -------
        DiscreteTF
            ``k num / den``.
        """
        return DiscreteTF(self.num * float(k), self.den, self.ts)

    def parallel(self, other: "DiscreteTF") -> "DiscreteTF":
        """``self + other``.

        Parameters
        ----------
        other : DiscreteTF
            The second term (same sample period).

        Returns
        -------
        DiscreteTF
            The sum, over the product of the denominators.
        """
        num = poly_add(np.convolve(self.num, other.den), np.convolve(other.num, self.den))
        return DiscreteTF(num, np.convolve(self.den, other.den), self.ts)

    def feedback(self, other: "DiscreteTF | None" = None, sign: int = -1) -> "DiscreteTF":
        """Closed loop ``G / (1 - sign * G H)``; ``H = 1`` when ``other`` is None.

        With the default negative feedback this is ``G/(1 + G H)``, computed as
        ``nG dH / (dG dH + nG nH)``.

        Parameters
        ----------
        other : DiscreteTF, optional
            ``H``, the feedback path (default 1).
        sign : {-1, 1}
            ``-1`` for negative feedback.

        Returns
        -------
        DiscreteTF
            The closed loop.
        """
        h = other if other is not None else DiscreteTF([1.0], [1.0], self.ts)
        num = np.convolve(self.num, h.den)
        den = poly_add(np.convolve(self.den, h.den), -sign * np.convolve(self.num, h.num))
        return DiscreteTF(num, den, self.ts)

    # ---- responses ----------------------------------------------------------------------
    def freqresp(self, w_rad_per_sample: np.ndarray) -> np.ndarray:
        """Complex response at normalised angular frequencies [rad/sample]
        (:func:`scipy.signal.freqz`).

        Parameters
        ----------
        w_rad_per_sample : numpy.ndarray
            Angular frequencies ``w = 2 pi f ts`` [rad/sample], in ``[0, pi]``.

        Returns
        -------
        numpy.ndarray of complex
            ``num(e^{-jw}) / den(e^{-jw})``.
        """
        _, h = scipy.signal.freqz(self.num, self.den, worN=np.asarray(w_rad_per_sample, float))
        return h

    def freqresp_hz(self, f_hz: np.ndarray) -> np.ndarray:
        """Complex response at frequencies in Hz (uses ``ts``).

        Parameters
        ----------
        f_hz : numpy.ndarray
            Frequencies [Hz], up to the Nyquist frequency ``1 / (2 ts)``.

        Returns
        -------
        numpy.ndarray of complex
            The response at ``w = 2 pi f ts``.
        """
        return self.freqresp(2.0 * np.pi * np.asarray(f_hz, dtype=float) * self.ts)

    def lfilter(self, x: np.ndarray) -> np.ndarray:
        """Filter a signal from rest (:func:`scipy.signal.lfilter`).

        Parameters
        ----------
        x : numpy.ndarray
            Input samples.

        Returns
        -------
        numpy.ndarray
            Output samples, ``x``'s length.
        """
        return scipy.signal.lfilter(self.num, self.den, np.asarray(x, dtype=float))

    def impulse(self, n: int) -> np.ndarray:
        """First ``n`` samples of the impulse response.

        Parameters
        ----------
        n : int
            Samples.

        Returns
        -------
        numpy.ndarray
            ``h[0..n-1]``.
        """
        x = np.zeros(int(n))
        if n:
            x[0] = 1.0
        return self.lfilter(x)

    def step(self, n: int) -> np.ndarray:
        """First ``n`` samples of the unit step response.

        Parameters
        ----------
        n : int
            Samples.

        Returns
        -------
        numpy.ndarray
            ``s[0..n-1]``, the running sum of the impulse response.
        """
        return self.lfilter(np.ones(int(n)))

    def mean_delay(self) -> float:
        """Low-frequency group delay [samples]: ``-d(phase)/dw`` at w = 0, i.e.
        ``sum(k num_k)/sum(num_k) - sum(k den_k)/sum(den_k)``.

        Returns
        -------
        float
            The delay [samples] (multiply by ``ts`` for seconds).
        """
        kn = np.arange(len(self.num))
        kd = np.arange(len(self.den))
        return float(np.dot(kn, self.num) / np.sum(self.num)
                     - np.dot(kd, self.den) / np.sum(self.den))

    def to_json(self) -> dict[str, list[float]]:
        """The JSON form used in profiles and designs.

        Returns
        -------
        dict of str to list of float
            ``{"num": [...], "den": [...]}``, ascending powers of z^-1.
        """
        return {"num": [float(c) for c in self.num], "den": [float(c) for c in self.den]}
