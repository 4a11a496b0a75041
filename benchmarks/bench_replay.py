"""Closed-loop kernel speed: ``python benchmarks/bench_replay.py [--samples N]``.

Kernel figures (this script's first section): steps per second of the one numba kernel
(:mod:`dbbkit.sim.kernel`) for a 2-axis full-controller run (``P+ZPETC+DDOB+CCC+NC`` on
``paper-vmc``, with friction, Karnopp stiction and 1 um quantisation) of 10^6 samples; the
same loop in python-control's ``input_output_response`` (its fastest form: one discrete
``nlsys`` whose update function advances the whole 2-axis loop, inputs precomputed) and in
plain Python (the kernel's own source run by CPython) on fewer samples, compared per step;
and the fraction of the latency limit reached: the limit is one dependent chain per step,
``CRITICAL_CHAIN_OPS`` dependent floating-point operations each costing the latency
measured by a dependent multiply-add chain in the same run.

A step is one sample of the whole 2-axis loop (``axis_steps_per_s`` counts axes). Times
are CPU time of this process (``time.process_time``), so that other jobs sharing the two
cores do not inflate them; the kernel's wall time is printed too. The kernel figure is the
median of ``--rounds`` runs, each followed by a run of the first generic kernel
(``tests/sim/kernel_v1.py``, the reference of the kernel tests) on the same inputs:
``ratio_vs_first_kernel`` is the median of the per-round ratios, so both see the same load
(the 1-minute load average is printed with it).
Batched and objective-only figures (second section): the batched entry
:func:`dbbkit.sim.kernel.closed_loop_batch` on copies of the same run, one thread and one
per core (ratios to one ``closed_loop`` call, and the threads' wall-time speed-up); the
same entry on 16 runs with their own gains, friction and commands
(``batch_own_inputs_steps_per_s_per_core``, also under the ``batch_lockstep_*`` keys of
the lockstep kernel it replaced, with its ratios to one ``closed_loop`` call and to the
first generic kernel in the same rounds); and
:func:`dbbkit.sim.objective.replay_objectives` on a 6 s R50 circle sample log
(``objective_replays_per_s``, per core; ratio to a ServoLog + analyze per design measured
in the same run).

Targets on one core of this machine: >= 50 M steps/s, >= 2500x python-control per step,
>= 200 objective-only replays of the 6 s circle per second.
Ends with one JSON line ``{"benchmark": "replay", "figures": {...}}``.
"""
from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from dbbkit.sim import kernel
from dbbkit.sim import trajectories as tr
from dbbkit.sim.machine import paper_vmc
from dbbkit.sim.simulate import FULL, design_for, run_closed_loop


def _capture_args(plant, design, traj, n):
    """Run once through run_closed_loop, capturing the kernel's prepared arguments."""
    box = {}
    real = kernel.closed_loop

    def spy(*args):
        box["args"] = args
        return real(*args)

    kernel.closed_loop = spy
    try:
        run_closed_loop(plant, design, FULL, {a: traj.reference_mm[a][:n] for a in "xy"},
                        metadata=traj.metadata)
    finally:
        kernel.closed_loop = real
    return box["args"]


def _fresh(args):
    args = list(args)
    for i in range(-5, 0):
        args[i] = np.zeros_like(args[i])
    return args


def _kernel_v1():
    """The first generic kernel (``tests/sim/kernel_v1.py``, the reference of the kernel
    tests), or None when the tests are not next to the benchmarks."""
    import importlib.util
    import os

    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir, "tests",
                        "sim", "kernel_v1.py")
    if not os.path.exists(path):
        return None
    import sys

    spec = importlib.util.spec_from_file_location("kernel_v1", path)   # the tests' name,
    mod = importlib.util.module_from_spec(spec)                         # which numba's
    sys.modules.setdefault("kernel_v1", mod)                            # disk cache keeps
    spec.loader.exec_module(mod)
    return mod.closed_loop_v1


def _op_latency_s(n=20_000_000):
    """Seconds per dependent floating-point operation (a dependent mul-add chain)."""
    if not kernel.JIT_ENABLED:
        return float("nan")
    import numba

    @numba.njit(cache=False)
    def chain(n, a, b):
        x = 0.5
        for _ in range(n):
            x = x * a + b   # two dependent ops per iteration (mul, add; no contraction)
        return x

    chain(10, 0.999, 0.001)
    t0 = time.process_time()
    chain(n, 0.999999, 1e-7)
    return (time.process_time() - t0) / (2 * n)


def _control_system(args):
    """The same loop as one python-control discrete nlsys (state = the kernel's buffers)."""
    import control as ct

    (ref, rz_k, kp, ff, ffm, closed, C, sin_t, cos_t, kappa, use_ccc,
     f1n, f1d, f2n, f2d, use_ddob, vn, vd, gn, gd, fric, tk, tm, pg, bl, fbt, q, x0,
     nfb, nvel, ncur, nm, *_outs) = args
    A, R = ref.shape[0], kernel.RING
    n = ref.shape[1]
    last = n - 1
    # precomputed inputs: ZPETC output, reference, geometry, known torque
    rz = rz_k
    tkn = tk if tk.shape[1] == n else np.zeros((A, n))
    U = np.vstack([rz, ref, sin_t[None], cos_t[None], kappa[None], tkn])
    nst = A * (7 * R + 2) + 1  # 7 rings per axis, xm and vel per axis, the sample counter
    h0 = gn[:, 1]

    def upd(t, x, u, params):
        x = x.copy()
        rings = x[:A * 7 * R].reshape(7, A, R)
        rw, rvw, rvt, rtau, rvm, ry1, ry2 = rings
        xm = x[A * 7 * R:A * 7 * R + A]
        vel = x[A * 7 * R + A:A * 7 * R + 2 * A]
        k = int(x[-1])
        m, m1 = k & (R - 1), (k + 1) & (R - 1)
        xm += vel * pg
        fb = np.where(q > 0, np.floor(xm / np.where(q > 0, q, 1) + 0.5) * q, xm)
        rvm[:, m] = vel
        e = u[:A] - fb
        ex, ey = u[A] - fb[0], u[A + 1] - fb[1]
        cx = u[2 * A] - 0.5 * u[2 * A + 2] * ex
        cy = u[2 * A + 1] + 0.5 * u[2 * A + 2] * ey
        eps = -ex * cx + ey * cy
        e[0] += -C * cx * eps
        e[1] += C * cy * eps
        uu = kp * e
        back = (k - np.arange(R)) & (R - 1)
        y2 = (f2n[:, 1:] * rw[:, back[1:f2n.shape[1]]]).sum(1) - \
            (f2d[:, 1:] * ry2[:, back[1:f2d.shape[1]]]).sum(1)
        y1 = (f1n * rvm[:, back[:f1n.shape[1]]]).sum(1) - \
            (f1d[:, 1:] * ry1[:, back[1:f1d.shape[1]]]).sum(1)
        ry1[:, m], ry2[:, m] = y1, y2
        w = uu - (y1 - y2)
        rw[:, m] = w
        back1 = (k + 1 - np.arange(R)) & (R - 1)
        yv = (vn[:, 1:] * rw[:, back1[1:vn.shape[1]]]).sum(1) - \
            (vd[:, 1:] * rvw[:, back1[1:vd.shape[1]]]).sum(1)
        rvw[:, m1] = yv
        yt = h0 * u[2 * A + 3:] + yv + (gn[:, 2:] * rtau[:, back1[2:gn.shape[1]]]).sum(1) - \
            (gd[:, 1:] * rvt[:, back1[1:gd.shape[1]]]).sum(1)
        vnext = np.where(yt > h0 * fric[:, 0], (yt - h0 * fric[:, 0]) / (1 + h0 * fric[:, 1]),
                         np.where(yt < h0 * fric[:, 2],
                                  (yt - h0 * fric[:, 2]) / (1 + h0 * fric[:, 3]), 0.0))
        tf = np.where(vnext > 0, fric[:, 0] + fric[:, 1] * vnext,
                      np.where(vnext < 0, fric[:, 2] + fric[:, 3] * vnext, yt / h0))
        rtau[:, m] = u[2 * A + 3:] - tf
        rvt[:, m1] = vnext - yv
        vel[:] = vnext
        x[-1] = k + 1
        return x

    def out(t, x, u, params):
        return x[A * 7 * R:A * 7 * R + A]

    sys_ = ct.nlsys(upd, out, dt=1, states=nst, inputs=U.shape[0], outputs=A)
    x_init = np.zeros(nst)
    x_init[A * 7 * R:A * 7 * R + A] = x0
    return ct, sys_, U, x_init


# ---- replay timing over the sample logs -------------------------------------------------------
def replay_section(sample_dir="sample_logs"):
    """Replay every recorded P+VFF circle test of ``sample_dir`` through all six
    configurations (plus the validation run) with the profile identified from the sample
    identification logs; CPU seconds, with the time inside ``dbbkit.dbb.analyze.analyze``
    split out, under one BLAS thread as the CLI runs it. The first replay (numba cache
    load, imports) is a warm-up, excluded. Also the wall time of the same replays in two
    worker processes, as ``dbbkit replay --jobs 2`` runs them.
    Returns the figures (``{}`` when the sample logs are missing)."""
    from dbbkit._blas import single_threaded_blas

    with single_threaded_blas():
        return _replay_section(sample_dir)


def _replay_section(sample_dir):
    import glob
    import os

    import dbbkit
    import dbbkit.dbb.analyze as an
    from dbbkit.control.variants import DesignCache
    from dbbkit.sim.replay_folder import _replay_all
    from dbbkit.sim.replay_log import replay

    ident = [os.path.join(sample_dir, f"{k}_{a}.pmc") for k in ("sweep", "prbs") for a in "XY"]
    logs = sorted(glob.glob(os.path.join(sample_dir, "*_P-VFF.pmc")))
    if not logs or not all(os.path.exists(p) for p in ident):
        print(f"replay timing skipped: no sample logs in {sample_dir}")
        return {}
    t0 = time.process_time()
    profile = dbbkit.identify([dbbkit.read_log(p) for p in ident]).profile
    t_ident = time.process_time() - t0
    recs = [dbbkit.read_log(p) for p in logs]
    cache = DesignCache()                                      # designed once, as before
    replay(recs[0], profile, design_cache=cache)               # warm-up
    spent = {"analyze": 0.0}
    real = an.analyze

    def timed(*a, **k):
        t = time.process_time()
        try:
            return real(*a, **k)
        finally:
            spent["analyze"] += time.process_time() - t

    an.analyze = timed
    try:
        t0, w0 = time.process_time(), time.perf_counter()
        results = [replay(r, profile, design_cache=cache) for r in recs]
        total, wall = time.process_time() - t0, time.perf_counter() - w0
    finally:
        an.analyze = real
    w0 = time.perf_counter()
    _replay_all(recs, profile, None, jobs=2, design=None)
    wall_jobs2 = time.perf_counter() - w0
    runs = sum(len(r.runs) + (r.validation is not None) for r in results)
    samples = sum(r.source.n_samples * (len(r.runs) + 1) for r in results)
    print(f"replay: {len(recs)} recorded P+VFF circle logs x 6 configurations + validation "
          f"= {runs} simulated runs, {samples} samples (identification {t_ident:.1f} s CPU, "
          f"excluded)")
    print(f"  total {total:.2f} s CPU ({wall:.2f} s wall): analysis {spent['analyze']:.2f} s, "
          f"simulation and the rest {total - spent['analyze']:.2f} s; target < 10 s: "
          f"{'met' if total < 10 else 'NOT met'}")
    print(f"  jobs=2 (two worker processes): {wall_jobs2:.2f} s wall")
    return {"replay_logs": len(recs), "replay_runs": runs, "replay_samples": samples,
            "replay_seconds": total, "replay_wall_seconds": wall,
            "replay_jobs2_wall_seconds": wall_jobs2,
            "replay_analysis_seconds": spent["analyze"],
            "replay_without_analysis_seconds": total - spent["analyze"],
            "identify_seconds": t_ident}


# ---- batched and objective-only replays -------------------------------------------------------
def batch_section(kargs, n_runs=8, rounds=5):
    """The kernel's batched entry on ``n_runs`` copies of the full-controller run of 10^5
    samples (gains perturbed by a few per cent per run), one thread and one per core,
    alternating with one ``closed_loop`` call for ``rounds`` rounds: steps per second of
    CPU (per core) and of wall time (all cores), medians, their ratios to the call and the
    wall-time speed-up of the threads over one thread (medians of the per-round ratios)."""
    import os

    n = kargs[0].shape[1]
    runs = []
    for d in range(n_runs):
        a = list(kargs[:32])
        a[2] = kargs[2] * (1.0 + 0.01 * d)
        runs.append(tuple(a))
    cores = os.cpu_count() or 1
    kernel.closed_loop_batch(runs[:2], threads=cores)             # compiled already
    one, cpu1, wall1, wall_n, cpu_n = [], [], [], [], []
    for _ in range(rounds):
        out = _fresh(kargs)
        t0 = time.process_time()
        kernel.closed_loop(*out)
        one.append(time.process_time() - t0)
        w0, t0 = time.perf_counter(), time.process_time()
        kernel.closed_loop_batch(runs, threads=1)
        cpu1.append(time.process_time() - t0)
        wall1.append(time.perf_counter() - w0)
        w0, t0 = time.perf_counter(), time.process_time()
        kernel.closed_loop_batch(runs, threads=cores)
        wall_n.append(time.perf_counter() - w0)
        cpu_n.append(time.process_time() - t0)
    one, cpu1, wall_n = np.array(one), np.array(cpu1), np.array(wall_n)
    single = n / float(np.median(one))
    per_core = n_runs * n / float(np.median(cpu1))
    all_cores = n_runs * n / float(np.median(wall_n))
    speedup = float(np.median(np.array(wall1) / wall_n))
    r_core = float(np.median(n_runs * one / cpu1))      # per-round ratios to one call
    r_wall = float(np.median(n_runs * one / wall_n))
    print(f"batched kernel: {n_runs} runs x {n} samples (medians of {rounds} rounds, "
          f"load average {os.getloadavg()[0]:.1f})")
    print(f"  one thread: {per_core:.4g} steps/s per core ({r_core:.2f}x one "
          f"closed_loop call, {single:.4g} steps/s)")
    print(f"  {cores} threads: {all_cores:.4g} steps/s wall ({r_wall:.2f}x one "
          f"call; {speedup:.2f}x one thread's wall time; CPU {np.median(cpu_n):.3f} s in "
          f"{np.median(wall_n):.3f} s wall)")
    return {"batch_runs": n_runs, "batch_steps_per_s_per_core": per_core,
            "batch_steps_per_s_wall": all_cores, "batch_threads": cores,
            "batch_ratio_vs_single_call": r_core,
            "batch_wall_ratio_vs_single_call": r_wall,
            "batch_threads_speedup": speedup}


def own_inputs_section(kargs, v1, n_runs=16, rounds=7, asm=False):
    """The batched entry (:func:`~dbbkit.sim.kernel.closed_loop_batch`, one thread) on
    ``n_runs`` runs of the full-controller run (10^5 samples) with their own position
    gains, CCC gain, friction and ZPETC command (each run reads its own per-sample
    command), two-axis steps per second of CPU; each round also runs one ``closed_loop``
    call and the first generic kernel on the same inputs, and the ratios are medians of
    the per-round ratios. (The ``batch_lockstep_*`` keys are this figure: the lockstep
    kernel they once measured is gone, the runs go one by one, ``batch_lockstep_lanes``
    is 1.) With ``asm``, compiles uncached copies of the two-axis loop (the single call's
    and the batch's specialisations) and counts their packed and scalar double-precision
    instructions."""
    n = kargs[0].shape[1]
    rng = np.random.default_rng(5)
    runs = []
    for _ in range(n_runs):
        a = list(kargs[:32])
        a[2] = kargs[2] * (1.0 + 0.05 * rng.standard_normal(2))
        a[6] = kargs[6] * (1.0 + 0.1 * rng.standard_normal())
        a[20] = kargs[20] * rng.uniform(0.8, 1.2, size=kargs[20].shape)
        a[1] = kargs[1] + 1e-5 * rng.standard_normal(kargs[1].shape)
        runs.append(tuple(a))
    kernel.closed_loop_batch(runs[:1], threads=1)             # compiled already
    batch, single, first = [], [], []
    for _ in range(rounds):
        t0 = time.process_time()
        kernel.closed_loop_batch(runs, threads=1)
        batch.append(time.process_time() - t0)
        out = _fresh(kargs)
        t0 = time.process_time()
        kernel.closed_loop(*out)
        single.append(time.process_time() - t0)
        if v1 is not None:
            out = _fresh(kargs)
            t0 = time.process_time()
            v1(*out)
            first.append(time.process_time() - t0)
    batch, single = np.array(batch), np.array(single)
    rate = n_runs * n / float(np.median(batch))
    r_single = float(np.median(n_runs * single / batch))
    r_first = float(np.median(n_runs * np.array(first) / batch)) if first else float("nan")
    print(f"batch of runs with their own commands: {n_runs} runs x {n} samples, one "
          f"thread (medians of {rounds} rounds, load average {os.getloadavg()[0]:.1f})")
    print(f"  {rate:.4g} steps/s per core ({1e9 / rate:.1f} ns per step); "
          f"{r_single:.2f}x one closed_loop call, {r_first:.2f}x the first generic kernel "
          f"(same rounds); target >= 5e7: {'met' if rate >= 5e7 else 'NOT met'}")
    fig = {"batch_own_inputs_runs": n_runs,
           "batch_own_inputs_steps_per_s_per_core": rate,
           "batch_own_inputs_ratio_vs_single_call": r_single,
           "batch_own_inputs_ratio_vs_first_kernel": r_first,
           "batch_lockstep_runs": n_runs, "batch_lockstep_lanes": 1,
           "batch_lockstep_steps_per_s_per_core": rate,
           "batch_lockstep_ratio_vs_single_call": r_single,
           "batch_lockstep_ratio_vs_first_kernel": r_first}
    if asm:
        fig.update(_kernel_asm(kargs))
    return fig


def _kernel_asm(kargs):
    """Packed (vector) and scalar double-precision instructions of uncached copies of the
    two-axis loop compiled for ``kargs`` (LLVM's output for this CPU): the single call's
    specialisation (every output) and the batch's (feedback and maxima only), with the
    CPU seconds each took to compile."""
    import re

    import numba

    spec = kernel.specialise(*kargs[:32])
    n_ax, n = kargs[0].shape
    fig = {}
    for name, outs in (("kernel", [np.empty((n_ax, n)) for _ in range(5)] + [None]),
                       ("batch_lockstep", [np.empty((n_ax, n))] + [None] * 4 +
                        [np.empty((2, 2))])):
        fn = numba.njit(nogil=True, error_model="numpy")(kernel._loop2.py_func)
        t0 = time.process_time()
        fn(*spec, *outs)
        t_compile = time.process_time() - t0
        text = fn.inspect_asm(fn.signatures[0])
        packed = len(re.findall(r"\tv\w+pd\s[^\n]*%[xyz]mm", text))
        scalar = len(re.findall(r"\tv?\w+sd\s", text))
        print(f"  {name} loop: {packed} packed double instructions, {scalar} scalar; "
              f"compile {t_compile:.1f} s CPU")
        fig.update({f"{name}_packed_ops": packed, f"{name}_scalar_ops": scalar,
                    f"{name}_compile_seconds": t_compile})
    return fig


def objective_section(sample_dir="sample_logs", n_designs=64):
    """Objective-only replays of a 6 s R50 circle (the sample ``circle_R50_F3000_CCW_P-VFF``,
    6.3 s at 1 kHz) with the full controller, on the built-in profile with its design and
    ``n_designs`` gain draws: replays per second of CPU on one thread (per core) and of
    wall time on every core; the baseline is the full path in the same run, a simulated
    ServoLog and ``analyze`` per design (what :func:`dbbkit.sim.replay.replay` does per
    configuration). Returns the figures (``{}`` without the sample log)."""
    import os

    from dbbkit._blas import single_threaded_blas
    from dbbkit.dbb.analyze import analyze
    from dbbkit.ident.profile import builtin_profile
    from dbbkit.log.registry import read_log
    from dbbkit.sim.objective import prepare_replay, replay_objectives

    path = os.path.join(sample_dir, "circle_R50_F3000_CCW_P-VFF.pmc")
    if not os.path.exists(path):
        print(f"objective timing skipped: no {path}")
        return {}
    with single_threaded_blas():
        prof = builtin_profile("paper-vmc")
        des = design_for(prof, "auto")
        log = read_log(path)
        t0 = time.process_time()
        prep = prepare_replay(log, prof)
        t_prep = time.process_time() - t0
        rng = np.random.default_rng(1)
        from dataclasses import replace
        designs = [replace(des, axes={a: replace(ax, kp_rpm_per_mm=ax.kp_rpm_per_mm *
                                                 (1 + 0.05 * rng.standard_normal()))
                                      for a, ax in des.axes.items()})
                   for _ in range(n_designs)]
        replay_objectives(prep, designs[:2], controller=FULL, threads=1)      # warm-up
        t0 = time.process_time()
        replay_objectives(prep, designs, controller=FULL, threads=1)
        cpu1 = time.process_time() - t0
        cores = os.cpu_count() or 1
        w0 = time.perf_counter()
        replay_objectives(prep, designs, controller=FULL, threads=cores)
        wall_n = time.perf_counter() - w0
        n_base = 4
        t0 = time.process_time()
        for d in designs[:n_base]:
            sim = run_closed_loop(prep.plant, d, FULL, prep.reference_mm,
                                  metadata={**prep.metadata, "controller": FULL},
                                  geometry=prep.geometry)
            analyze(sim)
        base = (time.process_time() - t0) / n_base
    per_core = n_designs / cpu1
    wall = n_designs / wall_n
    n = prep.reference_mm["x"].size
    print(f"objective-only replays: {path} ({n} samples, "
          f"{n * prof.sample_period_s:.1f} s), {FULL}, {n_designs} designs "
          f"(preparation {t_prep:.2f} s CPU, once)")
    print(f"  one thread: {per_core:.0f} replays/s per core ({1e3 / per_core:.2f} ms each); "
          f"{cores} threads: {wall:.0f} replays/s wall")
    print(f"  baseline, ServoLog + analyze per design: {1 / base:.1f} replays/s; ratio "
          f"{per_core * base:.0f}x; target >= 200 per s per core: "
          f"{'met' if per_core >= 200 else 'NOT met'}")
    return {"objective_samples": n, "objective_designs": n_designs,
            "objective_replays_per_s": per_core, "objective_replays_per_s_wall": wall,
            "objective_threads": cores, "objective_prepare_seconds": t_prep,
            "full_replays_per_s": 1.0 / base,
            "objective_ratio_vs_full_replay": per_core * base}



def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--samples", type=int, default=1_000_000)
    p.add_argument("--no-replay", action="store_true",
                   help="skip the replay timing over sample_logs/")
    p.add_argument("--sample-dir", default="sample_logs")
    p.add_argument("--py-samples", type=int, default=3000)
    p.add_argument("--control-samples", type=int, default=1000)
    p.add_argument("--asm", action="store_true",
                   help="also compile uncached copies of the two-axis loop and count "
                        "their vector ops")
    p.add_argument("--rounds", type=int, default=7,
                   help="kernel runs (medians are quoted), alternating with the first kernel")
    args = p.parse_args(argv)
    n = args.samples
    plant = paper_vmc()
    design = design_for(plant.profile, "auto")
    revs = n * 1e-3 * 3000 / 60 / (2 * np.pi * 50) + 1
    traj = tr.circle(50.0, 3000.0, revolutions=revs)
    kargs = _capture_args(plant, design, traj, n)

    # kernel (compiled and cached already by the capture run), alternating with the first
    # generic kernel (tests/sim/kernel_v1.py) on the same inputs: medians of the rounds
    v1 = _kernel_v1()
    if v1 is not None:
        v1(*_fresh(kargs))                                        # compile
    cpu, walls, cpu_v1 = [], [], []
    for _ in range(args.rounds):
        a = _fresh(kargs)
        t0, w0 = time.process_time(), time.perf_counter()
        kernel.closed_loop(*a)
        cpu.append(time.process_time() - t0)
        walls.append(time.perf_counter() - w0)
        if v1 is not None:
            a = _fresh(kargs)
            t0 = time.process_time()
            v1(*a)
            cpu_v1.append(time.process_time() - t0)
    best = float(np.median(cpu))
    wall = float(np.median(walls))
    kernel_s_per_step = best / n
    v1_ratio = (float(np.median(np.array(cpu_v1) / np.array(cpu))) if cpu_v1
                else float("nan"))

    # plain Python: the kernel's own source under CPython
    small = _capture_args(plant, design, traj, args.py_samples)
    t0 = time.process_time()
    kernel.closed_loop.py_func(*_fresh(small))
    py_s_per_step = (time.process_time() - t0) / args.py_samples

    # python-control
    nc = args.control_samples
    cargs = _capture_args(plant, design, traj, nc)
    ct, sys_, U, x_init = _control_system(cargs)
    t0 = time.process_time()
    resp = ct.input_output_response(sys_, np.arange(nc), U, x_init)
    ctl_s_per_step = (time.process_time() - t0) / nc
    ref_out = _fresh(cargs)
    kernel.closed_loop(*ref_out)
    xm_idx = slice(2 * 7 * kernel.RING, 2 * 7 * kernel.RING + 2)
    # python-control's state at k is x_m after sample k-1; the kernel's pos[:, k-1]
    ctl_err_mm = float(np.abs(np.asarray(resp.states)[xm_idx, 1:] - ref_out[-1][:, :-1]).max())

    lat = _op_latency_s()
    limit_s = kernel.CRITICAL_CHAIN_OPS * lat
    figures = {
        "samples": n,
        "steps_per_s": 1.0 / kernel_s_per_step,
        "axis_steps_per_s": 2.0 / kernel_s_per_step,
        "kernel_ns_per_step": kernel_s_per_step * 1e9,
        "kernel_seconds": best,
        "kernel_wall_seconds": wall,
        "kernel_rounds": args.rounds,
        "ratio_vs_first_kernel": v1_ratio,
        "first_kernel_steps_per_s": (n / float(np.median(cpu_v1)) if cpu_v1
                                     else float("nan")),
        "load_average_1min": os.getloadavg()[0],
        "python_control_us_per_step": ctl_s_per_step * 1e6,
        "plain_python_us_per_step": py_s_per_step * 1e6,
        "ratio_vs_python_control": ctl_s_per_step / kernel_s_per_step,
        "ratio_vs_plain_python": py_s_per_step / kernel_s_per_step,
        "dependent_op_latency_ns": lat * 1e9,
        "latency_limit_ns_per_step": limit_s * 1e9,
        "fraction_of_latency_limit": limit_s / kernel_s_per_step,
        "python_control_max_abs_diff_mm": ctl_err_mm,
    }
    print(f"closed-loop kernel, 2 axes, {FULL}, paper-vmc, {n} samples")
    print(f"  {'form':<34}{'per step':>14}{'steps/s':>16}{'ratio':>12}")
    rows = [("numba kernel", kernel_s_per_step, 1.0),
            (f"plain Python ({args.py_samples} samples)", py_s_per_step,
             py_s_per_step / kernel_s_per_step),
            (f"python-control ({nc} samples)", ctl_s_per_step,
             ctl_s_per_step / kernel_s_per_step)]
    for name, s, r in rows:
        print(f"  {name:<34}{s * 1e9:>11.1f} ns{1 / s:>16.4g}{r:>11.0f}x")
    print(f"  kernel wall time {wall:.3f} s for {n} samples (CPU {best:.3f} s; medians of "
          f"{args.rounds} runs; load average {os.getloadavg()[0]:.1f})")
    print(f"  vs the first generic kernel (tests/sim/kernel_v1.py), same inputs, alternating: "
          f"{v1_ratio:.2f}x")
    print(f"  latency limit: {kernel.CRITICAL_CHAIN_OPS} dependent ops x {lat * 1e9:.2f} ns = "
          f"{limit_s * 1e9:.2f} ns/step; reached {limit_s / kernel_s_per_step:.0%}")
    print(f"  python-control loop vs kernel: max |x difference| = {ctl_err_mm:.2e} mm")
    print(f"  targets: >= 5e7 steps/s: {'met' if 1 / kernel_s_per_step >= 5e7 else 'NOT met'}; "
          f">= 2500x python-control: "
          f"{'met' if ctl_s_per_step / kernel_s_per_step >= 2500 else 'NOT met'}")
    k100 = _capture_args(plant, design, traj, min(n, 100_000))
    figures.update(batch_section(k100))
    figures.update(own_inputs_section(k100, v1, rounds=args.rounds, asm=args.asm))
    figures.update(objective_section(args.sample_dir))
    if not args.no_replay:
        figures.update(replay_section(args.sample_dir))
    print(json.dumps({"benchmark": "replay", "figures": figures}))


if __name__ == "__main__":
    main()
