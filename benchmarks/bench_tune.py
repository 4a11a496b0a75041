"""Tuning speed: ``python benchmarks/bench_tune.py [--maxiter N] [--popsize N] [--quick]``.

Figures:

* ``candidate_seconds``: one candidate evaluation of ``dbbkit tune`` on the sample logs'
  recorded P+VFF circles (R50, four feeds, both directions: 8 tests), as the tuner runs it:
  a generation of 36 candidates (the default population) designed, checked for margins,
  robust stability and noise amplification, and replayed on the 8 tests in one batched
  kernel call per test (:func:`dbbkit.sim.objective.replay_objectives`); per candidate,
  median of repeats;
* ``linear_seconds``: the design and the analytic checks of one candidate;
* ``replay_seconds_per_test``: one objective replay per test inside the batched call;
  ``replay_seconds_per_test_single``: the per-run objective of the prediction intervals
  (:func:`dbbkit.sim.prediction.objective_metrics`);
* ``tune_seconds``: a whole tune of those 8 tests with the default budget of
  ``dbbkit tune`` (``maxiter`` 12, ``popsize`` 6, 16 interval draws), including the case
  preparation, the final design and the prediction intervals; goal < 60 s on 2 cores;
* ``ratio_vs_full_replay``: one batched objective replay against one full replay
  (:func:`dbbkit.sim.replay.replay` of the same log and configuration: kernel plus the
  complete analysis), the baseline measured in the same process.

Wall-clock times (``time.perf_counter``): the tuner runs in one process. Ends with one JSON
line ``{"benchmark": "tune", "figures": {...}}``.
"""
from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maxiter", type=int, default=12)
    ap.add_argument("--popsize", type=int, default=6)
    ap.add_argument("--draws", type=int, default=16)
    ap.add_argument("--quick", action="store_true", help="F3000 and F5000 CCW only, "
                    "maxiter 3, popsize 4 (a smoke run)")
    args = ap.parse_args(argv)

    from dbbkit.control import tune as ct
    from dbbkit.control.design import design
    from dbbkit.ident.identify import identify
    from dbbkit.log.registry import read_log
    from dbbkit.sim import tuning as tu
    from dbbkit.sim.replay import replay

    ident = sorted(SAMPLES.glob("prbs_*.pmc")) + sorted(SAMPLES.glob("sweep_*.pmc"))
    profile = identify([read_log(p) for p in ident])
    if args.quick:
        paths = [SAMPLES / f"circle_R50_F{f}_CCW_P-VFF.pmc" for f in (3000, 5000)]
        args.maxiter, args.popsize = 3, 4
    else:
        paths = sorted(SAMPLES.glob("circle_R50_F*_P-VFF.pmc"))
    logs = [read_log(p) for p in paths]

    t0 = time.perf_counter()
    cases = [tu.make_case(lg, profile) for lg in logs]
    t_cases = time.perf_counter() - t0
    paper = design(profile)
    params = {"kv_x_per_s": 32.0, "kv_y_per_s": 33.0, "ccc_gain": 1.0,
              "ddob_cutoff_hz": 90.0, "ddob_order": 2, "nc_blend_rpm": 3.0}
    nf = {a: max(c.noise_fb_mm[a] for c in cases) for a in "xy"}
    nv = {a: max(c.noise_vel_rpm[a] for c in cases) for a in "xy"}
    cache: dict = {}
    ct.linear_constraints(profile, paper, ct.TuningConstraints(), noise_fb_mm=nf,
                          noise_vel_rpm=nv, band_cache=cache)

    from dbbkit.sim.objective import prepare_replay
    preps = [prepare_replay(lg, profile) for lg in logs]
    gen = 36
    plist = [dict(params, ddob_cutoff_hz=40.0 + 3.0 * k) for k in range(gen)]

    def linear(p):
        des = ct.candidate_design(profile, p)
        ct.linear_constraints(profile, des, ct.TuningConstraints(), noise_fb_mm=nf,
                              noise_vel_rpm=nv, band_cache=cache)
        return des

    tu.objective_batch(cases, [linear(params)], "P+ZPETC+DDOB+CCC+NC", preps)  # JIT warm-up
    cand, lin, rep = [], [], []
    for _ in range(3):
        t = time.perf_counter()
        designs = [linear(p) for p in plist]
        t1 = time.perf_counter()
        tu.objective_batch(cases, designs, "P+ZPETC+DDOB+CCC+NC", preps)
        t2 = time.perf_counter()
        cand.append((t2 - t) / gen)
        lin.append((t1 - t) / gen)
        rep.append((t2 - t1) / gen / len(cases))
    des = designs[0]
    single = []
    for _ in range(3):
        t = time.perf_counter()
        for c in cases:
            tu.objective_metrics(c, des)
        single.append((time.perf_counter() - t) / len(cases))
    t = time.perf_counter()
    replay(logs[0], profile, ["P+ZPETC+DDOB+CCC+NC"], design=des, validate=False)
    full = time.perf_counter() - t

    lines = []
    t = time.perf_counter()
    res = tu.tune(logs, profile, maxiter=args.maxiter, popsize=args.popsize,
                  n_draws=args.draws, progress=lines.append)
    t_tune = time.perf_counter() - t
    rec = res.record
    figs = {"tests": len(logs), "candidate_seconds": statistics.median(cand),
            "linear_seconds": statistics.median(lin),
            "replay_seconds_per_test": statistics.median(rep),
            "replay_seconds_per_test_single": statistics.median(single),
            "full_replay_seconds": full,
            "ratio_vs_full_replay": statistics.median(rep) / full,
            "ratio_batched_vs_single": statistics.median(rep) / statistics.median(single),
            "case_preparation_seconds": t_cases,
            "tune_seconds": t_tune, "evaluations": rec["optimizer"]["evaluations"],
            "feasible_evaluations": rec["optimizer"]["feasible_evaluations"],
            "search_seconds": rec["optimizer"]["seconds"],
            "worst_max_contour_paper_um": rec["objective"]["paper_value_um"],
            "worst_max_contour_tuned_um": rec["objective"]["value_um"]}
    print(f"{'tests':<34}{len(logs):>10d}")
    for k, v in figs.items():
        if k != "tests":
            print(f"{k:<34}{v:>10.4g}")
    print(lines[-1] if lines else "")
    print(json.dumps({"benchmark": "tune", "figures": figs}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
