"""Residual noise model of a circular test: an autoregressive (AR) process.

The residual of the diagnosis fit is not white: servo noise, unmodelled dynamics and
quantisation leave it correlated over many samples (a correlation of 0.95 from one
millisecond to the next is common), and every test that treats it as white is too
confident by the square root of the correlation time. dbbkit models the residual
``e_t`` of each direction as one stationary AR(p) process,

.. math:: e_t = \\sum_{k=1}^{p} \\varphi_k e_{t-k} + w_t, \\qquad w_t \\sim N(0, \\sigma_w^2),

fitted by Yule-Walker (Levinson-Durbin recursion) on the autocovariance pooled over
the directions, with the samples excluded from the fit (reversal spikes) left out of
every lag product; the order ``p <= MAX_ORDER`` minimises the BIC
``N ln sigma_p^2 + p ln N`` [1]_ [2]_. From the model:

* the **covariance of least-squares coefficients** (a sandwich with the model
  covariance ``Sigma = sigma_w^2 L^-1 L^-T``, ``L`` the AR whitening filter):
  ``Cov(b) = (X'X)^-1 X' Sigma X (X'X)^-1``; ``X' Sigma X = sigma_w^2 Z'Z`` with
  ``Z = L^-T X``, one backward all-pole filter of the design's columns
  (:meth:`NoiseModel.coefficient_covariance`);
* the **integrated correlation time** ``tau = S(0) / gamma(0)`` [samples], so that a
  mean of ``n`` samples has the variance of ``n / tau`` independent ones (the effective
  sample size ``n_eff = n / tau``);
* **replicates** of the noise for the AR-sieve bootstrap [3]_: innovations resampled with
  replacement from the fitted ones and filtered by ``1 / L`` (:meth:`NoiseModel.simulate`).

References
----------
.. [1] Brockwell, P. J., Davis, R. A. (1991). Time Series: Theory and Methods, 2nd ed.,
   Springer, sections 8.1-8.2 (Yule-Walker, Durbin-Levinson) and 9.3 (order selection).
.. [2] Schwarz, G. (1978). Estimating the dimension of a model. Ann. Statist. 6, 461-464.
.. [3] Buehlmann, P. (1997). Sieve bootstrap for time series. Bernoulli 3, 123-148.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

MAX_ORDER = 8


@dataclass(frozen=True)
class NoiseModel:
    """A fitted AR(p) noise model (module docstring); the residual's unit is µm.

    Attributes
    ----------
    phi : numpy.ndarray
        AR coefficients ``phi_1..phi_p`` (empty for white noise).
    innovation_sigma_um : float
        Standard deviation of the innovations ``w_t`` [µm].
    sigma_um : float
        Marginal standard deviation of the process, ``sqrt(gamma(0))`` [µm].
    n : int
        Samples the fit used (those kept).
    innovations : numpy.ndarray
        Fitted innovations [µm], resampled by :meth:`simulate`.
    """

    phi: np.ndarray
    innovation_sigma_um: float
    sigma_um: float
    n: int
    innovations: np.ndarray

    @property
    def order(self) -> int:
        """The AR order ``p``."""
        return int(self.phi.size)

    @property
    def filter_a(self) -> np.ndarray:
        """Denominator ``[1, -phi_1, ..., -phi_p]`` of the all-pole colouring filter."""
        return np.concatenate([[1.0], -self.phi])

    @property
    def correlation_time(self) -> float:
        """Integrated correlation time ``tau = S(0) / gamma(0)`` [samples] (>= small)."""
        if self.sigma_um <= 0:
            return 1.0
        s0 = self.innovation_sigma_um ** 2 / max(1.0 - float(self.phi.sum()), 1e-6) ** 2
        return float(max(s0 / self.sigma_um ** 2, 1e-3))

    def effective_samples(self, n: int) -> float:
        """Effective number of independent samples of a mean of ``n`` consecutive ones.

        ``n / tau`` with ``tau`` the integrated correlation time (at least 1).

        Parameters
        ----------
        n : int
            Consecutive samples averaged.

        Returns
        -------
        float
            ``n_eff``, at least 1.
        """
        return float(max(1.0, n / max(self.correlation_time, 1.0)))

    def spectrum(self, freq_cycles_per_sample: np.ndarray) -> np.ndarray:
        """Two-sided power spectral density ``S(f) = sigma_w^2 / |1 - sum phi_k e^{-2 pi i f k}|^2``.

        Parameters
        ----------
        freq_cycles_per_sample : array_like
            Frequencies [cycles/sample] (0.5 is the Nyquist frequency).

        Returns
        -------
        numpy.ndarray
            ``S(f)`` [µm^2 per cycle/sample].
        """
        f = np.asarray(freq_cycles_per_sample, float)
        k = np.arange(1, self.order + 1)
        z = np.exp(-2j * np.pi * np.outer(f, k))
        den = np.abs(1.0 - z @ self.phi) ** 2 if self.order else np.ones(f.size)
        return self.innovation_sigma_um ** 2 / den

    def coefficient_covariance(self, blocks: Sequence[np.ndarray],
                               angles_rad: Sequence[np.ndarray] | None = None) -> np.ndarray:
        """``X' Sigma X`` of a design given per independent run (rows in time order).

        ``Sigma`` is the covariance of the modelled noise (module docstring), computed as
        ``sigma_w^2 sum_d Z_d' Z_d`` with ``Z_d = L^-T X_d`` (one backward all-pole filter).

        With ``angles_rad`` (the polar angle of each row) the noise is taken to be in
        the **axes**, ``r = e_x cos t + e_y sin t`` with ``e_x``, ``e_y`` independent
        processes of this model: ``Sigma_ts = gamma(t - s) cos(t_t - t_s)``, so
        ``X' Sigma X = (X cos t)' Gamma (X cos t) + (X sin t)' Gamma (X sin t)``. Its
        spectrum is the model's shifted by the revolution frequency, which the residual
        cannot show (the fit removes the residual's content at that frequency).

        Parameters
        ----------
        blocks : sequence of numpy.ndarray
            One design matrix ``(n_d, p)`` per direction, rows in time order, the rows
            excluded from the fit set to zero (so they carry no weight).
        angles_rad : sequence of numpy.ndarray, optional
            Polar angle of each row of each block [rad]; given, the noise is in the axes.

        Returns
        -------
        numpy.ndarray
            ``(p, p)`` matrix ``X' Sigma X`` [µm^2 times the squared unit of the design]; the
            sandwich ``(X'X)^-1 X' Sigma X (X'X)^-1`` is the coefficients' covariance.
        """
        if angles_rad is not None:
            # both projections filtered in one pass (side by side), then each one's Gram
            both = [np.hstack([x * np.cos(a)[:, None], x * np.sin(a)[:, None]])
                    for x, a in zip(blocks, angles_rad)]
            g = self.coefficient_covariance(both)
            k = g.shape[0] // 2
            return g[:k, :k] + g[k:, k:]
        a = self.filter_a
        out = None
        for x in blocks:
            # columns as rows, time reversed: the backward filter, then their Gram matrix
            z = _allpole_rows(a, x.T[:, ::-1]) if self.order else x.T
            g = z @ z.T
            out = g if out is None else out + g
        return self.innovation_sigma_um ** 2 * out

    def coefficient_covariances(self, blocks: Sequence[np.ndarray] | None = None,
                                angles_rad: Sequence[np.ndarray] | None = None, *,
                                basis: Sequence[tuple[np.ndarray, np.ndarray]] | None = None
                                ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`coefficient_covariance` for the noise in the radius and in the axes at
        once (one filter pass over the columns, their projections and the design).

        Parameters
        ----------
        blocks : sequence of array
            One design ``(n_d, p)`` per direction, excluded rows set to zero.
        angles_rad : sequence of array
            The polar angle of each row [rad].
        basis : sequence of (rows, mix) pairs, optional
            Instead of ``blocks`` and ``angles_rad``: per direction, rows ``B`` ``(m,
            n_d)`` **in reversed time order** and a matrix ``mix`` ``(3 p, m)`` with
            ``[X, X cos t, X sin t]' = mix B`` (time reversed): the design's columns and
            their projections as combinations of fewer rows (the products of harmonics
            are harmonics). The filter is linear, so only ``B`` is filtered:
            ``Z = mix L^-T B``, the same matrices up to rounding.

        Returns
        -------
        radial, axial : array
            ``X' Sigma X`` with the noise in the radius, and in the axes.
        """
        radial = axial = None
        if basis is not None:
            for rows, mix in basis:
                k = mix.shape[0] // 3
                z = _allpole_rows(self.filter_a, rows) if self.order else rows
                g = mix @ (z @ z.T) @ mix.T
                g_r = g[:k, :k]
                g_a = g[k:2 * k, k:2 * k] + g[2 * k:, 2 * k:]
                radial = g_r if radial is None else radial + g_r
                axial = g_a if axial is None else axial + g_a
            w = self.innovation_sigma_um ** 2
            return w * radial, w * axial
        for x, a in zip(blocks, angles_rad):
            k = x.shape[1]
            rows = np.vstack([x.T, x.T * np.cos(a), x.T * np.sin(a)])
            z = _allpole_rows(self.filter_a, rows[:, ::-1]) if self.order else rows
            g_r = z[:k] @ z[:k].T
            g_a = z[k:2 * k] @ z[k:2 * k].T + z[2 * k:] @ z[2 * k:].T
            radial = g_r if radial is None else radial + g_r
            axial = g_a if axial is None else axial + g_a
        w = self.innovation_sigma_um ** 2
        return w * radial, w * axial

    def simulate(self, rng: np.random.Generator, n: int, replicates: int) -> np.ndarray:
        """AR-sieve bootstrap noise (Buehlmann 1997): resampled, centred innovations filtered by
        the AR model after a burn-in of about ``5 tau`` samples.

        Parameters
        ----------
        rng : numpy.random.Generator
            Source of the resampling indices.
        n : int
            Samples per replicate.
        replicates : int
            Replicates drawn.

        Returns
        -------
        numpy.ndarray
            Noise of shape ``(replicates, n)`` [µm].
        """
        return self.replicate_noise(rng, n, replicates).block(0, n)

    def replicate_noise(self, rng: np.random.Generator, n: int, replicates: int
                        ) -> ReplicateNoise:
        """The replicates of :meth:`simulate` (the same draws from ``rng``, the same
        values), held compactly and read a block of samples at a time.

        White noise (order 0) keeps only the resampling indices (4 bytes a sample) and
        gathers a block's innovations when asked; an AR model filters the draws at once
        (as :meth:`simulate` does) and keeps the filtered noise.

        Parameters
        ----------
        rng : numpy.random.Generator
            Source of the resampling indices (drawn now, in :meth:`simulate`'s order).
        n : int
            Samples per replicate.
        replicates : int
            Replicates drawn.

        Returns
        -------
        ReplicateNoise
            The replicates, ``(replicates, n)`` [µm] when read.
        """
        burn = int(min(5 * max(self.correlation_time, 1.0) + 5 * self.order, 20000))
        w = self.innovations - self.innovations.mean()
        if w.size < 2:
            w = np.array([-1.0, 1.0]) * self.innovation_sigma_um
        total = n + burn
        # every index at once: the generator's stream is the same whether the indices are
        # drawn at once or row block by row block, and int32 draws equal int64 ones
        idx_dtype = np.int32 if w.size < 2 ** 31 else np.int64
        idx = rng.integers(0, w.size, size=(replicates, total), dtype=idx_dtype)
        if not self.order:
            return ReplicateNoise(w, idx, burn, None)
        # filtered a few replicates at a time, the innovations gathered straight into the
        # filter's buffer; when one pass takes them all, the burn-in is cut by a view
        step = max(1, CHUNK_SAMPLES * 4 // total)
        if step >= replicates:
            return ReplicateNoise(w, None, 0, _allpole_rows(self.filter_a, w, take=idx)[:, burn:])
        out = np.empty((replicates, n))
        for r0 in range(0, replicates, step):
            draw = _allpole_rows(self.filter_a, w, take=idx[r0:r0 + step])
            out[r0:r0 + step] = draw[:, burn:]
        return ReplicateNoise(w, None, 0, out)


@dataclass(frozen=True, eq=False)
class ReplicateNoise:
    """Bootstrap noise replicates of :meth:`NoiseModel.replicate_noise`, read by blocks.

    Attributes
    ----------
    innovations : numpy.ndarray
        The centred innovations resampled [µm].
    indices : numpy.ndarray or None
        White noise: the resampling indices, ``(replicates, burn + n)``; else None.
    burn : int
        Burn-in samples at the start of each row of ``indices``.
    filtered : numpy.ndarray or None
        An AR model: the filtered replicates ``(replicates, n)`` [µm]; else None.
    """

    innovations: np.ndarray
    indices: np.ndarray | None
    burn: int
    filtered: np.ndarray | None

    @property
    def shape(self) -> tuple[int, int]:
        """``(replicates, n)``."""
        if self.filtered is not None:
            return self.filtered.shape
        return self.indices.shape[0], self.indices.shape[1] - self.burn

    def block(self, start: int, stop: int, out: np.ndarray | None = None) -> np.ndarray:
        """Samples ``start:stop`` of every replicate.

        Parameters
        ----------
        start, stop : int
            The sample range.
        out : numpy.ndarray, optional
            Where to write them, ``(replicates, stop - start)``.

        Returns
        -------
        numpy.ndarray
            ``(replicates, stop - start)`` [µm] (``out`` when given).
        """
        if self.filtered is not None:
            if out is None:
                return self.filtered[:, start:stop].copy()
            np.copyto(out, self.filtered[:, start:stop])
            return out
        idx = self.indices[:, self.burn + start:self.burn + stop]
        if out is None:
            return self.innovations[idx]
        return np.take(self.innovations, idx, out=out, mode="clip")  # indices are in range

    def rows_block(self, rows: np.ndarray, start: int, stop: int) -> np.ndarray:
        """Samples ``start:stop`` of the replicates ``rows``.

        Parameters
        ----------
        rows : numpy.ndarray of int
            Replicate indices.
        start, stop : int
            The sample range.

        Returns
        -------
        numpy.ndarray
            ``(rows.size, stop - start)`` [µm].
        """
        if self.filtered is not None:
            return self.filtered[rows, start:stop]
        return self.innovations[self.indices[rows, self.burn + start:self.burn + stop]]

    def columns(self, cols: np.ndarray) -> np.ndarray:
        """The samples at the indices ``cols`` of every replicate.

        Parameters
        ----------
        cols : numpy.ndarray of int
            Sample indices in ``[0, n)``.

        Returns
        -------
        numpy.ndarray
            ``(replicates, cols.size)`` [µm].
        """
        cols = np.asarray(cols)
        if self.filtered is not None:
            return self.filtered[:, cols]
        return self.innovations[self.indices[:, self.burn + cols]]


def _autocovariance(segments: Sequence[tuple[np.ndarray, np.ndarray]], max_lag: int
                    ) -> tuple[np.ndarray, int]:
    """Autocovariance pooled over segments ``(e, keep)``; lag products need both samples kept."""
    num = np.zeros(max_lag + 1)
    den = np.zeros(max_lag + 1)
    total = 0
    for e, keep in segments:
        e = np.where(keep, e, 0.0)
        m = keep.astype(float)
        total += int(keep.sum())
        n = e.size
        for k in range(min(max_lag, n - 1) + 1):
            num[k] += float(e[:n - k] @ e[k:])
            den[k] += float(m[:n - k] @ m[k:])
    gamma = np.where(den > 0, num / np.maximum(den, 1.0), 0.0)
    return gamma, total


def fit_ar(segments: Sequence[tuple[np.ndarray, np.ndarray]], *, max_order: int = MAX_ORDER,
           innovations: bool = True) -> NoiseModel:
    """Fit the AR noise model to residual segments (module docstring).

    Parameters
    ----------
    segments : sequence of (residual_um, keep) pairs
        One pair per independent run (direction), samples in time order; ``keep`` is
        a bool mask of the samples that belong to the noise (False = excluded).
    max_order : int
        Largest AR order tried (BIC chooses).
    innovations : bool
        Keep the fitted innovations (for :meth:`NoiseModel.simulate`); without them the
        model still gives spectra, correlation times and covariances.

    Returns
    -------
    NoiseModel
        The order minimising the BIC up to ``min(max_order, n // 10)``; a zero-variance
        residual gives an order-0 model with zero sigmas.
    """
    segments = [(np.asarray(e, float), np.asarray(k, bool)) for e, k in segments]
    kept = [e[k] for e, k in segments]
    mean = float(np.concatenate(kept).mean()) if any(x.size for x in kept) else 0.0
    centred = [(e - mean, k) for e, k in segments]
    gamma, n = _autocovariance(centred, max_order)
    n = max(n, 1)
    g0 = float(gamma[0])
    if g0 <= 0:
        return NoiseModel(np.zeros(0), 0.0, 0.0, n, np.zeros(1))
    # Levinson-Durbin: phi of every order, innovation variance v_p
    best_phi, best_v, best_bic = np.zeros(0), g0, n * np.log(g0)
    phi = np.zeros(0)
    v = g0
    p_max = int(min(max_order, max(0, n // 10)))
    for p in range(1, p_max + 1):
        k = (gamma[p] - float(phi @ gamma[p - 1:0:-1])) / v if p > 1 else gamma[1] / v
        if not np.isfinite(k) or abs(k) >= 1.0:
            break
        phi = np.concatenate([phi - k * phi[::-1], [k]])
        v = v * (1.0 - k * k)
        if v <= 0:
            break
        bic = n * np.log(v) + p * np.log(n)
        if bic < best_bic:
            best_phi, best_v, best_bic = phi.copy(), v, bic
    if not innovations:
        w = np.array([-1.0, 1.0]) * np.sqrt(best_v)
        return NoiseModel(best_phi, float(np.sqrt(best_v)), float(np.sqrt(g0)), n, w)
    innov = []
    a = np.concatenate([[1.0], -best_phi])
    for e, k in centred:
        w = fir_filter(a, np.where(k, e, 0.0))
        # an innovation is valid when its sample and the p before it are kept
        ok = k.copy()
        for j in range(1, best_phi.size + 1):
            ok[j:] &= k[:-j]
            ok[:j] = False
        innov.append(w[ok])
    innovations = np.concatenate(innov) if innov else np.zeros(1)
    if innovations.size < 2:
        innovations = np.array([-1.0, 1.0]) * np.sqrt(best_v)
    return NoiseModel(best_phi, float(np.sqrt(best_v)), float(np.sqrt(g0)), n, innovations)


# ---- the AR filters (no scipy.signal: its import costs more than an analysis) ---------
def fir_filter(b: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``y[t] = sum_k b[k] x[t-k]`` (zero initial state) along the 1-D ``x``: the first
    ``x.size`` samples of ``numpy.convolve(b, x)`` (what ``scipy.signal.lfilter(b, [1],
    x)`` computes for a 1-D signal, value for value).

    Parameters
    ----------
    b : array
        Filter coefficients ``b[0..q]``.
    x : array
        The signal (samples in time order).

    Returns
    -------
    array
        The filtered signal, ``x``'s size.
    """
    x = np.asarray(x, float)
    if x.size == 0:
        return x.copy()
    return np.convolve(np.asarray(b, float), x)[:x.size]


def allpole_filter(a: np.ndarray, x: np.ndarray, *, axis: int = 0) -> np.ndarray:
    """``y[t] = (x[t] - sum_{k>=1} a[k] y[t-k]) / a[0]`` along ``axis``, zero initial state
    (``scipy.signal.lfilter([1], a, x, axis=axis)``), computed in blocks.

    The signals are laid out as rows, time along them, cut into blocks of ``L``
    samples. Each block's output is its zero-state response -- the product with the
    ``L x L`` lower-triangular Toeplitz matrix of the impulse response, exact since the
    response within a block needs no more of it -- plus the response to the last ``p``
    outputs of the block before, which enter like an input on the block's first ``p``
    samples (``x_eq[t] = -sum_{k>t} a_k y[t-k]``). The state entering block ``b`` obeys
    ``s_{b+1} = c_b + A s_b`` (``c_b`` the block's last zero-state outputs); it is
    found for all blocks at once by a prefix scan (doubling: ``log2`` of the number of
    blocks matrix products). The values equal the sample recursion's up to rounding
    (about 1e-15 relative).

    Parameters
    ----------
    a : array
        Denominator ``a[0..p]`` (``a[0] != 0``).
    x : array
        Input; every 1-D slice along ``axis`` is filtered independently.
    axis : int
        The time axis.

    Returns
    -------
    array
        The output, ``x``'s shape.
    """
    a = np.asarray(a, float)
    x = np.asarray(x, float)
    if x.ndim == 0 or a.size == 1 or x.shape[axis] == 0:
        return x / a[0]
    xm = np.moveaxis(x, axis, -1)
    rows = xm.reshape(-1, xm.shape[-1])
    return np.moveaxis(_allpole_rows(a, rows).reshape(xm.shape), -1, axis)


def _allpole_rows(a: np.ndarray, rows: np.ndarray, *, take: np.ndarray | None = None
                  ) -> np.ndarray:
    """:func:`allpole_filter` of each row of the 2-D ``rows`` (time along the rows), a
    few rows at a time (each pass then stays in the processor's cache).

    ``take``: the rows are ``rows[take]`` instead (``rows`` 1-D, ``take`` 2-D indices in
    range), gathered a chunk at a time into the filter's own buffer (no gathered copy)."""
    p = a.size - 1
    m, n = rows.shape if take is None else take.shape
    an = a / a[0]
    blk = max(p, min(max(BLOCK_PER_ORDER * p, 16), n))  # block length (>= p)
    nb = -(-n // blk)
    h = np.zeros(blk)  # impulse response over one block
    h[0] = 1.0 / a[0]
    for t in range(1, blk):
        k = min(t, p)
        h[t] = -float(an[1:k + 1] @ h[t - 1::-1][:k])
    i = np.arange(blk)
    toep_t = np.where(i[None, :] >= i[:, None], h[np.abs(i[:, None] - i[None, :])], 0.0)
    e = np.zeros((p, p))  # state (y[-1], ..., y[-p]) -> equivalent input, samples 0..p-1
    for t in range(p):
        e[t, :p - t] = -a[t + 1:]
    g = toep_t[:p].T @ e  # (L, p): a block's response to its entering state
    # states: s_0 = 0; s_{b+1} = c_b + A s_b  ->  s_b = sum_{i<b} A^(b-1-i) c_i, by
    # doubling: the powers A^(2^l) (row-vector form, transposed)
    powers = [(g[blk - p:][::-1]).T]
    while 2 ** len(powers) < nb:
        powers.append(powers[-1] @ powers[-1])
    out = np.empty((m, nb * blk))
    rstep = max(1, CHUNK_SAMPLES // (nb * blk))  # rows at a time, and blocks at a time
    for r0 in range(0, m, rstep):
        xr = rows[r0:r0 + rstep] if take is None else take[r0:r0 + rstep]
        mr = xr.shape[0]
        y = out[r0:r0 + mr]
        if nb * blk != n:
            y[:, n:] = 0.0
        if take is None:
            y[:, :n] = xr
        else:
            np.take(rows, xr, out=y[:, :n], mode="clip")  # (in range: clip never acts)
        yb = y.reshape(mr, nb, blk)
        tstep = max(1, CHUNK_SAMPLES // (mr * blk))
        s_in = np.zeros((mr, p))  # the state entering the first block of the chunk
        for b0 in range(0, nb, tstep):
            c = yb[:, b0:b0 + tstep]
            k = c.shape[1]
            c[...] = (c.reshape(mr * k, blk) @ toep_t).reshape(mr, k, blk)  # zero-state
            # the states block-major (block, row, state): each doubling step is then one
            # product of a contiguous slab (rows of p values, the same row products as
            # per signal row)
            st = np.empty((k, mr, p))
            st[0] = s_in
            st[1:] = c[:, :k - 1, blk - p:][:, :, ::-1].transpose(1, 0, 2)
            st2 = st.reshape(k * mr, p)
            shift = 1
            for power_t in powers:
                if shift >= k:
                    break
                st2[shift * mr:] += st2[:(k - shift) * mr] @ power_t
                shift *= 2
            c += (st.transpose(1, 0, 2).reshape(mr * k, p) @ g.T).reshape(mr, k, blk)
            s_in = c[:, -1, blk - p:][:, ::-1]
    return out[:, :n]


#: block length of :func:`allpole_filter` per AR order, and the samples filtered at once
BLOCK_PER_ORDER = 8
CHUNK_SAMPLES = 1 << 16
