"""Report size and render time.

1. The report of every sample log (``sample_logs/``), plus, when given, a profile and a
   replay folder (the main job's report): ``--profile PROFILE.json --replay OUTDIR``.
   Target: < 20 s, < 8 MB.
2. The report of a single 10^6-sample circle log (a synthetic one-revolution-per-minute
   circle with noise, written as MCAP first). Target: < 3 MB.

Usage::

    python benchmarks/bench_report.py [--profile P.json] [--replay DIR] [--jobs N] [--no-main-job]

Without ``--profile``/``--replay`` it first identifies the machine and replays the recorded
tests (as ``dbbkit pipeline`` does; not timed), so case 1 is the main job's report. The
baseline, measured in the same process, is analysing every sample log once without
figures; the ratio says what the figures, tables and HTML add. BLAS runs single-threaded,
as in the CLI.

Prints a table, then one JSON line ``{"benchmark": "report", "figures": {...}}``.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _big_log(path: Path, n: int = 1_000_000) -> None:
    from dbbkit.log.model import Metadata, ServoLog
    from dbbkit.log.registry import write_log
    ts, radius, feed = 0.001, 50.0, 300.0
    t = np.arange(n) * ts
    period = 2 * np.pi * radius / (feed / 60)
    th = 2 * np.pi * t / period
    th_fb = 2 * np.pi * (t - 0.002) / period
    r_fb = radius + np.random.default_rng(0).normal(0, 3e-4, n)
    cols = {"t": t, "x_cmd": radius * np.cos(th), "y_cmd": radius * np.sin(th),
            "x_fb": r_fb * np.cos(th_fb), "y_fb": r_fb * np.sin(th_fb)}
    md = Metadata(sample_period_s=ts, machine="bench", test="circle", controller="P+VFF",
                  feed_mm_min=feed, radius_mm=radius, center_x_mm=0, center_y_mm=0,
                  direction="ccw", feedback="encoder")
    write_log(ServoLog(columns=cols, metadata=md), path, force=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile")
    ap.add_argument("--replay")
    ap.add_argument("--jobs", type=int, default=None)
    ap.add_argument("--no-main-job", dest="main_job", action="store_false",
                    help="without --profile/--replay, report the logs alone (default: "
                         "identify and replay first, as `dbbkit pipeline` does)")
    args = ap.parse_args(argv)
    from dbbkit._blas import single_threaded_blas
    from dbbkit.report.html import render_report
    figures: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp, single_threaded_blas():  # as the CLI runs
        tmp = Path(tmp)
        profile, replay = args.profile, args.replay
        if args.main_job and not (profile or replay):
            from dbbkit.pipeline import discover_logs, is_recorded_test
            from dbbkit.ident.identify import identify
            from dbbkit.sim.replay import replay_to_folder
            logs, _ = discover_logs(ROOT / "sample_logs")
            prof = identify([lg for lg in logs if lg.metadata.test in ("sweep", "prbs")]).profile
            profile = str(prof.save(tmp / "profile.json"))
            replay = str(tmp / "replay")
            replay_to_folder([lg for lg in logs if is_recorded_test(lg)], prof, replay, jobs=2)
        # baseline in the same process: analysing every sample log once, no figures
        from dbbkit.dbb.analyze import analyze
        from dbbkit.pipeline import discover_logs
        logs, _ = discover_logs(ROOT / "sample_logs")
        t0 = time.perf_counter()
        for lg in logs:
            analyze(lg)
        figures["baseline_analyze_all_seconds"] = time.perf_counter() - t0
        inputs = [str(ROOT / "sample_logs")] + [p for p in (profile, replay) if p]
        t0 = time.perf_counter()
        out = render_report(inputs, tmp / "sample.html", jobs=args.jobs)
        figures["sample_report_seconds"] = time.perf_counter() - t0
        figures["sample_report_mb"] = out.stat().st_size / 1e6
        figures["sample_report_ratio_vs_analyze_all"] = (figures["sample_report_seconds"]
                                                        / figures["baseline_analyze_all_seconds"])
        big = tmp / "big.mcap"
        _big_log(big)
        t0 = time.perf_counter()
        out = render_report([big], tmp / "big.html", jobs=args.jobs)
        figures["single_1e6_log_report_seconds"] = time.perf_counter() - t0
        figures["single_1e6_log_report_mb"] = out.stat().st_size / 1e6
    print(f"{'case':<34}{'seconds':>10}{'MB':>8}{'target':>22}")
    print(f"{'baseline: analyze every sample log':<34}"
          f"{figures['baseline_analyze_all_seconds']:>10.1f}{'':>8}{'':>22}")
    main = args.main_job or args.profile or args.replay
    print(f"{'sample_logs' + (' + profile + replay' if main else ''):<34}"
          f"{figures['sample_report_seconds']:>10.1f}{figures['sample_report_mb']:>8.2f}"
          f"{'< 20 s, < 8 MB':>22}")
    print(f"{'single 10^6-sample log':<34}{figures['single_1e6_log_report_seconds']:>10.1f}"
          f"{figures['single_1e6_log_report_mb']:>8.2f}{'< 3 MB':>22}")
    print(f"report / baseline: {figures['sample_report_ratio_vs_analyze_all']:.2f}x "
          "(the rest is figures, tables and HTML)")
    print(json.dumps({"benchmark": "report",
                      "figures": {k: round(v, 3) for k, v in figures.items()}}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
