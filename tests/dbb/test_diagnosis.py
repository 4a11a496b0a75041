"""Error-source diagnosis against injected known truth.

Required accuracy: backlash within 10 % or 0.3 um, servo mismatch within 5 % or
0.05 ms, squareness and scale mismatch within 5 %, centre offset within 0.1 um.
Every case carries white noise of 0.2 um per axis.
"""
import numpy as np
import pytest

from dbbkit.dbb.analyze import analyze

from .synth import Errors, circle_log, circle_pair

NOISE = 2e-4  # mm


def close(value, truth, rel, abs_):
    return abs(value - truth) <= max(rel * abs(truth), abs_)


def check(d, e: Errors, feed, both=True):
    """Assert every injected source is recovered (and absent ones stay near zero)."""
    bx, by = e.backlash_x_mm * 1e3, e.backlash_y_mm * 1e3
    assert close(d["backlash_um"]["x"], bx, 0.10, 0.3), d["backlash_um"]
    assert close(d["backlash_um"]["y"], by, 0.10, 0.3), d["backlash_um"]
    assert close(d["center_offset_um"]["x"], e.ox_mm * 1e3, 0, 0.1), d["center_offset_um"]
    assert close(d["center_offset_um"]["y"], e.oy_mm * 1e3, 0, 0.1), d["center_offset_um"]
    scale = (e.kx - e.ky) * 1e6
    assert close(d["scale_mismatch_ppm"], scale, 0.05, 0.5), d["scale_mismatch_ppm"]
    if both:
        servo = (e.tau_x_s - e.tau_y_s) * 1e3
        assert close(d["servo_mismatch_ms"], servo, 0.05, 0.05 if servo == 0 else 0.0), \
            d["servo_mismatch_ms"]
        sq = e.alpha_rad * 1e6
        assert close(d["squareness_urad"], sq, 0.05, 0.5), d["squareness_urad"]
    else:
        assert d["servo_mismatch_ms"] is None and d["squareness_urad"] is None


ONE_AT_A_TIME = {
    "centre": Errors(ox_mm=0.004, oy_mm=-0.0025, noise_mm=NOISE),
    "scale": Errors(kx=25e-6, ky=-15e-6, noise_mm=NOISE),
    "squareness": Errors(alpha_rad=40e-6, noise_mm=NOISE),
    "servo": Errors(tau_x_s=0.0013, tau_y_s=0.001, noise_mm=NOISE),
    "backlash": Errors(backlash_x_mm=0.005, backlash_y_mm=-0.002, noise_mm=NOISE),
    "spikes": Errors(spike_x_mm=0.004, spike_y_mm=0.003, noise_mm=NOISE),
    "cyclic": Errors(cyclic_x_mm=0.0008, cyclic_y_mm=0.0005, cyclic_lambda_mm=10.0,
                     noise_mm=NOISE),
    "noise": Errors(noise_mm=NOISE),
}


@pytest.mark.parametrize("name", list(ONE_AT_A_TIME))
def test_one_source_at_a_time(name):
    e = ONE_AT_A_TIME[name]
    d = analyze(circle_pair(50.0, 3000.0, e)).to_json()["diagnosis"]
    check(d, e, 3000.0)
    if name == "spikes":
        assert close(d["reversal_spike_um"]["x"], 4.0, 0.15, 0.0)
        assert close(d["reversal_spike_um"]["y"], 3.0, 0.15, 0.0)
        sig = [s for s in d["reversal_spikes"] if s["significant"]]
        assert {(s["axis"], s["quadrant"]) for s in sig} >= {("x", 1), ("x", 3), ("y", 2),
                                                             ("y", 4)}
    if name == "cyclic":
        assert d["cyclic_significant"]["x"] and d["cyclic_significant"]["y"]
        assert close(d["cyclic_error_um"]["x"], 0.8, 0.1, 0.0)
        assert close(d["cyclic_error_um"]["y"], 0.5, 0.1, 0.0)
        assert close(d["cyclic_wavelength_mm"]["x"], 10.0, 0.01, 0.0)


COMBINED = Errors(ox_mm=0.003, oy_mm=-0.002, kx=20e-6, ky=-10e-6, alpha_rad=30e-6,
                  tau_x_s=0.0012, tau_y_s=0.001, backlash_x_mm=0.004, backlash_y_mm=0.002,
                  spike_x_mm=0.003, spike_y_mm=0.002, cyclic_x_mm=0.0005, noise_mm=NOISE)


@pytest.mark.parametrize("radius,feed,ts,start", [(50.0, 1000.0, 0.002, 0.0),
                                                  (50.0, 5000.0, 0.001, 25.0),
                                                  (150.0, 8000.0, 0.001, -45.0)])
def test_all_sources_combined(radius, feed, ts, start):
    logs = circle_pair(radius, feed, COMBINED, sample_period_s=ts, start_deg=start)
    d = analyze(logs).to_json()["diagnosis"]
    check(d, COMBINED, feed)
    assert close(d["reversal_spike_um"]["x"], 3.0, 0.2, 0.0)
    ranked = [c["percent"] for c in d["contributions"]]
    assert ranked == sorted(ranked, reverse=True)
    top = {c["source"] for c in d["contributions"][:4]}
    assert "servo_mismatch" in top


def test_one_direction_merges_squareness_and_servo():
    e = Errors(alpha_rad=40e-6, tau_x_s=0.0012, tau_y_s=0.001, backlash_x_mm=0.003,
               noise_mm=NOISE)
    d = analyze(circle_log(50.0, 3000.0, "ccw", e)).to_json()["diagnosis"]
    check(d, e, 3000.0, both=False)
    # sin 2t amplitude: R alpha / 2 + R Omega (tau_x - tau_y) / 2 (ccw)
    v = 3000.0 / 60
    expected = (50.0 * 40e-6 / 2 + v * 0.0002 / 2) * 1e3
    assert close(d["sin2theta_um"], expected, 0.05, 0.0)
    assert d["lateral_play_um"] == {"x": None, "y": None}


def test_observability_follows_the_feedback_topology():
    e = Errors(noise_mm=NOISE)
    enc = analyze(circle_log(50.0, 3000.0, "ccw", e, feedback="encoder")).to_json()
    ball = analyze(circle_log(50.0, 3000.0, "ccw", e, feedback="ballbar")).to_json()
    assert not enc["diagnosis"]["observable"]["squareness"]
    assert not enc["diagnosis"]["observable"]["scale_mismatch"]
    assert not enc["diagnosis"]["observable"]["straightness"]
    assert all(ball["diagnosis"]["observable"].values())
    assert enc["iso230_4"]["annex_e_feedback_test"] is True
    assert ball["iso230_4"]["annex_e_feedback_test"] is False


def test_removing_the_dominant_source_predicts_its_share_of_g():
    e = Errors(tau_x_s=0.0015, tau_y_s=0.001, noise_mm=1e-4)
    res = analyze(circle_pair(50.0, 3000.0, e)).to_json()
    top = res["diagnosis"]["contributions"][0]
    assert top["source"] == "servo_mismatch"
    assert top["percent"] > 80.0
    assert top["G_after_um"] < 0.2 * max(res["circle"]["G_lsc_um"].values())


def test_transitions_are_found_for_a_slow_take_up():
    # a lost motion taken up exponentially over a few degrees after the reversal
    e = Errors(backlash_x_mm=0.02, noise_mm=NOISE)
    logs = circle_pair(50.0, 3000.0, e)
    out = []
    for lg in logs:
        x = np.array(lg["x_fb"])
        theta = np.arctan2(lg["y_cmd"], lg["x_cmd"])
        s = 1.0 if lg.metadata.direction == "ccw" else -1.0
        p = np.mod(s * theta, np.pi)  # angle since the last x reversal
        tau = np.radians(2.0)
        sx = -s * np.sign(np.sin(theta))
        x = x + 0.5 * 0.02 * sx * 2 * np.exp(-p / tau)  # old side, relaxing to the new
        out.append(lg.replace(columns={**lg.columns, "x_fb": x}))
    d = analyze(out).to_json()["diagnosis"]
    assert close(d["backlash_um"]["x"], 20.0, 0.10, 0.3)
    assert d["reversal_transition_deg"]["x"]["width"] == pytest.approx(2.0, abs=0.3)
    assert abs(d["reversal_spike_um"]["x"]) < 2.0  # the take-up is not a spike


def test_lateral_play_with_backlash_and_scale():
    e = Errors(lateral_x_mm=0.002, lateral_y_mm=-0.001, backlash_x_mm=0.003,
               backlash_y_mm=0.002, kx=10e-6, noise_mm=NOISE)
    d = analyze(circle_pair(50.0, 3000.0, e)).to_json()["diagnosis"]
    check(d, e, 3000.0)
    assert close(d["lateral_play_um"]["x"], 2.0, 0.10, 0.3)
    assert close(d["lateral_play_um"]["y"], -1.0, 0.10, 0.3)


def test_vibration_frequency_and_amplitude():
    out = []
    for lg in circle_pair(50.0, 3000.0, Errors(noise_mm=NOISE)):
        th = np.arctan2(lg["y_fb"], lg["x_fb"])
        a = 0.0005 * np.sin(2 * np.pi * 40.0 * lg.t)  # 0.5 um radial at 40 Hz
        out.append(lg.replace(columns={**lg.columns, "x_fb": lg["x_fb"] + a * np.cos(th),
                                       "y_fb": lg["y_fb"] + a * np.sin(th)}))
    vib = analyze(out).to_json()["diagnosis"]["vibration"]
    assert vib["significant"]
    assert vib["frequency_hz"] == pytest.approx(40.0, abs=0.5)
    assert vib["amplitude_um"] == pytest.approx(0.5, rel=0.1)


def test_numpy_helpers_match_the_scipy_routines_they_replace():
    """Median filters, fast FFT lengths, the bounded scalar minimiser and the uniform-grid
    DFT of the diagnosis, against scipy and direct sums (independent computations)."""
    from scipy.fft import next_fast_len
    from scipy.ndimage import median_filter
    from scipy.optimize import minimize_scalar

    from dbbkit.dbb import diagnosis as dg
    rng = np.random.default_rng(11)
    for n in (1, 2, 3, 10, 777):
        x = rng.exponential(size=n)
        assert np.array_equal(dg._median3(x), median_filter(x, size=3, mode="nearest"))
        for size in {min(51, n), min(10, n), 1}:
            ref = median_filter(x, size=size, mode="nearest")
            assert np.array_equal(dg._running_median(x, size), ref)
            for j in (0, n // 2, n - 1):
                assert dg._running_median(x, size, at=j) == ref[j]
    assert all(dg._next_fast_len(n) == next_fast_len(n, real=True) for n in range(1, 2000))
    for i in range(40):
        c = rng.normal(size=5)
        f = lambda x: float(np.sin(c[0] * x + c[1]) + c[2] * (x - c[3]) ** 2)  # noqa: E731
        lo, hi = c[4] - 1.0, c[4] + 0.8
        ref = minimize_scalar(f, bounds=(lo, hi), method="bounded", options={"xatol": 1e-6})
        assert dg._fminbound(f, lo, hi, xatol=1e-6) == ref.x
    pos = 50 * np.cos(np.linspace(0, 7, 3001)) + rng.normal(0, 0.01, 3001)
    w = rng.normal(size=pos.size)
    for nf in (1, 2, 37, 784):
        f0, df = 0.04, 1 / 400
        got = dg._dft_uniform_grid(pos, w, f0, df, nf)
        ref = np.array([w @ np.exp(-2j * np.pi * (f0 + k * df) * pos) for k in range(nf)])
        assert np.max(np.abs(got - ref)) <= 1e-11 * np.sum(np.abs(w))


def test_cyclic_alternative_stops_only_once_the_comparison_is_decided():
    """The early stop returns a partial sum only when it already exceeds the bound:
    ``ess > bound`` is the same as for the full two-axis sum, for every bound, and below
    the bound the full sum is returned."""
    from dbbkit.dbb import diagnosis as dg
    rng = np.random.default_rng(5)
    n, r_mm = 6000, 50.0
    ang = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    u, v = r_mm * np.cos(ang), r_mm * np.sin(ang)
    # cyclic errors of both axes (x: 2 um at 10 mm, y: 1 um at 8 mm) seen in the radius
    radial = (2.0 * np.sin(2 * np.pi * u / 10.0) * np.cos(ang)
              + 1.0 * np.sin(2 * np.pi * v / 8.0) * np.sin(ang) + rng.normal(0, 0.3, n))
    d = dg.DirectionData("ccw", np.arange(n) * 1e-3, ang, ang, radial, u, v, 1000.0)
    excl = {"ccw": np.zeros(n, bool)}
    full = dg._cyclic_alternative([d], {"ccw": radial}, excl, r_mm)
    # below any trial the first trial (x, the larger cyclic error) decides at once
    first = dg._cyclic_alternative([d], {"ccw": radial}, excl, r_mm, stop_above=-1.0)
    assert 0.0 < first < full  # the second axis adds to the sum
    bounds = [-1.0, 0.0, 0.5 * first, first, 0.5 * (first + full), full, 2 * full]
    bounds += list(np.linspace(0.0, 1.2 * full, 25))
    for bound in bounds:
        got = dg._cyclic_alternative([d], {"ccw": radial}, excl, r_mm, stop_above=bound)
        assert (got > bound) == (full > bound)
        assert got <= full
        if got <= bound or bound >= full:
            assert got == full
        if bound < first:
            assert got == first


def test_background_peak_is_the_full_running_median_ratio():
    """The pruned peak search gives the same bin and the same ratio as the ratio over the
    full running-median background (planted peaks, ties, flat and short spectra)."""
    from dbbkit.dbb import diagnosis as dg
    rng = np.random.default_rng(3)
    cases = []
    for n in (5, 31, 40, 257, 3001):
        for kind in ("noise", "peak", "ties", "flat", "zeros"):
            x = rng.exponential(size=n)
            if kind == "peak":
                x[rng.integers(n)] *= 40.0
            elif kind == "ties":
                x = np.round(x, 1)
            elif kind == "flat":
                x = np.ones(n)
            elif kind == "zeros":
                x[: n // 2] = 0.0
            band = np.ones(n, bool)
            band[: n // 10] = False
            cases.append((x, band))
    for x, band in cases:
        for half in (3, 25):
            bg = dg._background(x, half)
            ratio = np.where(band, x / bg, 0.0)
            j = int(np.argmax(ratio))
            assert dg._background_peak(x, band, half) == (j, float(ratio[j]))


def _unobservable_by_mgs(data, both, cfg):
    """The unobservable columns by modified Gram-Schmidt on the columns themselves (the
    direct computation the diagnosis takes from the Gram matrix instead)."""
    from dbbkit.dbb import diagnosis as dg
    names, _, a, _ = dg._design(data, both, cfg, {})
    out, basis = [], []
    for j, nm in enumerate(names):
        v = a[:, j].astype(float).copy()
        norm = float(np.sqrt(v @ v))
        if norm == 0:
            out.append(nm)
            continue
        v /= norm
        for q in basis:
            v -= (q @ v) * q
        rest = float(np.sqrt(v @ v))
        if rest < 1e-4:
            out.append(nm)
            continue
        basis.append(v / rest)
    return out


@pytest.mark.parametrize("arc_deg", [(10.0, 170.0), (-80.0, 80.0), (30.0, 100.0),
                                     (0.0, 360.0), (5.0, 300.0)])
def test_unobservable_columns_match_gram_schmidt(arc_deg):
    """An arc without a reversal of an axis cannot separate that axis's backlash (and the
    other axis's lateral play) from the centre offset; the Gram-matrix test names the same
    columns as Gram-Schmidt on the columns, with the reason."""
    from dbbkit.dbb import diagnosis as dg
    r_mm, n = 50.0, 3000
    data = []
    for direction, seed in (("ccw", 1), ("cw", 2)):
        lo, hi = np.radians(arc_deg)
        ang = np.linspace(lo, hi, n) if direction == "ccw" else np.linspace(hi, lo, n)
        rng = np.random.default_rng(seed)
        data.append(dg.DirectionData(direction, np.arange(n) * 1e-3, np.mod(ang, 2 * np.pi),
                                     np.mod(ang, 2 * np.pi), rng.normal(0, 0.3, n),
                                     r_mm * np.cos(ang), r_mm * np.sin(ang), 3000.0))
    for dd, both in ((data, True), (data[:1], False)):
        cfg = {"cyclic": {}, "trans": {}, "vib": None, "drop": {}}
        got = dg._unobservable_columns(dd, both, cfg)
        assert sorted(got) == sorted(_unobservable_by_mgs(dd, both, cfg))
        lo, hi = arc_deg
        x_rev = any(lo < m * 180.0 < hi for m in range(-2, 3))
        y_rev = any(lo < 90.0 + m * 180.0 < hi for m in range(-2, 3))
        if both:  # the second direction's centre columns come last: one of them goes
            assert bool(got) == (not (x_rev and y_rev))
        else:
            assert ("back_x" in got) == (not x_rev) and ("back_y" in got) == (not y_rev)
            if "back_x" in got:
                assert got["back_x"] == "no x reversal inside the evaluated arc"


def test_spectrum_peak_from_a_prior_spectrum_is_the_full_argmax():
    """The peak found from a bound by another spectrum of the same grid is the argmax of
    the whole spectrum: near and far priors, a prior without the peak, flat weights."""
    from dbbkit.dbb import diagnosis as dg
    rng = np.random.default_rng(8)
    n, r_mm = 3000, 50.0
    ang = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    u = r_mm * np.cos(ang)
    d = dg.DirectionData("ccw", np.arange(n) * 1e-3, ang, ang, np.zeros(n), u,
                         r_mm * np.sin(ang), 1000.0)
    grid = dg._cyclic_grid([d], "x", r_mm)
    full_calls = []
    call = grid.dft.__class__.__call__

    def counted(self, w):
        full_calls.append(1)
        return call(self, w)
    base = 0.4 * np.sin(2 * np.pi * u / 10.0) * np.cos(ang)
    cases = [(base + rng.normal(0, 0.3, n), base + rng.normal(0, 0.3, n)),
             (base + rng.normal(0, 0.3, n), rng.normal(0, 0.3, n)),  # prior without peak
             (rng.normal(0, 0.3, n), rng.normal(0, 0.3, n)),
             (np.ones(n), np.ones(n))]
    for res, res1 in cases:
        w = dg._cyclic_weights([d], {"ccw": res}, grid)
        w1 = dg._cyclic_weights([d], {"ccw": res1}, grid)
        want = int(np.argmax(np.abs(grid.dft(w)) / grid.denom))
        for prior in (None, (w1, np.abs(grid.dft(w1))), (w, np.abs(grid.dft(w)))):
            full_calls.clear()
            try:
                grid.dft.__class__.__call__ = counted
                got = dg._spectrum_peak(grid, w, prior)
            finally:
                grid.dft.__class__.__call__ = call
            assert got == want
            if prior is not None and prior[0] is w:
                assert not full_calls  # its own spectrum: no second full product


def test_median_is_numpys_median():
    """The one-partition median equals numpy's (odd and even sizes, ties, one element)."""
    from dbbkit.dbb import diagnosis as dg
    rng = np.random.default_rng(4)
    for n in (1, 2, 3, 4, 7, 10, 101, 1000, 5991):
        for k in range(6):
            x = rng.normal(size=n)
            if k % 2:
                x = np.round(x, 1)  # ties
            if k == 4:
                x = np.abs(x)
            assert dg._median(x) == np.median(x)


def _two_directions(n=2500, arc=(0.0, 360.0), r_mm=50.0, seed=3):
    from dbbkit.dbb import diagnosis as dg
    data = []
    for direction, sd in (("ccw", seed), ("cw", seed + 1)):
        lo, hi = np.radians(arc)
        ang = np.linspace(lo, hi, n) if direction == "ccw" else np.linspace(hi, lo, n)
        rng = np.random.default_rng(sd)
        data.append(dg.DirectionData(direction, np.arange(n) * 1e-3, np.mod(ang, 2 * np.pi),
                                     np.mod(ang, 2 * np.pi),
                                     np.cumsum(rng.normal(0, 0.05, n)) + rng.normal(0, 0.3, n),
                                     r_mm * np.cos(ang), r_mm * np.sin(ang), 3000.0))
    return data


@pytest.mark.parametrize("cond_log10", [0, 3, 6, 7])
def test_normal_equations_with_refinement_equal_the_svd_least_squares(cond_log10):
    """The fit's normal equations (unit-scaled Gram, one refinement step) give the SVD
    least-squares solution to 1e-12 on well and ill-conditioned designs (two columns
    made nearly collinear, condition of the scaled Gram ~6 .. 4e7; column scales
    1e-3 .. 1e3): each coefficient times its column's rms, and the fitted values,
    relative to the data."""
    from dbbkit.dbb import diagnosis as dg
    rng = np.random.default_rng(int(cond_log10 * 10))
    n, p = 3000, 9
    x = rng.normal(size=(n, p)) * np.logspace(-3, 3, p)  # column scales 1e-3 .. 1e3
    x[:, 1] = x[:, 0] * (1e3 / 1e-3) ** (1 / 8) + 10 ** (-cond_log10 / 2) * x[:, 1]
    y = x @ rng.normal(size=p) + rng.normal(0, 0.1, n)
    keep = rng.random(n) > 0.05
    xk, yk = x[keep], y[keep]
    s = np.sqrt(np.mean(xk * xk, axis=0))
    want = np.linalg.lstsq(xk / s, yk, rcond=None)[0] / s

    def xt_residual(b):
        return (yk - xk @ b) @ xk
    gram = xk.T @ xk
    got = dg._gram_solve(gram, yk @ xk, xt_residual)
    d = np.sqrt(np.diag(gram))
    ev = np.linalg.eigvalsh(gram / np.outer(d, d))
    assert 10 ** cond_log10 / 10 < ev[-1] / ev[0] < dg.GRAM_CONDITION_MAX
    scale_y = np.max(np.abs(yk))
    assert np.max(np.abs((got - want) * s)) < 1e-12 * scale_y
    assert np.max(np.abs(xk @ got - xk @ want)) < 1e-12 * scale_y


def test_normal_equations_fall_back_to_the_svd():
    """A design whose scaled Gram is worse conditioned than GRAM_CONDITION_MAX, or with
    a zero column, is not solved by the normal equations; the fit then returns the SVD
    least squares bit for bit (a singular design included)."""
    from dbbkit.dbb import diagnosis as dg
    rng = np.random.default_rng(2)
    n = 2000
    x = rng.normal(size=(n, 4))
    x[:, 3] = x[:, 2] + 1e-6 * rng.normal(size=n)  # condition ~1e12
    y = rng.normal(size=n)
    assert dg._gram_solve(x.T @ x, y @ x, lambda b: (y - x @ b) @ x) is None
    x0 = x.copy()
    x0[:, 3] = 0.0
    assert dg._gram_solve(x0.T @ x0, y @ x0, lambda b: (y - x0 @ b) @ x0) is None
    # an arc without a y reversal: backlash y is a constant offset of y, i.e. the centre
    # offset; kept in the design, the fit takes the SVD path and equals it exactly
    data = _two_directions(arc=(10.0, 80.0))[:1]
    cfg = {"cyclic": {}, "trans": {}, "vib": None, "drop": {}}
    exclude = {"ccw": np.zeros(data[0].radial_um.size, bool)}
    calls = []
    orig = dg._fit_lstsq
    try:
        dg._fit_lstsq = lambda *a: calls.append(1) or orig(*a)
        names, coef, _ = dg._fit(data, False, cfg, exclude)
    finally:
        dg._fit_lstsq = orig
    assert calls
    names2, coef2, _ = orig(data, False, cfg, exclude)
    assert names == names2 and np.array_equal(coef, coef2)


@pytest.mark.parametrize("case", ["one", "both", "both_vib_cyc_trans"])
def test_fit_and_covariance_equal_the_direct_computation(case):
    """The fit from cached Gram matrices minus the excluded rows equals the SVD least
    squares of the kept rows, and the coefficient covariance from the reduced basis of
    harmonic rows equals the sandwich computed on the full design (its columns, and
    their cos t and sin t projections, filtered one by one), both to 1e-12."""
    from dbbkit.dbb import diagnosis as dg
    from dbbkit.dbb import noise as noisemod
    data = _two_directions()
    if case == "one":
        data = data[:1]
    both = len(data) == 2
    cfg = {"cyclic": {}, "trans": {}, "vib": None, "drop": {}}
    if case == "both_vib_cyc_trans":
        cfg = {"cyclic": {"x": 9.7, "y": 12.3}, "trans": {"x": (0.02, 0.03)}, "vib": 37.0,
               "drop": {}}
    rng = np.random.default_rng(5)
    exclude = {}
    for d in data:
        ex = np.zeros(d.radial_um.size, bool)
        for i in rng.integers(0, d.radial_um.size - 60, 4):
            ex[i:i + 50] = True
        exclude[d.direction] = ex
    names, coef, cols = dg._fit(data, both, cfg, exclude)
    names2, coef2, _ = dg._fit_lstsq(data, both, cfg, exclude)
    assert names == names2
    assert np.max(np.abs(coef - coef2)) <= 1e-12 * np.max(np.abs(coef2))
    res = [(d.radial_um - dg._evaluate(names, coef, cols[d.direction]), ~exclude[d.direction])
           for d in data]
    nmodel = noisemod.fit_ar(res)
    assert nmodel.order > 0
    got = dg._coefficient_covariance(data, names, cols, exclude, nmodel)
    # the direct sandwich: the design's rows, excluded ones zero, scaled; every product
    blocks = []
    for d in data:
        x = dg._stacked(d, names, cols[d.direction]).copy()
        x[exclude[d.direction]] = 0.0
        blocks.append(x)
    scale = np.sqrt(np.mean(np.vstack(blocks) ** 2, axis=0))
    scale[scale == 0] = 1.0
    blocks = [b / scale for b in blocks]
    inv = np.linalg.pinv(sum(b.T @ b for b in blocks))
    meats = nmodel.coefficient_covariances(blocks, [d.angle_rad for d in data])
    for g, meat in zip(got, meats):
        want = inv @ meat @ inv / np.outer(scale, scale)
        assert np.max(np.abs(g - want)) <= 1e-12 * np.max(np.abs(want))
    # the basis is smaller than the 3 p rows it stands for
    b, mix = dg._covariance_basis(data[0], names, cols[data[0].direction],
                                  ~exclude[data[0].direction], scale)
    assert b.shape[0] < mix.shape[0] and mix.shape == (3 * len(names), b.shape[0])


def test_transition_sse_grid_is_the_direct_sum_of_squares():
    """The transition search's sums of squares (prefix and suffix sums on the sorted
    points, and the one-delay products of the refinement) equal the direct
    ``sum (r - q (h - 1))^2`` with ``h = -1`` before the delay and ``1 - 2 exp(-(p -
    delay) / width)`` after (width 0: an ideal step at the delay)."""
    from dbbkit.dbb import diagnosis as dg
    rng = np.random.default_rng(6)
    pre = []
    for n in (300, 451):
        pre.append((rng.normal(0, 0.4, n), rng.normal(0, 1.5, n),
                    rng.uniform(0.0, np.radians(20.0), n)))
    sse = dg._TransitionSSE(pre)
    r = np.concatenate([t[0] for t in pre])
    q = np.concatenate([t[1] for t in pre])
    p = np.concatenate([t[2] for t in pre])

    def direct(delay, width):
        if width > 0:
            h = np.where(p < delay, -1.0, 1.0 - 2.0 * np.exp(-np.maximum(p - delay, 0) / width))
        else:
            h = np.where(p < delay, -1.0, 1.0)
        return float(np.sum((r - q * (h - 1.0)) ** 2))
    delays = np.radians([0.0, 0.3, 2.0, 7.5, 25.0])
    widths = np.radians([0.0, 1e-5, 0.1, 1.0, 4.0])
    for dl in delays:
        for got in (sse.grid([dl], widths)[0], sse.grid(delays, widths)[list(delays).index(dl)]):
            want = [direct(dl, w) for w in widths]
            assert np.allclose(got, want, rtol=1e-11, atol=0.0)


def test_block_mean_is_the_reshaped_mean():
    """Block means from strided slices (blocks of 2..7) equal numpy's reshaped mean bit
    for bit, a shorter last block included."""
    from dbbkit.dbb import diagnosis as dg
    rng = np.random.default_rng(9)
    for n in (1, 2, 7, 8, 100, 4712, 4713, 5991):
        x = rng.normal(0, 3.0, n) * 10.0 ** rng.integers(-3, 4, n)
        for k in range(1, 12):
            m = (n // k) * k
            want = x[:m].reshape(-1, k).mean(axis=1)
            if m < n:
                want = np.concatenate([want, [x[m:].mean()]])
            assert np.array_equal(dg._block_mean(x, k), want)


def test_spike_widths_and_masks_are_the_sample_walk():
    """The half-height run and the excluded tail of each reversal spike equal the walk
    sample by sample from the peak (random smoothed residuals, peaks at the edges)."""
    from dbbkit.dbb import diagnosis as dg
    rng = np.random.default_rng(12)
    n = 3000
    ang = np.mod(np.linspace(0.3, 0.3 + 2 * np.pi, n), 2 * np.pi)
    d = dg.DirectionData("ccw", np.arange(n) * 1e-3, ang, ang, np.zeros(n),
                         50 * np.cos(ang), 50 * np.sin(ang), 3000.0)
    dps = 360.0 / n
    for trial in range(20):
        sm = np.cumsum(rng.normal(0, 0.2, n)) * 0.05 + rng.normal(0, 0.1, n)
        for _, i in dg._reversals(d):
            sm[i:i + 40] += rng.choice([-1, 1]) * rng.uniform(0, 3) * np.exp(-np.arange(40) / 8)
        span = int(rng.integers(2, 200))
        thr, sig_sm = float(rng.uniform(0.1, 1.0)), float(rng.uniform(0.05, 0.5))
        got, mask = dg._spikes(d, sm, 3, dps, span, thr, sig_sm)
        want_mask = np.zeros(n, bool)
        k = 0
        for _, i in dg._reversals(d):
            seg = sm[i:min(n, i + span)]
            if seg.size < 2:
                continue
            j = int(np.argmax(np.abs(seg)))
            half = abs(seg[j]) / 2
            lo = j
            while lo > 0 and abs(seg[lo - 1]) >= half:
                lo -= 1
            hi = j
            while hi < seg.size - 1 and abs(seg[hi + 1]) >= half:
                hi += 1
            assert got[k].width_deg == (hi - lo + 1) * dps
            if abs(seg[j]) > thr:
                end = hi
                floor_ = max(2 * sig_sm, 0.05 * abs(seg[j]))
                while end < seg.size - 1 and abs(seg[end + 1]) >= floor_:
                    end += 1
                margin = max(1, int(round(0.5 / dps)))
                want_mask[max(0, i - margin):min(n, i + int(1.5 * (end + 1)) + margin)] = True
            k += 1
        assert k == len(got)
        assert np.array_equal(mask, want_mask)
