"""Today's (first) closed-loop kernel, kept verbatim as the reference of the fixed-order kernel.

:mod:`dbbkit.sim.kernel` replaced this one generic loop (runtime filter lengths, runtime
configuration flags, ring buffers indexed modulo 32) by specialisations compiled per filter
order and configuration; ``tests/sim/test_kernel.py`` checks that both give the same numbers
on every configuration and on identification runs.
"""
import numpy as np

from dbbkit.sim.kernel import jit

RING = 32
_MASK = RING - 1


@jit
def closed_loop_v1(ref, rz, kp, ff, ffmask, closed,
                ccc_gain, sin_t, cos_t, kappa, use_ccc,
                f1n, f1d, f2n, f2d, use_ddob,
                vn, vd, gn, gd, fric, tau_ext_known, tmask,
                pos_gain, backlash, fb_table, quantum, x0,
                noise_fb, noise_vel, noise_cur, nmask,
                fb, vcmd, vel_out, cur, pos):
    """Run the loop over ``n = 0 .. N-1`` for ``A`` axes; outputs are written in place.

    Parameters (A = axes, N = samples; all float64 unless noted)
    ----------
    ref : (A, N) nominal reference [mm] (for the CCC errors)
    rz : (A, N) position command after ZPETC (:func:`zpetc_command`; ``ref`` without ZPETC)
    kp : (A,) position gain [rpm/mm]
    ff : (A, NF) feedforward / open-loop velocity command [rpm]; ``ffmask`` 0 if NF == 1
        (constant), -1 if NF == N (``ff[a, n & ffmask]``)
    closed : int, 1 = position loop closed, 0 = open-loop velocity command ``w = ff``
    ccc_gain : float; sin_t, cos_t, kappa : (N,) path geometry; use_ccc : int
    f1n, f1d, f2n, f2d : (A, L) DDOB filters, ``f*d[a, 0] == 1``; use_ddob : int
    vn, vd : (A, L) velocity model V (``vd[a, 0] == 1``, ``vn[a, 0] == 0``)
    gn, gd : (A, L) drive path G_d (``gn[a, 0] == 0``, ``gn[a, 1] = h0 > 0``)
    fric : (A, 4) ``c_pos, b_pos, c_neg, b_neg``
    tau_ext_known : (A, NT) ``tau_comp - tau_load`` [torque unit]; ``tmask`` as ``ffmask``
    pos_gain : float, mm per rpm per sample (``lead_mm / 60 * Ts``)
    backlash : (A,) [mm]; fb_table : int (1 = feedback from the table side)
    quantum : (A,) feedback quantum [mm], 0 = none; x0 : (A,) initial position [mm]
    noise_fb, noise_vel, noise_cur : (A, NN); ``nmask`` as ``ffmask``
    fb, vcmd, vel_out, cur, pos : (A, N) outputs (feedback, velocity command, measured
        velocity, drive torque command, true table position)
    """
    n_ax = ref.shape[0]
    n_s = ref.shape[1]
    l1n = f1n.shape[1]
    l1d = f1d.shape[1]
    l2n = f2n.shape[1]
    l2d = f2d.shape[1]
    lvn = vn.shape[1]
    lvd = vd.shape[1]
    lgn = gn.shape[1]
    lgd = gd.shape[1]
    # ring buffers (per axis): w, vel_w (V output), vel_t (G_d output), tau_ext, vm, F1, F2
    rw = np.zeros((n_ax, RING))
    rvw = np.zeros((n_ax, RING))
    rvt = np.zeros((n_ax, RING))
    rtau = np.zeros((n_ax, RING))
    rvm = np.zeros((n_ax, RING))
    ry1 = np.zeros((n_ax, RING))
    ry2 = np.zeros((n_ax, RING))
    xm = np.empty(n_ax)
    xt = np.empty(n_ax)
    vel = np.zeros(n_ax)          # vel[n] (true motor velocity)
    fbn = np.empty(n_ax)
    u = np.empty(n_ax)
    inv_pos = np.empty(n_ax)
    inv_neg = np.empty(n_ax)
    inv_h0 = np.empty(n_ax)
    for a in range(n_ax):
        xm[a] = x0[a]
        xt[a] = x0[a]
        inv_pos[a] = 1.0 / (1.0 + gn[a, 1] * fric[a, 1])
        inv_neg[a] = 1.0 / (1.0 + gn[a, 1] * fric[a, 3])
        inv_h0[a] = 1.0 / gn[a, 1]
    for n in range(n_s):
        m = n & _MASK
        # ---- plant position and measurement ------------------------------------------
        for a in range(n_ax):
            xm[a] = xm[a] + vel[a] * pos_gain
            half = 0.5 * backlash[a]
            d = xm[a] - xt[a]
            if d > half:
                xt[a] = xm[a] - half
            elif d < -half:
                xt[a] = xm[a] + half
            meas = (xt[a] if fb_table else xm[a]) + noise_fb[a, n & nmask]
            q = quantum[a]
            if q > 0.0:
                meas = np.floor(meas / q + 0.5) * q
            fbn[a] = meas
            fb[a, n] = meas
            pos[a, n] = xt[a]
            vm = vel[a] + noise_vel[a, n & nmask]
            vel_out[a, n] = vm
            rvm[a, m] = vm
        # ---- controller ---------------------------------------------------------------
        if closed:
            for a in range(n_ax):
                u[a] = rz[a, n] - fbn[a]
            if use_ccc and n_ax >= 2:
                ex = ref[0, n] - fbn[0]
                ey = ref[1, n] - fbn[1]
                cx = sin_t[n] - 0.5 * kappa[n] * ex
                cy = cos_t[n] + 0.5 * kappa[n] * ey
                eps = -ex * cx + ey * cy
                u[0] += -ccc_gain * cx * eps
                u[1] += ccc_gain * cy * eps
            for a in range(n_ax):
                u[a] = kp[a] * u[a] + ff[a, n & ffmask]
        else:
            for a in range(n_ax):
                u[a] = ff[a, n & ffmask]
        # ---- DDOB and the velocity command ----------------------------------------------
        for a in range(n_ax):
            if use_ddob:
                # F2 on past w (strictly proper), F1 on vm up to now
                y2 = 0.0
                for k in range(l2d - 1, 0, -1):
                    y2 -= f2d[a, k] * ry2[a, (n - k) & _MASK]
                for k in range(l2n - 1, 0, -1):
                    y2 += f2n[a, k] * rw[a, (n - k) & _MASK]
                y1 = 0.0
                for k in range(l1d - 1, 0, -1):
                    y1 -= f1d[a, k] * ry1[a, (n - k) & _MASK]
                for k in range(l1n - 1, -1, -1):
                    y1 += f1n[a, k] * rvm[a, (n - k) & _MASK]
                ry1[a, m] = y1
                ry2[a, m] = y2
                w = u[a] - (y1 - y2)
            else:
                w = u[a]
            rw[a, m] = w
            vcmd[a, n] = w
        # ---- plant: velocity at n + 1 -----------------------------------------------------
        n1 = n + 1
        m1 = n1 & _MASK
        for a in range(n_ax):
            yv = 0.0
            for k in range(lvn - 1, 0, -1):
                yv += vn[a, k] * rw[a, (n1 - k) & _MASK]
            for k in range(lvd - 1, 0, -1):
                yv -= vd[a, k] * rvw[a, (n1 - k) & _MASK]
            rvw[a, m1] = yv
            h0 = gn[a, 1]
            known = tau_ext_known[a, n & tmask]
            yt = h0 * known + yv
            for k in range(lgn - 1, 1, -1):
                yt += gn[a, k] * rtau[a, (n1 - k) & _MASK]
            for k in range(lgd - 1, 0, -1):
                yt -= gd[a, k] * rvt[a, (n1 - k) & _MASK]
            vstar = yt
            c_pos = fric[a, 0]
            c_neg = fric[a, 2]
            if vstar > h0 * c_pos:
                vnext = (vstar - h0 * c_pos) * inv_pos[a]
                tf = c_pos + fric[a, 1] * vnext
            elif vstar < h0 * c_neg:
                vnext = (vstar - h0 * c_neg) * inv_neg[a]
                tf = c_neg + fric[a, 3] * vnext
            else:
                vnext = 0.0
                tf = vstar * inv_h0[a]
            tau = known - tf
            rtau[a, m] = tau
            rvt[a, m1] = vnext - yv
            cur[a, n] = (vnext - vel[a]) * inv_h0[a] - tau + noise_cur[a, n & nmask]
            vel[a] = vnext
    return 0
