"""ISO 230-4 figures against independent brute-force computations and analytic cases."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbbkit.dbb.iso230_4 import bidirectional_figures, direction_figures, minimum_zone


def trace(r_of_theta, n=3000, center=(0.0, 0.0), start=0.0, sweep=2 * np.pi):
    th = start + np.arange(n) * sweep / n
    r = r_of_theta(th)
    return center[0] + r * np.cos(th), center[1] + r * np.sin(th)


def brute_centre(x, y, objective, c0, half_um=20.0):
    """Exhaustive grid search of the centre, refined 8 times by 10x (independent of the code)."""
    cx, cy = c0
    half = half_um * 1e-3
    for _ in range(8):
        g = np.linspace(-half, half, 41)
        best = None
        for dx in g:
            for dy in g:
                val = objective(np.hypot(x - cx - dx, y - cy - dy))
                if best is None or val < best[0]:
                    best = (val, dx, dy)
        cx, cy = cx + best[1], cy + best[2]
        half /= 10
    return cx, cy


def sse(r):
    return float(np.sum((r - r.mean()) ** 2))


def zone(r):
    return float(r.max() - r.min())


@pytest.fixture(scope="module")
def wavy():
    rng = np.random.default_rng(5)
    x, y = trace(lambda t: 50 + 0.004 * np.cos(2 * t) + 0.0025 * np.sin(3 * t + 1)
                 + 0.0015 * np.sign(np.sin(t)) + rng.normal(0, 3e-4, t.size),
                 n=1500, center=(0.003, -0.002))
    return x, y


def test_g_lsc_matches_brute_force_within_10_nm(wavy):
    x, y = wavy
    f = direction_figures("ccw", x, y, (0.0, 0.0), 50.0)
    bx, by = brute_centre(x, y, sse, (0.0, 0.0))
    g_brute = zone(np.hypot(x - bx, y - by)) * 1e3
    assert abs(f.G_lsc_um - g_brute) < 0.01
    assert np.hypot(f.lsc_center_mm[0] - bx, f.lsc_center_mm[1] - by) < 1e-6


def test_g_mz_is_the_minimum_zone(wavy):
    x, y = wavy
    f = direction_figures("ccw", x, y, (0.0, 0.0), 50.0)
    bx, by = brute_centre(x, y, zone, f.lsc_center_mm)
    g_brute = zone(np.hypot(x - bx, y - by)) * 1e3
    # the exact minimum can only be below a grid search, and the grid gets within 10 nm
    assert f.G_mz_um <= g_brute + 1e-6
    assert g_brute - f.G_mz_um < 0.01
    assert f.G_mz_um <= f.G_lsc_um
    # the reported centre attains the reported zone on every point
    r = np.hypot(x - f.mz_center_mm[0], y - f.mz_center_mm[1])
    assert zone(r) * 1e3 == pytest.approx(f.G_mz_um, abs=1e-9)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.floats(30.0, 360.0))
def test_g_mz_never_exceeds_g_lsc(seed, sweep_deg):
    rng = np.random.default_rng(seed)
    k = rng.integers(2, 9)
    amp = rng.uniform(0, 0.01, k)
    ph = rng.uniform(0, 2 * np.pi, k)
    x, y = trace(lambda t: 20 + sum(a * np.cos((i + 2) * t + p) for i, (a, p) in
                                    enumerate(zip(amp, ph))) + rng.normal(0, 1e-4, t.size),
                 n=400, sweep=np.radians(sweep_deg), center=tuple(rng.normal(0, 0.01, 2)))
    f = direction_figures("ccw", x, y, (0.0, 0.0), 20.0)
    assert f.G_mz_um <= f.G_lsc_um
    r = np.hypot(x - f.mz_center_mm[0], y - f.mz_center_mm[1])
    assert zone(r) * 1e3 == pytest.approx(f.G_mz_um, abs=1e-9)


def test_analytic_ellipse_and_offset():
    # r = R + a cos 2t about (dx, dy): G = 2a about either centre; F from the nominal centre
    a = 0.005
    x, y = trace(lambda t: 50 + a * np.cos(2 * t), n=3600, center=(0.002, 0.0))
    f = direction_figures("ccw", x, y, (0.0, 0.0), 50.0)
    assert f.G_lsc_um == pytest.approx(2 * a * 1e3, abs=1e-3)
    assert f.G_mz_um == pytest.approx(2 * a * 1e3, abs=1e-3)
    assert f.F_max_um == pytest.approx(a * 1e3 + 2.0, abs=1e-2)  # at t = 0: a + offset
    assert f.lsc_center_mm[0] == pytest.approx(0.002, abs=1e-9)


def test_bidirectional_h_gb_d():
    a, d = 0.003, 0.0015
    ccw = trace(lambda t: 50 + d + a * np.sin(2 * t), n=3600)
    cw = trace(lambda t: 50 + d - a * np.sin(2 * t), n=3600, start=2 * np.pi, sweep=-2 * np.pi)
    b = bidirectional_figures(ccw, cw, 50.0)
    assert b.H_um == pytest.approx(2 * a * 1e3, abs=1e-2)  # max |a sin 2t - (-a sin 2t)|
    assert b.G_b_um == pytest.approx(2 * a * 1e3, abs=1e-3)
    assert b.D_um == pytest.approx(d * 1e3, abs=1e-6)
    assert b.overlap_deg == pytest.approx(360.0)


def test_bidirectional_partial_arcs_use_the_overlap():
    ccw = trace(lambda t: 50 + 0.001 * np.ones_like(t), n=900, sweep=np.radians(180))
    cw = trace(lambda t: 50 - 0.001 * np.ones_like(t), n=900, start=np.radians(270),
               sweep=-np.radians(180))
    b = bidirectional_figures(ccw, cw, 50.0)
    assert b.overlap_deg == pytest.approx(90.0, abs=1.0)


def test_minimum_zone_reports_its_certificate():
    x, y = trace(lambda t: 10 + 0.002 * np.cos(3 * t), n=600)  # extremes sampled
    mz = minimum_zone(x, y, (0.0001, 0.0))
    assert mz.zone_um == pytest.approx(4.0, abs=1e-6)
    assert mz.linearisation_bound_um < 1e-9


def test_hysteresis_of_a_known_backlash():
    # backlash b on X only: r_ccw - r_cw = b sign(sin t) cos t, so H = b
    from dbbkit.dbb.analyze import analyze

    from .synth import Errors, circle_pair
    r = analyze(circle_pair(50.0, 3000.0, Errors(backlash_x_mm=0.004))).to_json()
    assert r["circle"]["H_um"] == pytest.approx(4.0, rel=0.02)
    assert r["circle"]["D_um"] == pytest.approx(0.0, abs=1e-3)


@pytest.mark.parametrize("seed", range(60))
def test_zone_simplex_matches_highs(seed):
    """The small simplex of the minimum zone reaches HiGHS' optimum (independent solver)
    on arcs and full circles, quantised (many ties) and exact (zero zone) deviations."""
    from dbbkit.dbb.iso230_4 import _zone_highs, _zone_lp
    rng = np.random.default_rng(seed)
    k = int(rng.integers(4, 300))
    sweep = 2 * np.pi if seed % 3 == 0 else rng.uniform(0.3, 1.0) * 2 * np.pi
    th = np.sort(rng.uniform(0, sweep, k))
    ux, uy = np.cos(th), np.sin(th)
    dev = rng.normal(0, 5, k) + 3 * np.cos(th) - 2 * np.sin(th)
    if seed % 4 == 1:
        dev = np.round(dev)
    if seed % 10 == 7:
        dev = np.zeros(k)

    def zone(step):
        g = dev - ux * step[0] - uy * step[1]
        return g.max() - g.min()
    span = max(float(dev.max() - dev.min()), 1e-6)
    ours = _zone_lp(ux, uy, dev)
    assert ours is not None
    ref = _zone_highs(ux, uy, dev, 10 * span + 10)
    assert zone(ours) == pytest.approx(zone(ref), abs=1e-9)
    assert zone(ours) <= zone((0.0, 0.0)) + 1e-12


def _intervals_by_brute_force(ang, rad, res, model, figs, bi, b, seed=0):
    """The bootstrap of :func:`figure_intervals` spelt out: every replicate materialised
    and every figure refitted per replicate by ``numpy.linalg.lstsq`` (independent of the
    blocked passes and of their pruning)."""
    rng = np.random.default_rng(seed)
    dirs = list(figs)
    reps, out = {}, {}
    def fit(th, r):
        x = np.column_stack([np.ones_like(th), np.cos(th), np.sin(th)])
        c = np.linalg.lstsq(x, r, rcond=None)[0]
        return c, r - x @ c
    for d in dirs:
        sim = model.simulate(rng, rad[d].size, b) + (rad[d] - res[d])
        reps[d] = sim
        g = np.array([np.ptp(fit(ang[d], row)[1]) for row in sim])
        shift = g - np.ptp(fit(ang[d], rad[d])[1])
        out[("G_lsc_um", d)] = np.percentile(figs[d].G_lsc_um + shift, [2.5, 97.5])
        out[("F_max_um", d)] = np.percentile(sim.max(axis=1), [2.5, 97.5])
        out[("F_min_um", d)] = np.percentile(sim.min(axis=1), [2.5, 97.5])
    if bi is not None:
        th = np.concatenate([ang[d] for d in dirs])
        c_obs, z_obs = fit(th, np.concatenate([rad[d] for d in dirs]))
        gb, dd = [], []
        for k in range(b):
            c, z = fit(th, np.concatenate([reps[d][k] for d in dirs]))
            gb.append(np.ptp(z))
            dd.append(c[0])
        out["G_b_um"] = np.percentile(bi.G_b_um + np.array(gb) - np.ptp(z_obs), [2.5, 97.5])
        out["D_um"] = np.percentile(bi.D_um + np.array(dd) - c_obs[0], [2.5, 97.5])
    return out


@pytest.mark.parametrize("ar", [False, True])
@pytest.mark.parametrize("block", [None, 97])
@pytest.mark.parametrize("keep", [True, False])
def test_figure_intervals_equal_the_brute_force_bootstrap(ar, block, keep, monkeypatch):
    """The blocked, pruned passes give the intervals of the spelt-out bootstrap (white and
    AR noise; small blocks, so that the pruning of pass 2 is exercised; pass 2 on the
    blocks pass 1 kept, and on blocks gathered again)."""
    from dbbkit.dbb import iso230_4 as iso
    from dbbkit.dbb.noise import allpole_filter, fit_ar
    if block:
        monkeypatch.setattr(iso, "BLOCK_ELEMENTS", block * 16)
    monkeypatch.setattr(iso, "KEEP_ELEMENTS", 1 << 30 if keep else 0)
    rng = np.random.default_rng(11)
    ang, rad, res, pts = {}, {}, {}, {}
    for d, sign, n in (("ccw", 1, 5000), ("cw", -1, 4400)):
        th = sign * np.arange(n) * 2 * np.pi / n + 0.3
        w = rng.normal(0, 0.3, n)
        e = allpole_filter([1.0, -0.8], w) if ar else w
        r = 2.0 * np.cos(2 * th) + 1.5 * np.sign(np.sin(th)) * (d == "cw") + e  # um
        x, y = 0.002 + (50 + r * 1e-3) * np.cos(th), -0.001 + (50 + r * 1e-3) * np.sin(th)
        ang[d] = np.mod(np.arctan2(y, x), 2 * np.pi)
        rad[d] = (np.hypot(x, y) - 50) * 1e3
        res[d] = e
        pts[d] = (x, y)
    model = fit_ar([(res[d], np.ones(res[d].size, bool)) for d in res])
    assert (model.order > 0) == ar
    figs = {d: iso.direction_figures(d, *pts[d], (0.0, 0.0), 50.0) for d in pts}
    bi = iso.bidirectional_figures(pts["ccw"], pts["cw"], 50.0)
    got = iso.figure_intervals(ang, rad, res, model, figs, bi, replicates=24)
    ref = _intervals_by_brute_force(ang, rad, res, model, figs, bi, 24)
    for key, want in ref.items():
        val = got[key[0]][key[1]] if isinstance(key, tuple) else got[key]
        assert val["ci95"] == pytest.approx(list(want), rel=1e-10, abs=1e-12), key
    assert got["H_um"]["ci95"][0] <= got["H_um"]["ci95"][1]


def test_direction_figures_take_the_callers_radial_deviation_as_f():
    """Given the contour error about the nominal circle, F is that (bit for bit what it
    would compute); G and the centres do not depend on it."""
    x, y = trace(lambda th: 50 + 0.002 * np.cos(3 * th), n=5000, center=(0.001, -0.002))
    own = direction_figures("ccw", x, y, (0.0, 0.0), 50.0)
    f = (np.hypot(x - 0.0, y - 0.0) - 50.0) * 1000.0
    given = direction_figures("ccw", x, y, (0.0, 0.0), 50.0, radial_deviation_um=f)
    assert given == own


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_candidates_of_an_ordered_arc_are_the_reduction_ones(seed):
    """On an arc in angular order the run-by-run extremes equal the vectorised reduction's
    (the last sample at each run's max and min; ties from a quantised radius included)."""
    from dbbkit.dbb.iso230_4 import _candidates
    rng = np.random.default_rng(seed)
    n = 4000 + 37 * seed
    th = np.arange(n) * 2 * np.pi / n - 1.0
    r = 50 + np.round(rng.normal(0, 2e-3, n), 3)  # 1 um steps: many ties
    x, y = r * np.cos(th), r * np.sin(th)
    rr = np.hypot(x, y)
    got = _candidates(x, y, 0.0, 0.0, rr, 36, 24)
    # the reference: the reductions over runs of equal bin (independent of the loop)
    b = np.clip(((np.arctan2(y, x) + np.pi) / (2 * np.pi) * 36).astype(np.int64), 0, 35)
    starts = np.concatenate([[0], np.flatnonzero(np.diff(b)) + 1])
    seg = np.repeat(np.arange(starts.size), np.diff(np.append(starts, n)))
    idx = np.arange(n)
    i_hi = np.maximum.reduceat(np.where(rr == np.maximum.reduceat(rr, starts)[seg], idx, -1),
                               starts)
    i_lo = np.maximum.reduceat(np.where(rr == np.minimum.reduceat(rr, starts)[seg], idx, -1),
                               starts)
    order_r = np.argpartition(rr, (23, n - 24))
    want = np.unique(np.concatenate([order_r[:24], order_r[n - 24:], i_hi, i_lo]))
    assert np.array_equal(got, want)


@pytest.mark.parametrize("ar", [False, True])
def test_figure_intervals_in_two_threads_equal_the_serial_ones(ar, monkeypatch):
    """The draws beside the designs and pass 1 in two halves on two threads: the same
    bits as one thread (small blocks, so that the arcs are split)."""
    from dbbkit.dbb import _threads
    from dbbkit.dbb import iso230_4 as iso
    from dbbkit.dbb.noise import allpole_filter
    monkeypatch.setattr(iso, "BLOCK_ELEMENTS", 97 * 16)
    ang, rad, res, model, figs, bi = _noisy_pair(
        np.random.default_rng(5), (6000, 5100), 0.1, 1.5, 2,
        (lambda w: allpole_filter([1.0, -0.7], w)) if ar else (lambda w: w))
    assert len(iso._pass1_spans((24, 6000))) == 2
    out = {}
    for force in (False, True):
        monkeypatch.setattr(_threads, "FORCE", force)
        out[force] = iso.figure_intervals(ang, rad, res, model, figs, bi, replicates=24)
    assert out[True] == out[False]


def test_pass_two_on_kept_blocks_equals_pass_two_on_gathered_ones(monkeypatch):
    """A short arc's pass 2 on the blocks pass 1 kept gives the intervals of the pruned
    pass 2 over blocks gathered again (every bound is exact: the same zones)."""
    from dbbkit.dbb import iso230_4 as iso
    ang, rad, res, model, figs, bi = _noisy_pair(np.random.default_rng(2), (4000, 3900),
                                                 0.2, 1.0, 3, lambda w: w)
    monkeypatch.setattr(iso, "BLOCK_ELEMENTS", 64 * 32)
    out = {}
    for keep in (True, False):
        monkeypatch.setattr(iso, "KEEP_ELEMENTS", 1 << 30 if keep else 0)
        out[keep] = iso.figure_intervals(ang, rad, res, model, figs, bi, replicates=32)
    for key in ("G_lsc_um", "G_mz_um", "F_max_um", "F_min_um"):
        for d in ("ccw", "cw"):
            assert out[True][key][d]["ci95"] == pytest.approx(out[False][key][d]["ci95"],
                                                               rel=1e-13, abs=1e-13)
    for key in ("G_b_um", "H_um", "D_um"):
        assert out[True][key]["ci95"] == pytest.approx(out[False][key]["ci95"], rel=1e-13,
                                                       abs=1e-13)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(-1e6, 1e6, allow_nan=False, width=64), min_size=1, max_size=70))
def test_interval_percentiles_are_numpys_value_for_value(values):
    from dbbkit.dbb.iso230_4 import _pct
    x = np.array(values)
    want = [float(v) for v in np.percentile(x, [2.5, 97.5])]
    assert _pct(x)["ci95"] == want
    assert _pct(np.append(x, np.nan))["ci95"] == pytest.approx(
        [float(v) for v in np.percentile(np.append(x, np.nan), [2.5, 97.5])], nan_ok=True)


def _noisy_pair(rng, sizes, phase, amp_um, lobes, colour):
    """A CCW and a CW R50 circle with a ``lobes``-lobed form error of ``amp_um`` plus noise
    (white, 0.3 um, through ``colour``): angles, radii, residuals, their AR model and the
    ISO 230-4 figures the intervals take."""
    from dbbkit.dbb import iso230_4 as iso
    from dbbkit.dbb.noise import fit_ar
    ang, rad, res, pts = {}, {}, {}, {}
    for (d, sign), n in zip((("ccw", 1), ("cw", -1)), sizes):
        th = sign * np.arange(n) * 2 * np.pi / n + phase
        e = colour(rng.normal(0, 0.3, n))
        r = amp_um * np.cos(lobes * th) + e
        x, y = (50 + r * 1e-3) * np.cos(th), (50 + r * 1e-3) * np.sin(th)
        ang[d], rad[d], res[d], pts[d] = (np.mod(np.arctan2(y, x), 2 * np.pi),
                                          (np.hypot(x, y) - 50) * 1e3, e, (x, y))
    model = fit_ar([(res[d], np.ones(res[d].size, bool)) for d in res])
    figs = {d: iso.direction_figures(d, *pts[d], (0.0, 0.0), 50.0) for d in pts}
    return ang, rad, res, model, figs, iso.bidirectional_figures(pts["ccw"], pts["cw"], 50.0)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(-2**62, 2**62) | st.integers(0, 30), max_size=80))
def test_unique_is_numpys(values):
    from dbbkit.dbb.iso230_4 import _unique
    a = np.asarray(values, dtype=np.int64)
    got, want = _unique(a), np.unique(a)
    assert got.dtype == want.dtype and np.array_equal(got, want)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_solve_is_numpys_solve_and_raises_on_a_singular_matrix(seed):
    from dbbkit.dbb.iso230_4 import _solve
    rng = np.random.default_rng(seed)
    m = rng.standard_normal((4, 4)) * 10.0 ** rng.integers(-3, 4)
    v = rng.standard_normal(4)
    for mat in (m, m.T, m[:, ::-1]):  # contiguous and strided views, as the simplex passes
        assert np.array_equal(_solve(mat, v), np.linalg.solve(mat, v))
    m[:, 3] = 0.0  # exactly singular: LAPACK finds a zero pivot
    with pytest.raises(np.linalg.LinAlgError):
        np.linalg.solve(m, v)
    with pytest.raises(np.linalg.LinAlgError):
        _solve(m, v)


def _candidates_run_by_run(x, y, cx, cy, r, bins, extremes):
    """_candidates' ordered-arc branch taken run by run (its loop, the reference)."""
    import dbbkit.dbb.iso230_4 as iso_mod
    old = iso_mod._SHORT_ARC
    iso_mod._SHORT_ARC = -1  # every arc takes the loop over the runs
    try:
        return iso_mod._candidates(x, y, cx, cy, r, bins, extremes)
    finally:
        iso_mod._SHORT_ARC = old


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(30, 3000), st.floats(30.0, 360.0),
       st.booleans())
def test_candidates_by_reductions_equal_the_run_by_run_ones(seed, n, sweep_deg, ties):
    """On arcs (samples in angular order), with ties of the radius (quantised values) and
    with a NaN radius: the same candidate indexes as the loop over the runs."""
    from dbbkit.dbb.iso230_4 import _candidates
    rng = np.random.default_rng(seed)
    t = np.radians(rng.uniform(0, 360) + np.linspace(0.0, sweep_deg, n))
    rad = 50.0 + rng.standard_normal(n) * 1e-3
    if ties:
        rad = np.round(rad, 3)  # many equal radii in a run
    x, y = rad * np.cos(t), rad * np.sin(t)
    r = np.hypot(x, y)
    assert np.array_equal(_candidates(x, y, 0.0, 0.0, r, 36, 24),
                          _candidates_run_by_run(x, y, 0.0, 0.0, r, 36, 24))
    r[n // 2] = np.nan
    assert np.array_equal(_candidates(x, y, 0.0, 0.0, r, 36, 24),
                          _candidates_run_by_run(x, y, 0.0, 0.0, r, 36, 24))


@pytest.mark.parametrize("seed", [0, 1])
def test_candidates_of_unordered_points_are_each_bins_last_extremes(seed):
    """Points in no angular order: per bin, the last point (in the input's order) at the
    bin's largest and at its smallest radius, written out bin by bin, plus the overall
    extremes; quantised radii give ties."""
    from dbbkit.dbb.iso230_4 import _candidates
    rng = np.random.default_rng(seed)
    n = 3000
    th = rng.uniform(-np.pi, np.pi, n)
    r0 = 50 + np.round(rng.normal(0, 2e-3, n), 3)
    x, y = r0 * np.cos(th), r0 * np.sin(th)
    r = np.hypot(x, y)
    got = _candidates(x, y, 0.0, 0.0, r, 36, 24)
    b = np.clip(((np.arctan2(y, x) + np.pi) / (2 * np.pi) * 36).astype(np.int64), 0, 35)
    order_r = np.argpartition(r, (23, n - 24))
    want = set(order_r[:24].tolist()) | set(order_r[n - 24:].tolist())
    for k in np.unique(b):
        members = np.flatnonzero(b == k)
        want.add(int(members[r[members] == r[members].max()][-1]))
        want.add(int(members[r[members] == r[members].min()][-1]))
    assert got.tolist() == sorted(want)
