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


def _row(x, d):
    """``x[d]``, or None when ``x`` is None (typed at compile time under numba)."""
    return None if x is None else x[d]


def _at1(x, a):
    """``x[a]``, or 0.0 when ``x`` is None (typed at compile time under numba)."""
    return 0.0 if x is None else x[a]


def _at(x, a, n):
    """``x[a, n]``, or 0.0 when ``x`` is None (typed at compile time under numba)."""
    return 0.0 if x is None else x[a, n]


def _sh(x, a, n):
    """``x[a, n]`` if ``x`` is a per-sample input every lockstep lane shares (2-D), else
    0.0 (typed at compile time under numba)."""
    return x[a, n] if x is not None and x.ndim == 2 else 0.0


def _lanes_in(x, k, o, s0, s1, n, w):
    """Copy sample ``n`` of a per-run input ``x`` (D, 2, N) of runs ``s0 ..`` into the
    lanes ``k[o:o + w]`` (axis 0) and ``k[o + w:o + 2 w]`` (axis 1); nothing for a shared
    (2-D) or absent input (typed at compile time under numba)."""
    if x is not None and x.ndim == 3:
        for lane in range(w):
            d = min(s0 + lane, s1 - 1)
            k[o + lane] = x[d, 0, n]
            k[o + w + lane] = x[d, 1, n]


def _ln(x, shared, io, i):
    """A lane's per-sample input: ``shared`` (from :func:`_sh`) if ``x`` is shared (2-D),
    else ``io[i]`` (typed at compile time under numba)."""
    return shared if x is not None and x.ndim == 2 else io[i]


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

    @_overload(_row)
    def _row_typed(x, d):
        if _is_none(x):
            return lambda x, d: None
        return lambda x, d: x[d]

    @_overload(_sh)
    def _sh_typed(x, a, n):
        if isinstance(x, _numba.types.Array) and x.ndim == 2:
            return lambda x, a, n: x[a, n]
        return lambda x, a, n: 0.0

    @_overload(_ln)
    def _ln_typed(x, shared, io, i):
        if isinstance(x, _numba.types.Array) and x.ndim == 2:
            return lambda x, shared, io, i: shared
        return lambda x, shared, io, i: io[i]

    @_overload(_lanes_in)
    def _lanes_in_typed(x, k, o, s0, s1, n, w):
        if isinstance(x, _numba.types.Array) and x.ndim == 3:
            def copy(x, k, o, s0, s1, n, w):
                for lane in range(w):
                    d = min(s0 + lane, s1 - 1)
                    k[o + lane] = x[d, 0, n]
                    k[o + w + lane] = x[d, 1, n]
            return copy
        return lambda x, k, o, s0, s1, n, w: None



@jit
def _loop(dims, ref, rz, kp, ff, ccc_gain, sin_t, cos_t, kappa,
          f1n, f1d, f2n, f2d, vn, vd, gn, gd, fric, tk,
          pos_gain, backlash, fb_table, quantum, x0, nfb, nvel, ncur,
          fb, vcmd, vel_out, cur, pos):
    """The loop of :func:`closed_loop`, specialised on its configuration and filter orders.

    ``dims`` is a tuple of tuples whose lengths are the number of axes and the filter
    lengths ``f1n, f1d, f2n, f2d, vn, vd, gn, gd`` (:func:`_tag`), then the first
    delays with a non-zero coefficient of ``f1n, f2n, vn, gn`` (:func:`_delay`, used by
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
      (row 1) per axis, NaN if any was NaN (what :func:`_batch` reports), computed on
      the way (None: the branch is removed at compile time);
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
        pos[0, n] = xt_0
        pos[1, n] = xt_1
        vm_0 = vel_0
        vm_1 = vel_1
        if nvel is not None:
            vm_0 = vm_0 + nvel[0, n]
            vm_1 = vm_1 + nvel[1, n]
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


def _trim(coef, keep):
    """``coef`` (A, L) without its trailing columns that are zero on every axis (at least
    ``keep`` columns stay): those terms add exact zeros."""
    coef = np.asarray(coef, dtype=float)
    nz = np.flatnonzero(np.any(coef != 0.0, axis=0))
    return coef[:, :max(keep, nz[-1] + 1 if nz.size else 0)]


def _delay(num, first):
    """The first delay ``k >= first`` at which numerator ``num`` (A, L) is non-zero on some
    axis (``L`` if none): the kernel skips the leading zero terms (a dead time), which
    removes them from the loop-carried dependency chains."""
    nz = np.flatnonzero(np.any(num[:, first:] != 0.0, axis=0))
    return first + (int(nz[0]) if nz.size else num.shape[1] - first)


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
    f1n, f1d, f2n, f2d, vn, vd, gn, gd = (_trim(x, keep) for x, keep in (
        (f1n, 1), (f1d, 1), (f2n, 1), (f2d, 1), (vn, 1), (vd, 1), (gn, 2), (gd, 1)))
    dims = (_tag(n_ax), _tag(f1n.shape[1]), _tag(f1d.shape[1]), _tag(f2n.shape[1]),
            _tag(f2d.shape[1]), _tag(vn.shape[1]), _tag(vd.shape[1]), _tag(gn.shape[1]),
            _tag(gd.shape[1]), _tag(_delay(f1n, 0)), _tag(_delay(f2n, 1)),
            _tag(_delay(vn, 1)), _tag(_delay(gn, 2)))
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


@jit
def _batch(dims, ref, rz, kp, ff, ccc_gain, sin_t, cos_t, kappa,
           f1n, f1d, f2n, f2d, vn, vd, gn, gd, fric, tk,
           pos_gain, backlash, fb_table, quantum, x0, nfb, nvel, ncur,
           fb, vcmd_max, cur_max, use2, start, stop):
    """Runs ``start .. stop-1`` of ``D`` independent runs of :func:`_loop`.

    Every per-run input has a leading axis ``D`` (``ref``, the geometry, ``pos_gain`` and
    ``fb_table`` are shared); ``kp``, ``ff``, ``f1n...``, ``tk``, ``backlash``,
    ``quantum`` and the noises may be ``None`` as in :func:`_loop`, for every run at once.
    Writes the feedback ``fb`` (D, A, N) and, per run and axis, the largest absolute
    velocity command ``vcmd_max`` (D, A) and drive torque command ``cur_max`` (D, A)
    (NaN when a run produced NaN). The velocities and positions are scratch. ``use2``:
    run :func:`_loop2` (two axes, :func:`_two_axis` true for every run). The GIL is
    released (``nogil``), so :func:`closed_loop_batch` runs slices of the runs in threads,
    one per core. (A ``prange`` loop would do the same, but numba's parallel backend
    cannot pass the ``dims`` tuples that select the specialisation into its outlined
    loop body.)
    """
    n_ax = fb.shape[1]
    n_s = fb.shape[2]
    vcmd = np.empty((n_ax, n_s))     # scratch, reused by every run of the slice
    vel = np.empty((n_ax, n_s))
    cur = np.empty((n_ax, n_s))
    pos = np.empty((n_ax, n_s))
    mx = np.empty((2, 2))
    for d in range(start, stop):
        if use2:
            _loop2(dims, ref, rz[d], _row(kp, d), _row(ff, d),
                   ccc_gain[d], sin_t, cos_t, kappa,
                   _row(f1n, d), _row(f1d, d),
                   _row(f2n, d), _row(f2d, d),
                   vn[d], vd[d], gn[d], gd[d], fric[d], _row(tk, d),
                   pos_gain, _row(backlash, d), fb_table,
                   _row(quantum, d), x0[d],
                   _row(nfb, d), _row(nvel, d),
                   _row(ncur, d), fb[d], vcmd, vel, cur, pos, mx)
            for a in range(n_ax):
                vcmd_max[d, a] = mx[0, a]
                cur_max[d, a] = mx[1, a]
            continue
        else:
            _loop(dims, ref, rz[d], _row(kp, d), _row(ff, d),
                  ccc_gain[d], sin_t, cos_t, kappa,
                  _row(f1n, d), _row(f1d, d),
                  _row(f2n, d), _row(f2d, d),
                  vn[d], vd[d], gn[d], gd[d], fric[d], _row(tk, d),
                  pos_gain, _row(backlash, d), fb_table,
                  _row(quantum, d), x0[d],
                  _row(nfb, d), _row(nvel, d),
                  _row(ncur, d), fb[d], vcmd, vel, cur, pos)
        for a in range(n_ax):
            mv = 0.0
            mc = 0.0
            for n in range(n_s):
                v = abs(vcmd[a, n])
                if v > mv or v != v:
                    mv = v
                c = abs(cur[a, n])
                if c > mc or c != c:
                    mc = c
            vcmd_max[d, a] = mv
            cur_max[d, a] = mc
    return 0


#: lanes of the lockstep kernel (:func:`_lock2`): runs advanced together, one vector
#: register's worth of doubles per two (AVX2) or one (AVX-512) instructions
LANES = 16


@jit
def _lock2(dims, ref, rz, kp, ff, ccc_gain, sin_t, cos_t, kappa,
           f1n, f1d, f2n, f2d, vn, vd, gn, gd, fric, tk,
           pos_gain, backlash, fb_table, quantum, x0, nfb, nvel, ncur,
           fb, rows, vcmd_max, cur_max, start, stop):
    """:func:`_loop2` for ``W = len(dims[13])`` runs at once, in lockstep (two axes).

    Runs ``start .. stop-1`` of a group of runs (:func:`_stack_group`: every run has the
    same ``dims`` and the same blocks switched off), ``W`` of them (the "lanes")
    advanced together one sample at a time: every per-run quantity of :func:`_loop2` (the
    state, the rings, the coefficients) is an array with the lane innermost, and each
    sample is one loop over the lanes, which LLVM's loop vectoriser turns into vector
    instructions across the runs (four doubles each). The arithmetic of each lane is
    :func:`_loop2`'s, term by term and in its order (the same expressions with the same
    parentheses, no reassociation, no contraction), so every run gives the bits of its
    own :func:`_loop2` call. Only the order of independent statements differs: every
    value of the previous samples is read before any of this sample's stores (the
    velocity model and the drive path come before the controller when V has a dead
    time, as they do not depend on this sample's velocity command).

    Per-run inputs (gains, filters, friction, ...) are stacked on a leading run axis
    (:func:`_stack_group`). A per-sample input (``rz``, ``ff``, ``tk``, the noises) is
    None (off), a shared (A, N) array read once per sample (every run has the same), or
    per run (D, 2, N): then each sample's values of the chunk's runs are copied into
    ``K`` before the lane loop (column offsets ``dims[14:21]``), so that the loop reads no
    other array; so is ``ref`` (used by the CCC only). The path geometry is shared. The feedback of the last
    ``RING`` samples is a ring too (slot ``m``), copied to ``fb[rows[d]]`` (D_all, 2, N)
    every ``RING`` samples; ``vcmd_max``
    and ``cur_max`` (D_all, 2) get rows ``rows[d]`` as in :func:`_batch`. Runs past
    ``stop`` in a chunk (its padding) repeat the last run and are discarded.

    Rings are flat as in :func:`_loop2` (slot ``j`` of axis ``a`` at ``2 j + a``, times
    ``W`` lanes), all in one array and indexed from ``m = n mod RING`` only (the velocity
    model's and the drive path's outputs for sample ``n + 1`` are stored at slot ``m``),
    and every index is unsigned (no negative-index wrap-around), so that the vectoriser
    sees constant distances between the accesses.
    """
    W = len(dims[13])
    L1N = len(dims[1])
    L1D = len(dims[2])
    L2N = len(dims[3])
    L2D = len(dims[4])
    LVN = len(dims[5])
    LVD = len(dims[6])
    LGN = len(dims[7])
    LGD = len(dims[8])
    K1N = max(len(dims[9]), 1)
    K2N = max(len(dims[10]), 1)
    KVN = max(len(dims[11]), 1)
    KGN = max(len(dims[12]), 2)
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
    NCF = OVD + 4 * PVD + 4
    # per-lane constants and state after cf (offsets in units of W)
    OCG = NCF                     # cg (LGN + LGD, 2) flat
    OS = OCG + 2 * (LGN + LGD)    # scalars, two per name (axis 0, 1)
    S_F1N0 = OS
    S_F1D1 = OS + 2
    S_F2D1 = OS + 4
    S_VD1 = OS + 6
    S_GN2 = OS + 8
    S_GD1 = OS + 10
    S_H0 = OS + 12
    S_HCP = OS + 14
    S_HCN = OS + 16
    S_IPOS = OS + 18
    S_INEG = OS + 20
    S_IH0 = OS + 22
    S_KP = OS + 24
    S_HALF = OS + 26
    S_Q = OS + 28
    S_C = OS + 30                 # ccc gain (one)
    S_XM = OS + 32                # state from here
    S_XT = OS + 34
    S_VEL = OS + 36
    S_TAU = OS + 38
    S_VT = OS + 40
    S_MW = OS + 42
    S_MC = OS + 44
    S_NW = OS + 46
    S_NC = OS + 48
    S_IN = OS + 50                # this sample's per-run inputs (_lanes_in)
    # ring offsets (units of W): rw, rvw, rvt, rtau, rvm, ry1, ry2, 4 RING each
    r4 = 4 * RING + 3             # + 3: the rings do not start 4 KiB apart (aliasing)
    RW = 0
    RVW = r4
    RVT = 2 * r4
    RTAU = 3 * r4
    RVM = 4 * r4
    RY1 = 5 * r4
    RY2 = 6 * r4
    RFB = 7 * r4                  # the feedback of the last RING samples (slot m)
    n_s = fb.shape[2]
    # columns of the per-run inputs in K (two axes each): those of rz, ff, tk, nfb, nvel,
    # ncur, ref that differ between the runs
    C_RZ = len(dims[14])
    C_FF = len(dims[15])
    C_TK = len(dims[16])
    C_NFB = len(dims[17])
    C_NVEL = len(dims[18])
    C_NCUR = len(dims[19])
    C_REF = len(dims[20])
    NC = len(dims[21])
    for s0 in range(start, stop, W):
        s1 = min(s0 + W, stop)
        K = np.zeros((S_IN + NC) * W)
        R = np.zeros((7 * r4 + 2 * RING) * W)  # + the feedback of RING samples (RFB)
        for l in range(W):
            d = min(s0 + l, s1 - 1)
            for a in range(2):
                if f1n is not None:
                    for i in range(2 * P2N):
                        k = K2N + 2 * P2N - 1 - i
                        if k < L2N:
                            K[(O2N + 2 * i + a) * W + l] = f2n[d, k, a]
                    for i in range(2 * P2D):
                        k = 2 + 2 * P2D - 1 - i
                        if k < L2D:
                            K[(O2D + 2 * i + a) * W + l] = -f2d[d, k, a]
                    for i in range(2 * P1N):
                        k = K1N + 2 * P1N - 1 - i
                        if k < L1N:
                            K[(O1N + 2 * i + a) * W + l] = f1n[d, k, a]
                    for i in range(2 * P1D):
                        k = 2 + 2 * P1D - 1 - i
                        if k < L1D:
                            K[(O1D + 2 * i + a) * W + l] = -f1d[d, k, a]
                for i in range(2 * PVN):
                    k = KVN + 2 * PVN - 1 - i
                    if k < LVN:
                        K[(OVN + 2 * i + a) * W + l] = vn[d, k, a]
                for i in range(2 * PVD):
                    k = 2 + 2 * PVD - 1 - i
                    if k < LVD:
                        K[(OVD + 2 * i + a) * W + l] = -vd[d, k, a]
                for k in range(LGN):
                    K[(OCG + 2 * k + a) * W + l] = gn[d, k, a]
                for k in range(LGD):
                    K[(OCG + 2 * (LGN + k) + a) * W + l] = gd[d, k, a]
                if f1n is not None:
                    K[(S_F1N0 + a) * W + l] = f1n[d, 0, a] if len(dims[9]) == 0 else 0.0
                    K[(S_F1D1 + a) * W + l] = f1d[d, 1, a] if L1D > 1 else 0.0
                    K[(S_F2D1 + a) * W + l] = f2d[d, 1, a] if L2D > 1 else 0.0
                K[(S_VD1 + a) * W + l] = vd[d, 1, a] if LVD > 1 else 0.0
                K[(S_GN2 + a) * W + l] = gn[d, 2, a] if LGN > 2 else 0.0
                K[(S_GD1 + a) * W + l] = gd[d, 1, a] if LGD > 1 else 0.0
                h0 = gn[d, 1, a]
                K[(S_H0 + a) * W + l] = h0
                K[(S_HCP + a) * W + l] = h0 * fric[d, a, 0]
                K[(S_HCN + a) * W + l] = h0 * fric[d, a, 2]
                K[(S_IPOS + a) * W + l] = 1.0 / (1.0 + h0 * fric[d, a, 1])
                K[(S_INEG + a) * W + l] = 1.0 / (1.0 + h0 * fric[d, a, 3])
                K[(S_IH0 + a) * W + l] = 1.0 / h0
                if kp is not None:
                    K[(S_KP + a) * W + l] = kp[d, a]
                if backlash is not None:
                    K[(S_HALF + a) * W + l] = 0.5 * backlash[d, a]
                if quantum is not None:
                    K[(S_Q + a) * W + l] = quantum[d, a]
                K[(S_XM + a) * W + l] = x0[d, a]
                K[(S_XT + a) * W + l] = x0[d, a]
            K[S_C * W + l] = ccc_gain[d]
        for n0 in range(0, n_s, RING):
            nb = min(RING, n_s - n0)
            for n in range(n0, n0 + nb):
                m = n & _MASK
                mr = m + RING
                if sin_t is not None:
                    st_n = sin_t[n]
                    ct_n = cos_t[n]
                    kap_n = kappa[n]
                    r_0 = _sh(ref, 0, n)
                    r_1 = _sh(ref, 1, n)
                else:
                    st_n = 0.0
                    ct_n = 0.0
                    kap_n = 0.0
                    r_0 = 0.0
                    r_1 = 0.0
                # this sample's per-run inputs into K (the lane loop reads no other array)
                _lanes_in(rz, K, (S_IN + C_RZ) * W, s0, s1, n, W)
                _lanes_in(ff, K, (S_IN + C_FF) * W, s0, s1, n, W)
                _lanes_in(tk, K, (S_IN + C_TK) * W, s0, s1, n, W)
                _lanes_in(nfb, K, (S_IN + C_NFB) * W, s0, s1, n, W)
                _lanes_in(nvel, K, (S_IN + C_NVEL) * W, s0, s1, n, W)
                _lanes_in(ncur, K, (S_IN + C_NCUR) * W, s0, s1, n, W)
                _lanes_in(ref, K, (S_IN + C_REF) * W, s0, s1, n, W)
                # the per-sample inputs every run shares (2-D: read here, once per sample)
                rz_0s = _sh(rz, 0, n)
                rz_1s = _sh(rz, 1, n)
                ff_0s = _sh(ff, 0, n)
                ff_1s = _sh(ff, 1, n)
                tk_0s = _sh(tk, 0, n)
                tk_1s = _sh(tk, 1, n)
                nfb_0s = _sh(nfb, 0, n)
                nfb_1s = _sh(nfb, 1, n)
                nvel_0s = _sh(nvel, 0, n)
                nvel_1s = _sh(nvel, 1, n)
                ncur_0s = _sh(ncur, 0, n)
                ncur_1s = _sh(ncur, 1, n)
                for l in range(np.uint64(W)):
                    # every read of the previous samples' state first, every store last (a load
                    # that follows a store of the same sample waits for it)
                    vel_0 = K[np.uint64((S_VEL) * W) + l]
                    vel_1 = K[np.uint64((S_VEL + 1) * W) + l]
                    vm_0 = vel_0
                    vm_1 = vel_1
                    if nvel is not None:
                        vm_0 = vm_0 + _ln(nvel, nvel_0s, K, np.uint64((S_IN + C_NVEL) * W) + l)
                        vm_1 = vm_1 + _ln(nvel, nvel_1s, K, np.uint64((S_IN + C_NVEL + 1) * W) + l)
                    if f1n is not None:
                        # F2 and F1 (the k = 0 term of F1, vm[n], is added on its own): older terms
                        b = 2 * (mr - (K2N + 2 * P2N - 1))
                        a0 = 0.0
                        a1 = 0.0
                        a2 = 0.0
                        a3 = 0.0
                        for j in range(0, 4 * P2N, 4):
                            a0 += K[np.uint64((O2N + j) * W) + l] * R[np.uint64((RW + b + j) * W) + l]
                            a1 += K[np.uint64((O2N + j + 1) * W) + l] * R[np.uint64((RW + b + j + 1) * W) + l]
                            a2 += K[np.uint64((O2N + j + 2) * W) + l] * R[np.uint64((RW + b + j + 2) * W) + l]
                            a3 += K[np.uint64((O2N + j + 3) * W) + l] * R[np.uint64((RW + b + j + 3) * W) + l]
                        b = 2 * (mr - (2 * P2D + 1))
                        c0 = 0.0
                        c1 = 0.0
                        c2 = 0.0
                        c3 = 0.0
                        for j in range(0, 4 * P2D, 4):
                            c0 += K[np.uint64((O2D + j) * W) + l] * R[np.uint64((RY2 + b + j) * W) + l]
                            c1 += K[np.uint64((O2D + j + 1) * W) + l] * R[np.uint64((RY2 + b + j + 1) * W) + l]
                            c2 += K[np.uint64((O2D + j + 2) * W) + l] * R[np.uint64((RY2 + b + j + 2) * W) + l]
                            c3 += K[np.uint64((O2D + j + 3) * W) + l] * R[np.uint64((RY2 + b + j + 3) * W) + l]
                        y2_0 = (a0 + a2) + (c0 + c2) - K[np.uint64((S_F2D1) * W) + l] * R[np.uint64((RY2 + 2 * mr - 2) * W) + l]
                        y2_1 = (a1 + a3) + (c1 + c3) - K[np.uint64((S_F2D1 + 1) * W) + l] * R[np.uint64((RY2 + 2 * mr - 1) * W) + l]
                        b = 2 * (mr - (K1N + 2 * P1N - 1))
                        a0 = 0.0
                        a1 = 0.0
                        a2 = 0.0
                        a3 = 0.0
                        for j in range(0, 4 * P1N, 4):
                            a0 += K[np.uint64((O1N + j) * W) + l] * R[np.uint64((RVM + b + j) * W) + l]
                            a1 += K[np.uint64((O1N + j + 1) * W) + l] * R[np.uint64((RVM + b + j + 1) * W) + l]
                            a2 += K[np.uint64((O1N + j + 2) * W) + l] * R[np.uint64((RVM + b + j + 2) * W) + l]
                            a3 += K[np.uint64((O1N + j + 3) * W) + l] * R[np.uint64((RVM + b + j + 3) * W) + l]
                        b = 2 * (mr - (2 * P1D + 1))
                        c0 = 0.0
                        c1 = 0.0
                        c2 = 0.0
                        c3 = 0.0
                        for j in range(0, 4 * P1D, 4):
                            c0 += K[np.uint64((O1D + j) * W) + l] * R[np.uint64((RY1 + b + j) * W) + l]
                            c1 += K[np.uint64((O1D + j + 1) * W) + l] * R[np.uint64((RY1 + b + j + 1) * W) + l]
                            c2 += K[np.uint64((O1D + j + 2) * W) + l] * R[np.uint64((RY1 + b + j + 2) * W) + l]
                            c3 += K[np.uint64((O1D + j + 3) * W) + l] * R[np.uint64((RY1 + b + j + 3) * W) + l]
                        y1_0 = (((a0 + a2) + (c0 + c2) - K[np.uint64((S_F1D1) * W) + l] * R[np.uint64((RY1 + 2 * mr - 2) * W) + l])
                                + K[np.uint64((S_F1N0) * W) + l] * vm_0)
                        y1_1 = (((a1 + a3) + (c1 + c3) - K[np.uint64((S_F1D1 + 1) * W) + l] * R[np.uint64((RY1 + 2 * mr - 1) * W) + l])
                                + K[np.uint64((S_F1N0 + 1) * W) + l] * vm_1)
                    else:
                        y1_0 = 0.0
                        y1_1 = 0.0
                        y2_0 = 0.0
                        y2_1 = 0.0
                    if KVN > 1:
                        # V and G_d do not depend on this sample's w (V's dead time): before it
                        # V: sample n + 1 - k of rw is slot mr + 1 - k; of rvw (outputs for n + 1
                        # stored at slot m) slot mr - k
                        b = 2 * (mr + 1 - (KVN + 2 * PVN - 1))
                        a0 = 0.0
                        a1 = 0.0
                        a2 = 0.0
                        a3 = 0.0
                        for j in range(0, 4 * PVN, 4):
                            a0 += K[np.uint64((OVN + j) * W) + l] * R[np.uint64((RW + b + j) * W) + l]
                            a1 += K[np.uint64((OVN + j + 1) * W) + l] * R[np.uint64((RW + b + j + 1) * W) + l]
                            a2 += K[np.uint64((OVN + j + 2) * W) + l] * R[np.uint64((RW + b + j + 2) * W) + l]
                            a3 += K[np.uint64((OVN + j + 3) * W) + l] * R[np.uint64((RW + b + j + 3) * W) + l]
                        b = 2 * (mr - (2 * PVD + 1))
                        c0 = 0.0
                        c1 = 0.0
                        c2 = 0.0
                        c3 = 0.0
                        for j in range(0, 4 * PVD, 4):
                            c0 += K[np.uint64((OVD + j) * W) + l] * R[np.uint64((RVW + b + j) * W) + l]
                            c1 += K[np.uint64((OVD + j + 1) * W) + l] * R[np.uint64((RVW + b + j + 1) * W) + l]
                            c2 += K[np.uint64((OVD + j + 2) * W) + l] * R[np.uint64((RVW + b + j + 2) * W) + l]
                            c3 += K[np.uint64((OVD + j + 3) * W) + l] * R[np.uint64((RVW + b + j + 3) * W) + l]
                        yv_0 = (a0 + a2) + (c0 + c2) - K[np.uint64((S_VD1) * W) + l] * R[np.uint64((RVW + 2 * mr - 2) * W) + l]
                        yv_1 = (a1 + a3) + (c1 + c3) - K[np.uint64((S_VD1 + 1) * W) + l] * R[np.uint64((RVW + 2 * mr - 1) * W) + l]
                        # G_d and Karnopp friction (rtau: sample n + 1 - k at slot mr + 1 - k; rvt, values
                        # for n + 1 at slot m: sample n + 1 - k at slot mr - k)
                        if tk is None:
                            known_0 = 0.0
                            known_1 = 0.0
                        else:
                            known_0 = _ln(tk, tk_0s, K, np.uint64((S_IN + C_TK) * W) + l)
                            known_1 = _ln(tk, tk_1s, K, np.uint64((S_IN + C_TK + 1) * W) + l)
                        yt_0 = K[np.uint64((S_H0) * W) + l] * known_0 + yv_0
                        yt_1 = K[np.uint64((S_H0 + 1) * W) + l] * known_1 + yv_1
                        for k in range(LGN - 1, max(KGN, 3) - 1, -1):
                            yt_0 += K[np.uint64((OCG + 2 * k) * W) + l] * R[np.uint64((RTAU + 2 * (mr + 1 - k)) * W) + l]
                            yt_1 += K[np.uint64((OCG + 2 * k + 1) * W) + l] * R[np.uint64((RTAU + 2 * (mr + 1 - k) + 1) * W) + l]
                        for k in range(LGD - 1, 1, -1):
                            yt_0 -= K[np.uint64((OCG + 2 * (LGN + k)) * W) + l] * R[np.uint64((RVT + 2 * (mr - k)) * W) + l]
                            yt_1 -= K[np.uint64((OCG + 2 * (LGN + k) + 1) * W) + l] * R[np.uint64((RVT + 2 * (mr - k) + 1) * W) + l]
                        if KGN == 2 and LGN > 2:
                            yt_0 += K[np.uint64((S_GN2) * W) + l] * K[np.uint64((S_TAU) * W) + l]
                            yt_1 += K[np.uint64((S_GN2 + 1) * W) + l] * K[np.uint64((S_TAU + 1) * W) + l]
                        if LGD > 1:
                            yt_0 -= K[np.uint64((S_GD1) * W) + l] * K[np.uint64((S_VT) * W) + l]
                            yt_1 -= K[np.uint64((S_GD1 + 1) * W) + l] * K[np.uint64((S_VT + 1) * W) + l]
                        vp_0 = (yt_0 - K[np.uint64((S_HCP) * W) + l]) * K[np.uint64((S_IPOS) * W) + l]
                        vp_1 = (yt_1 - K[np.uint64((S_HCP + 1) * W) + l]) * K[np.uint64((S_IPOS + 1) * W) + l]
                        vq_0 = (yt_0 - K[np.uint64((S_HCN) * W) + l]) * K[np.uint64((S_INEG) * W) + l]
                        vq_1 = (yt_1 - K[np.uint64((S_HCN + 1) * W) + l]) * K[np.uint64((S_INEG + 1) * W) + l]
                        vnext_0 = max(vp_0, 0.0) + min(vq_0, 0.0)
                        vnext_1 = max(vp_1, 0.0) + min(vq_1, 0.0)
                        ih0_0 = K[np.uint64((S_IH0) * W) + l]
                        ih0_1 = K[np.uint64((S_IH0 + 1) * W) + l]
                        tf_0 = (yt_0 - vnext_0) * ih0_0
                        tf_1 = (yt_1 - vnext_1) * ih0_1
                        tau_0 = known_0 - tf_0
                        tau_1 = known_1 - tf_1
                        vt_0 = vnext_0 - yv_0
                        vt_1 = vnext_1 - yv_1
                        c_0 = (vnext_0 - vel_0) * ih0_0 - tau_0
                        c_1 = (vnext_1 - vel_1) * ih0_1 - tau_1
                        if ncur is not None:
                            c_0 = c_0 + _ln(ncur, ncur_0s, K, np.uint64((S_IN + C_NCUR) * W) + l)
                            c_1 = c_1 + _ln(ncur, ncur_1s, K, np.uint64((S_IN + C_NCUR + 1) * W) + l)
                    # ---- the sample: position, feedback, controller ----------------------------
                    xm_0 = K[np.uint64((S_XM) * W) + l] + vel_0 * pos_gain
                    xm_1 = K[np.uint64((S_XM + 1) * W) + l] + vel_1 * pos_gain
                    if backlash is None:
                        meas_0 = xm_0
                        meas_1 = xm_1
                    else:
                        half_0 = K[np.uint64((S_HALF) * W) + l]
                        half_1 = K[np.uint64((S_HALF + 1) * W) + l]
                        xt_0 = K[np.uint64((S_XT) * W) + l]
                        xt_1 = K[np.uint64((S_XT + 1) * W) + l]
                        d_0 = xm_0 - xt_0
                        d_1 = xm_1 - xt_1
                        xt_0 = (xm_0 - half_0) if d_0 > half_0 else (
                            (xm_0 + half_0) if d_0 < -half_0 else xt_0)
                        xt_1 = (xm_1 - half_1) if d_1 > half_1 else (
                            (xm_1 + half_1) if d_1 < -half_1 else xt_1)
                        meas_0 = xt_0 if fb_table else xm_0
                        meas_1 = xt_1 if fb_table else xm_1
                    if nfb is not None:
                        meas_0 = meas_0 + _ln(nfb, nfb_0s, K, np.uint64((S_IN + C_NFB) * W) + l)
                        meas_1 = meas_1 + _ln(nfb, nfb_1s, K, np.uint64((S_IN + C_NFB + 1) * W) + l)
                    if quantum is not None:
                        q_0 = K[np.uint64((S_Q) * W) + l]
                        q_1 = K[np.uint64((S_Q + 1) * W) + l]
                        mq_0 = np.floor(meas_0 / q_0 + 0.5) * q_0
                        mq_1 = np.floor(meas_1 / q_1 + 0.5) * q_1
                        meas_0 = mq_0 if q_0 > 0.0 else meas_0
                        meas_1 = mq_1 if q_1 > 0.0 else meas_1
                    if ff is None:
                        ff_0 = 0.0
                        ff_1 = 0.0
                    else:
                        ff_0 = _ln(ff, ff_0s, K, np.uint64((S_IN + C_FF) * W) + l)
                        ff_1 = _ln(ff, ff_1s, K, np.uint64((S_IN + C_FF + 1) * W) + l)
                    if kp is None:
                        u_0 = ff_0
                        u_1 = ff_1
                    else:
                        u_0 = _ln(rz, rz_0s, K, np.uint64((S_IN + C_RZ) * W) + l) - meas_0
                        u_1 = _ln(rz, rz_1s, K, np.uint64((S_IN + C_RZ + 1) * W) + l) - meas_1
                        if sin_t is not None:
                            cg_ = K[np.uint64((S_C) * W) + l]
                            ex = _ln(ref, r_0, K, np.uint64((S_IN + C_REF) * W) + l) - meas_0
                            ey = _ln(ref, r_1, K, np.uint64((S_IN + C_REF + 1) * W) + l) - meas_1
                            cx = st_n - 0.5 * kap_n * ex
                            cy = ct_n + 0.5 * kap_n * ey
                            eps = -ex * cx + ey * cy
                            u_0 += -cg_ * cx * eps
                            u_1 += cg_ * cy * eps
                        u_0 = K[np.uint64((S_KP) * W) + l] * u_0 + ff_0
                        u_1 = K[np.uint64((S_KP + 1) * W) + l] * u_1 + ff_1
                    if f1n is None:
                        w_0 = u_0
                        w_1 = u_1
                    else:
                        w_0 = u_0 - (y1_0 - y2_0)
                        w_1 = u_1 - (y1_1 - y2_1)
                    if KVN <= 1:
                        # V's first delay sees this sample's w (no dead time): after it
                        R[np.uint64((RW + 2 * mr) * W) + l] = w_0
                        R[np.uint64((RW + 2 * mr + 1) * W) + l] = w_1
                        # V: sample n + 1 - k of rw is slot mr + 1 - k; of rvw (outputs for n + 1
                        # stored at slot m) slot mr - k
                        b = 2 * (mr + 1 - (KVN + 2 * PVN - 1))
                        a0 = 0.0
                        a1 = 0.0
                        a2 = 0.0
                        a3 = 0.0
                        for j in range(0, 4 * PVN, 4):
                            a0 += K[np.uint64((OVN + j) * W) + l] * R[np.uint64((RW + b + j) * W) + l]
                            a1 += K[np.uint64((OVN + j + 1) * W) + l] * R[np.uint64((RW + b + j + 1) * W) + l]
                            a2 += K[np.uint64((OVN + j + 2) * W) + l] * R[np.uint64((RW + b + j + 2) * W) + l]
                            a3 += K[np.uint64((OVN + j + 3) * W) + l] * R[np.uint64((RW + b + j + 3) * W) + l]
                        b = 2 * (mr - (2 * PVD + 1))
                        c0 = 0.0
                        c1 = 0.0
                        c2 = 0.0
                        c3 = 0.0
                        for j in range(0, 4 * PVD, 4):
                            c0 += K[np.uint64((OVD + j) * W) + l] * R[np.uint64((RVW + b + j) * W) + l]
                            c1 += K[np.uint64((OVD + j + 1) * W) + l] * R[np.uint64((RVW + b + j + 1) * W) + l]
                            c2 += K[np.uint64((OVD + j + 2) * W) + l] * R[np.uint64((RVW + b + j + 2) * W) + l]
                            c3 += K[np.uint64((OVD + j + 3) * W) + l] * R[np.uint64((RVW + b + j + 3) * W) + l]
                        yv_0 = (a0 + a2) + (c0 + c2) - K[np.uint64((S_VD1) * W) + l] * R[np.uint64((RVW + 2 * mr - 2) * W) + l]
                        yv_1 = (a1 + a3) + (c1 + c3) - K[np.uint64((S_VD1 + 1) * W) + l] * R[np.uint64((RVW + 2 * mr - 1) * W) + l]
                        # G_d and Karnopp friction (rtau: sample n + 1 - k at slot mr + 1 - k; rvt, values
                        # for n + 1 at slot m: sample n + 1 - k at slot mr - k)
                        if tk is None:
                            known_0 = 0.0
                            known_1 = 0.0
                        else:
                            known_0 = _ln(tk, tk_0s, K, np.uint64((S_IN + C_TK) * W) + l)
                            known_1 = _ln(tk, tk_1s, K, np.uint64((S_IN + C_TK + 1) * W) + l)
                        yt_0 = K[np.uint64((S_H0) * W) + l] * known_0 + yv_0
                        yt_1 = K[np.uint64((S_H0 + 1) * W) + l] * known_1 + yv_1
                        for k in range(LGN - 1, max(KGN, 3) - 1, -1):
                            yt_0 += K[np.uint64((OCG + 2 * k) * W) + l] * R[np.uint64((RTAU + 2 * (mr + 1 - k)) * W) + l]
                            yt_1 += K[np.uint64((OCG + 2 * k + 1) * W) + l] * R[np.uint64((RTAU + 2 * (mr + 1 - k) + 1) * W) + l]
                        for k in range(LGD - 1, 1, -1):
                            yt_0 -= K[np.uint64((OCG + 2 * (LGN + k)) * W) + l] * R[np.uint64((RVT + 2 * (mr - k)) * W) + l]
                            yt_1 -= K[np.uint64((OCG + 2 * (LGN + k) + 1) * W) + l] * R[np.uint64((RVT + 2 * (mr - k) + 1) * W) + l]
                        if KGN == 2 and LGN > 2:
                            yt_0 += K[np.uint64((S_GN2) * W) + l] * K[np.uint64((S_TAU) * W) + l]
                            yt_1 += K[np.uint64((S_GN2 + 1) * W) + l] * K[np.uint64((S_TAU + 1) * W) + l]
                        if LGD > 1:
                            yt_0 -= K[np.uint64((S_GD1) * W) + l] * K[np.uint64((S_VT) * W) + l]
                            yt_1 -= K[np.uint64((S_GD1 + 1) * W) + l] * K[np.uint64((S_VT + 1) * W) + l]
                        vp_0 = (yt_0 - K[np.uint64((S_HCP) * W) + l]) * K[np.uint64((S_IPOS) * W) + l]
                        vp_1 = (yt_1 - K[np.uint64((S_HCP + 1) * W) + l]) * K[np.uint64((S_IPOS + 1) * W) + l]
                        vq_0 = (yt_0 - K[np.uint64((S_HCN) * W) + l]) * K[np.uint64((S_INEG) * W) + l]
                        vq_1 = (yt_1 - K[np.uint64((S_HCN + 1) * W) + l]) * K[np.uint64((S_INEG + 1) * W) + l]
                        vnext_0 = max(vp_0, 0.0) + min(vq_0, 0.0)
                        vnext_1 = max(vp_1, 0.0) + min(vq_1, 0.0)
                        ih0_0 = K[np.uint64((S_IH0) * W) + l]
                        ih0_1 = K[np.uint64((S_IH0 + 1) * W) + l]
                        tf_0 = (yt_0 - vnext_0) * ih0_0
                        tf_1 = (yt_1 - vnext_1) * ih0_1
                        tau_0 = known_0 - tf_0
                        tau_1 = known_1 - tf_1
                        vt_0 = vnext_0 - yv_0
                        vt_1 = vnext_1 - yv_1
                        c_0 = (vnext_0 - vel_0) * ih0_0 - tau_0
                        c_1 = (vnext_1 - vel_1) * ih0_1 - tau_1
                        if ncur is not None:
                            c_0 = c_0 + _ln(ncur, ncur_0s, K, np.uint64((S_IN + C_NCUR) * W) + l)
                            c_1 = c_1 + _ln(ncur, ncur_1s, K, np.uint64((S_IN + C_NCUR + 1) * W) + l)
                    # ---- every store of the sample ------------------------------------------------
                    K[np.uint64((S_XM) * W) + l] = xm_0
                    K[np.uint64((S_XM + 1) * W) + l] = xm_1
                    if backlash is not None:
                        K[np.uint64((S_XT) * W) + l] = xt_0
                        K[np.uint64((S_XT + 1) * W) + l] = xt_1
                    R[np.uint64((RFB + 2 * m) * W) + l] = meas_0
                    R[np.uint64((RFB + 2 * m + 1) * W) + l] = meas_1
                    R[np.uint64((RVM + 2 * m) * W) + l] = vm_0
                    R[np.uint64((RVM + 2 * m + 1) * W) + l] = vm_1
                    R[np.uint64((RVM + 2 * mr) * W) + l] = vm_0
                    R[np.uint64((RVM + 2 * mr + 1) * W) + l] = vm_1
                    if f1n is not None:
                        R[np.uint64((RY1 + 2 * m) * W) + l] = y1_0
                        R[np.uint64((RY1 + 2 * m + 1) * W) + l] = y1_1
                        R[np.uint64((RY1 + 2 * mr) * W) + l] = y1_0
                        R[np.uint64((RY1 + 2 * mr + 1) * W) + l] = y1_1
                        R[np.uint64((RY2 + 2 * m) * W) + l] = y2_0
                        R[np.uint64((RY2 + 2 * m + 1) * W) + l] = y2_1
                        R[np.uint64((RY2 + 2 * mr) * W) + l] = y2_0
                        R[np.uint64((RY2 + 2 * mr + 1) * W) + l] = y2_1
                    R[np.uint64((RW + 2 * m) * W) + l] = w_0
                    R[np.uint64((RW + 2 * m + 1) * W) + l] = w_1
                    R[np.uint64((RW + 2 * mr) * W) + l] = w_0
                    R[np.uint64((RW + 2 * mr + 1) * W) + l] = w_1
                    R[np.uint64((RVW + 2 * m) * W) + l] = yv_0
                    R[np.uint64((RVW + 2 * m + 1) * W) + l] = yv_1
                    R[np.uint64((RVW + 2 * mr) * W) + l] = yv_0
                    R[np.uint64((RVW + 2 * mr + 1) * W) + l] = yv_1
                    K[np.uint64((S_TAU) * W) + l] = tau_0
                    K[np.uint64((S_TAU + 1) * W) + l] = tau_1
                    R[np.uint64((RTAU + 2 * m) * W) + l] = tau_0
                    R[np.uint64((RTAU + 2 * m + 1) * W) + l] = tau_1
                    R[np.uint64((RTAU + 2 * mr) * W) + l] = tau_0
                    R[np.uint64((RTAU + 2 * mr + 1) * W) + l] = tau_1
                    K[np.uint64((S_VT) * W) + l] = vt_0
                    K[np.uint64((S_VT + 1) * W) + l] = vt_1
                    R[np.uint64((RVT + 2 * m) * W) + l] = vt_0
                    R[np.uint64((RVT + 2 * m + 1) * W) + l] = vt_1
                    R[np.uint64((RVT + 2 * mr) * W) + l] = vt_0
                    R[np.uint64((RVT + 2 * mr + 1) * W) + l] = vt_1
                    K[np.uint64((S_VEL) * W) + l] = vnext_0
                    K[np.uint64((S_VEL + 1) * W) + l] = vnext_1
                    aw_0 = abs(w_0)
                    aw_1 = abs(w_1)
                    ac_0 = abs(c_0)
                    ac_1 = abs(c_1)
                    K[np.uint64((S_MW) * W) + l] = max(K[np.uint64((S_MW) * W) + l], aw_0)
                    K[np.uint64((S_MW + 1) * W) + l] = max(K[np.uint64((S_MW + 1) * W) + l], aw_1)
                    K[np.uint64((S_MC) * W) + l] = max(K[np.uint64((S_MC) * W) + l], ac_0)
                    K[np.uint64((S_MC + 1) * W) + l] = max(K[np.uint64((S_MC + 1) * W) + l], ac_1)
                    K[np.uint64((S_NW) * W) + l] += aw_0 != aw_0
                    K[np.uint64((S_NW + 1) * W) + l] += aw_1 != aw_1
                    K[np.uint64((S_NC) * W) + l] += ac_0 != ac_0
                    K[np.uint64((S_NC + 1) * W) + l] += ac_1 != ac_1
            # the block's feedback to its runs' rows
            for l in range(s1 - s0):
                d = rows[s0 + l]
                for a in range(2):
                    for t in range(nb):
                        fb[d, a, n0 + t] = R[(RFB + 2 * t + a) * W + l]
        for l in range(s1 - s0):
            d = rows[s0 + l]
            for a in range(2):
                nw = K[(S_NW + a) * W + l]
                nc = K[(S_NC + a) * W + l]
                vcmd_max[d, a] = np.nan if nw > 0 else K[(S_MW + a) * W + l]
                cur_max[d, a] = np.nan if nc > 0 else K[(S_MC + a) * W + l]
    return 0


#: positions of the per-run inputs in :func:`specialise`'s tuple (after ``dims``)
_SHARED = {"sin_t": 6, "cos_t": 7, "kappa": 8, "pos_gain": 19, "fb_table": 21}
_OPTIONAL_ZERO = (4, 18, 20, 22, 24, 25, 26)      # ff, tk, backlash, quantum, noises
_FILTERS = (9, 10, 11, 12, 13, 14, 15, 16)         # f1n f1d f2n f2d vn vd gn gd


#: runs in a chunk below which the lockstep kernel is not used (the chunk's runs run one
#: by one in :func:`_loop2`): a chunk costs about as much as this many single runs
_LOCK_FILL = 12

#: LLVM loop-vectoriser limits raised while the lockstep kernel compiles (name, value,
#: LLVM's default, restored after): its lane loop reads and writes a few arrays at many
#: offsets, and the runtime overlap checks that this needs exceed the default limits,
#: which would leave the loop scalar. They only decide whether a loop is vectorised
#: (the vectoriser never reorders floating-point arithmetic without fast-math flags).
_VECTORISER_LIMITS = (("vectorize-scev-check-threshold", 100000, 16),
                      ("runtime-memory-check-threshold", 100000, 8),
                      ("pragma-vectorize-memory-check-threshold", 100000, 128),
                      ("vectorize-memory-check-threshold", 100000, 128),
                      ("memory-check-merge-threshold", 100000, 100))


class _vectoriser_limits:
    """Context: :data:`_VECTORISER_LIMITS` raised (numba compiles lazily, at the first call
    of a specialisation, and caches the result on disk)."""

    def __enter__(self):
        if _numba is not None:
            import llvmlite.binding as ll
            for name, high, _ in _VECTORISER_LIMITS:
                ll.set_option("", f"-{name}={high}")
        return self

    def __exit__(self, *exc):
        if _numba is not None:
            import llvmlite.binding as ll
            for name, _, default in _VECTORISER_LIMITS:
                ll.set_option("", f"-{name}={default}")
        return False


#: the inputs that switch a block off when None (a lockstep group shares the pattern)
_OPTIONAL = (3, 4, 6, 9, 10, 11, 12, 18, 20, 22, 24, 25, 26)


def closed_loop_batch(runs, *, threads=None, lockstep=False):
    """Run several closed loops of one length in one call, in parallel across cores.

    By default every run goes through :func:`_batch` (two-axis runs through
    :func:`_loop2`), slices of the runs in GIL-free threads. With ``lockstep=True``,
    two-axis runs go through the lockstep kernel (:func:`_lock2`): runs with the same
    specialisation (filter orders and dead times, blocks switched on) are advanced
    :data:`LANES` at a time, vectorised across the runs (a last chunk of fewer than
    :data:`_LOCK_FILL` runs runs them one by one). It is not the default: end to end it
    measured 0.8-0.9x the speed of the runs one by one when each run has its own
    commands (the stacking of per-run inputs costs what the vectorised loop saves), and
    each new specialisation costs about 10 s of compilation on first use.

    Parameters
    ----------
    runs : sequence of tuples
        Each the 32 inputs of :func:`closed_loop` (without its outputs), e.g. what
        :func:`dbbkit.sim.simulate.kernel_inputs` returns; every run must have the same
        axes and samples, and share the path geometry, the configuration (open/closed
        loop, DDOB, CCC), ``pos_gain`` and ``fb_table``. Plants and designs (gains,
        filters of any order, friction, backlash, quantum, noise) and, for two-axis
        runs, the reference and commands may differ per run (the other runs are batched
        per reference).
    threads : int, optional
        Threads at once (default one per core, at most one per chunk of runs); each runs
        a contiguous slice of the chunks in the compiled, GIL-free loop.
    lockstep : bool
        Advance two-axis runs of one specialisation together in :func:`_lock2`.

    Returns
    -------
    fb : (D, A, N) ndarray
        The feedback of every run [mm].
    vcmd_max, cur_max : (D, A) ndarray
        Largest absolute velocity command [rpm] and drive torque command per run and axis.

    Notes
    -----
    Every two-axis run gives the bits of its own :func:`closed_loop` call (the lockstep
    lanes do its arithmetic in its order). The other runs are padded to the longest
    filters among them at their highest delays, which are summed first from 0.0, and
    give their :func:`closed_loop` numbers to rounding (a block present in only some runs
    runs with zero inputs in the others).
    """
    specs = [specialise(*r) for r in runs]
    if not specs:
        raise ValueError("closed_loop_batch needs at least one run")
    first = specs[0]
    for sp in specs[1:]:
        for name, i in _SHARED.items():
            x, y = first[i], sp[i]
            same = (x is None and y is None) or (x is not None and y is not None and
                                                 np.array_equal(x, y))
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
    n_thr = (os.cpu_count() or 1) if threads is None else max(1, int(threads))
    groups: dict = {}
    rest = []
    for d, sp in enumerate(specs):
        if JIT_ENABLED and lockstep and _two_axis(sp):
            key = (sp[0], tuple(sp[i] is None for i in _OPTIONAL))
            groups.setdefault(key, []).append(d)
        else:
            rest.append(d)
    # a chunk of fewer than _LOCK_FILL runs costs more than its runs one by one: the last
    # such chunk of a group runs _loop2 per run (the group's runs have equal filters)
    loose = [rest] if rest else []
    for key in list(groups):
        idx = groups[key]
        cut = len(idx) if len(idx) % LANES >= _LOCK_FILL else len(idx) - len(idx) % LANES
        if cut < len(idx):
            loose.append(idx[cut:])
        if cut:
            groups[key] = idx[:cut]
        else:
            del groups[key]
    by_ref: dict = {}                 # the padded loop: one batch per reference and list
    for j, part in enumerate(loose):
        for d in part:
            key = next((k for k in by_ref if k[0] == j and
                        np.array_equal(specs[k[1]][1], specs[d][1])), (j, d))
            by_ref.setdefault(key, []).append(d)
    if not groups and len(by_ref) == 1:          # one batch of every run, in order
        return _padded_batch(specs, n_thr)
    fb = np.empty((n_runs, n_ax, n_s))
    vmax = np.empty((n_runs, n_ax))
    cmax = np.empty((n_runs, n_ax))
    parts = []
    for idx in groups.values():
        parts.append((idx, _stack_group([specs[d] for d in idx]),
                      np.asarray(idx, dtype=np.int64)))
    jobs = []
    n_chunks = sum(-(-len(idx) // LANES) for idx, _, _ in parts)
    per = max(1, -(-n_chunks // n_thr))                   # chunks per job
    for idx, args, rows in parts:
        for c0 in range(0, len(idx), per * LANES):
            jobs.append((args, (fb, rows, vmax, cmax), c0, min(c0 + per * LANES, len(idx))))
    with _vectoriser_limits():
        if len(jobs) <= 1 or n_thr == 1:
            for args, outs, a, b in jobs:
                _lock2(*args, *outs, a, b)
        else:
            from concurrent.futures import ThreadPoolExecutor
            with ThreadPoolExecutor(max_workers=min(n_thr, len(jobs))) as pool:
                for j in [pool.submit(_lock2, *args, *outs, a, b)
                          for args, outs, a, b in jobs]:
                    j.result()
    for rest in by_ref.values():
        fb[rest], vmax[rest], cmax[rest] = _padded_batch([specs[d] for d in rest], n_thr)
    return fb, vmax, cmax


def _stack_group(specs):
    """The arguments of :func:`_lock2` for runs of one specialisation (equal ``dims`` and
    blocks): per-run inputs stacked on a leading run axis; a per-sample input the same in
    every run as one (A, N) array, else stacked (D, A, N) with its columns in ``dims``."""
    first = specs[0]
    cols = list(zip(*specs))
    out = list(first)
    for i in (3, 9, 10, 11, 12, 13, 14, 15, 16, 17, 20, 22, 23):
        if first[i] is not None:
            out[i] = np.ascontiguousarray(np.stack(cols[i]))
    out[5] = np.array(cols[5], dtype=float)
    col = {}
    for i in (2, 4, 18, 24, 25, 26, 1):       # rz, ff, tk, nfb, nvel, ncur, ref
        x = first[i]
        if x is None:
            continue
        if (i == 1 and (first[6] is None or first[3] is None)) or all(
                y is x or np.array_equal(y, x) for y in cols[i]):
            out[i] = np.ascontiguousarray(x)          # shared: read once per sample
        else:
            col[i] = 2 * len(col)
            out[i] = np.ascontiguousarray(np.stack(cols[i]))     # (D, 2, N): per run
    out[0] = first[0] + (_tag(LANES),) + tuple(_tag(col.get(i, 0)) for i in (
        2, 4, 18, 24, 25, 26, 1)) + (_tag(2 * len(col)),)
    return out


def _padded_batch(specs, n_thr):
    """:func:`closed_loop_batch` through :func:`_batch` (filters padded to the longest)."""
    first = specs[0]
    n_ax, n_s = first[1].shape
    cols = list(zip(*specs))
    out = list(first)
    out[0] = (first[0][0],) + tuple(_tag(max(len(sp[0][j]) for sp in specs))
                                    for j in range(1, 9)) + tuple(
        _tag(min(len(sp[0][j]) for sp in specs)) for j in range(9, 13))

    def stack(rows, width=None):
        if width is None:
            return np.ascontiguousarray(np.stack(rows))
        arr = np.zeros((len(rows), width, n_ax))       # filters are (L, A)
        for d, r in enumerate(rows):
            arr[d, :r.shape[0]] = r
        return arr

    out[2] = stack(cols[2])
    out[3] = None if first[3] is None else stack(cols[3])
    out[5] = np.array(cols[5], dtype=float)
    for j, i in enumerate(_FILTERS):
        out[i] = None if first[i] is None else stack(cols[i], len(out[0][j + 1]))
    out[17] = stack(cols[17])
    out[23] = stack(cols[23])
    for i in _OPTIONAL_ZERO:
        if all(x is None for x in cols[i]):
            out[i] = None
        else:
            shape = next(x for x in cols[i] if x is not None).shape
            out[i] = stack([np.zeros(shape) if x is None else x for x in cols[i]])
    n_runs = len(specs)
    fb = np.empty((n_runs, n_ax, n_s))
    vmax = np.empty((n_runs, n_ax))
    cmax = np.empty((n_runs, n_ax))
    n_thr = min(n_thr, n_runs) if JIT_ENABLED else 1
    edges = np.linspace(0, n_runs, n_thr + 1).round().astype(int)
    use2 = all(_two_axis(sp) for sp in specs)
    if n_thr == 1:
        _batch(*out, fb, vmax, cmax, use2, 0, n_runs)
    else:
        from concurrent.futures import ThreadPoolExecutor
        with ThreadPoolExecutor(max_workers=n_thr) as pool:
            jobs = [pool.submit(_batch, *out, fb, vmax, cmax, use2, int(a), int(b))
                    for a, b in zip(edges[:-1], edges[1:])]
            for j in jobs:
                j.result()
    return fb, vmax, cmax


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
