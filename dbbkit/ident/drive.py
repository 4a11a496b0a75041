"""The drive model: how a torque disturbance reaches the motor velocity.

The profile's :class:`~dbbkit.ident.profile.DriveModel` (see the docstring of
:mod:`dbbkit.ident.profile`) describes ``G_d = h0 M / (1 + g D M)`` with the rigid
inertia ``M = z^-1 / (1 - z^-1)``, the drive's delay + lag ``D = z^-1 (1-p) / (1 - p z^-1)``
and ``h0 = Ts / J * 60 / (2 pi)`` rpm per torque unit per sample (NOTES.md 1.7 and 3.1 (12)).
Two estimates make it:

* :func:`estimate_inertia`: the paper's Eq. 19, ``J dw/dt = tau_cmd - tau_friction``,
  in discrete form ``J (2 pi / 60) (v[n+1] - v[n]) / Ts = i[n - L] - tau_f(v[n - L])``,
  solved by least squares for ``1/J`` (the acceleration, which carries the differenced
  velocity noise, is the dependent variable, so that noise does not bias the estimate).
  The alignment ``L`` (0..3 samples) is chosen by the best fit. Samples slower than
  ``min_speed_rpm`` are dropped: the friction model is not valid in stiction.
* :func:`fit_p_loop`: the P-type rigid-inertia loop ``T = g D M / (1 + g D M)`` fitted to
  the identified velocity model ``V`` on ``0 < f <= f_max_hz`` (complex least squares,
  ``scipy.optimize.least_squares``), giving ``g`` and ``p``.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.optimize

from dbbkit.errors import IdentificationError
from dbbkit.ident.arx import freqresp
from dbbkit.ident.profile import DriveModel


@dataclass(frozen=True)
class InertiaEstimate:
    """Result of :func:`estimate_inertia`.

    Attributes
    ----------
    inertia_A_s2_per_rad : float
        Effective inertia ``J`` [current (torque) unit s^2 per rad, A s^2/rad for currents
        in A].
    lag_samples : int
        Alignment ``L`` between current and acceleration [samples].
    r2 : float
        Coefficient of determination of the fit.
    n_samples : int
        Samples used (moving faster than ``min_speed_rpm``).
    """

    inertia_A_s2_per_rad: float
    lag_samples: int
    r2: float
    n_samples: int


def estimate_inertia(velocity_rpm: Sequence[np.ndarray], current: Sequence[np.ndarray],
                     friction: Callable[[np.ndarray], np.ndarray], *, sample_period_s: float,
                     min_speed_rpm: float = 5.0, max_lag: int = 3) -> InertiaEstimate:
    """Inertia ``J`` [torque unit per rad/s^2] from current against acceleration (Eq. 19).

    Parameters
    ----------
    velocity_rpm : sequence of numpy.ndarray
        Motor velocity per experiment [rpm]; experiments with accelerations (PRBS, chirp,
        sweep steps).
    current : sequence of numpy.ndarray
        Current (torque) command per experiment, aligned with ``velocity_rpm`` [A].
    friction : callable
        ``tau_f(v_rpm)`` [A], e.g. ``FrictionModel.torque``.
    sample_period_s : float
        Sample period ``Ts`` [s].
    min_speed_rpm : float
        Samples slower than this are dropped (stiction) [rpm].
    max_lag : int
        Largest alignment ``L`` tried [samples].

    Returns
    -------
    InertiaEstimate
        ``J`` with the alignment and the fit quality.

    Raises
    ------
    IdentificationError
        Not enough moving samples or no correlation between current and acceleration.
    """
    best = None
    for lag in range(max_lag + 1):
        xs, ys = [], []
        for v, i in zip(velocity_rpm, current):
            v = np.asarray(v, float)
            i = np.asarray(i, float)
            n = v.size
            if n < lag + 3:
                continue
            idx = np.arange(lag, n - 1)
            acc = (v[idx + 1] - v[idx]) / sample_period_s * 2 * math.pi / 60.0
            vl = v[idx - lag]
            ok = (np.abs(vl) >= min_speed_rpm) & (np.abs(v[idx]) >= min_speed_rpm)
            tau_f = np.asarray(friction(vl[ok]), float)
            good = np.isfinite(tau_f)
            xs.append((i[idx - lag][ok] - tau_f)[good])
            ys.append(acc[ok][good])
        if not xs:
            continue
        x, y = np.concatenate(xs), np.concatenate(ys)
        if x.size < 100 or not np.any(x):
            continue
        h = float(x @ y / (x @ x))
        r2 = 1.0 - float(np.sum((y - h * x) ** 2)) / max(float(np.sum((y - y.mean()) ** 2)),
                                                        1e-300)
        if best is None or r2 > best[2]:
            best = (h, lag, r2, x.size)
    if best is None:
        raise IdentificationError(
            f"cannot estimate the inertia: need >= 100 samples faster than {min_speed_rpm} "
            "rpm with current ('a_cur') and velocity in the PRBS/chirp or sweep logs")
    h, lag, r2, n = best
    if h <= 0 or r2 < 0.2:
        raise IdentificationError(
            f"current does not explain the acceleration (R^2 = {r2:.2f}, slope {h:.3g}): "
            "the inertia cannot be estimated; check that 'a_cur' is the torque command of "
            "the same axis")
    return InertiaEstimate(1.0 / h, int(lag), float(r2), int(n))


def p_loop_tf(g: float, p: float) -> tuple[np.ndarray, np.ndarray]:
    """``T = g D M / (1 + g D M)`` as ascending z^-1 lists (num with 2 leading zeros).

    ``D = z^-1 (1-p) / (1 - p z^-1)`` the drive's delay and lag, ``M = z^-1 / (1 - z^-1)``
    the rigid inertia (module docstring; NOTES.md 1.7).

    Parameters
    ----------
    g : float
        Loop gain (dimensionless, per sample).
    p : float
        Lag pole of ``D``, ``0 <= p < 1``.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        Numerator and denominator of ``T``.
    """
    num = np.array([0.0, 0.0, g * (1 - p)])
    den = np.array([1.0, -(1 + p), p + g * (1 - p)])
    return num, den


@dataclass(frozen=True)
class LoopFit:
    """Result of :func:`fit_p_loop`.

    Attributes
    ----------
    loop_gain : float
        ``g`` of ``T = g D M / (1 + g D M)``.
    lag_pole : float
        ``p`` of ``D``.
    max_error : float
        Largest ``|T(f) - V(f)|`` over the band (dimensionless).
    f_max_hz : float
        Upper end of the band fitted [Hz].
    """

    loop_gain: float
    lag_pole: float
    max_error: float
    f_max_hz: float


def fit_p_loop(num, den, *, sample_period_s: float, f_max_hz: float = 10.0,
               n_freq: int = 200) -> LoopFit:
    """Fit the P-type loop ``g D M / (1 + g D M)`` to the velocity model ``num/den``.

    Minimises ``sum |T(f) - V(f)|^2`` over ``n_freq`` frequencies on
    ``(0, f_max_hz]`` with ``0 < g <= 4`` and ``0 <= p < 1``; reports the largest
    ``|T - V|`` there (NOTES.md 1.7 quotes 0.004 for the paper's Vx).

    Parameters
    ----------
    num, den : array_like
        The identified velocity model ``V``, ascending powers of z^-1.
    sample_period_s : float
        Sample period [s].
    f_max_hz : float
        Upper end of the band fitted [Hz].
    n_freq : int
        Frequencies on the band.

    Returns
    -------
    LoopFit
        ``g``, ``p`` and the largest error.
    """
    f = np.linspace(f_max_hz / n_freq, f_max_hz, n_freq)
    v = freqresp(num, den, f, sample_period_s)
    zi = np.exp(-2j * np.pi * f * sample_period_s)  # z^-1

    def loop(x):
        g, p = x
        return g * (1 - p) * zi ** 2 / (1 - (1 + p) * zi + (p + g * (1 - p)) * zi ** 2)

    def res(x):
        d = loop(x) - v
        return np.concatenate([d.real, d.imag])

    best = None
    for x0 in ((0.15, 0.6), (0.05, 0.3), (0.6, 0.9)):
        sol = scipy.optimize.least_squares(res, x0, bounds=([1e-6, 0.0], [4.0, 0.999]),
                                           xtol=1e-12, ftol=1e-12)
        if best is None or sol.cost < best.cost:
            best = sol
    g, p = (float(t) for t in best.x)
    err = float(np.max(np.abs(loop((g, p)) - v)))
    return LoopFit(g, p, err, float(f_max_hz))


def drive_model(inertia: InertiaEstimate, loop: LoopFit) -> DriveModel:
    """The profile's :class:`DriveModel` from the two estimates (with their fit figures).

    Parameters
    ----------
    inertia : InertiaEstimate
        The inertia estimate.
    loop : LoopFit
        The P-type loop fit.

    Returns
    -------
    DriveModel
        ``J`` [A s^2/rad], loop gain ``g``, lag pole ``p``, loop type ``"P"`` and the fit
        figures (r2, alignment, largest loop error, band).
    """
    return DriveModel(float(inertia.inertia_A_s2_per_rad), loop.loop_gain, loop.lag_pole, "P",
                      inertia_r2=inertia.r2, inertia_lag_samples=inertia.lag_samples,
                      loop_fit_max_error=loop.max_error, loop_fit_band_hz=loop.f_max_hz)
