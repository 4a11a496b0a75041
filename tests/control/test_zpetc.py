"""ZPETC (paper Eqs. 1-6) against the paper's printed Zx/Zy and zero-phase identities."""
import math

import numpy as np
import pytest

from dbbkit.control.lti import DiscreteTF
from dbbkit.control.zpetc import position_loop, unacceptable_zeros, zpetc, zpetc_response
from dbbkit.errors import DesignError
from dbbkit.ident.profile import paper_models

PM = paper_models()
TS = 0.001


@pytest.mark.parametrize("a", ["x", "y"])
def test_printed_P_reproduces_printed_Z(a):
    """NOTES.md 1.5: Z = z^3 A/A(1) from the corrected Px/Py equals the printed Zx/Zy up to
    the rounding of A (shape within 1e-6) and the printed sum (~3e-4, renormalised)."""
    P = PM["P" + a]
    z = zpetc(DiscreteTF(P["num"], P["den"], TS))
    assert z.preview == 3 and z.n_unacceptable_zeros == 0
    assert math.fsum(z.coef) == pytest.approx(1.0, abs=1e-13)
    printed = np.array(PM["Z" + a]["printed"])
    np.testing.assert_allclose(z.coef / z.coef[0], printed / printed[0], atol=1.5e-6)
    np.testing.assert_allclose(z.coef, printed / printed.sum(), rtol=4e-4)
    np.testing.assert_allclose(z.coef, PM["Z" + a]["coef_zpos3_to_zneg2"], rtol=1e-10)
    # and it is z^3 A/A(1)
    A = np.array(P["den"])
    np.testing.assert_allclose(z.coef, A / A.sum(), rtol=1e-10)


def _paper_loop(a):
    V = DiscreteTF(PM["V" + a]["num"], PM["V" + a]["den"], TS)
    k = PM["derived"][a.upper()]["k_position_increment_per_velocity_unit"]
    return V, position_loop(V, 0.035 * 1000 * 6 * k, 10.0)


@pytest.mark.parametrize("a", ["x", "y"])
def test_velocity_model_loop(a):
    """T = kp g V/(1 - z^-1 + kp g V): DC gain 1, delay 3, the printed P lag (NOTES 1.4)."""
    V, T = _paper_loop(a)
    assert T.dc_gain() == pytest.approx(1.0, abs=1e-12)
    assert T.delay == 3
    assert T.mean_delay() * 1e-3 * 1e3 == pytest.approx(
        PM["derived"][a.upper()]["P_mean_delay_ms"], abs=0.01)
    np.testing.assert_allclose(np.sort_complex(T.zeros()), np.sort_complex(V.zeros()),
                               atol=1e-9)


@pytest.mark.parametrize("a", ["x", "y"])
def test_velocity_model_zpetc_zero_phase_unity(a):
    """ZPETC x loop: zero phase and unity gain to 1e-6 below 10 Hz (the paper's Eq. 5)."""
    _, T = _paper_loop(a)
    z = zpetc(T)
    assert z.preview == 3 and z.n_unacceptable_zeros == 0
    assert math.fsum(z.coef) == pytest.approx(1.0, abs=1e-13)
    w = 2 * np.pi * np.linspace(0.0, 10.0, 401) * TS
    r = zpetc_response(z, w) * T.freqresp(w)
    assert np.max(np.abs(np.abs(r) - 1)) < 1e-6
    assert np.max(np.abs(np.angle(r))) < 1e-6


def test_fir_contract_tracks_a_smooth_reference():
    """Applied as r_z[n] = sum coef[i] r[n+preview-i], the loop output equals r."""
    _, T = _paper_loop("x")
    z = zpetc(T)
    n = 3000
    t = np.arange(n) * TS
    r = 5.0 * (1 - np.cos(2 * np.pi * 2.0 * (t - 0.1))) * (t > 0.1)   # at rest first
    rp = np.concatenate([r, np.full(z.preview, r[-1])])
    rz = np.convolve(rp, z.coef)[z.preview:z.preview + n]
    y = T.lfilter(rz)
    assert np.max(np.abs(y - r)[:-200]) < 1e-9


def _test_plant(extra_zeros):
    """Closed-loop-like test plant z^-2 b0 prod(1 - q z^-1) / A with DC gain 1."""
    b = np.real(np.poly([0.4] + list(extra_zeros)))
    A = np.real(np.poly([0.9, 0.7 + 0.2j, 0.7 - 0.2j]))
    num = np.concatenate([[0, 0], b * A.sum() / b.sum()])
    return DiscreteTF(num, A, TS)


@pytest.mark.parametrize("zeros,n_bad", [([-1.2], 1), ([-0.98], 1), ([-1.2, -0.98], 2),
                                         ([1.3], 1), ([-0.5], 0)])
def test_unacceptable_zeros_get_dpf(zeros, n_bad):
    """Zeros at -1.2 (unstable) and -0.98 (near -1) are not cancelled: DPF (Eq. 4),
    p extra samples of preview, Z T = B_u(z) B_u(z^-1)/B_u(1)^2: real, DC 1 (Eq. 5)."""
    T = _test_plant(zeros)
    z = zpetc(T)
    assert z.n_unacceptable_zeros == n_bad
    assert z.preview == 2 + n_bad
    assert math.fsum(z.coef) == pytest.approx(1.0, abs=1e-13)
    w = np.linspace(0.0, np.pi, 301)
    r = zpetc_response(z, w) * T.freqresp(w)
    assert np.max(np.abs(r.imag)) < 1e-8            # zero phase at every frequency
    assert r[0].real == pytest.approx(1.0, abs=1e-12)
    bu = np.real(np.poly(z.unacceptable)) if n_bad else np.array([1.0])
    expect = np.abs(np.polyval(bu[::-1], np.exp(-1j * w))) ** 2 / bu.sum() ** 2
    np.testing.assert_allclose(r.real, expect, atol=1e-8)
    # the FIR is bounded (no unstable inverse)
    assert np.all(np.isfinite(z.coef)) and np.max(np.abs(z.coef)) < 1e4


def test_threshold_documented_values():
    m = unacceptable_zeros(np.array([-1.2, -0.98, -0.624, 0.153 + 0.525j, 0.96, -0.75]))
    assert m.tolist() == [True, True, False, False, True, True]


def test_unstable_loop_is_design_error():
    with pytest.raises(DesignError, match="unstable"):
        zpetc(DiscreteTF([0, 1.0], [1, -1.1]))
