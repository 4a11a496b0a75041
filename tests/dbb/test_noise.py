"""The AR noise model against processes of known correlation."""
import numpy as np
import pytest
from scipy.signal import lfilter

from dbbkit.dbb.noise import fit_ar


def ar1(phi, sigma, n, seed):
    rng = np.random.default_rng(seed)
    w = rng.normal(0.0, sigma * np.sqrt(1 - phi * phi), n + 2000)
    return lfilter([1.0], [1.0, -phi], w)[2000:]


def test_ar1_coefficient_and_correlation_time():
    e = ar1(0.95, 1.0, 40000, 1)
    m = fit_ar([(e, np.ones(e.size, bool))])
    assert m.order >= 1
    assert m.phi[0] == pytest.approx(0.95, abs=0.02)
    assert m.sigma_um == pytest.approx(1.0, rel=0.1)
    # tau = (1 + phi) / (1 - phi) = 39 samples
    assert m.correlation_time == pytest.approx(39.0, rel=0.25)


def test_white_noise_is_order_zero():
    e = np.random.default_rng(2).normal(0, 0.3, 20000)
    m = fit_ar([(e, np.ones(e.size, bool))])
    assert m.order == 0
    assert m.correlation_time == pytest.approx(1.0, rel=0.05)


def test_excluded_samples_do_not_enter_the_lags():
    e = ar1(0.8, 1.0, 20000, 3)
    keep = np.ones(e.size, bool)
    keep[5000:5200] = False
    spiked = e.copy()
    spiked[5000:5200] += 100.0  # a spike excluded from the fit must not matter
    a = fit_ar([(e, keep)])
    b = fit_ar([(spiked, keep)])
    assert b.phi[0] == pytest.approx(a.phi[0], abs=1e-9)


def test_mean_variance_from_the_sandwich_matches_the_process():
    """The sandwich variance of a sample mean equals sigma^2 tau / n for long records."""
    n = 20000
    e = ar1(0.9, 1.0, n, 4)
    m = fit_ar([(e, np.ones(n, bool))])
    x = np.ones((n, 1))
    meat = m.coefficient_covariance([x])
    var_mean = float(meat[0, 0]) / n ** 2
    assert var_mean == pytest.approx(m.sigma_um ** 2 * m.correlation_time / n, rel=0.05)
    # and the empirical variance of means of independent records agrees with the model
    means = [ar1(0.9, 1.0, 2000, s).mean() for s in range(200)]
    assert np.var(means) == pytest.approx(19.0 / 2000, rel=0.3)


def test_simulated_replicates_have_the_model_correlation():
    e = ar1(0.9, 2.0, 30000, 5)
    m = fit_ar([(e, np.ones(e.size, bool))])
    sim = m.simulate(np.random.default_rng(0), 20000, 3)
    for row in sim:
        r1 = np.corrcoef(row[:-1], row[1:])[0, 1]
        assert r1 == pytest.approx(0.9, abs=0.02)
        assert row.std() == pytest.approx(2.0, rel=0.1)


@pytest.mark.parametrize("phi", [[0.95], [1.2, -0.3], [0.5, 0.2, 0.1, -0.05, 0.02, 0.01, 0.005, 0.1]])
@pytest.mark.parametrize("shape", [(5000, 20), (10000,), (700, 3), (5, 2), (1,), (30, 4, 2)])
def test_allpole_filter_is_the_recursion(phi, shape):
    """The blocked all-pole filter against scipy's sample recursion (independent)."""
    from dbbkit.dbb.noise import allpole_filter
    rng = np.random.default_rng(len(phi) + len(shape))
    for a0 in (1.0, 2.5):
        a = np.concatenate([[a0], -np.asarray(phi)])
        x = rng.normal(size=shape)
        ref = lfilter([1.0], a, x, axis=0)
        out = allpole_filter(a, x)
        assert out.shape == x.shape
        assert np.max(np.abs(out - ref)) <= 1e-13 * np.max(np.abs(ref))


def test_fir_filter_is_lfilter_bit_for_bit():
    from dbbkit.dbb.noise import fir_filter
    rng = np.random.default_rng(5)
    for q in (0, 1, 4, 8):
        b = np.concatenate([[1.0], rng.normal(size=q)])
        for n in (1, 3, 9, 5000):
            x = rng.normal(size=n)
            assert np.array_equal(fir_filter(b, x), lfilter(b, [1.0], x))


def test_simulate_draws_the_same_stream_in_row_blocks():
    """Replicates drawn a few rows at a time are the ones one draw of all would give."""
    from dbbkit.dbb import noise
    e = ar1(0.9, 1.0, 3000, 4)
    m = fit_ar([(e, np.ones(e.size, bool))])
    n, b = 5000, 7
    got = m.simulate(np.random.default_rng(3), n, b)
    rng = np.random.default_rng(3)
    burn = int(min(5 * max(m.correlation_time, 1.0) + 5 * m.order, 20000))
    w = m.innovations - m.innovations.mean()
    ref = lfilter([1.0], m.filter_a, w[rng.integers(0, w.size, size=(b, n + burn))],
                  axis=1)[:, burn:]
    assert got.shape == (b, n)
    assert np.max(np.abs(got - ref)) <= 1e-12 * np.max(np.abs(ref))
    old = noise.CHUNK_SAMPLES
    try:
        noise.CHUNK_SAMPLES = 1000  # one row per block
        again = m.simulate(np.random.default_rng(3), n, b)
    finally:
        noise.CHUNK_SAMPLES = old
    assert np.max(np.abs(again - got)) <= 1e-12 * np.max(np.abs(ref))


@pytest.mark.parametrize("phi", [None, 0.9])
def test_replicate_noise_blocks_are_the_simulated_replicates(phi):
    """Read by blocks, rows or columns, the replicates equal :meth:`simulate`'s (white noise
    keeps only the indices, an AR model the filtered noise)."""
    e = ar1(phi, 1.0, 4000, 6) if phi else np.random.default_rng(6).normal(0, 1.0, 4000)
    m = fit_ar([(e, np.ones(e.size, bool))])
    assert (m.order == 0) == (phi is None)
    n, b = 3001, 5
    ref = m.simulate(np.random.default_rng(9), n, b)
    src = m.replicate_noise(np.random.default_rng(9), n, b)
    assert src.shape == (b, n)
    assert np.array_equal(src.block(0, n), ref)
    out = np.empty((b, 700))
    assert np.array_equal(src.block(1000, 1700, out=out), ref[:, 1000:1700])
    rows = np.array([0, 3])
    assert np.array_equal(src.rows_block(rows, 2990, 3001), ref[rows, 2990:])
    cols = np.array([5, 0, 3000, 17])
    assert np.array_equal(src.columns(cols), ref[:, cols])


def test_allpole_rows_gathers_the_rows_it_is_given_by_index():
    """``take`` filters ``rows[take]`` gathered into the filter's own buffer: the same values
    as filtering the gathered rows, which match scipy's ``lfilter``."""
    from dbbkit.dbb import noise
    rng = np.random.default_rng(12)
    w = rng.normal(size=900)
    a = np.array([1.0, -1.2, 0.5, -0.1])
    for shape in ((1, 7), (5, 1000), (37, 2500)):
        idx = rng.integers(0, w.size, size=shape, dtype=np.int32)
        got = noise._allpole_rows(a, w, take=idx)
        assert np.array_equal(got, noise._allpole_rows(a, w[idx]))
        ref = lfilter([1.0], a, w[idx], axis=1)
        assert np.max(np.abs(got - ref)) <= 1e-12 * np.max(np.abs(ref))
