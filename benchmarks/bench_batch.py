"""Benchmark of ``dbbkit batch``: files per second with --jobs 1 and
--jobs 2 in the same run, and the batch's own overhead per file.

Usage::

    python benchmarks/bench_batch.py [--dir sample_logs] [--repeat 2]

Without ``--dir`` it uses ``sample_logs/`` when present, else a generated set of
synthetic circle logs. Per-log HTML reports and direction pairs are off, so the
figures are about the batch machinery around :func:`dbbkit.dbb.analyze.analyze`:

* ``analysis_ms_per_file``: read_log + analyze called directly in this process
  (after a warm-up call, so imports and any compilation are excluded), with one
  BLAS thread as in the batch;
* ``overhead_ms_per_file``: the batch's own cost per file, isolated with a
  near-free analysis function: (batch ``--jobs 1`` wall time minus a direct loop of
  read_log + that function) / files: discovery by sniffing, hashing, task and
  result handling, results.json and index.html;
* ``overhead_real_analysis_ms_per_file``: the same difference with the real analysis
  (its run-to-run noise included, so it can even come out negative);
* ``pool_start_seconds``: starting two worker processes (fork + initializer),
  reported separately; it is included in the ``--jobs 2`` time;
* ``ratio_jobs2_vs_jobs1``: speed-up of ``--jobs 2`` over ``--jobs 1``.

Targets: ratio >= 1.7 on a 2-core machine, overhead < 50 ms per file. Each batch
is run ``--repeat`` times, interleaved, and the fastest is kept; CPU seconds (own
and children, :func:`os.times`) and the load average are printed too, because on a
shared machine only they tell whether the wall-clock figures mean anything.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _noop(_: int = 0) -> int:
    return os.getpid()


def light_analysis(logs) -> dict:
    """A near-free analysis (max |tracking error| per axis), to isolate the batch's cost."""
    import numpy as np
    return {"tracking_um": {a: {"max": float(np.max(np.abs(lg.tracking_error_mm(a)))) * 1e3}
                            for lg in logs[:1] for a in lg.axes}}


def generate(folder: Path, n: int = 24) -> Path:
    """Synthetic circle logs (dbbkit CSV): R50, several feeds, both directions."""
    import numpy as np
    from dbbkit.log.model import Metadata, ServoLog
    from dbbkit.log.registry import write_log
    folder.mkdir(parents=True, exist_ok=True)
    feeds = [1000.0, 2000.0, 3000.0, 5000.0, 8000.0, 4000.0]
    for i in range(n):
        feed, direction = feeds[i % len(feeds)], ("ccw", "cw")[(i // len(feeds)) % 2]
        r, ts = 50.0, 0.001
        v = feed / 60.0
        t = np.arange(int(2 * np.pi * r / v / ts) + 1) * ts
        s = 1.0 if direction == "ccw" else -1.0
        th = s * v / r * t
        thf = s * v / r * (t - 0.002)
        rng = np.random.default_rng(i)
        cols = {"t": t, "x_cmd": r * np.cos(th), "y_cmd": r * np.sin(th),
                "x_fb": r * np.cos(thf) + rng.normal(0, 1e-4, t.size),
                "y_fb": r * np.sin(thf) + rng.normal(0, 1e-4, t.size)}
        md = Metadata.from_mapping(dict(sample_period_s=ts, machine="bench", test="circle",
                                        controller=f"C{i // 12}", feed_mm_min=feed,
                                        radius_mm=r, center_x_mm=0, center_y_mm=0,
                                        direction=direction))
        write_log(ServoLog(columns=cols, metadata=md), folder / f"c{i:02d}_{direction}.csv")
    return folder


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", type=Path, default=None)
    ap.add_argument("--repeat", type=int, default=2, help="interleaved rounds (best kept)")
    args = ap.parse_args(argv)

    from dbbkit.batch import run_batch
    from dbbkit.batch.discover import discover_logs
    from dbbkit.batch.execute import single_threaded_blas
    from dbbkit.dbb.analyze import analyze
    from dbbkit.log.registry import read_log

    tmp = tempfile.TemporaryDirectory(prefix="dbbkit-bench-batch-")
    src = args.dir
    if src is None:
        src = ROOT / "sample_logs" if (ROOT / "sample_logs").is_dir() else \
            generate(Path(tmp.name) / "logs")
    found = discover_logs(src)
    files = [f.path for f in found.logs]
    n = len(files)
    if n == 0:
        print(f"no logs in {src}", file=sys.stderr)
        return 2
    mb = sum(p.stat().st_size for p in files) / 1e6

    analyze([read_log(files[0])])  # warm-up: imports, caches

    def cpu() -> float:
        t = os.times()
        return t.user + t.system + t.children_user + t.children_system

    def direct_once() -> tuple[float, float, int]:
        w, c, ok = time.perf_counter(), cpu(), 0
        with single_threaded_blas():  # as the batch runs each analysis
            for p in files:
                try:
                    analyze([read_log(p)])
                    ok += 1
                except Exception:  # noqa: BLE001 -- a bad file costs its time too
                    pass
        return time.perf_counter() - w, cpu() - c, ok

    def batch_once(jobs: int, k: int) -> tuple[float, float]:
        out = Path(tmp.name) / f"out_j{jobs}_{k}"
        w, c = time.perf_counter(), cpu()
        res = run_batch(src, out, jobs=jobs, reports=False, pairs=False, progress=False)
        wall, used = time.perf_counter() - w, cpu() - c
        assert len(res.logs) == n
        return wall, used

    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=2) as pool:
        list(pool.map(_noop, range(2)))
    pool_start = time.perf_counter() - t0

    # the batch's own cost, isolated: a near-free analysis, batch --jobs 1 vs a direct loop
    light_direct = light_batch = float("inf")
    for k in range(max(2, args.repeat)):
        w = time.perf_counter()
        for p in files:
            light_analysis([read_log(p)])
        light_direct = min(light_direct, time.perf_counter() - w)
        w = time.perf_counter()
        run_batch(src, Path(tmp.name) / f"light_{k}", jobs=1, reports=False, pairs=False,
                  progress=False, analysis=light_analysis)
        light_batch = min(light_batch, time.perf_counter() - w)
    light_overhead_ms = (light_batch - light_direct) / n * 1e3

    load_before = os.getloadavg()[0]
    best = {"direct": (float("inf"),) * 2, 1: (float("inf"),) * 2, 2: (float("inf"),) * 2}
    n_ok = 0
    for k in range(args.repeat):  # interleaved, best of each: the machine may be shared
        w, c, n_ok = direct_once()
        best["direct"] = min(best["direct"], (w, c))
        best[1] = min(best[1], batch_once(1, k))
        best[2] = min(best[2], batch_once(2, k))
    load_after = os.getloadavg()[0]
    direct, direct_cpu = best["direct"]
    (t1, cpu1), (t2, cpu2) = best[1], best[2]
    overhead_ms = (t1 - direct) / n * 1e3
    overhead_cpu_ms = (cpu1 - direct_cpu) / n * 1e3
    figures = {
        "files": n, "megabytes": round(mb, 2), "analysed_ok": n_ok,
        "analysis_ms_per_file": round(direct / n * 1e3, 2),
        "overhead_ms_per_file": round(light_overhead_ms, 2),
        "read_ms_per_file": round(light_direct / n * 1e3, 2),
        "overhead_real_analysis_ms_per_file": round(overhead_ms, 2),
        "overhead_real_analysis_cpu_ms_per_file": round(overhead_cpu_ms, 2),
        "pool_start_seconds": round(pool_start, 3),
        "seconds_jobs1": round(t1, 3), "seconds_jobs2": round(t2, 3),
        "cpu_seconds_jobs1": round(cpu1, 3), "cpu_seconds_jobs2": round(cpu2, 3),
        "files_per_s_jobs1": round(n / t1, 2), "files_per_s_jobs2": round(n / t2, 2),
        "ratio_jobs2_vs_jobs1": round(t1 / t2, 3),
        "cpu_count": os.cpu_count(), "load_avg_1min_before": round(load_before, 2),
        "load_avg_1min_after": round(load_after, 2),
    }
    print(f"dbbkit batch benchmark: {n} logs, {mb:.1f} MB from {src}")
    print(f"{'':24s}{'wall s':>9s}{'cpu s':>9s}{'files/s':>9s}{'ms/file':>9s}")
    for label, w, c in (("direct read+analyze", direct, direct_cpu),
                        ("batch --jobs 1", t1, cpu1), ("batch --jobs 2", t2, cpu2)):
        print(f"{label:24s}{w:9.3f}{c:9.3f}{n / w:9.2f}{w / n * 1e3:9.1f}")
    print(f"speed-up jobs 2 / jobs 1: {t1 / t2:.2f}x (target >= 1.7x)")
    print(f"batch overhead per file (near-free analysis, --jobs 1 vs direct loop): "
          f"{light_overhead_ms:.1f} ms (target < 50 ms; read alone {light_direct / n * 1e3:.1f} "
          f"ms/file)")
    print(f"with the real analysis: {overhead_ms:.1f} ms wall, {overhead_cpu_ms:.1f} ms CPU per "
          f"file (noise of the analysis time included); pool start {pool_start * 1e3:.0f} ms "
          f"(excluded)")
    if max(load_before, load_after) > 0.5:
        print(f"note: load average {load_before:.1f} -> {load_after:.1f} on "
              f"{os.cpu_count()} cores: other work was running, wall-clock figures are "
              f"pessimistic")
    print(json.dumps({"benchmark": "batch", "figures": figures}))
    tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
