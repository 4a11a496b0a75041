"""CCC (paper Eqs. 7-15): Koren's gains, the CETF and the friction-free circle (NOTES pitfall 7)."""
import math

import numpy as np
import pytest

from dbbkit.control.ccc import ccc_correction, ccc_gains, cetf, cetf_margins, contour_error_estimate
from dbbkit.control.design import paper_design
from dbbkit.ident.profile import builtin_profile

from _circle_sim import run_circle


@pytest.mark.parametrize("ccw", [True, False])
def test_eps_is_radial_error_to_second_order(ccw):
    """eps = |x| - R (CCW) or R - |x| (CW) to O(E^3/R^2); the correction points back."""
    rng = np.random.default_rng(1)
    R = 50.0
    phi = rng.uniform(0, 2 * np.pi, 200)
    ex, ey = rng.normal(0, 0.02, 200), rng.normal(0, 0.02, 200)     # 20 um errors
    rx, ry = R * np.cos(phi), R * np.sin(phi)
    theta = phi + (np.pi / 2 if ccw else -np.pi / 2)
    cx, cy = ccc_gains(ex, ey, theta, R, ccw=ccw)
    eps = contour_error_estimate(ex, ey, cx, cy)
    radial = np.hypot(rx - ex, ry - ey) - R
    out = np.stack([np.cos(phi), np.sin(phi)])
    e_r = ex * out[0] + ey * out[1]
    s = 1.0 if ccw else -1.0
    # Koren's formula is -n.e + |E|^2/(2R): exact to first order, and its second-order term
    # differs from the true one by e_r^2/(2R)
    np.testing.assert_allclose(eps, s * (-e_r + (ex ** 2 + ey ** 2) / (2 * R)), atol=1e-15)
    assert np.all(np.abs(eps - s * radial) <= e_r ** 2 / (2 * R) * 1.01 + 1e-10)
    assert np.corrcoef(eps, s * radial)[0, 1] > 0.999999
    dx, dy = ccc_correction(ex, ey, theta, R, 1.3, ccw=ccw)
    # the corrected command moves the axis towards the circle: (dx, dy) . outward = -1.3 radial
    np.testing.assert_allclose(dx * out[0] + dy * out[1], -1.3 * radial, rtol=3e-3, atol=1e-6)
    assert np.all(np.sign(dx * out[0] + dy * out[1]) == -np.sign(radial))


def test_line_gains_give_normal_deviation():
    th = math.radians(30.0)
    # actual point displaced by 5 um to the left of the direction of travel: e = -5um * n_left
    n_left = np.array([-math.sin(th), math.cos(th)])
    e = -0.005 * n_left + 0.01 * np.array([math.cos(th), math.sin(th)])   # plus along-path
    cx, cy = ccc_gains(e[0], e[1], th)
    assert (cx, cy) == (pytest.approx(math.sin(th)), pytest.approx(math.cos(th)))
    assert contour_error_estimate(e[0], e[1], cx, cy) == pytest.approx(-0.005)
    dx, dy = ccc_correction(e[0], e[1], th, math.inf, 2.0)
    np.testing.assert_allclose([dx, dy], 2.0 * -0.005 * n_left, atol=1e-15)


def test_cetf_margins_match_notes():
    """NOTES.md 1.6: at position-error level the normal gain Kp(1+C) has a gain margin of
    4.0-4.9 and the low-frequency contour error is cut by 1/(1+C)."""
    d = paper_design()
    tx, ty = (d.axes[a].position_loop.tf(d.sample_period_s) for a in "xy")
    m = cetf_margins(tx, ty, 1.3)
    assert 4.0 <= m.normal_gain_margin <= 4.9
    assert m.max_pole_radius < 1.0
    assert m.lf_attenuation == pytest.approx(1 / 2.3)
    for th in (0.0, math.pi / 4, math.pi / 2):
        assert cetf(tx, ty, 1.3, th).dc_gain() == pytest.approx(1 / 2.3, rel=1e-9)
    # beyond the margin the frozen-angle loop is unstable
    assert not cetf(tx, ty, 1.3 * m.gain_margin * 1.05, 0.0).is_stable() or \
        not cetf(tx, ty, 1.3 * m.gain_margin * 1.05, math.pi / 2).is_stable()


def test_ccc_halves_radial_error_of_friction_free_circle():
    """NOTES.md pitfall 7 / 3.4: friction-free P + printed ZPETC at R50 F3000 on the V-based
    plant gives ~4.2 um (printed-P vs V-loop mismatch); CCC brings it to ~1.8 um."""
    prof = builtin_profile()
    d = paper_design()
    b, _ = run_circle(d, prof)
    dd, _ = run_circle(d, prof, ccc=True)
    assert b == pytest.approx(4.2, abs=0.3)
    assert dd == pytest.approx(1.8, abs=0.3)
    assert dd <= 0.5 * b
