"""The one closed-loop kernel: every controller configuration, every plant, one loop.

This is the only dbbkit module that imports numba, through a shim (MNE style): when numba
is missing or ``DBBKIT_NO_JIT=1`` is set, :func:`jit` is the identity and the kernel runs as
plain Python (slow, but identical arithmetic). Compiled code is cached on disk
(``cache=True``). The kernel takes arrays and floats only; :mod:`dbbkit.sim.simulate`
unpacks the dataclasses.

Signal flow per axis ``a`` and sample ``n`` (the contract of :mod:`dbbkit.control.design`)::

    x_m[n]  = x_m[n-1] + vel[n] * pos_gain                 motor position [mm]
    x_t[n]  = backlash dead band of x_m                      table position [mm]
    fb[n]   = quantise((x_t if fb_table else x_m) + noise_fb[n])
    vm[n]   = vel[n] + noise_vel[n]                          measured velocity [rpm]
    r_z[n]  = r[0] + sum_i zc[i] (r[n + prev - i] - r[0])    (ZPETC, zpetc_command: the
                                                              preview read ahead in the
                                                              command buffer, held at ends)
    E       = r[n] - fb[n]                                   (CCC, against the nominal r)
    u       = kp (r_z - fb + e_ccc) + ff[n]                  (open loop: u = ff[n])
    w[n]    = u - dhat,  dhat = F1 vm - F2 w                 (DDOB; F2 strictly proper)
    vel[n+1]= V w + G_d tau_ext,  tau_ext = tau_comp - tau_fric - tau_load
    cur[n]  = (vel[n+1] - vel[n]) / h0 - tau_ext[n] + noise_cur[n]

CCC (NOTES.md 1.6, Koren Eqs. 9-10 with a signed curvature ``kappa``, +1/R for CCW circles,
-1/R for CW, 0 for lines; ``sin_t``, ``cos_t`` of the reference tangent angle)::

    Cx = sin_t - kappa Ex / 2,  Cy = cos_t + kappa Ey / 2,  eps = -Ex Cx + Ey Cy
    e_ccc_x = -C Cx eps,        e_ccc_y = +C Cy eps          (axes 0 and 1 only)

Friction (Karnopp, exact in discrete time): let ``v*`` be ``vel[n+1]`` without this
sample's friction. With ``h0`` the first Markov parameter of ``G_d``: if
``h0 c_neg <= v* <= h0 c_pos`` the axis sticks (``vel[n+1] = 0``, ``tau_fric = v*/h0``);
else it slides, ``vel[n+1] = (v* - h0 c) / (1 + h0 b)`` with the side's Coulomb ``c`` and
viscous ``b`` (friction evaluated at the new velocity, so it never reverses the motion).

Filters are direct form with 32-sample ring buffers (orders up to 31); every recursion
adds its most recent terms last, which keeps the loop-carried dependency chain short, and
the two-axis loop skips the numerators' dead-time zeros (:func:`_loop2`). The longest
chain per sample is the drive-path/Karnopp recursion
``vel_t[n] -> * gd[1] -> - -> - h0 c -> * 1/(1 + h0 b) -> - yv -> vel_t[n+1]``: about
:data:`CRITICAL_CHAIN_OPS` dependent floating-point operations (the feedback through
``w`` closes only after V's 3-sample delay, and the axes are independent chains).
"""
from __future__ import annotations

import os

import numpy as np

try:  # the shim: numba is optional, and DBBKIT_NO_JIT=1 disables it
    if os.environ.get("DBBKIT_NO_JIT", "") not in ("", "0"):
        raise ImportError
    # LLVM's SLP vectoriser packs the two axes of _loop2 into vector instructions; numba
    # leaves it off by default. It only reorders independent operations into lanes (no
    # reassociation, no contraction), so the results are unchanged.
    os.environ.setdefault("NUMBA_SLP_VECTORIZE", "1")
    import numba as _numba
except ImportError:  # pragma: no cover - exercised with DBBKIT_NO_JIT=1
    _numba = None

JIT_ENABLED = _numba is not None
RING = 32  # ring-buffer length; filter orders up to RING - 1
_MASK = RING - 1
#: Dependent floating-point operations on the longest loop-carried chain of one sample
#: (``rvt[n]``: mul, sub; Karnopp: sub, mul; ``vel_t = vnext - yv``: sub), used by the
#: benchmark for its latency limit.
CRITICAL_CHAIN_OPS = 5


def jit(fn):
    """``numba.njit(cache=True, nogil=True)`` or, without numba / with DBBKIT_NO_JIT=1, the
    identity.

    Parameters
    ----------
    fn : callable
        The function to compile (arrays and floats only).

    Returns
    -------
    callable
        The compiled function, or ``fn`` itself (with ``fn.py_func = fn``) without numba.
    """
    if _numba is None:
        fn.py_func = fn
        return fn
    return _numba.njit(cache=True, nogil=True, error_model="numpy")(fn)


def _tag(k: int) -> tuple:
    """A tuple of ``k`` zeros: its length is a compile-time constant of the kernel."""
    return (0,) * int(k)


def _at1(x, a):
    """``x[a]``, or 0.0 when ``x`` is None (typed at compile time under numba)."""
    return 0.0 if x is None else x[a]


def _at(x, a, n):
    """``x[a, n]``, or 0.0 when ``x`` is None (typed at compile time under numba)."""
    return 0.0 if x is None else x[a, n]


if _numba is not None:
    from numba.extending import overload as _overload

    def _is_none(x):
        return isinstance(x, (_numba.types.NoneType, _numba.types.Omitted))

    @_overload(_at)
    def _at_typed(x, a, n):
        if _is_none(x):
            return lambda x, a, n: 0.0
        return lambda x, a, n: x[a, n]

    @_overload(_at1)
    def _at1_typed(x, a):
        if _is_none(x):
            return lambda x, a: 0.0
        return lambda x, a: x[a]


@jit
def _loop(dims, ref, rz, kp, ff, ccc_gain, sin_t, cos_t, kappa,
          f1n, f1d, f2n, f2d, vn, vd, gn, gd, fric, tk,
          pos_gain, backlash, fb_table, quantum, x0, nfb, nvel, ncur,
          fb, vcmd, vel_out, cur, pos):
    """The loop of :func:`closed_loop`, specialised on its configuration and filter orders.

    ``dims`` is a tuple of tuples whose lengths are the number of axes and the filter
    lengths ``f1n, f1d, f2n, f2d, vn, vd, gn, gd`` (:func:`_tag`), then the first
    delays with a non-zero coefficient of ``f1n, f2n, vn, gn`` (:func:`_trim`, used by
    :func:`_loop2`): numba compiles (and caches on disk) one version per combination,
    with every filter loop of constant trip count (unrolled). Optional inputs are
    ``None`` to switch a block off; numba removes the dead branches at compile time, so
    no configuration is tested per sample:

    * ``ff is None``: no feedforward (adds 0.0, as the generic kernel did);
      ``kp is None``: open loop, ``w = ff`` (then ``ff`` is required);
      a branch on ``x is None`` is removed only when ``x`` *is* None, so the code under
      such a test uses no other optional input except through :func:`_at`;
    * ``sin_t is None``: no CCC; ``f1n is None``: no DDOB;
    * ``tk is None``: no known torque; ``backlash is None``: no backlash (table =
      motor position); ``quantum is None``: no quantisation; ``nfb``, ``nvel``,
      ``ncur`` ``None``: no noise on that signal.

    Per-sample arrays are ``(A, N)`` (no masks); filter coefficients ``(L, A)`` (the
    transpose of :func:`closed_loop`'s, so that one delay's coefficients of all axes are
    adjacent). Ring buffers are ``(2 RING, A)`` and
    every value is written twice (slots ``m`` and ``m + RING``), so ``x[n - k]`` is the
    constant offset ``m + RING - k`` (no index wrapping). The arithmetic (every product,
    sum and their order) is that of the generic loop, so results are bit-identical.
    """
    A = len(dims[0])
    L1N = len(dims[1])
    L1D = len(dims[2])
    L2N = len(dims[3])
    L2D = len(dims[4])
    LVN = len(dims[5])
    LVD = len(dims[6])
    LGN = len(dims[7])
    LGD = len(dims[8])
    n_s = ref.shape[1]
    r2 = 2 * RING
    rw = np.zeros((r2, A))
    rvw = np.zeros((r2, A))
    rvt = np.zeros((r2, A))
    rtau = np.zeros((r2, A))
    rvm = np.zeros((r2, A))
    ry1 = np.zeros((r2, A))
    ry2 = np.zeros((r2, A))
    xm = np.empty(A)
    xt = np.empty(A)
    vel = np.zeros(A)
    fbn = np.empty(A)
    u = np.empty(A)
    h0 = np.empty(A)
    hcp = np.empty(A)
    hcn = np.empty(A)
    inv_pos = np.empty(A)
    inv_neg = np.empty(A)
    inv_h0 = np.empty(A)
    for a in range(A):
        xm[a] = x0[a]
        xt[a] = x0[a]
        h0[a] = gn[1, a]
        hcp[a] = gn[1, a] * fric[a, 0]
        hcn[a] = gn[1, a] * fric[a, 2]
        inv_pos[a] = 1.0 / (1.0 + gn[1, a] * fric[a, 1])
        inv_neg[a] = 1.0 / (1.0 + gn[1, a] * fric[a, 3])
        inv_h0[a] = 1.0 / gn[1, a]
    for n in range(n_s):
        m = n & _MASK
        mr = m + RING
        # ---- plant position and measurement ------------------------------------------
        for a in range(A):
            xm[a] = xm[a] + vel[a] * pos_gain
            if backlash is None:
                xt[a] = xm[a]
                meas = xm[a]
            else:
                half = 0.5 * backlash[a]
                d = xm[a] - xt[a]
                if d > half:
                    xt[a] = xm[a] - half
                elif d < -half:
                    xt[a] = xm[a] + half
                meas = xt[a] if fb_table else xm[a]
            if nfb is not None:
                meas = meas + nfb[a, n]
            if quantum is not None:
                q = quantum[a]
                if q > 0.0:
                    meas = np.floor(meas / q + 0.5) * q
            fbn[a] = meas
            fb[a, n] = meas
            pos[a, n] = xt[a]
            vm = vel[a]
            if nvel is not None:
                vm = vm + nvel[a, n]
            vel_out[a, n] = vm
            rvm[m, a] = vm
            rvm[mr, a] = vm
        # ---- controller ---------------------------------------------------------------
        if kp is None:          # open loop: w = ff
            for a in range(A):
                u[a] = _at(ff, a, n)
        else:
            for a in range(A):
                u[a] = rz[a, n] - fbn[a]
            if sin_t is not None:
                ex = ref[0, n] - fbn[0]
                ey = ref[1, n] - fbn[1]
                cx = sin_t[n] - 0.5 * kappa[n] * ex
                cy = cos_t[n] + 0.5 * kappa[n] * ey
                eps = -ex * cx + ey * cy
                u[0] += -ccc_gain * cx * eps
                u[1] += ccc_gain * cy * eps
            for a in range(A):
                u[a] = kp[a] * u[a] + _at(ff, a, n)
        # ---- DDOB and the velocity command ----------------------------------------------
        for a in range(A):
            if f1n is None:
                w = u[a]
            else:
                y2 = 0.0
                for k in range(L2D - 1, 0, -1):
                    y2 -= f2d[k, a] * ry2[mr - k, a]
                for k in range(L2N - 1, 0, -1):
                    y2 += f2n[k, a] * rw[mr - k, a]
                y1 = 0.0
                for k in range(L1D - 1, 0, -1):
                    y1 -= f1d[k, a] * ry1[mr - k, a]
                for k in range(L1N - 1, -1, -1):
                    y1 += f1n[k, a] * rvm[mr - k, a]
                ry1[m, a] = y1
                ry1[mr, a] = y1
                ry2[m, a] = y2
                ry2[mr, a] = y2
                w = u[a] - (y1 - y2)
            rw[m, a] = w
            rw[mr, a] = w
            vcmd[a, n] = w
        # ---- plant: velocity at n + 1 -----------------------------------------------------
        m1 = (n + 1) & _MASK
        mr1 = m1 + RING
        for a in range(A):
            yv = 0.0
            for k in range(LVN - 1, 0, -1):
                yv += vn[k, a] * rw[mr1 - k, a]
            for k in range(LVD - 1, 0, -1):
                yv -= vd[k, a] * rvw[mr1 - k, a]
            rvw[m1, a] = yv
            rvw[mr1, a] = yv
            known = 0.0
            if tk is not None:
                known = tk[a, n]
            yt = h0[a] * known + yv
            for k in range(LGN - 1, 1, -1):
                yt += gn[k, a] * rtau[mr1 - k, a]
            for k in range(LGD - 1, 0, -1):
                yt -= gd[k, a] * rvt[mr1 - k, a]
            if yt > hcp[a]:
                vnext = (yt - hcp[a]) * inv_pos[a]
                tf = fric[a, 0] + fric[a, 1] * vnext
            elif yt < hcn[a]:
                vnext = (yt - hcn[a]) * inv_neg[a]
                tf = fric[a, 2] + fric[a, 3] * vnext
            else:
                vnext = 0.0
                tf = yt * inv_h0[a]
            tau = known - tf
            rtau[m, a] = tau
            rtau[mr, a] = tau
            rvt[m1, a] = vnext - yv
            rvt[mr1, a] = vnext - yv
            c = (vnext - vel[a]) * inv_h0[a] - tau
            if ncur is not None:
                c = c + ncur[a, n]
            cur[a, n] = c
            vel[a] = vnext
    return 0


@jit
def _loop2(dims, ref, rz, kp, ff, ccc_gain, sin_t, cos_t, kappa,
           f1n, f1d, f2n, f2d, vn, vd, gn, gd, fric, tk,
           pos_gain, backlash, fb_table, quantum, x0, nfb, nvel, ncur,
           fb, vcmd, vel_out, cur, pos, mx):
    """:func:`_loop` for exactly two axes, every per-axis quantity a scalar (registers).

    The statements of the two axes alternate, so LLVM's SLP vectoriser packs the two
    axes' arithmetic into two-lane vector instructions; the Karnopp, backlash and
    quantiser branches are selects between values computed on both sides. The filters
    are evaluated for speed, with the same terms as :func:`_loop` in another order
    (results equal to rounding: the differences random-walk with the run length, about
    1e-13 of a signal's largest value over 10^6 samples, more for the drive torque
    command, a difference of velocities; no contraction or fast-math, so the numbers do
    not depend on the CPU):

    * rings are flat, slot ``j`` of axis ``a`` at ``2 j + a``, so the older terms of a
      filter (all but the newest one or two) are a contiguous window of both axes and
      two samples, summed in four lanes (one four-wide vector multiply-add per two
      delays; the four partial sums are stored to a scratch array, which is what makes
      the vectoriser use four lanes) and reduced pairwise;
    * the newest terms (``y[n-1]``, ``vm[n]``, and of the drive path ``tau[n-1]`` and
      ``vt[n]``, kept in registers) are added last, one each, which keeps the
      loop-carried dependency chains short;
    * the leading zero coefficients of the numerators (dead times; ``dims[9:13]``) are
      skipped, so a value enters no chain it cannot affect;
    * every coefficient sits in a local array at a constant offset (no strides to load);
    * ``mx`` (2, 2), if not None, receives the largest ``|vcmd|`` (row 0) and ``|cur|``
      (row 1) per axis, NaN if any was NaN (what :func:`closed_loop_batch` reports),
      computed on the way (None: the branch is removed at compile time); the outputs
      other than ``fb`` may be None (not stored: the batched runs need only ``fb`` and
      ``mx``);
    * the Karnopp cases are a max and a min (no branches, so both axes share vector
      instructions), and the friction torque is ``(yt - vnext) / h0``, equal in exact
      arithmetic to :func:`_loop`'s per-case formulas; :func:`_two_axis` checks the
      friction parameters this needs.
    """
    L1N = len(dims[1])
    L1D = len(dims[2])
    L2N = len(dims[3])
    L2D = len(dims[4])
    LVN = len(dims[5])
    LVD = len(dims[6])
    LGN = len(dims[7])
    LGD = len(dims[8])
    # the first delay of each numerator with a non-zero coefficient (the terms before
    # it are exact zeros and are skipped)
    K1N = max(len(dims[9]), 1)      # F1's k = 0 term (vm[n]) is added on its own
    K2N = max(len(dims[10]), 1)
    KVN = max(len(dims[11]), 1)
    KGN = max(len(dims[12]), 2)
    # the older terms of each filter as pair-of-samples windows (four lanes: x, y of two
    # samples); P* windows of two delays each, the oldest delay padded with a zero
    P2N = (max(L2N - K2N, 0) + 1) // 2
    P2D = (max(L2D - 2, 0) + 1) // 2
    P1N = (max(L1N - K1N, 0) + 1) // 2
    P1D = (max(L1D - 2, 0) + 1) // 2
    PVN = (max(LVN - KVN, 0) + 1) // 2
    PVD = (max(LVD - 2, 0) + 1) // 2
    O2N = 0
    O2D = O2N + 4 * P2N
    O1N = O2D + 4 * P2D
    O1D = O1N + 4 * P1N
    OVN = O1D + 4 * P1D
    OVD = OVN + 4 * PVN
    cf = np.zeros(OVD + 4 * PVD + 4)
    for a in range(2):
        if f1n is not None:
            for i in range(2 * P2N):
                k = K2N + 2 * P2N - 1 - i
                if k < L2N:
                    cf[O2N + 2 * i + a] = f2n[k, a]
            for i in range(2 * P2D):
                k = 2 + 2 * P2D - 1 - i
                if k < L2D:
                    cf[O2D + 2 * i + a] = -f2d[k, a]
            for i in range(2 * P1N):
                k = K1N + 2 * P1N - 1 - i
                if k < L1N:
                    cf[O1N + 2 * i + a] = f1n[k, a]
            for i in range(2 * P1D):
                k = 2 + 2 * P1D - 1 - i
                if k < L1D:
                    cf[O1D + 2 * i + a] = -f1d[k, a]
        for i in range(2 * PVN):
            k = KVN + 2 * PVN - 1 - i
            if k < LVN:
                cf[OVN + 2 * i + a] = vn[k, a]
        for i in range(2 * PVD):
            k = 2 + 2 * PVD - 1 - i
            if k < LVD:
                cf[OVD + 2 * i + a] = -vd[k, a]
    # the newest terms (added last, on their own) and the drive path G_d
    f1n0_0 = _at(f1n, 0, 0) if len(dims[9]) == 0 else 0.0
    f1n0_1 = _at(f1n, 0, 1) if len(dims[9]) == 0 else 0.0
    f1d1_0 = _at(f1d, 1, 0) if L1D > 1 else 0.0
    f1d1_1 = _at(f1d, 1, 1) if L1D > 1 else 0.0
    f2d1_0 = _at(f2d, 1, 0) if L2D > 1 else 0.0
    f2d1_1 = _at(f2d, 1, 1) if L2D > 1 else 0.0
    vd1_0 = vd[1, 0] if LVD > 1 else 0.0
    vd1_1 = vd[1, 1] if LVD > 1 else 0.0
    cg = np.zeros((LGN + LGD, 2))
    for a in range(2):
        for k in range(LGN):
            cg[k, a] = gn[k, a]
        for k in range(LGD):
            cg[LGN + k, a] = gd[k, a]
    gn2_0 = cg[2, 0] if LGN > 2 else 0.0
    gn2_1 = cg[2, 1] if LGN > 2 else 0.0
    gd1_0 = cg[LGN + 1, 0] if LGD > 1 else 0.0
    gd1_1 = cg[LGN + 1, 1] if LGD > 1 else 0.0
    mw_0 = 0.0                  # largest |vcmd| and |cur| so far, NaN counts (mx)
    mw_1 = 0.0
    mc_0 = 0.0
    mc_1 = 0.0
    nw_0 = 0.0
    nw_1 = 0.0
    nc_0 = 0.0
    nc_1 = 0.0
    tau_0 = 0.0                 # tau[n-1] and vt[n] of the drive path (ring values too)
    tau_1 = 0.0
    vt_0 = 0.0
    vt_1 = 0.0
    n_s = ref.shape[1]
    acc = np.zeros(24)          # scratch for the four-lane partial sums (see above)
    r4 = 4 * RING               # rings: slot j of axis a at 2 j + a, each value twice
    rw = np.zeros(r4)
    rvw = np.zeros(r4)
    rvt = np.zeros(r4)
    rtau = np.zeros(r4)
    rvm = np.zeros(r4)
    ry1 = np.zeros(r4)
    ry2 = np.zeros(r4)
    xm_0 = x0[0]
    xm_1 = x0[1]
    xt_0 = x0[0]
    xt_1 = x0[1]
    vel_0 = 0.0
    vel_1 = 0.0
    h0_0 = gn[1, 0]
    h0_1 = gn[1, 1]
    fr0_0 = fric[0, 0]
    fr1_0 = fric[0, 1]
    fr2_0 = fric[0, 2]
    fr3_0 = fric[0, 3]
    fr0_1 = fric[1, 0]
    fr1_1 = fric[1, 1]
    fr2_1 = fric[1, 2]
    fr3_1 = fric[1, 3]
    hcp_0 = h0_0 * fr0_0
    hcp_1 = h0_1 * fr0_1
    hcn_0 = h0_0 * fr2_0
    hcn_1 = h0_1 * fr2_1
    inv_pos_0 = 1.0 / (1.0 + h0_0 * fr1_0)
    inv_pos_1 = 1.0 / (1.0 + h0_1 * fr1_1)
    inv_neg_0 = 1.0 / (1.0 + h0_0 * fr3_0)
    inv_neg_1 = 1.0 / (1.0 + h0_1 * fr3_1)
    inv_h0_0 = 1.0 / h0_0
    inv_h0_1 = 1.0 / h0_1
    kp_0 = _at1(kp, 0)
    kp_1 = _at1(kp, 1)
    half_0 = 0.5 * _at1(backlash, 0)
    half_1 = 0.5 * _at1(backlash, 1)
    q_0 = _at1(quantum, 0)
    q_1 = _at1(quantum, 1)
    for n in range(n_s):
        m = n & _MASK
        mr = m + RING
        xm_0 = xm_0 + vel_0 * pos_gain
        xm_1 = xm_1 + vel_1 * pos_gain
        if backlash is None:
            xt_0 = xm_0
            xt_1 = xm_1
            meas_0 = xm_0
            meas_1 = xm_1
        else:
            d_0 = xm_0 - xt_0
            d_1 = xm_1 - xt_1
            xt_0 = (xm_0 - half_0) if d_0 > half_0 else (
                (xm_0 + half_0) if d_0 < -half_0 else xt_0)
            xt_1 = (xm_1 - half_1) if d_1 > half_1 else (
                (xm_1 + half_1) if d_1 < -half_1 else xt_1)
            meas_0 = xt_0 if fb_table else xm_0
            meas_1 = xt_1 if fb_table else xm_1
        if nfb is not None:
            meas_0 = meas_0 + nfb[0, n]
            meas_1 = meas_1 + nfb[1, n]
        if quantum is not None:
            mq_0 = np.floor(meas_0 / q_0 + 0.5) * q_0
            mq_1 = np.floor(meas_1 / q_1 + 0.5) * q_1
            meas_0 = mq_0 if q_0 > 0.0 else meas_0
            meas_1 = mq_1 if q_1 > 0.0 else meas_1
        fb[0, n] = meas_0
        fb[1, n] = meas_1
        if pos is not None:
            pos[0, n] = xt_0
            pos[1, n] = xt_1
        vm_0 = vel_0
        vm_1 = vel_1
        if nvel is not None:
            vm_0 = vm_0 + nvel[0, n]
            vm_1 = vm_1 + nvel[1, n]
        if vel_out is not None:
            vel_out[0, n] = vm_0
            vel_out[1, n] = vm_1
        rvm[2 * m] = vm_0
        rvm[2 * m + 1] = vm_1
        rvm[2 * mr] = vm_0
        rvm[2 * mr + 1] = vm_1
        if kp is None:
            u_0 = _at(ff, 0, n)
            u_1 = _at(ff, 1, n)
        else:
            u_0 = rz[0, n] - meas_0
            u_1 = rz[1, n] - meas_1
            if sin_t is not None:
                ex = ref[0, n] - meas_0
                ey = ref[1, n] - meas_1
                cx = sin_t[n] - 0.5 * kappa[n] * ex
                cy = cos_t[n] + 0.5 * kappa[n] * ey
                eps = -ex * cx + ey * cy
                u_0 += -ccc_gain * cx * eps
                u_1 += ccc_gain * cy * eps
            u_0 = kp_0 * u_0 + _at(ff, 0, n)
            u_1 = kp_1 * u_1 + _at(ff, 1, n)
        if f1n is None:
            w_0 = u_0
            w_1 = u_1
        else:
            # F2 (strictly proper): older inputs and outputs in four lanes, then y2[n-1]
            b = 2 * (mr - (K2N + 2 * P2N - 1))
            a0 = 0.0
            a1 = 0.0
            a2 = 0.0
            a3 = 0.0
            for j in range(0, 4 * P2N, 4):
                a0 += cf[O2N + j] * rw[b + j]
                a1 += cf[O2N + j + 1] * rw[b + j + 1]
                a2 += cf[O2N + j + 2] * rw[b + j + 2]
                a3 += cf[O2N + j + 3] * rw[b + j + 3]
            b = 2 * (mr - (2 * P2D + 1))
            c0 = 0.0
            c1 = 0.0
            c2 = 0.0
            c3 = 0.0
            for j in range(0, 4 * P2D, 4):
                c0 += cf[O2D + j] * ry2[b + j]
                c1 += cf[O2D + j + 1] * ry2[b + j + 1]
                c2 += cf[O2D + j + 2] * ry2[b + j + 2]
                c3 += cf[O2D + j + 3] * ry2[b + j + 3]
            acc[0] = a0
            acc[1] = a1
            acc[2] = a2
            acc[3] = a3
            acc[4] = c0
            acc[5] = c1
            acc[6] = c2
            acc[7] = c3
            y2_0 = (acc[0] + acc[2]) + (acc[4] + acc[6]) - f2d1_0 * ry2[2 * mr - 2]
            y2_1 = (acc[1] + acc[3]) + (acc[5] + acc[7]) - f2d1_1 * ry2[2 * mr - 1]
            # F1: older inputs and outputs in four lanes, then y1[n-1], then vm[n]
            b = 2 * (mr - (K1N + 2 * P1N - 1))
            a0 = 0.0
            a1 = 0.0
            a2 = 0.0
            a3 = 0.0
            for j in range(0, 4 * P1N, 4):
                a0 += cf[O1N + j] * rvm[b + j]
                a1 += cf[O1N + j + 1] * rvm[b + j + 1]
                a2 += cf[O1N + j + 2] * rvm[b + j + 2]
                a3 += cf[O1N + j + 3] * rvm[b + j + 3]
            b = 2 * (mr - (2 * P1D + 1))
            c0 = 0.0
            c1 = 0.0
            c2 = 0.0
            c3 = 0.0
            for j in range(0, 4 * P1D, 4):
                c0 += cf[O1D + j] * ry1[b + j]
                c1 += cf[O1D + j + 1] * ry1[b + j + 1]
                c2 += cf[O1D + j + 2] * ry1[b + j + 2]
                c3 += cf[O1D + j + 3] * ry1[b + j + 3]
            acc[8] = a0
            acc[9] = a1
            acc[10] = a2
            acc[11] = a3
            acc[12] = c0
            acc[13] = c1
            acc[14] = c2
            acc[15] = c3
            y1_0 = (((acc[8] + acc[10]) + (acc[12] + acc[14]) - f1d1_0 * ry1[2 * mr - 2])
                    + f1n0_0 * vm_0)
            y1_1 = (((acc[9] + acc[11]) + (acc[13] + acc[15]) - f1d1_1 * ry1[2 * mr - 1])
                    + f1n0_1 * vm_1)
            ry1[2 * m] = y1_0
            ry1[2 * m + 1] = y1_1
            ry1[2 * mr] = y1_0
            ry1[2 * mr + 1] = y1_1
            ry2[2 * m] = y2_0
            ry2[2 * m + 1] = y2_1
            ry2[2 * mr] = y2_0
            ry2[2 * mr + 1] = y2_1
            w_0 = u_0 - (y1_0 - y2_0)
            w_1 = u_1 - (y1_1 - y2_1)
        rw[2 * m] = w_0
        rw[2 * m + 1] = w_1
        rw[2 * mr] = w_0
        rw[2 * mr + 1] = w_1
        if vcmd is not None:
            vcmd[0, n] = w_0
            vcmd[1, n] = w_1
        m1 = (n + 1) & _MASK
        mr1 = m1 + RING
        # V: older inputs and outputs in four lanes, then yv[n]
        b = 2 * (mr1 - (KVN + 2 * PVN - 1))
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        a3 = 0.0
        for j in range(0, 4 * PVN, 4):
            a0 += cf[OVN + j] * rw[b + j]
            a1 += cf[OVN + j + 1] * rw[b + j + 1]
            a2 += cf[OVN + j + 2] * rw[b + j + 2]
            a3 += cf[OVN + j + 3] * rw[b + j + 3]
        b = 2 * (mr1 - (2 * PVD + 1))
        c0 = 0.0
        c1 = 0.0
        c2 = 0.0
        c3 = 0.0
        for j in range(0, 4 * PVD, 4):
            c0 += cf[OVD + j] * rvw[b + j]
            c1 += cf[OVD + j + 1] * rvw[b + j + 1]
            c2 += cf[OVD + j + 2] * rvw[b + j + 2]
            c3 += cf[OVD + j + 3] * rvw[b + j + 3]
        acc[16] = a0
        acc[17] = a1
        acc[18] = a2
        acc[19] = a3
        acc[20] = c0
        acc[21] = c1
        acc[22] = c2
        acc[23] = c3
        yv_0 = (acc[16] + acc[18]) + (acc[20] + acc[22]) - vd1_0 * rvw[2 * mr1 - 2]
        yv_1 = (acc[17] + acc[19]) + (acc[21] + acc[23]) - vd1_1 * rvw[2 * mr1 - 1]
        rvw[2 * m1] = yv_0
        rvw[2 * m1 + 1] = yv_1
        rvw[2 * mr1] = yv_0
        rvw[2 * mr1 + 1] = yv_1
        # G_d and Karnopp friction
        known_0 = _at(tk, 0, n)
        known_1 = _at(tk, 1, n)
        # the older terms first; the newest, tau[n-1] and vt[n] (the previous sample's
        # results, kept in registers), last: they close the loop-carried chain
        yt_0 = h0_0 * known_0 + yv_0
        yt_1 = h0_1 * known_1 + yv_1
        for k in range(LGN - 1, max(KGN, 3) - 1, -1):
            yt_0 += cg[k, 0] * rtau[2 * (mr1 - k)]
            yt_1 += cg[k, 1] * rtau[2 * (mr1 - k) + 1]
        for k in range(LGD - 1, 1, -1):
            yt_0 -= cg[LGN + k, 0] * rvt[2 * (mr1 - k)]
            yt_1 -= cg[LGN + k, 1] * rvt[2 * (mr1 - k) + 1]
        if KGN == 2 and LGN > 2:
            yt_0 += gn2_0 * tau_0
            yt_1 += gn2_1 * tau_1
        if LGD > 1:
            yt_0 -= gd1_0 * vt_0
            yt_1 -= gd1_1 * vt_1
        vp_0 = (yt_0 - hcp_0) * inv_pos_0
        vp_1 = (yt_1 - hcp_1) * inv_pos_1
        vq_0 = (yt_0 - hcn_0) * inv_neg_0
        vq_1 = (yt_1 - hcn_1) * inv_neg_1
        # Karnopp without branches (c_neg <= c_pos, 1 + h0 b > 0: _two_axis): yt > hcp
        # makes vp > 0 and vq > 0, yt < hcn both < 0, and between them vp <= 0 <= vq,
        # so this is vp, vq or 0 exactly; the friction torque of every case is
        # (yt - vnext) / h0 (slide: c + b vnext; stick: yt / h0)
        vnext_0 = max(vp_0, 0.0) + min(vq_0, 0.0)
        vnext_1 = max(vp_1, 0.0) + min(vq_1, 0.0)
        tf_0 = (yt_0 - vnext_0) * inv_h0_0
        tf_1 = (yt_1 - vnext_1) * inv_h0_1
        tau_0 = known_0 - tf_0
        tau_1 = known_1 - tf_1
        rtau[2 * m] = tau_0
        rtau[2 * m + 1] = tau_1
        rtau[2 * mr] = tau_0
        rtau[2 * mr + 1] = tau_1
        vt_0 = vnext_0 - yv_0
        vt_1 = vnext_1 - yv_1
        rvt[2 * m1] = vt_0
        rvt[2 * m1 + 1] = vt_1
        rvt[2 * mr1] = vt_0
        rvt[2 * mr1 + 1] = vt_1
        c_0 = (vnext_0 - vel_0) * inv_h0_0 - tau_0
        c_1 = (vnext_1 - vel_1) * inv_h0_1 - tau_1
        if ncur is not None:
            c_0 = c_0 + ncur[0, n]
            c_1 = c_1 + ncur[1, n]
        if cur is not None:
            cur[0, n] = c_0
            cur[1, n] = c_1
        vel_0 = vnext_0
        vel_1 = vnext_1
        if mx is not None:
            aw_0 = abs(w_0)
            aw_1 = abs(w_1)
            ac_0 = abs(c_0)
            ac_1 = abs(c_1)
            mw_0 = max(mw_0, aw_0)
            mw_1 = max(mw_1, aw_1)
            mc_0 = max(mc_0, ac_0)
            mc_1 = max(mc_1, ac_1)
            nw_0 += aw_0 != aw_0
            nw_1 += aw_1 != aw_1
            nc_0 += ac_0 != ac_0
            nc_1 += ac_1 != ac_1
    if mx is not None:
        mx[0, 0] = np.nan if nw_0 > 0 else mw_0
        mx[0, 1] = np.nan if nw_1 > 0 else mw_1
        mx[1, 0] = np.nan if nc_0 > 0 else mc_0
        mx[1, 1] = np.nan if nc_1 > 0 else mc_1
    return 0


def _trim(coef, keep, first=None):
    """``coef`` (A, L) without its trailing columns that are zero on every axis (at least
    ``keep`` columns stay): those terms add exact zeros; with ``first``, also the first
    delay ``k >= first`` at which it is non-zero on some axis (its trimmed length if
    none): the kernel skips the leading zero terms (a dead time), which removes them from
    the loop-carried dependency chains."""
    coef = np.asarray(coef, dtype=float)
    nz = np.flatnonzero(coef.any(axis=0)).tolist()
    coef = coef[:, :max(keep, nz[-1] + 1 if nz else 0)]
    if first is None:
        return coef
    return coef, next((k for k in nz if k >= first), coef.shape[1])


def specialise(ref, rz, kp, ff, ffmask, closed, ccc_gain, sin_t, cos_t, kappa, use_ccc,
               f1n, f1d, f2n, f2d, use_ddob, vn, vd, gn, gd, fric, tau_ext_known, tmask,
               pos_gain, backlash, fb_table, quantum, x0, noise_fb, noise_vel, noise_cur,
               nmask):
    """The inputs of :func:`closed_loop` as the arguments of the specialised loop.

    Constant per-sample inputs are expanded or dropped, switched-off blocks become
    ``None``, filter coefficients are transposed to ``(L, A)`` with their trailing
    all-zero columns removed (:func:`_trim`), and the orders and numerator delays become
    ``dims`` (:func:`_loop`'s docstring).

    Parameters
    ----------
    ref, rz, kp, ff, ffmask, closed : see closed_loop
        Reference, command, gains, open or closed loop, as :func:`closed_loop` takes them.
    ccc_gain, sin_t, cos_t, kappa, use_ccc : see closed_loop
        The cross-coupled controller and the path geometry.
    f1n, f1d, f2n, f2d, use_ddob, vn, vd, gn, gd : see closed_loop
        The DDOB filters, the velocity model and the drive path.
    fric, tau_ext_known, tmask, pos_gain, backlash, fb_table : see closed_loop
        Friction, known torque, position gain, backlash and the feedback side.
    quantum, x0, noise_fb, noise_vel, noise_cur, nmask : see closed_loop
        Feedback quantum, initial position and the noises.

    Returns
    -------
    tuple
        ``(dims, ref, rz, kp, ff, ccc_gain, sin_t, cos_t, kappa, f1n, f1d, f2n, f2d, vn,
        vd, gn, gd, fric, tk, pos_gain, backlash, fb_table, quantum, x0, nfb, nvel,
        ncur)``: the arguments of :func:`_loop` / :func:`_loop2` before the outputs.
    """
    ref = np.ascontiguousarray(ref, dtype=float)
    n_ax, n_s = ref.shape

    def per_sample(x, mask, drop_zero):
        x = np.asarray(x, dtype=float)
        if mask == 0:
            if drop_zero and not np.any(x):
                return None
            return np.ascontiguousarray(np.repeat(x[:, :1], n_s, axis=1))
        return np.ascontiguousarray(x)

    ffa = per_sample(ff, ffmask, True)
    if not closed and ffa is None:
        ffa = np.zeros((n_ax, n_s))
    ddob = bool(use_ddob)
    ccc = bool(use_ccc) and n_ax >= 2
    bl = np.asarray(backlash, dtype=float)
    q = np.asarray(quantum, dtype=float)
    noise = [None if nmask == 0 and not np.any(x) else per_sample(x, nmask, False)
             for x in (noise_fb, noise_vel, noise_cur)]
    c = np.ascontiguousarray
    (f1n, k1n), (f2n, k2n), (vn, kvn), (gn, kgn) = (_trim(x, keep, first) for x, keep, first
                                                    in ((f1n, 1, 0), (f2n, 1, 1),
                                                        (vn, 1, 1), (gn, 2, 2)))
    f1d, f2d, vd, gd = (_trim(x, 1) for x in (f1d, f2d, vd, gd))
    dims = (_tag(n_ax), _tag(f1n.shape[1]), _tag(f1d.shape[1]), _tag(f2n.shape[1]),
            _tag(f2d.shape[1]), _tag(vn.shape[1]), _tag(vd.shape[1]), _tag(gn.shape[1]),
            _tag(gd.shape[1]), _tag(k1n), _tag(k2n), _tag(kvn), _tag(kgn))
    return (dims, ref, c(rz, dtype=float), c(kp, dtype=float) if closed else None, ffa,
            float(ccc_gain), c(sin_t, dtype=float) if ccc else None,
            c(cos_t, dtype=float) if ccc else None, c(kappa, dtype=float) if ccc else None,
            c(f1n.T) if ddob else None, c(f1d.T) if ddob else None,
            c(f2n.T) if ddob else None, c(f2d.T) if ddob else None, c(vn.T), c(vd.T),
            c(gn.T), c(gd.T), c(fric, dtype=float),
            per_sample(tau_ext_known, tmask, True), float(pos_gain),
            c(bl) if np.any(bl != 0) else None, bool(fb_table),
            c(q) if np.any(q > 0) else None, c(x0, dtype=float), *noise)


def closed_loop(ref, rz, kp, ff, ffmask, closed,
                ccc_gain, sin_t, cos_t, kappa, use_ccc,
                f1n, f1d, f2n, f2d, use_ddob,
                vn, vd, gn, gd, fric, tau_ext_known, tmask,
                pos_gain, backlash, fb_table, quantum, x0,
                noise_fb, noise_vel, noise_cur, nmask,
                fb, vcmd, vel_out, cur, pos):
    """Run the loop over ``n = 0 .. N-1`` for ``A`` axes; outputs are written in place.

    The generic entry: it specialises the inputs (:func:`specialise`) and runs the
    compiled loop for their filter orders and configuration (:func:`_loop2` for two
    axes, :func:`_loop` for any other number or for friction :func:`_two_axis` rejects).
    A = axes, N = samples; arrays are float64.

    Parameters
    ----------
    ref : (A, N) ndarray
        Nominal reference [mm] (for the CCC errors).
    rz : (A, N) ndarray
        Position command after ZPETC (:func:`zpetc_command`; ``ref`` without ZPETC) [mm].
    kp : (A,) ndarray
        Position gain [rpm/mm].
    ff : (A, NF) ndarray
        Feedforward / open-loop velocity command [rpm].
    ffmask : int
        0 if NF == 1 (constant), -1 if NF == N (``ff[a, n & ffmask]``).
    closed : int
        1 = position loop closed, 0 = open-loop velocity command ``w = ff``.
    ccc_gain : float
        Cross-coupled controller gain C.
    sin_t, cos_t, kappa : (N,) ndarray
        Path geometry: sine and cosine of the tangent angle, signed curvature [1/mm].
    use_ccc : int
        1 = CCC on (axes 0 and 1).
    f1n, f1d, f2n, f2d : (A, L) ndarray
        DDOB filters, ``f*d[a, 0] == 1``.
    use_ddob : int
        1 = DDOB on.
    vn, vd : (A, L) ndarray
        Velocity model V (``vd[a, 0] == 1``, ``vn[a, 0] == 0``).
    gn, gd : (A, L) ndarray
        Drive path G_d (``gn[a, 0] == 0``, ``gn[a, 1] = h0 > 0``).
    fric : (A, 4) ndarray
        ``c_pos, b_pos, c_neg, b_neg`` (torque unit, per rpm).
    tau_ext_known : (A, NT) ndarray
        ``tau_comp - tau_load`` [torque unit].
    tmask : int
        As ``ffmask``, for ``tau_ext_known``.
    pos_gain : float
        mm per rpm per sample (``lead_mm / 60 * Ts``).
    backlash : (A,) ndarray
        Backlash [mm].
    fb_table : int
        1 = feedback from the table side.
    quantum : (A,) ndarray
        Feedback quantum [mm], 0 = none.
    x0 : (A,) ndarray
        Initial position [mm].
    noise_fb, noise_vel, noise_cur : (A, NN) ndarray
        Noise on the feedback [mm], measured velocity [rpm], drive torque command.
    nmask : int
        As ``ffmask``, for the noises.
    fb, vcmd, vel_out, cur, pos : (A, N) ndarray
        Outputs, written in place: feedback [mm], velocity command [rpm], measured
        velocity [rpm], drive torque command, true table position [mm].

    Returns
    -------
    int
        0.
    """
    args = specialise(ref, rz, kp, ff, ffmask, closed, ccc_gain, sin_t, cos_t, kappa,
                      use_ccc, f1n, f1d, f2n, f2d, use_ddob, vn, vd, gn, gd, fric,
                      tau_ext_known, tmask, pos_gain, backlash, fb_table, quantum, x0,
                      noise_fb, noise_vel, noise_cur, nmask)
    return _run(*args, fb, vcmd, vel_out, cur, pos)


def _two_axis(spec) -> bool:
    """Whether :func:`_loop2` runs ``spec`` (:func:`specialise`'s tuple): two axes and a
    Karnopp model it may write without branches, ``c_neg <= c_pos`` and ``1 + h0 b > 0``
    on both sides (else :func:`_loop`, which tests the cases in their order)."""
    if len(spec[0][0]) != 2:
        return False
    h0, fric = spec[15][1], spec[17]
    return bool(np.all(h0 > 0) and np.all(fric[:, 2] <= fric[:, 0]) and
                np.all(1.0 + h0 * fric[:, 1] > 0) and np.all(1.0 + h0 * fric[:, 3] > 0))


def _run(*args):
    return _loop2(*args, None) if _two_axis(args) else _loop(*args)


def _run_py(*args):
    return _loop2.py_func(*args, None) if _two_axis(args) else _loop.py_func(*args)


def _closed_loop_py(*args):
    """:func:`closed_loop` through the plain-Python source of the loop (no JIT).

    Parameters
    ----------
    *args : ndarray, float or int
        The 37 arguments of :func:`closed_loop` (inputs, then the five outputs).

    Returns
    -------
    int
        0; the outputs are written in place, as by :func:`closed_loop`.
    """
    spec = specialise(*args[:-5])
    return _run_py(*spec, *args[-5:])


closed_loop.py_func = _closed_loop_py


#: positions of the per-run inputs in :func:`specialise`'s tuple (after ``dims``)
_SHARED = {"sin_t": 6, "cos_t": 7, "kappa": 8, "pos_gain": 19, "fb_table": 21}
_OPTIONAL_ZERO = (4, 18, 20, 22, 24, 25, 26)      # ff, tk, backlash, quantum, noises
_FILTERS = (9, 10, 11, 12, 13, 14, 15, 16)         # f1n f1d f2n f2d vn vd gn gd


def closed_loop_batch(runs, *, threads=None):
    """Run several closed loops of one length in one call, in parallel across cores.

    Runs of one reference are padded to a common specialisation (:func:`_common`: the
    longest filters among them, the shortest dead times, a block present in some runs
    with zero inputs in the others), so that they share one compiled loop; each run is
    then one call of the compiled loop (:func:`_loop2` for two axes, :func:`_loop`
    otherwise) on its own arrays, no per-run input copied or stacked, on a pool of
    threads that take the next run when they finish one. The compiled loops release the
    GIL, so the threads run on all cores at once. Two-axis runs write only their
    feedback (the loop's other outputs are not stored) and their maxima.

    Parameters
    ----------
    runs : sequence of tuples
        Each the 32 inputs of :func:`closed_loop` (without its outputs), e.g. what
        :func:`dbbkit.sim.simulate.kernel_inputs` returns; every run must have the same
        axes and samples, and share the path geometry, the configuration (open/closed
        loop, DDOB, CCC), ``pos_gain`` and ``fb_table``. Plants and designs (gains,
        filters of any order, friction, backlash, quantum, noise), the reference and the
        commands may differ per run.
    threads : int, optional
        Threads at once (default one per core, at most one per run).

    Returns
    -------
    fb : (D, A, N) ndarray
        The feedback of every run [mm].
    vcmd_max, cur_max : (D, A) ndarray
        Largest absolute velocity command [rpm] and drive torque command per run and axis
        (NaN when a run produced NaN).

    Notes
    -----
    Padding adds exact zeros at the oldest delays (summed first, from 0.0), so a two-axis
    run gives the bits of its own :func:`closed_loop` call; when one run of a reference
    needs the generic loop (friction outside :func:`_two_axis`' form, or not two axes),
    all runs of that reference run it and give their :func:`closed_loop` numbers to
    rounding.
    """
    specs = [specialise(*r) for r in runs]
    if not specs:
        raise ValueError("closed_loop_batch needs at least one run")
    first = specs[0]
    for sp in specs[1:]:
        for name, i in _SHARED.items():
            x, y = first[i], sp[i]
            same = x is y or (x is not None and y is not None and np.array_equal(x, y))
            if not same:
                raise ValueError(f"closed_loop_batch: every run must share {name}")
        if sp[1].shape != first[1].shape:
            raise ValueError("closed_loop_batch: every run must have the same axes and "
                             "samples")
        for i in (3, 9):   # kp (closed loop) and f1n (DDOB) present in all or none
            if (sp[i] is None) != (first[i] is None):
                raise ValueError("closed_loop_batch: every run must use the same "
                                 "configuration")
    n_ax, n_s = first[1].shape
    n_runs = len(specs)
    by_ref: dict = {}               # one common specialisation per reference
    for d, sp in enumerate(specs):
        key = next((k for k in by_ref if specs[k][1] is sp[1] or
                    np.array_equal(specs[k][1], sp[1])), d)
        by_ref.setdefault(key, []).append(d)
    calls = [None] * n_runs
    for idx in by_ref.values():
        for d, call in zip(idx, _common([specs[d] for d in idx])):
            calls[d] = call
    fb = np.empty((n_runs, n_ax, n_s))
    vmax = np.empty((n_runs, n_ax))
    cmax = np.empty((n_runs, n_ax))
    n_thr = (os.cpu_count() or 1) if threads is None else max(1, int(threads))
    n_thr = min(n_thr, n_runs) if JIT_ENABLED else 1
    if n_thr == 1:
        _runs(calls, iter(range(n_runs)), None, fb, vmax, cmax)
    else:
        import threading
        from concurrent.futures import ThreadPoolExecutor
        todo, lock = iter(range(n_runs)), threading.Lock()
        with ThreadPoolExecutor(max_workers=n_thr) as pool:
            for j in [pool.submit(_runs, calls, todo, lock, fb, vmax, cmax)
                      for _ in range(n_thr)]:
                j.result()
    return fb, vmax, cmax


def _common(specs):
    """The runs ``specs`` (:func:`specialise`'s tuples, one reference) padded to one
    specialisation, each as ``(use2, args)``: ``args`` the inputs of :func:`_loop2`
    (``use2``) or :func:`_loop`, filters padded with zeros at their highest delays to the
    longest among the runs, ``dims`` with those lengths and the shortest numerator dead
    times, and an optional per-sample input (ff, tk, backlash, quantum, noises) present
    in some runs given as zeros in the others. ``use2`` only if every run fits
    :func:`_two_axis`."""
    first = specs[0]
    n_ax = first[1].shape[0]
    dims = (first[0][0],) + tuple(_tag(max(len(sp[0][j]) for sp in specs))
                                  for j in range(1, 9)) + tuple(
        _tag(min(len(sp[0][j]) for sp in specs)) for j in range(9, 13))
    zero = {}
    for i in _OPTIONAL_ZERO:
        have = [sp[i] for sp in specs if sp[i] is not None]
        if have and len(have) < len(specs):
            zero[i] = np.zeros(have[0].shape)
    use2 = all(_two_axis(sp) for sp in specs)
    out = []
    for sp in specs:
        a = list(sp)
        a[0] = dims
        for j, i in enumerate(_FILTERS):
            width = len(dims[j + 1])
            if a[i] is not None and a[i].shape[0] != width:
                arr = np.zeros((width, n_ax))        # filters are (L, A)
                arr[:a[i].shape[0]] = a[i]
                a[i] = arr
        for i, z in zero.items():
            if a[i] is None:
                a[i] = z
        out.append((use2, tuple(a)))
    return out


def _runs(calls, todo, lock, fb, vmax, cmax):
    """Run the next run of ``todo`` (an iterator shared by the threads, ``lock`` held to
    advance it, None on one thread) until none is left, into row ``d`` of ``fb``,
    ``vmax`` and ``cmax``. Two-axis runs write only the feedback (the other outputs
    None) and their maxima (``mx``); the generic loop writes every output to scratch
    arrays of this thread, reduced here (a NaN propagates)."""
    scratch = None
    mx = np.empty((2, 2))
    while True:
        if lock is None:
            d = next(todo, None)
        else:
            with lock:
                d = next(todo, None)
        if d is None:
            return
        use2, args = calls[d]
        if use2:
            _loop2(*args, fb[d], None, None, None, None, mx)
            vmax[d] = mx[0]
            cmax[d] = mx[1]
        else:
            if scratch is None:
                scratch = [np.empty(fb.shape[1:]) for _ in range(4)]
            vcmd, vel, cur, pos = scratch
            _loop(*args, fb[d], vcmd, vel, cur, pos)
            vmax[d] = np.max(np.abs(vcmd), axis=1)
            cmax[d] = np.max(np.abs(cur), axis=1)


def zpetc_command(ref: np.ndarray, coef: np.ndarray, preview: int) -> np.ndarray:
    """ZPETC output ``r[0] + sum_i coef[i] (r[n + preview - i] - r[0])`` of one axis.

    The reference is held at its first and last values outside the buffer (NOTES.md
    pitfall 2: the preview comes from the command buffer; pitfall 3: applied relative to
    the start point).

    Parameters
    ----------
    ref : (N,) ndarray
        Reference of one axis [mm].
    coef : (L,) ndarray
        ZPETC coefficients.
    preview : int
        Preview [samples].

    Returns
    -------
    (N,) ndarray
        The position command [mm].
    """
    r = np.asarray(ref, dtype=float)
    c = np.asarray(coef, dtype=float)
    lz = c.size
    back = lz - 1 - preview          # samples of history the filter needs
    pad_lo = max(back, 0)
    pad_hi = max(preview, 0)
    rp = np.concatenate([np.full(pad_lo, r[0]), r, np.full(pad_hi, r[-1])]) - r[0]
    full = np.convolve(rp, c, mode="full")
    # r_z[n] = sum_i c[i] rp[n + preview - i + pad_lo] = full[n + preview + pad_lo]
    start = preview + pad_lo
    return r[0] + full[start:start + r.size]
