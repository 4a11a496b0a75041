"""Margins and robust stability against analytic loops and the closed-loop simulator."""
import math

import numpy as np
import pytest

from dbbkit.control.design import design
from dbbkit.control.lti import DiscreteTF
from dbbkit.control.margins import (axis_loops, design_margins, loop_margins,
                                    standstill_vcmd_rms_rpm, unmodelled_weight)
from dbbkit.ident.profile import builtin_profile


@pytest.mark.parametrize("k", [0.5, 1.0, 1.5])
def test_integrator_with_delay_matches_the_analytic_margins(k):
    """L = K z^-1/(1 - z^-1): phase -90 - w/2, so the phase crossover is at Nyquist with
    |L| = K/2 (GM = 2/K, the pole 1 - K reaches -1 at K = 2) and the gain crossover at
    w_c = 2 asin(K/2), PM = 90 deg - asin(K/2)."""
    m = loop_margins(DiscreteTF([0.0, k], [1.0, -1.0]))
    assert m.stable and m.max_pole_radius == pytest.approx(abs(1 - k))
    assert m.gain_margin_db == pytest.approx(20 * math.log10(2 / k), abs=1e-6)
    assert m.phase_margin_deg == pytest.approx(90 - math.degrees(math.asin(k / 2)), abs=1e-3)


def test_unstable_loop_has_no_margins():
    m = loop_margins(DiscreteTF([0.0, 2.5], [1.0, -1.0]))
    assert not m.stable and m.gain_margin_db == -math.inf


def test_unmodelled_weight_is_delay_and_gain_error():
    w = np.array([1e-4, 0.5, math.pi])
    wu = unmodelled_weight(w)
    assert wu[0] == pytest.approx(0.1, abs=1e-3)           # the gain error at DC
    assert wu[-1] == pytest.approx(2.1)                    # -1.1 - 1 at Nyquist
    assert wu[1] == pytest.approx(abs(1.1 * np.exp(-0.5j) - 1))


@pytest.fixture(scope="module")
def paper():
    prof = builtin_profile("paper-vmc")
    return prof, design(prof)


def test_paper_design_margins(paper):
    """The axis loop (position + DDOB) of the paper design keeps about 7 dB and 41 deg on
    its own model; the nominal closed-loop poles are the position loop's (the DDOB is
    invisible to the nominal loop), the CCC margin is NOTES.md 1.6's."""
    prof, des = paper
    ms = design_margins(prof, des)
    assert set(ms) == {"axis_x", "axis_y", "ddob_x", "ddob_y", "ccc"}
    for a in "xy":
        m = ms[f"axis_{a}"]
        assert m.stable and 6.0 < m.gain_margin_db < 8.0 and 38 < m.phase_margin_deg < 45
        pole = des.axes[a].position_loop.max_pole_radius
        assert m.max_pole_radius == pytest.approx(pole, abs=1e-6)
        assert m.robust_peak < 1.0
    gm_c = des.ccc_margins.gain_margin
    assert 10 ** (ms["ccc"].gain_margin_db / 20) == pytest.approx(gm_c, rel=0.02)


def test_gain_margin_predicts_the_stability_limit(paper):
    """Scaling the plant by the gain margin puts a closed-loop pole on the unit circle."""
    prof, des = paper
    ms = design_margins(prof, des)
    vm = prof.axes["x"].velocity_model
    v = DiscreteTF(vm.num, vm.den, 1e-3)
    gm = 10 ** (ms["axis_x"].gain_margin_db / 20)
    ad = des.axes["x"]
    below = axis_loops(DiscreteTF(np.asarray(v.num) * gm * 0.98, v.den, 1e-3),
                       ad.kp_rpm_per_mm, des.lead_mm, ad.ddob)
    above = axis_loops(DiscreteTF(np.asarray(v.num) * gm * 1.02, v.den, 1e-3),
                       ad.kp_rpm_per_mm, des.lead_mm, ad.ddob)
    assert below.max_pole_radius() < 1.0 < above.max_pole_radius()


def test_standstill_noise_matches_a_simulation(paper):
    """The Lyapunov RMS of the velocity command equals the RMS of a long simulation of the
    linear closed loop driven by white feedback and velocity noise (3 %)."""
    prof, des = paper
    vm = prof.axes["x"].velocity_model
    ad = des.axes["x"]
    loops = axis_loops(DiscreteTF(vm.num, vm.den, 1e-3), ad.kp_rpm_per_mm, des.lead_mm,
                       ad.ddob)
    sx, sv = 0.3e-3, 0.05
    rms = standstill_vcmd_rms_rpm(loops, noise_fb_mm=sx, noise_vel_rpm=sv)
    a, b, c, d = loops.closed_loop()
    rng = np.random.default_rng(1)
    n = 200_000
    u = rng.standard_normal((n, 2)) * [sx, sv]
    x = np.zeros(a.shape[0])
    out = np.empty(n)
    for i in range(n):
        out[i] = c[0] @ x + d[0] @ u[i]
        x = a @ x + b @ u[i]
    assert np.std(out[1000:]) == pytest.approx(rms, rel=0.03)
    # a higher DDOB cut-off amplifies the velocity noise more
    hi = design(prof, ddob_cutoff_hz=150)
    l2 = axis_loops(DiscreteTF(vm.num, vm.den, 1e-3), hi.axes["x"].kp_rpm_per_mm, hi.lead_mm,
                    hi.axes["x"].ddob)
    assert standstill_vcmd_rms_rpm(l2, noise_fb_mm=sx, noise_vel_rpm=sv) > 1.3 * rms
