"""Stability margins and robust stability of the integrated controller's loops.

Per axis, with the velocity model ``V`` (velocity command [rpm] -> velocity [rpm]), the
position integrator ``I = k / (1 - z^-1)`` (``k = lead / 60 Ts`` mm per rpm and sample),
the position gain ``kp`` and the DDOB filters (``dhat = F1 v - F2 w``, ``w = u - dhat``;
:mod:`dbbkit.control.ddob`), the signals leave the controller as (``n_x``, ``n_v`` the
feedback and velocity measurement noise, reference 0)::

    w = -(K1 (I v + n_x) + K2 (v + n_v)),   K1 = kp / (1 - F2),   K2 = F1 / (1 - F2)

so the loop broken at the drive input (where an actuator gain or delay error enters) is

    L_axis = (K1 I + K2) V                       (the axis loop: position + DDOB)
    L_ddob = K2 V                                (the DDOB loop alone, position loop open)

and, for the contouring loop of cross-coupled control at a frozen tangent angle ``theta``
(NOTES.md 1.6; the DDOB is invisible to the reference path on the nominal model),
``L_ccc = C (sin^2(theta) T_x + cos^2(theta) T_y)`` with ``T`` the closed position loops.

Margins (Skogestad & Postlethwaite 2005, Sect. 2.4): the **gain margin** is ``1/|L|`` at
the phase crossovers (``angle L = -180 deg``) where ``|L| < 1`` (the factor by which the
loop gain may grow), the **phase margin** ``180 deg + angle L`` at the gain crossovers
(``|L| = 1``), both the smallest over all crossovers, after checking that the nominal closed
loop is stable (poles of ``1 + L`` inside the unit circle). ``gain_reduction_margin_db`` is
the factor by which the gain may *drop* (phase crossovers where ``|L| > 1``; the axis loop
has two integrators, the position's and the DDOB's, so its phase starts at -180 deg).

**Robust stability** (Skogestad & Postlethwaite 2005, Sect. 7.5, Eq. 7.33): a plant
``V (1 + Delta)`` with ``|Delta(e^jw)| <= W(w)`` is stabilised by a controller that
stabilises ``V`` iff ``|W T| < 1`` at every frequency, ``T = L / (1 + L)`` the
complementary sensitivity at the drive input. :func:`uncertainty_weight` combines the
identified model's 95 % band (draws of the ARX parameters from their covariance) with an
unmodelled-dynamics weight, by default one extra sample of delay and a 10 % gain error:
``W_u(w) = max_{e = +-0.1} |(1 + e) e^{-jw} - 1|``. The peak ``max |W T|`` is reported
per loop (``robust_peak``); below 1 means robustly stable.

**Noise amplification at standstill**: the closed-loop transfer functions from ``n_x``
and ``n_v`` to ``w`` are ``-S K1`` and ``-S K2`` (``S = 1/(1 + L_axis)``); for white
noise of standard deviations ``sigma_x`` [mm], ``sigma_v`` [rpm] the velocity command's
RMS is ``sqrt(sigma_x^2 ||S K1||_2^2 + sigma_v^2 ||S K2||_2^2)`` [rpm]
(:func:`standstill_vcmd_rms_rpm`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dbbkit.control.ddob import DdobFilter
from dbbkit.control.design import ControllerDesign
from dbbkit.control.lti import DiscreteTF, poly_add

__all__ = ["LoopMargins", "AxisLoops", "axis_loops", "loop_margins", "uncertainty_weight",
           "unmodelled_weight", "model_band_weight", "standstill_vcmd_rms_rpm",
           "design_margins", "ccc_loop_margins", "N_FREQ"]

#: frequency grid (log-spaced from 1e-4 rad/sample to Nyquist)
N_FREQ = 2000


def _grid(n: int = N_FREQ) -> np.ndarray:
    return np.concatenate([np.geomspace(1e-4, math.pi * 0.999, n - 1), [math.pi]])


@dataclass(frozen=True)
class LoopMargins:
    """Margins of one loop (module docstring). ``inf`` when a crossover never occurs.

    Attributes
    ----------
    stable : bool
        The nominal closed loop is stable.
    max_pole_radius : float
        Largest closed-loop pole magnitude [-].
    gain_margin_db : float
        Factor by which the loop gain may grow [dB] (``-inf`` when unstable).
    phase_margin_deg : float
        [deg] (``-inf`` when unstable).
    gain_reduction_margin_db : float
        Factor by which the loop gain may drop [dB].
    gain_crossover_hz, phase_crossover_hz : float or None
        Where the margins are read [Hz]; None without a crossover.
    robust_peak : float or None
        ``max |W T|`` against the uncertainty weight (below 1: robustly stable) [-].
    robust_peak_hz : float or None
        Where the peak is [Hz].
    """

    stable: bool
    max_pole_radius: float
    gain_margin_db: float
    phase_margin_deg: float
    gain_reduction_margin_db: float
    gain_crossover_hz: float | None
    phase_crossover_hz: float | None
    robust_peak: float | None = None
    robust_peak_hz: float | None = None

    def to_json(self) -> dict:
        """The margins as a dict, keys as the attributes (infinities kept).

        Returns
        -------
        dict
        """
        return {"stable": self.stable, "max_pole_radius": self.max_pole_radius,
                "gain_margin_db": self.gain_margin_db,
                "phase_margin_deg": self.phase_margin_deg,
                "gain_reduction_margin_db": self.gain_reduction_margin_db,
                "gain_crossover_hz": self.gain_crossover_hz,
                "phase_crossover_hz": self.phase_crossover_hz,
                "robust_peak": self.robust_peak, "robust_peak_hz": self.robust_peak_hz}


@dataclass(frozen=True)
class AxisLoops:
    """The blocks of one axis (module docstring).

    Attributes
    ----------
    v : DiscreteTF
        Velocity model (velocity command [rpm] -> velocity [rpm]).
    kp : float
        Position gain [rpm/mm].
    k : float
        Integrator gain [mm per rpm and sample].
    f1, f2 : DiscreteTF or None
        DDOB filters (None without DDOB).
    """

    v: DiscreteTF
    kp: float
    k: float
    f1: DiscreteTF | None
    f2: DiscreteTF | None

    @property
    def ts(self) -> float:
        """Sample period [s]."""
        return self.v.ts

    def responses(self, w: np.ndarray) -> dict[str, np.ndarray]:
        """Frequency responses at ``w``, computed block by block (never from products of
        high-order polynomials).

        Parameters
        ----------
        w : ndarray
            Frequencies [rad/sample].

        Returns
        -------
        dict of str to ndarray or None
            ``axis`` = L_axis, ``ddob`` = L_ddob (or None), ``k1``, ``k2`` (None without
            DDOB), ``v``; complex.
        """
        z1 = np.exp(-1j * np.asarray(w, float))
        vv = self.v.freqresp(w)
        integ = self.k / (1.0 - z1)
        if self.f1 is None:
            k1 = np.full(vv.shape, self.kp, dtype=complex)
            return {"axis": k1 * integ * vv, "ddob": None, "k1": k1, "k2": None, "v": vv}
        a = 1.0 / (1.0 - self.f2.freqresp(w))
        k1 = self.kp * a
        k2 = self.f1.freqresp(w) * a
        return {"axis": (k1 * integ + k2) * vv, "ddob": k2 * vv, "k1": k1, "k2": k2, "v": vv}

    def closed_loop(self, *, open_position: bool = False):
        """State space of the closed axis loop, inputs ``[n_x, n_v]`` (feedback [mm] and
        velocity measurement noise [rpm]), output ``w`` [rpm]; built from each block's own
        realisation, so that its eigenvalues (the closed-loop poles) are well conditioned.

        Parameters
        ----------
        open_position : bool
            Drop the position feedback (the DDOB loop alone).

        Returns
        -------
        A, B, C, D : ndarray
            The state-space matrices.
        """
        import scipy.signal

        def ss(tf: DiscreteTF):
            import warnings
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", scipy.signal.BadCoefficients)
                a, b, c, d = scipy.signal.tf2ss(*_same_len(tf.num, tf.den))
            return (np.atleast_2d(a), np.atleast_2d(b).reshape(-1, 1),
                    np.atleast_2d(c).reshape(1, -1), float(np.atleast_2d(d)[0, 0]))

        av, bv, cv, dv = ss(self.v)
        if abs(dv) > 0:
            raise ValueError("the velocity model must be strictly proper")
        blocks = [(av, bv, cv)]
        if self.f1 is not None:
            a1, b1, c1, d1 = ss(self.f1)
            a2, b2, c2, d2 = ss(self.f2)
            if abs(d2) > 0:
                raise ValueError("DDOB F2 must be strictly proper")
        nv = av.shape[0]
        n1 = a1.shape[0] if self.f1 is not None else 0
        n2 = a2.shape[0] if self.f1 is not None else 0
        n = nv + 1 + n1 + n2
        kp = 0.0 if open_position else self.kp
        # signals as rows over [state | n_x, n_v]
        iv, ii, i1, i2 = 0, nv, nv + 1, nv + 1 + n1
        vrow = np.zeros(n + 2)
        vrow[iv:iv + nv] = cv[0]
        xrow = np.zeros(n + 2)
        xrow[ii] = 1.0
        xrow += self.k * vrow
        vm = vrow.copy()
        vm[n + 1] = 1.0                                   # measured velocity
        wrow = -kp * xrow
        wrow[n] -= kp                                     # feedback noise
        if self.f1 is not None:
            f1row = np.zeros(n + 2)
            f1row[i1:i1 + n1] = c1[0]
            f1row += d1 * vm
            f2row = np.zeros(n + 2)
            f2row[i2:i2 + n2] = c2[0]
            wrow = wrow - f1row + f2row
        big = np.zeros((n, n + 2))
        big[iv:iv + nv, iv:iv + nv] = av
        big[iv:iv + nv] += bv @ wrow[None, :]
        big[ii] = xrow
        if self.f1 is not None:
            big[i1:i1 + n1, i1:i1 + n1] = a1
            big[i1:i1 + n1] += b1 @ vm[None, :]
            big[i2:i2 + n2, i2:i2 + n2] = a2
            big[i2:i2 + n2] += b2 @ wrow[None, :]
        keep = np.arange(n) if not open_position else np.delete(np.arange(n), ii)
        return (big[np.ix_(keep, keep)], big[keep, n:], wrow[None, keep], wrow[None, n:])

    def max_pole_radius(self, *, open_position: bool = False) -> float:
        """Largest closed-loop pole magnitude (eigenvalues of :meth:`closed_loop`).

        Parameters
        ----------
        open_position : bool
            Of the DDOB loop alone.

        Returns
        -------
        float
            [-]; below 1 is stable.
        """
        a, _, _, _ = self.closed_loop(open_position=open_position)
        return float(np.max(np.abs(np.linalg.eigvals(a))))


def _same_len(num, den):
    n = max(len(num), len(den))
    return np.pad(np.asarray(num, float), (0, n - len(num))), \
        np.pad(np.asarray(den, float), (0, n - len(den)))


def axis_loops(v: DiscreteTF, kp_rpm_per_mm: float, lead_mm: float,
               ddob: DdobFilter | None) -> AxisLoops:
    """The loops of one axis from its velocity model, gain and DDOB.

    Parameters
    ----------
    v : DiscreteTF
        Velocity model (rpm -> rpm).
    kp_rpm_per_mm : float
        Position gain [rpm/mm].
    lead_mm : float
        Table travel per motor revolution [mm].
    ddob : DdobFilter or None
        The DDOB; None without one.

    Returns
    -------
    AxisLoops
    """
    ts = v.ts
    k = float(lead_mm) / 60.0 * ts
    if ddob is None:
        return AxisLoops(v, float(kp_rpm_per_mm), k, None, None)
    f1 = DiscreteTF(np.asarray(ddob.f1_num, float), np.asarray(ddob.f1_den, float), ts)
    f2 = DiscreteTF(np.asarray(ddob.f2_num, float), np.asarray(ddob.f2_den, float), ts)
    return AxisLoops(v, float(kp_rpm_per_mm), k, f1, f2)


def _interp_cross(x0: float, x1: float, y0: float, y1: float, level: float) -> float:
    return x0 if y1 == y0 else x0 + (level - y0) * (x1 - x0) / (y1 - y0)


def loop_margins(loop: DiscreteTF | np.ndarray, *, weight: np.ndarray | None = None,
                 w: np.ndarray | None = None, max_pole_radius: float | None = None,
                 ts: float | None = None) -> LoopMargins:
    """Gain and phase margins of a negative-feedback loop ``L`` (module docstring).

    Parameters
    ----------
    loop : DiscreteTF or ndarray
        Open loop ``L``, or its complex response on ``w`` (then give ``max_pole_radius``
        of the closed loop and ``ts``).
    weight : ndarray, optional
        Multiplicative uncertainty bound ``W`` on the grid ``w``; gives ``robust_peak``
        ``= max |W L / (1 + L)|``.
    w : ndarray, optional
        Frequency grid [rad/sample] (default :data:`N_FREQ` log-spaced points).
    max_pole_radius : float, optional
        Closed-loop pole radius; default from the roots of ``den + num`` of ``loop``.
    ts : float, optional
        Sample period [s] when ``loop`` is a response (default 1).

    Returns
    -------
    LoopMargins
    """
    w = _grid() if w is None else np.asarray(w, float)
    if isinstance(loop, DiscreteTF):
        ts = loop.ts
        h = loop.freqresp(w)
        if max_pole_radius is None:
            cl = np.trim_zeros(poly_add(loop.den, loop.num), "b")
            max_pole_radius = float(np.max(np.abs(np.roots(cl)))) if len(cl) > 1 else 0.0
    else:
        h = np.asarray(loop, complex)
        ts = 1.0 if ts is None else float(ts)
    r = float(max_pole_radius)
    stable = r < 1.0
    mag = np.abs(h)
    ph = np.degrees(np.unwrap(np.angle(h)))
    rel = np.mod(ph + 180.0 + 180.0, 360.0) - 180.0          # angle(L) + 180, wrapped
    gm_up, gm_down = math.inf, math.inf
    f_pc = None
    for i in np.flatnonzero(np.sign(rel[:-1]) != np.sign(rel[1:])):
        if abs(rel[i] - rel[i + 1]) > 180.0:   # a wrap, not a crossing
            continue
        wc = _interp_cross(w[i], w[i + 1], rel[i], rel[i + 1], 0.0)
        m = float(np.interp(wc, w[i:i + 2], mag[i:i + 2]))
        if m < 1.0:
            if -20 * math.log10(m) < gm_up:
                gm_up, f_pc = -20 * math.log10(m), wc / (2 * math.pi * ts)
        elif m > 1.0:
            gm_down = min(gm_down, 20 * math.log10(m))
    pm = math.inf
    f_gc = None
    ldb = 20 * np.log10(np.maximum(mag, 1e-300))
    for i in np.flatnonzero(np.sign(ldb[:-1]) != np.sign(ldb[1:])):
        wc = _interp_cross(w[i], w[i + 1], ldb[i], ldb[i + 1], 0.0)
        p = float(np.interp(wc, w[i:i + 2], rel[i:i + 2])) if abs(rel[i] - rel[i + 1]) < 180 \
            else float(rel[i])
        if abs(p) < abs(pm):
            pm, f_gc = abs(p), wc / (2 * math.pi * ts)
    peak = peak_hz = None
    if weight is not None:
        t = np.abs(h / (1.0 + h)) * np.asarray(weight, float)
        k = int(np.argmax(t))
        peak, peak_hz = float(t[k]), float(w[k] / (2 * math.pi * ts))
    if not stable:
        gm_up, pm = -math.inf, -math.inf
    return LoopMargins(stable, r, float(gm_up), float(pm), float(gm_down), f_gc, f_pc,
                       peak, peak_hz)


def unmodelled_weight(w: np.ndarray, *, delay_samples: int = 1,
                      gain_error: float = 0.1) -> np.ndarray:
    """``max_{e = +-gain_error} |(1 + e) e^{-j w delay} - 1|``: the multiplicative error of
    an extra delay and a gain error (the maximum over the real interval is at an end).

    Parameters
    ----------
    w : ndarray
        Frequencies [rad/sample].
    delay_samples : int
        Extra delay [samples].
    gain_error : float
        Relative gain error [-].

    Returns
    -------
    ndarray
        The weight ``W_u`` [-].
    """
    z = np.exp(-1j * np.asarray(w, float) * int(delay_samples))
    return np.maximum(np.abs((1 + gain_error) * z - 1), np.abs((1 - gain_error) * z - 1))


def model_band_weight(num, den, nk: int, coef_cov, w: np.ndarray, *, n_draws: int = 200,
                      seed: int = 0, level: float = 97.5) -> np.ndarray:
    """Relative error of the identified velocity model within its parameter uncertainty:
    the ``level`` percentile over Gaussian ARX draws of ``|V_draw / V - 1|`` at ``w``.

    Parameters
    ----------
    num, den : array_like
        Velocity model, ascending z^-1.
    nk : int
        Its delay [samples].
    coef_cov : array_like
        Covariance of the ARX parameters (the profile's ``coef_cov``).
    w : ndarray
        Frequencies [rad/sample].
    n_draws : int
        Parameter draws.
    seed : int
        Random seed.
    level : float
        Percentile [%].

    Returns
    -------
    ndarray
        The weight ``W_model`` [-] (zeros without draws).
    """
    from dbbkit.ident.arx import draw_parameters
    w = np.asarray(w, float)
    v0 = DiscreteTF(num, den).freqresp(w)
    draws = draw_parameters(num, den, nk, coef_cov, n_draws, seed=seed)
    if not draws:
        return np.zeros(w.size)
    rel = np.array([np.abs(DiscreteTF(n, d).freqresp(w) / v0 - 1.0) for n, d in draws])
    return np.percentile(rel, level, axis=0)


def uncertainty_weight(model_band: np.ndarray | None, unmodelled: np.ndarray) -> np.ndarray:
    """``W = (1 + W_model)(1 + W_u) - 1``: the bound of ``(1 + D1)(1 + D2) - 1``.

    Parameters
    ----------
    model_band : ndarray or None
        ``W_model`` (:func:`model_band_weight`); None: no model uncertainty.
    unmodelled : ndarray
        ``W_u`` (:func:`unmodelled_weight`).

    Returns
    -------
    ndarray
        ``W`` [-].
    """
    wm = 0.0 if model_band is None else np.asarray(model_band, float)
    return (1.0 + wm) * (1.0 + np.asarray(unmodelled, float)) - 1.0


def ccc_loop_margins(loop_x: DiscreteTF, loop_y: DiscreteTF, C: float, *, n_theta: int = 7,
                     w: np.ndarray | None = None) -> LoopMargins:
    """Worst margins of ``L_ccc(theta)`` over frozen tangent angles in [0, 90] deg (the
    closed position loops' responses are computed once; the CETF poles per angle).

    Parameters
    ----------
    loop_x, loop_y : DiscreteTF
        Closed position loops of the two axes.
    C : float
        Cross-coupled gain [-].
    n_theta : int
        Number of angles.
    w : ndarray, optional
        Frequencies [rad/sample] (default :data:`N_FREQ` log-spaced points).

    Returns
    -------
    LoopMargins
        The smallest margins over the angles.
    """
    w = _grid() if w is None else np.asarray(w, float)
    tx, ty = loop_x.freqresp(w), loop_y.freqresp(w)
    aa = np.convolve(loop_x.den, loop_y.den)
    bx, by = np.convolve(loop_x.num, loop_y.den), np.convolve(loop_y.num, loop_x.den)
    worst = None
    for th in np.linspace(0.0, math.pi / 2, n_theta):
        sx, sy = math.sin(th) ** 2, math.cos(th) ** 2
        cl = np.trim_zeros(poly_add(aa, C * poly_add(sx * bx, sy * by)), "b")
        r = float(np.max(np.abs(np.roots(cl)))) if len(cl) > 1 else 0.0
        m = loop_margins(C * (sx * tx + sy * ty), w=w, max_pole_radius=r, ts=loop_x.ts)
        if worst is None:
            worst = m
            continue
        key_m = (m.gain_margin_db, m.phase_margin_deg)
        key_w = (worst.gain_margin_db, worst.phase_margin_deg)
        base = m if key_m < key_w else worst
        worst = LoopMargins(worst.stable and m.stable,
                            max(worst.max_pole_radius, m.max_pole_radius),
                            min(worst.gain_margin_db, m.gain_margin_db),
                            min(worst.phase_margin_deg, m.phase_margin_deg),
                            base.gain_reduction_margin_db, base.gain_crossover_hz,
                            base.phase_crossover_hz)
    return worst


def standstill_vcmd_rms_rpm(loops: AxisLoops, *, noise_fb_mm: float, noise_vel_rpm: float
                            ) -> float:
    """RMS velocity command at standstill under white feedback and velocity noise
    (module docstring), exactly from the discrete Lyapunov equation of the closed loop.

    Parameters
    ----------
    loops : AxisLoops
        The axis.
    noise_fb_mm : float
        Standard deviation of the feedback noise [mm].
    noise_vel_rpm : float
        Standard deviation of the velocity noise [rpm].

    Returns
    -------
    float
        [rpm]; ``inf`` if the axis loop is unstable.
    """
    import scipy.linalg
    a, b, c, d = loops.closed_loop()
    if np.max(np.abs(np.linalg.eigvals(a))) >= 1.0:
        return math.inf
    q = np.diag([float(noise_fb_mm) ** 2, float(noise_vel_rpm) ** 2])
    p = scipy.linalg.solve_discrete_lyapunov(a, b @ q @ b.T)
    var = float((c @ p @ c.T)[0, 0] + (d @ q @ d.T)[0, 0])
    return float(math.sqrt(max(var, 0.0)))


def design_margins(profile, design: ControllerDesign, *, blocks: frozenset[str] | None = None,
                   delay_samples: int = 1, gain_error: float = 0.1,
                   model_band: bool = True, axes: tuple[str, ...] | None = None,
                   band_cache: dict | None = None) -> dict[str, LoopMargins]:
    """Margins of every loop of a design on a profile's velocity models.

    Loops: ``axis_<a>`` (position + DDOB), ``ddob_<a>`` (with DDOB in ``blocks``) and
    ``ccc`` (with CCC), each with the robust-stability peak against
    :func:`uncertainty_weight` (the model band when the profile stores ``coef_cov`` and
    ``model_band`` is True, plus ``delay_samples`` / ``gain_error``).

    Parameters
    ----------
    profile : MachineProfile
        The velocity models the loops are closed on.
    design : ControllerDesign
        Gains and DDOB of each axis, the CCC gain.
    blocks : frozenset of str, optional
        The configuration's blocks (default the full controller).
    delay_samples : int
        Unmodelled extra delay [samples].
    gain_error : float
        Unmodelled relative gain error [-].
    model_band : bool
        Include the identified model's parameter band.
    axes : tuple of str, optional
        The axes (default the design's).
    band_cache : dict, optional
        Model bands by axis and model, reused across calls.

    Returns
    -------
    dict of str to LoopMargins
        ``axis_<a>``, ``ddob_<a>``, ``ccc``.
    """
    from dbbkit.control.zpetc import position_loop
    blocks = frozenset({"P", "ZPETC", "DDOB", "CCC", "NC"}) if blocks is None else blocks
    axes = tuple(design.axes) if axes is None else axes
    w = _grid()
    wu = unmodelled_weight(w, delay_samples=delay_samples, gain_error=gain_error)
    out: dict[str, LoopMargins] = {}
    closed = {}
    for a in axes:
        vm = profile.axes[a].velocity_model
        v = DiscreteTF(np.asarray(vm.num, float), np.asarray(vm.den, float),
                       profile.sample_period_s)
        band = None
        cov = vm.coef_cov if model_band else None
        if cov is not None:
            key = (a, tuple(vm.num), tuple(vm.den))
            if band_cache is not None and key in band_cache:
                band = band_cache[key]
            else:
                band = model_band_weight(vm.num, vm.den, int(vm.delay), cov, w)
                if band_cache is not None:
                    band_cache[key] = band
        weight = uncertainty_weight(band, wu)
        ad = design.axes[a]
        loops = axis_loops(v, ad.kp_rpm_per_mm, design.lead_mm,
                           ad.ddob if "DDOB" in blocks else None)
        resp = loops.responses(w)
        ts = profile.sample_period_s
        out[f"axis_{a}"] = loop_margins(resp["axis"], weight=weight, w=w, ts=ts,
                                        max_pole_radius=loops.max_pole_radius())
        if resp["ddob"] is not None:
            out[f"ddob_{a}"] = loop_margins(
                resp["ddob"], weight=weight, w=w, ts=ts,
                max_pole_radius=loops.max_pole_radius(open_position=True))
        closed[a] = position_loop(v, ad.kp_rpm_per_mm, design.lead_mm)
    if "CCC" in blocks and len(axes) >= 2 and design.ccc_gain > 0:
        out["ccc"] = ccc_loop_margins(closed[axes[0]], closed[axes[1]], design.ccc_gain, w=w)
    return out
