"""The closed-loop kernel against an independent loop built from scipy.signal.lfilter blocks."""
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import lfilter, lfilter_zi  # noqa: F401

from dbbkit.sim import kernel
from dbbkit.sim import trajectories as tr
from dbbkit.sim.machine import CuttingForce, paper_vmc
from dbbkit.sim.simulate import paper_printed_design, run_closed_loop


class _Block:
    """One SISO filter advanced a sample at a time by scipy.signal.lfilter (TDF-II)."""

    def __init__(self, num, den):
        num = np.asarray(num, float)
        den = np.asarray(den, float)
        n = max(num.size, den.size)
        self.b = np.pad(num, (0, n - num.size)) / den[0]
        self.a = np.pad(den, (0, n - den.size)) / den[0]
        self.z = np.zeros(n - 1)

    def peek(self):
        """Output at this sample of a strictly proper block (independent of its input)."""
        assert self.b[0] == 0
        return self.z[0]

    def step(self, x):
        y, self.z = lfilter(self.b, self.a, [x], zi=self.z)
        return y[0]


def reference_loop(plant, design, blocks, ref, load, geom=None):
    """The signal flow of dbbkit.control.design's contract, written independently."""
    axes = list(ref)
    ts, lead = plant.sample_period_s, plant.lead_mm
    g = lead / 60 * ts
    n = len(ref[axes[0]])
    out = {a: {k: np.zeros(n) for k in ("fb", "vcmd", "vel", "cur")} for a in axes}
    st = {}
    for a in axes:
        p, d = plant.axes[a], design.axes[a]
        st[a] = dict(V=_Block(p.velocity_num, p.velocity_den), G=_Block(p.drive_num, p.drive_den),
                     F1=_Block(d.ddob.f1_num, d.ddob.f1_den), F2=_Block(d.ddob.f2_num, d.ddob.f2_den),
                     x=ref[a][0], vel_prev=0.0)
    for i in range(n):
        e, vm = {}, {}
        for a in axes:
            s = st[a]
            vel = s["V"].peek() + s["G"].peek()
            s["x"] = s["x"] + vel * g
            vm[a] = vel
            out[a]["fb"][i] = s["x"]
            out[a]["vel"][i] = vel
            r = ref[a]
            if "ZPETC" in blocks:
                z = design.axes[a].zpetc
                idx = np.clip(i + z.preview - np.arange(len(z.coef)), 0, n - 1)
                rz = r[0] + np.dot(z.coef, r[idx] - r[0])
            else:
                rz = r[i]
            e[a] = rz - s["x"]
        if "CCC" in blocks:
            ex, ey = ref["x"][i] - st["x"]["x"], ref["y"][i] - st["y"]["x"]
            cx = geom.sin_t[i] - 0.5 * geom.kappa[i] * ex
            cy = geom.cos_t[i] + 0.5 * geom.kappa[i] * ey
            eps = -ex * cx + ey * cy
            e["x"] += -design.ccc_gain * cx * eps
            e["y"] += design.ccc_gain * cy * eps
        for a in axes:
            s, d = st[a], design.axes[a]
            u = d.kp_rpm_per_mm * e[a]
            if "VFF" in blocks:
                u += d.vff_gain * np.gradient(ref[a])[i] / ts
            if "DDOB" in blocks:
                w = u - (s["F1"].step(vm[a]) - s["F2"].peek())
                s["F2"].step(w)
            else:
                w = u
            out[a]["vcmd"][i] = w
            s["V"].step(w)
            tau = -load[a][i]
            s["G"].step(tau)
            vnext = s["V"].peek() + s["G"].peek()
            h0 = plant.axes[a].drive_num[1]
            out[a]["cur"][i] = (vnext - vm[a]) / h0 - tau
    return out


@pytest.fixture(scope="module")
def linear_case():
    plant = paper_vmc(encoder_resolution_mm=0.0).without_friction()
    design = paper_printed_design()
    traj = tr.circle(10.0, 3000.0, ramp_s=0.05, settle_s=0.0, dwell_s=0.02, revolutions=0.3)
    n = traj.t.size
    rng = np.random.default_rng(3)
    load = {a: 0.5 * np.sin(2 * np.pi * 7 * traj.t) + 0.2 * rng.standard_normal(n) for a in "xy"}
    return plant, design, traj, load


@pytest.mark.parametrize("controller", ["P", "P+ZPETC", "P+ZPETC+DDOB", "P+VFF",
                                        "P+ZPETC+DDOB+CCC"])
def test_kernel_equals_lfilter_loop(linear_case, controller):
    plant, design, traj, load = linear_case
    log = run_closed_loop(plant, design, controller, traj.reference_mm, metadata=traj.metadata,
                          load_torque=load, geometry=traj.geometry)
    ref = reference_loop(plant, design, set(controller.split("+")), traj.reference_mm, load,
                         traj.geometry)
    for a in "xy":
        np.testing.assert_allclose(log[f"{a}_fb"], ref[a]["fb"], rtol=0, atol=1e-9)
        for sig in ("vcmd", "vel", "cur"):
            scale = max(1.0, np.abs(ref[a][sig]).max())
            np.testing.assert_allclose(log[f"{a}_{sig}"], ref[a][sig], rtol=0, atol=1e-9 * scale)


def test_loop_is_not_trivially_zero(linear_case):
    """The comparison above exercises the DDOB: its estimate of the load is non-zero."""
    plant, design, traj, load = linear_case
    a = run_closed_loop(plant, design, "P+ZPETC", traj.reference_mm, load_torque=load)
    b = run_closed_loop(plant, design, "P+ZPETC+DDOB", traj.reference_mm, load_torque=load)
    assert np.abs(a["x_vcmd"] - b["x_vcmd"]).max() > 1.0  # rpm


def test_karnopp_sticks_below_breakaway_and_slides_above():
    plant = paper_vmc(encoder_resolution_mm=0.0)
    n = 600
    ref = {"x": np.zeros(n), "y": np.zeros(n)}
    h = plant.axes["x"]
    g_dc = h.drive_num[1] * (1 - 0.61) / (0.157 * (1 - 0.61))  # G_d(1) = h0 / g
    for cmd, moves in ((0.9 * g_dc * 0.739, False), (3.0 * g_dc * 0.739, True)):
        vc = {"x": np.full(n, cmd), "y": np.zeros(n)}
        log = run_closed_loop(plant, None, "open-loop", ref, velocity_command_rpm=vc)
        v = log["x_vel"]
        if moves:
            assert v[-100:].min() > 0
            # on the plateau the drive current is the friction torque
            np.testing.assert_allclose(log["x_cur"][-50:],
                                       0.739 + 0.00185 * v[-50:], rtol=1e-6)
        else:
            assert np.all(v == 0.0)
            assert np.all(np.abs(log["x_cur"]) < 0.739)


def test_no_jit_path_equals_jit_path():
    plant = paper_vmc()
    design = paper_printed_design()
    traj = tr.circle(5.0, 2000.0, ramp_s=0.05, settle_s=0.0, dwell_s=0.01, revolutions=0.1)
    fast = run_closed_loop(plant, design, "P+ZPETC+DDOB+CCC+NC", traj.reference_mm,
                           metadata=traj.metadata)
    fn = kernel.closed_loop
    try:
        kernel.closed_loop = fn.py_func
        slow = run_closed_loop(plant, design, "P+ZPETC+DDOB+CCC+NC", traj.reference_mm,
                               metadata=traj.metadata)
    finally:
        kernel.closed_loop = fn
    for name in fast.columns:
        np.testing.assert_array_equal(fast[name], slow[name])


def test_env_variable_disables_jit():
    env = dict(os.environ, DBBKIT_NO_JIT="1")
    out = subprocess.run([sys.executable, "-c", "from dbbkit.sim import kernel; "
                          "print(kernel.JIT_ENABLED)"], env=env, capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"


def test_cutting_force_is_rejected_by_ddob():
    plant = paper_vmc(encoder_resolution_mm=0.0).without_friction().with_axes(
        cutting=CuttingForce(mean=0.5, start_s=0.05))
    design = paper_printed_design()
    n = 800
    ref = {"x": np.zeros(n), "y": np.zeros(n)}
    p = run_closed_loop(plant, design, "P+ZPETC", ref)
    d = run_closed_loop(plant, design, "P+ZPETC+DDOB", ref)
    assert np.abs(d["x_fb"]).max() < 0.5 * np.abs(p["x_fb"]).max()
    assert np.abs(d["x_fb"][-100:]).max() < 1e-3 * np.abs(p["x_fb"][-100:]).max() + 1e-9


# ---- the fixed-order kernel against the generic one it replaced -----------------------------
def _captured_runs(monkeypatch, make):
    """The kernel inputs of every closed_loop call that ``make()`` performs."""
    calls = []
    real = kernel.closed_loop

    def spy(*args):
        calls.append(args[:32])   # the inputs (without the five outputs)
        return real(*args)

    monkeypatch.setattr(kernel, "closed_loop", spy)
    make()
    monkeypatch.setattr(kernel, "closed_loop", real)
    return calls


def _identification_runs():
    from dbbkit.sim.simulate import simulate
    simulate("paper-vmc", "sweep", axis="x", levels_rpm=(50.0, -80.0), plateau_s=0.15)
    for test in ("prbs", "chirp"):
        simulate("paper-vmc", test, axis="y", plant_options={"noise_vel_rpm": 0.3},
                 duration_s=0.4)


def _circle_runs(controller, **plant_options):
    from dbbkit.sim.simulate import simulate
    return lambda: simulate("paper-vmc", "circle", radius_mm=10.0, feed_mm_min=2000.0,
                            controller=controller, revolutions=0.4, ramp_s=0.05,
                            plant_options=plant_options or None, seed=7)


KERNEL_CASES = {
    **{c: _circle_runs(c) for c in
       ("P", "P+ZPETC", "P+ZPETC+DDOB", "P+ZPETC+DDOB+CCC", "P+ZPETC+DDOB+CCC+NC", "P+VFF")},
    "full, noise + backlash + linear scale": _circle_runs(
        "P+ZPETC+DDOB+CCC+NC", noise_fb_mm=2e-4, noise_vel_rpm=0.5, noise_cur=0.01,
        backlash_mm=0.004, feedback="linear_scale"),
    "P+VFF, no quantisation": _circle_runs("P+VFF", encoder_resolution_mm=0.0),
    "identification (sweep, prbs, chirp)": _identification_runs,
}


@pytest.mark.parametrize("case", list(KERNEL_CASES))
def test_fixed_order_kernel_equals_generic_kernel(monkeypatch, case):
    """Every output of the specialised kernel equals today's generic kernel
    (tests/sim/kernel_v1.py, kept verbatim) to 1e-12, on each configuration."""
    from kernel_v1 import closed_loop_v1

    runs = _captured_runs(monkeypatch, KERNEL_CASES[case])
    assert runs
    for args in runs:
        n_ax, n = args[0].shape
        new = [np.zeros((n_ax, n)) for _ in range(5)]
        old = [np.zeros((n_ax, n)) for _ in range(5)]
        kernel.closed_loop(*args, *new)
        closed_loop_v1(*args, *old)
        assert np.abs(old[0]).max() > 0 and np.abs(old[1]).max() > 0
        for a, b in zip(new, old):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * max(1.0, np.abs(b).max()))


@pytest.mark.parametrize("case", ["full, noise + backlash + linear scale", "P+VFF",
                                  "identification (sweep, prbs, chirp)"])
def test_batch_equals_single_runs(monkeypatch, case):
    """closed_loop_batch over runs with different plants and designs gives each run's own
    feedback and its max |vcmd| and |cur|."""
    runs = _captured_runs(monkeypatch, KERNEL_CASES[case])
    groups = {}
    for r in runs:       # identification: one batch per (axis count, samples, open loop)
        groups.setdefault((r[0].shape, r[0].tobytes()), []).append(r)
    for group in groups.values():
        base = group[0]
        variants = [base]
        for scale in (0.7, 1.3):   # other gains, friction and plant gains per run
            v = list(base)
            v[2] = base[2] * scale
            v[20] = base[20] * scale
            v[16] = base[16] * scale
            v[11] = np.pad(base[11], ((0, 0), (0, 2))) if scale > 1 else base[11]
            variants.append(tuple(v))
        fb, vmax, cmax = kernel.closed_loop_batch(variants)
        for d, args in enumerate(variants):
            n_ax, n = args[0].shape
            out = [np.zeros((n_ax, n)) for _ in range(5)]
            kernel.closed_loop(*args, *out)
            np.testing.assert_allclose(fb[d], out[0], rtol=0,
                                       atol=1e-12 * max(1.0, np.abs(out[0]).max()))
            np.testing.assert_allclose(vmax[d], np.abs(out[1]).max(axis=1), rtol=1e-12)
            np.testing.assert_allclose(cmax[d], np.abs(out[3]).max(axis=1), rtol=1e-12)
        if len(variants) > 1 and base[5]:
            assert not np.allclose(fb[0], fb[1])


def _vary(args, rng, *, f1n_delay=False, vn_delay=3, f2n_delay=3, longer_vd=False,
          longer_g=False, no_quantum=False, backlash=False):
    """A copy of closed_loop's inputs with other filter orders and dead times but about
    the same (stable) dynamics: numerators perturbed by 1 %, small terms where the
    built-in machine has exact zeros (numerator delays ``*_delay`` instead of 3; F1
    without its k = 0 term), small extra terms (longer V and G_d), a trailing zero column
    (trimmed by the kernel)."""
    a = [np.array(x, float) if isinstance(x, np.ndarray) else x for x in args]
    for i in (11, 13, 16, 18):                          # f1n f2n vn gn
        a[i] = a[i] * (1.0 + 0.01 * rng.standard_normal(a[i].shape))
    if f1n_delay:
        a[11][:, 1] += a[11][:, 0]
        a[11][:, 0] = 0.0
    for i, k in ((16, vn_delay), (13, f2n_delay)):
        for j in range(k, 3):
            a[i][:, j] = 1e-3 * a[i][:, 3]
    if longer_vd:
        a[17] = np.pad(a[17], ((0, 0), (0, 2)))
        a[17][:, -2] = 1e-3
    if longer_g:
        a[18] = np.pad(a[18], ((0, 0), (0, 1)))
        a[18][:, -1] = 0.01 * a[18][:, 1]
        a[19] = np.pad(a[19], ((0, 0), (0, 1)))
        a[19][:, -1] = -1e-3
    a[12] = np.pad(a[12], ((0, 0), (0, 1)))            # a trailing zero column
    if no_quantum:
        a[26] = np.zeros_like(a[26])
    if backlash:
        a[24] = np.full(2, 0.003)
    return tuple(a)


VARIANTS = [dict(f1n_delay=True), dict(vn_delay=1), dict(vn_delay=2, f2n_delay=1),
            dict(longer_vd=True, no_quantum=True), dict(longer_g=True, backlash=True),
            dict(f1n_delay=True, vn_delay=2, f2n_delay=2, longer_vd=True, longer_g=True)]


@pytest.mark.parametrize("variant", range(len(VARIANTS)))
def test_two_axis_kernel_equals_generic_kernel_on_other_orders(monkeypatch, variant):
    """The two-axis loop (four-lane sums, dead-time skipping, branch-free Karnopp) equals
    the first generic kernel to 1e-12 for other filter orders and delays than the
    built-in machine's, on the full controller with friction."""
    from kernel_v1 import closed_loop_v1

    (base,) = [r for r in _captured_runs(monkeypatch, _circle_runs("P+ZPETC+DDOB+CCC+NC"))
               if r[0].shape[0] == 2][:1]
    args = _vary(base, np.random.default_rng(variant), **VARIANTS[variant])
    assert kernel._two_axis(kernel.specialise(*args))
    n_ax, n = args[0].shape
    new = [np.zeros((n_ax, n)) for _ in range(5)]
    old = [np.zeros((n_ax, n)) for _ in range(5)]
    kernel.closed_loop(*args, *new)
    closed_loop_v1(*args, *old)
    assert all(np.isfinite(x).all() for x in old) and np.abs(old[1]).max() > 1.0
    for a, b in zip(new, old):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * max(1.0, np.abs(b).max()))


def test_friction_outside_the_branch_free_model_runs_the_generic_loop(monkeypatch):
    """c_neg > c_pos (a fit gone wrong) is not what the two-axis loop's branch-free
    Karnopp assumes: the kernel runs the loop that tests the cases in order, and still
    equals the first generic kernel (single run and batch)."""
    from kernel_v1 import closed_loop_v1

    (base,) = [r for r in _captured_runs(monkeypatch, _circle_runs("P+ZPETC+DDOB+CCC+NC"))
               if r[0].shape[0] == 2][:1]
    args = list(base)
    args[20] = np.array(base[20], float)
    args[20][0, 0] = 0.3                           # c_pos
    args[20][0, 2] = 0.6                           # c_neg > c_pos
    args = tuple(args)
    assert not kernel._two_axis(kernel.specialise(*args))
    n_ax, n = args[0].shape
    new = [np.zeros((n_ax, n)) for _ in range(5)]
    old = [np.zeros((n_ax, n)) for _ in range(5)]
    kernel.closed_loop(*args, *new)
    closed_loop_v1(*args, *old)
    for a, b in zip(new, old):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * max(1.0, np.abs(b).max()))
    fb, _, _ = kernel.closed_loop_batch([args, base])
    np.testing.assert_allclose(fb[0], old[0], rtol=0, atol=1e-12 * np.abs(old[0]).max())


# ---- the batched entry: many runs in one call, bit-identical per run ------------------------
def _full_two_axis_run(monkeypatch):
    (base,) = [r for r in _captured_runs(monkeypatch, _circle_runs("P+ZPETC+DDOB+CCC+NC"))
               if r[0].shape[0] == 2][:1]
    return base


def _single(args):
    n_ax, n = args[0].shape
    out = [np.zeros((n_ax, n)) for _ in range(5)]
    kernel.closed_loop(*args, *out)
    return out


def _assert_bits(runs, **kw):
    """closed_loop_batch gives every run the bits of its own closed_loop call."""
    fb, vmax, cmax = kernel.closed_loop_batch(runs, **kw)
    for d, args in enumerate(runs):
        out = _single(args)
        np.testing.assert_array_equal(fb[d], out[0])
        np.testing.assert_array_equal(vmax[d], np.abs(out[1]).max(axis=1))
        np.testing.assert_array_equal(cmax[d], np.abs(out[3]).max(axis=1))
    return fb


def _spread(base, n_runs, rng, *, per_run_inputs):
    """``n_runs`` runs of one reference: gains, friction (stick and slide), plant gain and
    start per run; with ``per_run_inputs`` also the ZPETC command and the known torque."""
    runs = []
    for d in range(n_runs):
        a = list(base)
        a[2] = base[2] * (1.0 + 0.02 * rng.standard_normal(2))           # kp
        a[6] = base[6] * (1.0 + 0.1 * rng.standard_normal())             # ccc gain
        a[20] = base[20] * rng.uniform(0.2, 3.0, size=base[20].shape)    # friction
        a[18] = base[18] * (1.0 + 0.01 * rng.standard_normal(base[18].shape))   # gn
        if per_run_inputs:
            a[1] = base[1] + 1e-4 * rng.standard_normal(base[1].shape)   # ZPETC command
            a[21] = base[21] * rng.uniform(0.5, 1.5)                     # known torque
        runs.append(tuple(a))
    return runs


@pytest.mark.parametrize("n_runs,threads", [(1, 1), (5, 1), (13, 2), (30, None)])
def test_batch_runs_are_bit_identical_to_single_calls(monkeypatch, n_runs, threads):
    """Runs differing in gains, friction, plant gain, ZPETC command and known torque: every
    run's feedback and maxima are exactly those of its own closed_loop call, on one
    thread and on several (runs handed out to whichever thread is free)."""
    base = _full_two_axis_run(monkeypatch)
    runs = _spread(base, n_runs, np.random.default_rng(n_runs), per_run_inputs=n_runs != 5)
    assert kernel._two_axis(kernel.specialise(*runs[0]))
    fb = _assert_bits(runs, threads=threads)
    if n_runs > 1:
        assert not np.array_equal(fb[0], fb[1])


@pytest.mark.parametrize("variant", [0, 2, 5])
def test_batch_on_other_orders_and_dead_times(monkeypatch, variant):
    """Other filter orders and numerator dead times (V without a dead time included):
    bit-identical per run; so is a batch mixing two orders (padded to the longer at its
    oldest delays)."""
    base = _vary(_full_two_axis_run(monkeypatch), np.random.default_rng(variant),
                 **VARIANTS[variant])
    runs = _spread(base, 6, np.random.default_rng(7), per_run_inputs=True)
    _assert_bits(runs, threads=2)
    longer = list(runs[1])
    longer[17] = np.pad(runs[1][17], ((0, 0), (0, 2)))     # vd: two more delays
    longer[17][:, -1] = 1e-4
    mixed = [runs[0], tuple(longer), runs[2]]
    _assert_bits(mixed, threads=2)


def test_batch_noise_backlash_linear_scale_and_mixed_batches(monkeypatch):
    """Noise, backlash and table-side feedback; a batch mixing two specialisations (with
    and without backlash) keeps every run's bits and the order of the runs, on two
    threads; with a run outside the branch-free friction form too, every run takes the
    generic loop and keeps its numbers to rounding."""
    noisy = [r for r in _captured_runs(monkeypatch, KERNEL_CASES[
        "full, noise + backlash + linear scale"]) if r[0].shape[0] == 2][0]
    rng = np.random.default_rng(3)
    runs = _spread(noisy, 17, rng, per_run_inputs=True)
    for d in range(0, 17, 3):                       # per-run noise on some runs
        a = list(runs[d])
        a[28] = noisy[28] * 1.5
        runs[d] = tuple(a)
    _assert_bits(runs, threads=2)
    other = list(runs[4])
    other[24] = np.zeros(2)                          # no backlash: another specialisation
    odd = list(runs[5])
    odd[20] = np.array(runs[5][20], float)
    odd[20][0, 2] = 2.0 * odd[20][0, 0] + 0.1        # c_neg > c_pos: the generic loop
    mixed = runs[:3] + [tuple(other)] + runs[3:6] + [tuple(other)]
    _assert_bits(mixed, threads=2)
    fb, vmax, cmax = kernel.closed_loop_batch(mixed + [tuple(odd)], threads=2)
    for d, args in enumerate(mixed + [tuple(odd)]):
        out = _single(args)
        np.testing.assert_allclose(fb[d], out[0], rtol=0, atol=1e-12 * np.abs(out[0]).max())
        np.testing.assert_allclose(vmax[d], np.abs(out[1]).max(axis=1), rtol=1e-12)


def test_batch_runs_with_their_own_references(monkeypatch):
    """Runs of one length with their own references (a quantiser phase per run, as the
    prediction intervals draw them): bit-identical per run; runs the padded loop takes are
    batched per reference."""
    base = _full_two_axis_run(monkeypatch)
    rng = np.random.default_rng(11)
    runs = []
    for a in _spread(base, 13, rng, per_run_inputs=False):
        a = list(a)
        off = rng.uniform(-5e-4, 5e-4, size=(2, 1))
        a[0] = base[0] + off
        a[1] = base[1] + off
        a[27] = base[27] + off[:, 0]
        runs.append(tuple(a))
    _assert_bits(runs, threads=1)
    odd = []
    for r in runs[1:3]:                              # the generic loop, two references
        r = list(r)
        r[20] = np.array(r[20], float)
        r[20][0, 2] = 2.0 * r[20][0, 0] + 0.1
        odd.append(tuple(r))
    fb, _, _ = kernel.closed_loop_batch([runs[0]] + odd + [runs[3]])
    for d, args in enumerate([runs[0]] + odd + [runs[3]]):
        out = _single(args)
        np.testing.assert_allclose(fb[d], out[0], rtol=0, atol=1e-12 * np.abs(out[0]).max())
    np.testing.assert_array_equal(fb[0], _single(runs[0])[0])


# ---- random plants and gains: the two-axis loop against the first generic kernel ------------
@pytest.fixture(scope="module")
def full_two_axis_base():
    with pytest.MonkeyPatch.context() as mp:
        return _full_two_axis_run(mp)


def _friction(draw, base_row):
    """A Karnopp row ``c_pos, b_pos, c_neg, b_neg`` the two-axis loop writes without
    branches: Coulomb from none to 3x the machine's (``c_neg`` may even be positive, up to
    ``c_pos``), viscous from negative (``1 + h0 b`` stays near 1) to 4x."""
    c_pos = 0.0 if draw(st.booleans()) and draw(st.booleans()) else (
        base_row[0] * draw(st.floats(0.0, 3.0)))
    if draw(st.booleans()):
        c_neg = draw(st.floats(-3.0 * abs(base_row[2]), c_pos))
    else:
        c_neg = base_row[2] * draw(st.floats(0.0, 3.0))
    b_pos = base_row[1] * draw(st.floats(-1.0, 4.0))
    b_neg = base_row[3] * draw(st.floats(-1.0, 4.0))
    return [c_pos, b_pos, c_neg, b_neg]


@st.composite
def _random_run(draw, base):
    """The full controller's inputs with drawn gains, CCC gain, plant friction, drive gain,
    feedback quantum and start offset (the reference, ZPETC command and geometry kept)."""
    a = list(base)
    a[2] = base[2] * np.array([draw(st.floats(0.6, 1.4)) for _ in range(2)])       # kp
    a[6] = base[6] * draw(st.floats(0.0, 2.0))                                      # CCC
    a[20] = np.array([_friction(draw, base[20][i]) for i in range(2)])              # fric
    a[18] = base[18] * np.array([[draw(st.floats(0.9, 1.1))] for _ in range(2)])    # gn
    a[26] = np.full(2, draw(st.sampled_from([0.0, 5e-4, 1e-3])))                    # quantum
    a[27] = base[27] + np.array([draw(st.floats(-1e-3, 1e-3)) for _ in range(2)])   # x0
    return tuple(a)


@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_two_axis_kernel_equals_generic_kernel_on_random_plants(full_two_axis_base, data):
    """On drawn plants and gains (friction from none to 3x, asymmetric, negative viscous;
    other gains; with and without quantisation) the two-axis loop (branch-free Karnopp,
    four-lane sums, dead-time skipping) gives the first generic kernel's numbers to 1e-12
    of each signal's largest value, and a batch of the run gives its own call's bits.
    With ``c_neg > c_pos`` drawn on one axis (outside the branch-free form) the loop that
    tests the cases in order runs, and equals the first kernel too."""
    from kernel_v1 import closed_loop_v1

    args = data.draw(_random_run(full_two_axis_base))
    outside = data.draw(st.booleans())
    if outside:
        changed = list(args)
        changed[20] = np.array(args[20])
        axis = data.draw(st.integers(0, 1))
        changed[20][axis, 2] = changed[20][axis, 0] + data.draw(st.floats(0.01, 1.0))
        args = tuple(changed)
    assert kernel._two_axis(kernel.specialise(*args)) is not outside
    new = _single(args)
    old = [np.zeros_like(x) for x in new]
    closed_loop_v1(*args, *old)
    assert all(np.isfinite(x).all() for x in old) and np.abs(old[1]).max() > 1.0
    for a, b in zip(new, old):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * max(1.0, np.abs(b).max()))
    if not outside:
        _assert_bits([args, full_two_axis_base])
