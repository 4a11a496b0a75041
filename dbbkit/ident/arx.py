"""ARX identification of a velocity loop: least squares, order selection, residual tests.

Model (Ljung, *System Identification*, 2nd ed., Sect. 4.2; MATLAB ``arx`` convention)::

    y(t) + a1 y(t-1) + ... + a_na y(t-na) = b1 u(t-nk) + ... + b_nb u(t-nk-nb+1) + e(t)

``nk`` is the number of samples of pure input delay (MATLAB's ``nk``). The fitted
transfer function ``B/A`` is stored as coefficient lists in ascending powers of
``z^-1`` with the delay's ``nk`` leading zeros included (DESIGN.md convention):
``num_ = [0]*nk + [b1..b_nb]``, ``den_ = [1, a1..a_na]``. SIPPY's ``ARX_id`` calls the
same delay ``theta = nk - 1``.

Fit figures follow MATLAB's definitions: NRMSE fit ``100 (1 - |y - yhat| / |y - mean y|)``
for the one-step prediction (``fit_percent_prediction_``, MATLAB's ``Report.Fit.FitPercent``
for ARX) and for the free-run simulation (``fit_percent_simulation_``, MATLAB's
``compare``), the loss ``V = |e|^2 / N``, ``FPE = V (1 + d/N) / (1 - d/N)``,
``AIC = N log V + 2 d + N (log 2 pi + 1)`` and ``BIC = N log V + d log N + N (log 2 pi + 1)``
(MATLAB ``aic(sys, 'raw')``/``bic``), with ``d = na + nb`` parameters and ``N`` regression
rows. Several experiments are stacked row-wise; no regression row straddles two
experiments, and fits are pooled over experiments (the mean is taken per experiment).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.signal
import scipy.stats

from dbbkit.errors import IdentificationError, NotFittedError

#: Default order-selection grid (documented in docs/identification.md). It contains the
#: paper's Vx (na=7, nb=4, nk=3) and Vy (na=8, nb=2, nk=3).
DEFAULT_NA = tuple(range(1, 11))
DEFAULT_NB = tuple(range(1, 11))
DEFAULT_NK = tuple(range(0, 6))
#: Parsimony rule: the smallest model whose criterion is within this of the minimum.
#: For BIC a difference below 2 is "not worth more than a bare mention" (Kass & Raftery
#: 1995, J. Am. Stat. Assoc. 90:773, Sect. 3.2).
DEFAULT_PARSIMONY = 2.0
#: Each regression needs at least this many rows per parameter.
MIN_ROWS_PER_PARAMETER = 10


def _as_experiments(u, y) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Normalise ``u, y`` (arrays or sequences of arrays) to lists of 1-D float arrays."""
    def listify(x, name):
        if isinstance(x, np.ndarray) and x.ndim == 1:
            return [np.asarray(x, dtype=float)]
        if isinstance(x, np.ndarray) and x.ndim == 0:
            raise IdentificationError(f"'{name}' must be a 1-D signal, got a scalar", field=name)
        if isinstance(x, Sequence) and len(x) and np.ndim(x[0]) == 1:
            return [np.asarray(e, dtype=float) for e in x]
        arr = np.asarray(x, dtype=float)
        if arr.ndim != 1:
            raise IdentificationError(f"'{name}' must be 1-D or a list of 1-D experiments, "
                                      f"got shape {arr.shape}", field=name)
        return [arr]

    us, ys = listify(u, "u"), listify(y, "y")
    if len(us) != len(ys):
        raise IdentificationError(f"u has {len(us)} experiments but y has {len(ys)}")
    for k, (ue, ye) in enumerate(zip(us, ys)):
        if ue.shape != ye.shape:
            raise IdentificationError(f"experiment {k}: u has {ue.size} samples, y {ye.size}")
        if not (np.all(np.isfinite(ue)) and np.all(np.isfinite(ye))):
            raise IdentificationError(f"experiment {k}: u or y contains NaN or inf")
    return us, ys


def _regressor(u: np.ndarray, y: np.ndarray, na: int, nb: int, nk: int, n0: int
               ) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``t = n0 .. N-1`` of ``[-y(t-1)..-y(t-na), u(t-nk)..u(t-nk-nb+1)]`` and ``y(t)``."""
    n = y.size
    rows = n - n0
    phi = np.empty((rows, na + nb))
    for i in range(na):
        phi[:, i] = -y[n0 - 1 - i:n - 1 - i]
    for j in range(nb):
        lag = nk + j
        phi[:, na + j] = u[n0 - lag:n - lag]
    return phi, y[n0:]


def _check_orders(na: int, nb: int, nk: int) -> None:
    for name, val, lo in (("na", na, 0), ("nb", nb, 1), ("nk", nk, 0)):
        if not isinstance(val, (int, np.integer)) or isinstance(val, bool) or val < lo:
            raise IdentificationError(f"ARX order '{name}' must be an integer >= {lo}, "
                                      f"got {val!r}", field=name)


def _detrended(us, ys, detrend: bool):
    if not detrend:
        return us, ys, [0.0] * len(us), [0.0] * len(ys)
    umeans = [float(np.mean(e)) for e in us]
    ymeans = [float(np.mean(e)) for e in ys]
    return ([e - m for e, m in zip(us, umeans)], [e - m for e, m in zip(ys, ymeans)],
            umeans, ymeans)


def _check_excitation(us: list[np.ndarray], n_params: int, rows: int) -> None:
    if all(np.ptp(e) == 0.0 for e in us):
        raise IdentificationError(
            "the input (velocity command) is constant: ARX identification needs an exciting "
            "input such as a PRBS or chirp velocity command (test: prbs or chirp)", field="u")
    need = MIN_ROWS_PER_PARAMETER * n_params
    if rows < need:
        raise IdentificationError(
            f"too few samples for the orders: {rows} regression rows for {n_params} "
            f"parameters; need at least {need} (record a longer PRBS/chirp run or lower "
            f"na/nb)")


def nrmse_fit_percent(y: Sequence[np.ndarray], yhat: Sequence[np.ndarray]) -> float:
    """MATLAB's NRMSE fit ``100 (1 - |y - yhat| / |y - mean(y)|)`` pooled over experiments.

    Parameters
    ----------
    y : sequence of numpy.ndarray
        Measured outputs, one array per experiment.
    yhat : sequence of numpy.ndarray
        Model outputs, aligned with ``y`` (same unit).

    Returns
    -------
    float
        The fit [%]: 100 is perfect, 0 no better than the mean, negative worse.
    """
    num = sum(float(np.sum((a - b) ** 2)) for a, b in zip(y, yhat))
    den = sum(float(np.sum((a - np.mean(a)) ** 2)) for a in y)
    if den == 0.0:
        return float("nan")
    return 100.0 * (1.0 - np.sqrt(num / den))


def information_criteria(loss: float, n_rows: int, n_params: int) -> dict[str, float]:
    """FPE, AIC, BIC of a single-output model with loss ``V = |e|^2/N`` (MATLAB 'raw').

    Parameters
    ----------
    loss : float
        ``V``, mean squared one-step residual (the output's unit squared).
    n_rows : int
        ``N``, regression rows.
    n_params : int
        ``d``, estimated parameters.

    Returns
    -------
    dict of str to float
        ``fpe = V (1 + d/N) / (1 - d/N)`` (inf for ``d >= N``), ``aic = N ln V + 2 d + c``,
        ``bic = N ln V + d ln N + c`` with ``c = N (ln 2 pi + 1)`` (the Gaussian
        log-likelihood's constant).
    """
    n, d = n_rows, n_params
    logv = np.log(loss) if loss > 0 else -np.inf
    const = n * (np.log(2 * np.pi) + 1.0)
    fpe = loss * (1 + d / n) / (1 - d / n) if d < n else np.inf
    return {"fpe": float(fpe), "aic": float(n * logv + 2 * d + const),
            "bic": float(n * logv + d * np.log(n) + const)}


class ArxModel:
    """ARX estimator with the scikit-learn contract.

    Parameters
    ----------
    na, nb : int
        Number of denominator (``a``) and numerator (``b``) parameters.
    nk : int
        Input delay in samples (MATLAB's ``nk``).
    detrend : bool
        Remove each experiment's mean from ``u`` and ``y`` before fitting; the means
        are kept in ``u_offset_``/``y_offset_`` and restored by :meth:`predict`.

    Attributes
    ----------
    a_, b_ : ndarray
        Estimated ``a1..a_na`` and ``b1..b_nb``.
    num_, den_ : ndarray
        ``B`` (with ``nk`` leading zeros) and ``A = [1, a_]``, ascending powers of z^-1.
    coef_cov_ : ndarray
        Covariance of ``[a_, b_]`` (``V (Phi' Phi)^-1``).
    residual_rms_ : float
        RMS one-step prediction error on the estimation data.
    fit_percent_prediction_, fit_percent_simulation_ : float
        MATLAB NRMSE fits of the one-step prediction and of the free-run simulation.
    fit_percent_ : float
        Alias of ``fit_percent_simulation_`` (the figure recorded in the profile).
    loss_, fpe_, aic_, bic_ : float
        Loss ``V`` and the criteria of :func:`information_criteria`.
    n_rows_ : int
        Regression rows of the fit.
    sample_time_s_ : float
        Sample period given to :meth:`fit` [s].
    """

    _constraints = {"na": ">= 0 int", "nb": ">= 1 int", "nk": ">= 0 int", "detrend": "bool"}

    def __init__(self, *, na: int = 2, nb: int = 2, nk: int = 1, detrend: bool = False):
        self.na = na
        self.nb = nb
        self.nk = nk
        self.detrend = detrend

    def __repr__(self) -> str:
        return f"ArxModel(na={self.na}, nb={self.nb}, nk={self.nk}, detrend={self.detrend})"

    @property
    def n_params(self) -> int:
        """Estimated parameters, ``na + nb``."""
        return int(self.na + self.nb)

    @property
    def n0(self) -> int:
        """First sample that has a full regressor: ``max(na, nk + nb - 1)``."""
        return int(max(self.na, self.nk + self.nb - 1))

    def get_params(self) -> dict:
        """The constructor parameters (scikit-learn's ``get_params``).

        Returns
        -------
        dict
            ``na``, ``nb``, ``nk``, ``detrend``.
        """
        return {"na": self.na, "nb": self.nb, "nk": self.nk, "detrend": self.detrend}

    # ---- fitting -------------------------------------------------------------------
    def fit(self, u, y, *, sample_time_s: float = 1.0) -> "ArxModel":
        """Least-squares fit (QR via ``numpy.linalg.lstsq``) over one or more experiments.

        Parameters
        ----------
        u, y : array or sequence of arrays
            Input and output; a sequence means several experiments.
        sample_time_s : float
            Sample period [s]; used by :meth:`freqresp`.

        Returns
        -------
        ArxModel
            ``self``, fitted.

        Raises
        ------
        IdentificationError
            Bad orders, constant input, too few samples, or a rank-deficient regressor
            (input not persistently exciting for these orders).
        """
        _check_orders(self.na, self.nb, self.nk)
        if not (np.isfinite(sample_time_s) and sample_time_s > 0):
            raise IdentificationError(f"sample_time_s must be > 0, got {sample_time_s!r}",
                                      field="sample_time_s")
        us, ys = _as_experiments(u, y)
        us, ys, self.u_offset_, self.y_offset_ = _detrended(us, ys, self.detrend)
        n0 = self.n0
        blocks = [(_regressor(ue, ye, self.na, self.nb, self.nk, n0))
                  for ue, ye in zip(us, ys) if ye.size > n0]
        rows = sum(b[1].size for b in blocks)
        _check_excitation(us, self.n_params, rows)
        phi = np.vstack([b[0] for b in blocks])
        target = np.concatenate([b[1] for b in blocks])
        scale = np.sqrt(np.mean(phi ** 2, axis=0))
        if np.any(scale == 0.0):
            raise IdentificationError("a regressor column is identically zero: the input or "
                                      "output carries no signal for these orders")
        phis = phi / scale
        gram = phis.T @ phis
        ev = np.linalg.eigvalsh(gram)
        sv_ratio = np.sqrt(max(ev[0], 0.0) / ev[-1]) if ev[-1] > 0 else 0.0
        if sv_ratio < 1e-6:  # below the eigenvalue's resolution: ask the SVD
            sv = np.linalg.svd(phis, compute_uv=False)
            sv_ratio = sv[-1] / sv[0] if sv[0] > 0 else 0.0
        if sv_ratio < 1e-10:
            raise IdentificationError(
                f"the input is not exciting enough for na={self.na}, nb={self.nb}, "
                f"nk={self.nk} (regressor condition number "
                f"{1 / max(sv_ratio, 1e-300):.1e}); use a broadband velocity command (PRBS "
                "or chirp) or lower orders")
        if sv_ratio > 1e-6:
            # semi-normal equations with two steps of iterative refinement (Bjorck 1996,
            # Sect. 2.9): least-squares accuracy at a fraction of a QR's cost
            cho = scipy.linalg.cho_factor(gram)
            theta_s = scipy.linalg.cho_solve(cho, phis.T @ target)
            for _ in range(2):
                theta_s = theta_s + scipy.linalg.cho_solve(cho,
                                                           phis.T @ (target - phis @ theta_s))
        else:  # ill-conditioned: orthogonal factorisation
            theta_s = np.linalg.lstsq(phis, target, rcond=None)[0]
        theta = theta_s / scale
        resid = target - phi @ theta
        self.coef_ = theta
        self.a_ = theta[:self.na].copy()
        self.b_ = theta[self.na:].copy()
        self.den_ = np.concatenate([[1.0], self.a_])
        self.num_ = np.concatenate([np.zeros(self.nk), self.b_])
        self.n_rows_ = int(rows)
        self.loss_ = float(np.mean(resid ** 2))
        self.residual_rms_ = float(np.sqrt(self.loss_))
        dof = max(rows - self.n_params, 1)
        sigma2 = float(np.sum(resid ** 2)) / dof
        vs = np.linalg.pinv(gram)
        self.coef_cov_ = sigma2 * vs / np.outer(scale, scale)
        for key, val in information_criteria(self.loss_, rows, self.n_params).items():
            setattr(self, key + "_", val)
        self.sample_time_s_ = float(sample_time_s)
        # fits on the estimation data, from sample n0 on (initial conditions measured)
        yp = [self._predict_detrended(ue, ye)[n0:] for ue, ye in zip(us, ys) if ye.size > n0]
        ysim = [self._simulate_detrended(ue, ye)[n0:] for ue, ye in zip(us, ys)
                if ye.size > n0]
        ymeas = [ye[n0:] for ye in ys if ye.size > n0]
        self.fit_percent_prediction_ = nrmse_fit_percent(ymeas, yp)
        self.fit_percent_simulation_ = nrmse_fit_percent(ymeas, ysim)
        self.fit_percent_ = self.fit_percent_simulation_
        self._residuals = [ye - p for ye, p in zip(ymeas, yp)]
        self._inputs = [ue[n0:] for ue, ye in zip(us, ys) if ye.size > n0]
        return self

    def check_fitted(self) -> None:
        """Raise :class:`NotFittedError` unless :meth:`fit` has run."""
        if not hasattr(self, "coef_"):
            raise NotFittedError(f"this {self!r} is not fitted yet; call fit(u, y) first")

    # ---- use -----------------------------------------------------------------------
    def _predict_detrended(self, u: np.ndarray, y: np.ndarray) -> np.ndarray:
        # one-step predictor yhat = (1 - A) y + B u
        a_part = scipy.signal.lfilter(np.concatenate([[0.0], -self.a_]), [1.0], y)
        b_part = scipy.signal.lfilter(self.num_, [1.0], u)
        out = a_part + b_part
        out[:self.n0] = y[:self.n0]
        return out

    def _simulate_detrended(self, u: np.ndarray, y: np.ndarray | None) -> np.ndarray:
        if y is None or self.n0 == 0:
            return scipy.signal.lfilter(self.num_, self.den_, u)
        n0 = self.n0
        out = np.empty_like(u, dtype=float)
        out[:n0] = y[:n0]
        past_y = y[n0 - 1::-1][:self.na] if self.na else []
        past_u = u[n0 - 1::-1][:self.num_.size - 1] if self.num_.size > 1 else []
        zi = scipy.signal.lfiltic(self.num_, self.den_, past_y, past_u)
        out[n0:] = scipy.signal.lfilter(self.num_, self.den_, u[n0:], zi=zi)[0]
        return out

    def predict(self, u, y) -> np.ndarray | list[np.ndarray]:
        """One-step-ahead prediction of ``y`` from past ``y`` and ``u`` (same shapes as given).

        With ``detrend=True`` each given experiment's own means are removed first and the
        output mean is added back (the model describes deviations from the means).

        Parameters
        ----------
        u, y : array or sequence of arrays
            Input and measured output (one experiment, or a sequence of them).

        Returns
        -------
        numpy.ndarray or list of numpy.ndarray
            The prediction in the unit of ``y``; the first ``n0`` samples of each experiment
            are the measured ones.

        Raises
        ------
        NotFittedError
            Before :meth:`fit`.
        """
        self.check_fitted()
        single = isinstance(u, np.ndarray) and u.ndim == 1
        us, ys = _as_experiments(u, y)
        out = []
        for ue, ye in zip(us, ys):
            uo, yo = (float(np.mean(ue)), float(np.mean(ye))) if self.detrend else (0.0, 0.0)
            out.append(self._predict_detrended(ue - uo, ye - yo) + yo)
        return out[0] if single else out

    def simulate(self, u, y_init=None) -> np.ndarray:
        """Free-run simulation ``y = B/A u``.

        Parameters
        ----------
        u : array
            Input.
        y_init : array, optional
            Measured output; its first ``n0`` samples set the initial conditions (as for
            ``fit_percent_simulation_``). Without it the initial state is zero.
            With ``detrend=True`` the input mean is removed and the output mean added
            back (that of ``y_init``, else the steady state ``B(1)/A(1) mean(u)``).

        Returns
        -------
        numpy.ndarray
            The simulated output, ``u``'s length, in the unit of the fitted output.

        Raises
        ------
        NotFittedError
            Before :meth:`fit`.
        """
        self.check_fitted()
        u = np.asarray(u, dtype=float)
        yi = None if y_init is None else np.asarray(y_init, dtype=float)
        if not self.detrend:
            return self._simulate_detrended(u, yi)
        uo = float(np.mean(u))
        yo = float(np.mean(yi)) if yi is not None else \
            float(np.sum(self.num_) / np.sum(self.den_)) * uo
        return self._simulate_detrended(u - uo, None if yi is None else yi - yo) + yo

    def freqresp(self, f_hz) -> np.ndarray:
        """Complex frequency response ``B/A`` at ``f_hz`` [Hz].

        Parameters
        ----------
        f_hz : array_like
            Frequencies [Hz], below the Nyquist frequency ``1 / (2 sample_time_s)``.

        Returns
        -------
        numpy.ndarray of complex
            ``B(e^{-j w T}) / A(e^{-j w T})`` (output unit per input unit).

        Raises
        ------
        NotFittedError
            Before :meth:`fit`.
        """
        self.check_fitted()
        return freqresp(self.num_, self.den_, f_hz, self.sample_time_s_)

    def residuals(self) -> list[np.ndarray]:
        """One-step residuals on the estimation data, per experiment (from sample ``n0``).

        Returns
        -------
        list of numpy.ndarray
            One array per experiment, in the output's unit.

        Raises
        ------
        NotFittedError
            Before :meth:`fit`.
        """
        self.check_fitted()
        return [r.copy() for r in self._residuals]

    def residual_test(self, max_lag: int = 25) -> "ResidualTest":
        """Whiteness and independence tests of the estimation residuals (:func:`residual_test`).

        Parameters
        ----------
        max_lag : int
            Largest lag tested.

        Returns
        -------
        ResidualTest
            Autocorrelation and input cross-correlation with their 99 % bounds.

        Raises
        ------
        NotFittedError
            Before :meth:`fit`.
        """
        self.check_fitted()
        return residual_test(self._residuals, self._inputs, max_lag=max_lag)


def freqresp(num, den, f_hz, sample_time_s: float) -> np.ndarray:
    """Frequency response of ``num/den`` (ascending z^-1) at ``f_hz`` [Hz].

    Parameters
    ----------
    num, den : array_like
        Numerator and denominator coefficients, ascending powers of z^-1.
    f_hz : array_like
        Frequencies [Hz].
    sample_time_s : float
        Sample period ``T`` [s].

    Returns
    -------
    numpy.ndarray of complex
        ``num(e^{-j 2 pi f T}) / den(e^{-j 2 pi f T})``.
    """
    f = np.atleast_1d(np.asarray(f_hz, dtype=float))
    _, h = scipy.signal.freqz(num, den, worN=f, fs=1.0 / sample_time_s)
    return h


# ---- order selection --------------------------------------------------------------------
@dataclass(frozen=True)
class OrderCandidate:
    """One grid point of the order search: orders, loss and criteria.

    Attributes
    ----------
    na, nb, nk : int
        The ARX orders and delay [samples].
    n_params : int
        ``na + nb``.
    loss : float
        Mean squared one-step residual on the common rows (output unit squared).
    fpe, aic, bic : float
        Final prediction error, Akaike and Bayesian criteria (:func:`information_criteria`).
    """

    na: int
    nb: int
    nk: int
    n_params: int
    loss: float
    fpe: float
    aic: float
    bic: float


@dataclass(frozen=True)
class OrderSelection:
    """Result of :func:`select_order`: the chosen model, the whole table and why.

    Attributes
    ----------
    model : ArxModel
        The chosen orders refitted on all rows.
    na, nb, nk : int
        The chosen orders and delay [samples].
    criterion : str
        ``'bic'``, ``'aic'`` or ``'fpe'``.
    candidates : tuple of OrderCandidate
        Every grid point.
    best_by_criterion : (int, int, int)
        The orders with the minimum criterion (before the parsimony rule).
    reason : str
        Why these orders, in words (and a warning when one is at the grid's edge).
    """

    model: ArxModel
    na: int
    nb: int
    nk: int
    criterion: str
    candidates: tuple[OrderCandidate, ...]
    best_by_criterion: tuple[int, int, int]
    reason: str


def select_order(u, y, *, sample_time_s: float, na=DEFAULT_NA, nb=DEFAULT_NB, nk=DEFAULT_NK,
                 criterion: str = "bic", parsimony: float = DEFAULT_PARSIMONY,
                 detrend: bool = False) -> OrderSelection:
    """Choose ARX orders over a grid by an information criterion with a parsimony rule.

    Every ``(na, nb, nk)`` of the grid is fitted on the same regression rows (from
    ``max(na) + ... `` so that criteria are comparable, as MATLAB's ``arxstruc``); the
    criterion (``'bic'`` default, ``'aic'`` or ``'fpe'``) is computed; the model chosen
    is the one with the fewest parameters whose criterion lies within ``parsimony`` of
    the minimum (for ``'fpe'`` ``parsimony`` is relative: within ``parsimony`` percent),
    ties broken by the criterion. The loss is floored at ``1e-13 var(y)`` so that on
    noise-free data all exact models tie and the smallest exact one wins.
    The chosen orders are then refitted on all rows.

    Parameters
    ----------
    u, y : array or sequence of arrays
        Input and output (one experiment or several).
    sample_time_s : float
        Sample period [s].
    na, nb, nk : int or sequence of int
        The grid of each order (a single value fixes it).
    criterion : {'bic', 'aic', 'fpe'}
        The information criterion.
    parsimony : float
        Tolerance on the criterion for preferring fewer parameters (absolute for
        ``'bic'``/``'aic'``, percent for ``'fpe'``).
    detrend : bool
        Fit deviations from each experiment's means (:class:`ArxModel`).

    Returns
    -------
    OrderSelection
        The chosen model, the table and the reason.

    Raises
    ------
    IdentificationError
        Bad grid, constant input or too few samples (for the largest orders).
    """
    if criterion not in ("bic", "aic", "fpe"):
        raise IdentificationError(f"criterion must be 'bic', 'aic' or 'fpe', got {criterion!r}",
                                  field="criterion")
    na_g, nb_g, nk_g = (tuple(int(v) for v in np.atleast_1d(g)) for g in (na, nb, nk))
    if not na_g or not nb_g or not nk_g:
        raise IdentificationError("order grid is empty", field="orders")
    for a in na_g:
        for b in nb_g:
            for k in nk_g:
                _check_orders(a, b, k)
    us, ys = _as_experiments(u, y)
    us, ys, _, _ = _detrended(us, ys, detrend)
    na_max, ny_u = max(na_g), max(k + b - 1 for b in nb_g for k in nk_g)
    n0 = max(na_max, ny_u)
    max_params = na_max + max(nb_g)
    # one wide regressor: y lags 1..na_max and u lags 0..ny_u
    cols_y = na_max
    blocks = []
    for ue, ye in zip(us, ys):
        if ye.size <= n0:
            continue
        n = ye.size
        phi = np.empty((n - n0, cols_y + ny_u + 1))
        for i in range(cols_y):
            phi[:, i] = -ye[n0 - 1 - i:n - 1 - i]
        for lag in range(ny_u + 1):
            phi[:, cols_y + lag] = ue[n0 - lag:n - lag]
        blocks.append((phi, ye[n0:]))
    rows = sum(b[1].size for b in blocks)
    _check_excitation(us, max_params, rows)
    phi = np.vstack([b[0] for b in blocks])
    target = np.concatenate([b[1] for b in blocks])
    scale = np.sqrt(np.mean(phi ** 2, axis=0))
    scale[scale == 0] = 1.0
    phis = phi / scale
    gram = phis.T @ phis
    rhs = phis.T @ target
    yy = float(target @ target)
    floor = 1e-13 * max(float(np.var(target)), 1e-300)
    cands = []
    for a in na_g:
        for b in nb_g:
            for k in nk_g:
                idx = list(range(a)) + [cols_y + k + j for j in range(b)]
                g = gram[np.ix_(idx, idx)]
                r = rhs[idx]
                try:
                    th = np.linalg.solve(g, r)
                except np.linalg.LinAlgError:
                    continue
                if not np.all(np.isfinite(th)):
                    continue
                loss = max((yy - float(r @ th)) / rows, floor)
                ic = information_criteria(loss, rows, a + b)
                cands.append(OrderCandidate(a, b, k, a + b, loss, ic["fpe"], ic["aic"],
                                            ic["bic"]))
    if not cands:
        raise IdentificationError("no order of the grid could be fitted: the input is not "
                                  "exciting (use a PRBS or chirp velocity command)")
    vals = np.array([getattr(c, criterion) for c in cands])
    ibest = int(np.argmin(vals))
    best = cands[ibest]
    if criterion == "fpe":
        ok = vals <= vals[ibest] * (1 + parsimony / 100.0)
        tol_txt = f"within {parsimony:g} % of the minimum FPE"
    else:
        ok = vals <= vals[ibest] + parsimony
        tol_txt = f"within {parsimony:g} of the minimum {criterion.upper()}"
    admissible = [(c.n_params, getattr(c, criterion), c) for c, o in zip(cands, ok) if o]
    admissible.sort(key=lambda t: (t[0], t[1]))
    chosen = admissible[0][2]
    model = ArxModel(na=chosen.na, nb=chosen.nb, nk=chosen.nk, detrend=detrend).fit(
        u, y, sample_time_s=sample_time_s)
    if (chosen.na, chosen.nb, chosen.nk) == (best.na, best.nb, best.nk):
        reason = (f"na={chosen.na}, nb={chosen.nb}, nk={chosen.nk} has the minimum "
                  f"{criterion.upper()} ({getattr(best, criterion):.1f}) of {len(cands)} "
                  f"candidates and no smaller model is {tol_txt}")
    else:
        reason = (f"na={chosen.na}, nb={chosen.nb}, nk={chosen.nk} ({chosen.n_params} "
                  f"parameters) is the smallest model {tol_txt} "
                  f"({getattr(chosen, criterion):.1f} vs {getattr(best, criterion):.1f} for "
                  f"na={best.na}, nb={best.nb}, nk={best.nk}, {best.n_params} parameters) "
                  f"among {len(cands)} candidates")
    edge = [f"{k}={v}" for k, v, g in (("na", chosen.na, na_g), ("nb", chosen.nb, nb_g),
                                       ("nk", chosen.nk, nk_g)) if len(g) > 1 and v == max(g)]
    if edge:
        reason += (f"; {', '.join(edge)} is at the upper edge of the grid (output noise makes "
                   "an ARX model absorb a noise model with extra orders; a larger grid may "
                   "score better)")
    return OrderSelection(model, chosen.na, chosen.nb, chosen.nk, criterion, tuple(cands),
                          (best.na, best.nb, best.nk), reason)


# ---- residual analysis ------------------------------------------------------------------
@dataclass(frozen=True)
class ResidualTest:
    """Residual autocorrelation and input cross-correlation with 99 % bounds.

    Attributes
    ----------
    lags : numpy.ndarray
        ``0..max_lag`` for :attr:`acf`.
    acf : numpy.ndarray
        Normalised autocorrelation of the residuals (``acf[0] == 1``).
    ccf_lags : numpy.ndarray
        ``-max_lag..max_lag``; positive lag ``k`` correlates ``e(t)`` with ``u(t-k)``.
    ccf : numpy.ndarray
        Normalised cross-correlation residual/input.
    bound : float
        99 % confidence bound ``z_0.995 / sqrt(N)`` under the hypothesis (Ljung 2nd ed.,
        Sect. 16.6; MATLAB ``resid``).
    n : int
        ``N``, residual samples pooled over the experiments.
    acf_outside, ccf_outside : int
        Lags (``acf``: 1..max_lag) outside the bound.
    acf_allowed, ccf_allowed : int
        Largest count consistent with the hypothesis: the 95th percentile of
        ``Binomial(n_lags, 0.01)``.
    white, independent : bool
        Verdicts: residuals white / uncorrelated with the input.
    ljung_box_p : float
        Ljung-Box portmanteau p-value on lags 1..max_lag.
    verdict : str
        Both verdicts in words, with the counts.
    """

    lags: np.ndarray
    acf: np.ndarray
    ccf_lags: np.ndarray
    ccf: np.ndarray
    bound: float
    n: int
    acf_outside: int
    ccf_outside: int
    acf_allowed: int
    ccf_allowed: int
    white: bool
    independent: bool
    ljung_box_p: float
    verdict: str = field(default="")


def _xcorr_sum(a: np.ndarray, b: np.ndarray, max_lag: int) -> np.ndarray:
    """``sum_t a(t) b(t-k)`` for ``k = -max_lag..max_lag``."""
    n = a.size
    nfft = 1 << int(np.ceil(np.log2(2 * n + 1)))
    c = np.fft.irfft(np.fft.rfft(a, nfft) * np.conj(np.fft.rfft(b, nfft)), nfft)
    pos = c[:max_lag + 1]
    neg = c[nfft - max_lag:] if max_lag else c[:0]
    return np.concatenate([neg, pos])


def residual_test(residuals, inputs, *, max_lag: int = 25,
                  confidence: float = 0.99) -> ResidualTest:
    """Autocorrelation of residuals and cross-correlation with the input (Ljung Sect. 16.6).

    Parameters
    ----------
    residuals, inputs : array or sequence of arrays
        Per experiment, aligned.
    max_lag : int
        Largest lag (MATLAB ``resid`` default 25).
    confidence : float
        Two-sided confidence of the bound (0.99).

    Returns
    -------
    ResidualTest
        The correlations, bounds and verdicts.
    """
    es, us = _as_experiments(inputs, residuals)[::-1]
    n = sum(e.size for e in es)
    max_lag = int(min(max_lag, max(1, min(e.size for e in es) - 1)))
    ree = sum(_xcorr_sum(e, e, max_lag) for e in es)
    uu0 = sum(float(np.sum((u - u.mean()) ** 2)) for u in us)
    reu = sum(_xcorr_sum(e, u - u.mean(), max_lag) for e, u in zip(es, us))
    e0 = ree[max_lag]
    acf = ree[max_lag:] / e0 if e0 > 0 else np.zeros(max_lag + 1)
    ccf = reu / np.sqrt(e0 * uu0) if e0 > 0 and uu0 > 0 else np.zeros(2 * max_lag + 1)
    z = float(scipy.stats.norm.ppf(0.5 + confidence / 2))
    bound = z / np.sqrt(n)
    acf_out = int(np.sum(np.abs(acf[1:]) > bound))
    ccf_out = int(np.sum(np.abs(ccf) > bound))
    alpha = 1 - confidence
    acf_allowed = int(scipy.stats.binom.ppf(0.95, max_lag, alpha))
    ccf_allowed = int(scipy.stats.binom.ppf(0.95, 2 * max_lag + 1, alpha))
    k = np.arange(1, max_lag + 1)
    q = n * (n + 2) * float(np.sum(acf[1:] ** 2 / (n - k)))
    p = float(scipy.stats.chi2.sf(q, max_lag))
    white = acf_out <= acf_allowed
    indep = ccf_out <= ccf_allowed
    verdict = (f"residuals {'white' if white else 'NOT white'} ({acf_out}/{max_lag} ACF lags "
               f"outside the {confidence:.0%} bound, {acf_allowed} allowed); "
               f"{'uncorrelated with' if indep else 'CORRELATED with'} the input "
               f"({ccf_out}/{2 * max_lag + 1} CCF lags outside, {ccf_allowed} allowed)")
    return ResidualTest(np.arange(max_lag + 1), acf, np.arange(-max_lag, max_lag + 1), ccf,
                        float(bound), int(n), acf_out, ccf_out, acf_allowed, ccf_allowed,
                        bool(white), bool(indep), p, verdict)


# ---- nonparametric estimate -------------------------------------------------------------
@dataclass(frozen=True)
class H1Estimate:
    """Welch H1 estimate ``G = S_uy / S_uu`` and the magnitude-squared coherence.

    Attributes
    ----------
    f_hz : numpy.ndarray
        Frequencies [Hz].
    h : numpy.ndarray of complex
        The frequency response (output unit per input unit).
    coherence : numpy.ndarray
        ``gamma^2`` in [0, 1].
    nperseg : int
        Samples per Welch segment.
    n_segments : int
        Segments averaged over all experiments.
    """

    f_hz: np.ndarray
    h: np.ndarray
    coherence: np.ndarray
    nperseg: int
    n_segments: int


def h1_estimate(u, y, *, sample_time_s: float, nperseg: int | None = None) -> H1Estimate:
    """Nonparametric frequency response by Welch averaging (Bendat & Piersol, Sect. 9.1).

    ``H1 = S_uy / S_uu`` (cross-spectrum over input auto-spectrum; unbiased by output
    noise), ``gamma^2 = |S_uy|^2 / (S_uu S_yy)``. Hann window, 50 % overlap; several
    experiments are averaged spectrum-wise, weighted by their segment counts.
    ``nperseg`` defaults to ``min(1024, shortest experiment // 4)``.

    Parameters
    ----------
    u, y : array or sequence of arrays
        Input and output (one experiment or several).
    sample_time_s : float
        Sample period [s].
    nperseg : int, optional
        Samples per segment.

    Returns
    -------
    H1Estimate
        Response and coherence from 0 to the Nyquist frequency.
    """
    us, ys = _as_experiments(u, y)
    if nperseg is None:
        nperseg = int(min(1024, min(e.size for e in us) // 4))
    if nperseg < 16:
        raise IdentificationError("too few samples for a spectral estimate (need >= 64)")
    fs = 1.0 / sample_time_s
    suu = syy = suy = 0.0
    nseg_total = 0
    f = None
    for ue, ye in zip(us, ys):
        if ue.size < nperseg:
            continue
        nseg = 1 + (ue.size - nperseg) // (nperseg // 2)
        kw = dict(fs=fs, nperseg=nperseg, window="hann", detrend="constant")
        f, puu = scipy.signal.welch(ue, **kw)
        _, pyy = scipy.signal.welch(ye, **kw)
        _, puy = scipy.signal.csd(ue, ye, **kw)
        suu = suu + nseg * puu
        syy = syy + nseg * pyy
        suy = suy + nseg * puy
        nseg_total += nseg
    with np.errstate(divide="ignore", invalid="ignore"):
        h = suy / suu
        coh = np.abs(suy) ** 2 / (suu * syy)
    return H1Estimate(f, h, np.nan_to_num(coh), int(nperseg), int(nseg_total))


@dataclass(frozen=True)
class FrequencyBand:
    """Pointwise 95 % band of a model's frequency response from its parameter covariance.

    Attributes
    ----------
    f_hz : numpy.ndarray
        Frequencies [Hz].
    mag_db_lo, mag_db_hi : numpy.ndarray
        2.5 and 97.5 percentiles of the magnitude over the draws [dB].
    phase_deg_lo, phase_deg_hi : numpy.ndarray
        2.5 and 97.5 percentiles of the phase [deg].
    rel_halfwidth : numpy.ndarray
        Half the width of the magnitude band relative to the nominal magnitude.
    n_draws : int
        Gaussian parameter draws used.
    """

    f_hz: np.ndarray
    mag_db_lo: np.ndarray
    mag_db_hi: np.ndarray
    phase_deg_lo: np.ndarray
    phase_deg_hi: np.ndarray
    rel_halfwidth: np.ndarray
    n_draws: int


def draw_parameters(num, den, nk: int, coef_cov, n_draws: int, *, seed: int = 0
                    ) -> list[tuple[np.ndarray, np.ndarray]]:
    """Gaussian draws ``(num, den)`` of an ARX model from its parameter covariance.

    Parameters are ``[a_1..a_na, b_1..b_nb]`` (``den[1:]`` and ``num[nk:nk+nb]``, the
    order of :attr:`ArxModel.coef_cov_`); draws whose denominator is unstable are redrawn
    (at most ``10 n_draws`` tries; the truncation is negligible for a well-determined fit).

    Parameters
    ----------
    num, den : array_like
        The model, ascending powers of z^-1 (``num`` with ``nk`` leading zeros).
    nk : int
        Input delay [samples].
    coef_cov : array_like
        Covariance of ``[a_1..a_na, b_1..b_nb]``.
    n_draws : int
        Draws wanted.
    seed : int
        Seed of the random generator.

    Returns
    -------
    list of (numpy.ndarray, numpy.ndarray)
        Up to ``n_draws`` stable ``(num, den)`` pairs.
    """
    num = np.asarray(num, float)
    den = np.asarray(den, float)
    cov = np.asarray(coef_cov, float)
    na = den.size - 1
    nb = cov.shape[0] - na
    theta0 = np.concatenate([den[1:], num[nk:nk + nb]])
    rng = np.random.default_rng(seed)
    # eigen-decomposition tolerates a covariance that is only semi-definite
    w, vecs = np.linalg.eigh(0.5 * (cov + cov.T))
    root = vecs * np.sqrt(np.clip(w, 0.0, None))
    out: list[tuple[np.ndarray, np.ndarray]] = []
    tries = 0
    while len(out) < n_draws and tries < 10 * n_draws:
        tries += 1
        th = theta0 + root @ rng.standard_normal(theta0.size)
        d = np.concatenate([[1.0], th[:na]])
        if na and np.max(np.abs(np.roots(d))) >= 1.0:
            continue
        nn = num.copy()
        nn[nk:nk + nb] = th[na:]
        out.append((nn, d))
    return out


def frequency_band(num, den, nk: int, coef_cov, f_hz, sample_time_s: float, *,
                   n_draws: int = 400, seed: int = 0) -> FrequencyBand:
    """95 % band of ``num/den`` at ``f_hz`` [Hz] by Monte Carlo over the parameter
    covariance (Ljung 1999, Sect. 9.4: the covariance of the estimate carries over to
    the frequency response; Monte Carlo avoids the linearisation).

    Parameters
    ----------
    num, den : array_like
        The model, ascending powers of z^-1.
    nk : int
        Input delay [samples].
    coef_cov : array_like
        Covariance of ``[a_1..a_na, b_1..b_nb]``.
    f_hz : array_like
        Frequencies [Hz].
    sample_time_s : float
        Sample period [s].
    n_draws : int
        Monte Carlo draws.
    seed : int
        Seed of the random generator.

    Returns
    -------
    FrequencyBand
        The band at ``f_hz``.
    """
    f = np.atleast_1d(np.asarray(f_hz, float))
    h0 = freqresp(num, den, f, sample_time_s)
    draws = draw_parameters(num, den, nk, coef_cov, n_draws, seed=seed)
    if not draws:
        z = np.zeros(f.size)
        m = 20 * np.log10(np.abs(h0))
        p = np.degrees(np.unwrap(np.angle(h0)))
        return FrequencyBand(f, m, m, p, p, z, 0)
    hs = np.array([freqresp(n, d, f, sample_time_s) for n, d in draws])
    mag = 20 * np.log10(np.abs(hs))
    # phase relative to the nominal model, so that unwrapping never jumps between draws
    dph = np.degrees(np.angle(hs / h0))
    ph0 = np.degrees(np.unwrap(np.angle(h0)))
    lo, hi = np.percentile(mag, [2.5, 97.5], axis=0)
    plo, phi = np.percentile(dph, [2.5, 97.5], axis=0)
    rel = 0.5 * (10 ** (hi / 20) - 10 ** (lo / 20)) / np.abs(h0)
    return FrequencyBand(f, lo, hi, ph0 + plo, ph0 + phi, rel, len(draws))
