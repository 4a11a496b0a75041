"""Confidence intervals and the family-wise significance of diagnosed sources.

* **Intervals** are 95 % and two-sided. For a figure that is a linear function ``c'b``
  of the least-squares coefficients ``b`` the interval is model-based,
  ``c'b +- z_0.975 sqrt(c' Cov(b) c)``, with ``Cov(b)`` from the AR noise model
  (:mod:`dbbkit.dbb.noise`, a generalised-least-squares sandwich: the effective number
  of samples is what sets its width); a smooth non-linear function (the servo time
  constant, an amplitude) uses the first-order (delta-method) propagation of
  ISO/IEC Guide 98-3 (GUM) clause 5.1.2 [1]_. The ISO 230-4 figures (extremes of the
  radial deviation) are not smooth in the data; their intervals come from an AR-sieve
  residual bootstrap [2]_ (:func:`dbbkit.dbb.iso230_4.figure_intervals`).
* **Significance** controls the family-wise error rate (FWER) at ``ALPHA = 5 %`` over
  all the sources of one analysis with Holm's step-down procedure [3]_: sort the ``m``
  p-values, reject while ``p_(i) <= ALPHA / (m - i + 1)``. A log with no error source
  then flags nothing in at least 19 analyses out of 20 (whatever the dependence between
  the tests). Sources tested with a fixed threshold (the reversal spikes) are tested
  at ``ALPHA / m``, the first Holm step, which keeps the FWER bound.

References
----------
.. [1] JCGM 100:2008 (ISO/IEC Guide 98-3), Evaluation of measurement data - Guide to
   the expression of uncertainty in measurement, clauses 5.1.2 and 6.2.
.. [2] Buehlmann, P. (1997). Sieve bootstrap for time series. Bernoulli 3, 123-148;
   Kuensch, H. R. (1989). The jackknife and the bootstrap for general stationary
   observations. Ann. Statist. 17, 1217-1241.
.. [3] Holm, S. (1979). A simple sequentially rejective multiple test procedure.
   Scand. J. Statist. 6, 65-70.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from statistics import NormalDist

ALPHA = 0.05
Z95 = 1.959963984540054
_STANDARD_NORMAL = NormalDist()


def normal_sf(z: float) -> float:
    """Upper tail ``P(Z > z)`` of the standard normal.

    Parameters
    ----------
    z : float
        Standard score.

    Returns
    -------
    float
        The probability.
    """
    return 0.5 * math.erfc(z / math.sqrt(2.0))


def normal_isf(p: float) -> float:
    """``z`` with ``P(Z > z) = p``, the inverse of :func:`normal_sf`.

    Wichura's algorithm AS 241 (via :class:`statistics.NormalDist`, about 1e-16
    relative); ``p`` is clipped to ``[1e-300, 1 - 1e-16]``.

    Parameters
    ----------
    p : float
        Upper-tail probability (``0 < p < 1``).

    Returns
    -------
    float
        The standard score.
    """
    return -_STANDARD_NORMAL.inv_cdf(min(max(p, 1e-300), 1.0 - 1e-16))


def chi2_sf(dof: int, q: float) -> float:
    """Upper tail ``P(X > q)`` of a chi-square variable with ``dof`` degrees of freedom.

    The regularised incomplete gamma function ``Q(dof/2, q/2)`` in closed form for an
    integer ``dof`` (Abramowitz and Stegun 26.4.4-26.4.5), with ``h = q/2``:
    ``exp(-h) sum_{j<dof/2} h^j / j!`` for even ``dof``, ``erfc(sqrt h) + exp(-h)
    sum_{j<(dof-1)/2} h^(j+1/2) / Gamma(j+3/2)`` for odd ``dof`` (about 1e-13 relative).

    Parameters
    ----------
    dof : int
        Degrees of freedom (>= 1; 0 is the distribution concentrated at 0).
    q : float
        The statistic.

    Returns
    -------
    float
        The probability.
    """
    dof = int(dof)
    if not q > 0:
        return 1.0
    if dof < 1:
        return 0.0
    h = 0.5 * q
    if dof % 2 == 0:
        term = total = 1.0
        for j in range(1, dof // 2):
            term *= h / j
            total += term
        return math.exp(-h) * total
    total = math.erfc(math.sqrt(h))
    term = math.exp(-h) * math.sqrt(h) / math.gamma(1.5)
    for j in range(1, dof // 2 + 1):
        total += term
        term *= h / (j + 0.5)
    return total


def two_sided_p(value: float, sd: float) -> float:
    """p-value of ``value = 0`` for a normal estimate of standard deviation ``sd``.

    Parameters
    ----------
    value : float
        The estimate.
    sd : float
        Its standard deviation (0 or not finite: 0 for a non-zero estimate, else 1).

    Returns
    -------
    float
        ``2 P(Z > |value| / sd)``, at most 1.
    """
    if sd <= 0 or not math.isfinite(sd):
        return 0.0 if value != 0 else 1.0
    return min(1.0, 2.0 * normal_sf(abs(value) / sd))


def holm(pvalues: Mapping[str, float], alpha: float = ALPHA, *, m: int | None = None
         ) -> dict[str, bool]:
    """Holm step-down rejections (True = significant) of named p-values.

    Parameters
    ----------
    pvalues : mapping of str to float
        The p-values of the family's members tested here.
    alpha : float
        Family-wise error rate.
    m : int, optional
        Size of the family (default: the number of p-values given; larger when some
        members are tested elsewhere at ``alpha / m``).

    Returns
    -------
    dict of str to bool
        Per name, whether it is rejected (significant).
    """
    m = len(pvalues) if m is None else m
    order = sorted(pvalues, key=lambda k: pvalues[k])
    out = {k: False for k in pvalues}
    for i, k in enumerate(order):
        if pvalues[k] <= alpha / max(m - i, 1):
            out[k] = True
        else:
            break
    return out


def interval(value: float | None, sd: float | None) -> list[float] | None:
    """The 95 % interval ``[value - z sd, value + z sd]`` of a normal estimate.

    Parameters
    ----------
    value : float or None
        The estimate.
    sd : float or None
        Its standard deviation.

    Returns
    -------
    list of float or None
        ``[low, high]``; None when either is None or ``sd`` is not finite.
    """
    if value is None or sd is None or not math.isfinite(sd):
        return None
    return [float(value - Z95 * sd), float(value + Z95 * sd)]
