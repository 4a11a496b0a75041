"""Ingest speed of every writable log format (rows per second, read and write).

Usage::

    python benchmarks/bench_ingest.py [--samples 1000000] [--repeat 3]
    python benchmarks/bench_ingest.py --trace 9    # per-thread trace of Parquet reads

Builds a 2-axis log of ``--samples`` samples at 1 kHz with every canonical signal
(11 float64 columns: circle commands, 1 µm-quantised feedback with servo lag, noisy
velocity and current, like the simulator's output), then for each format (MCAP with
its default LZ4 chunks and with zstd, which the sample logs use) writes it
with :func:`dbbkit.write_log` and reads it back with :func:`dbbkit.read_log`
(content sniffing and validation included, i.e. what a user gets). It prints MB on
disk, write and read rows/s, the read speed relative to ``pandas.read_parquet`` on
the same data in the same run, and the peak memory of one read over the raw array
size (resident-set high-water mark of one read in a fresh process, reset through
``/proc/self/clear_refs`` after a warm-up read so that pyarrow's allocations count
too; tracemalloc as a fallback). Read speed is given per wall-clock second and per
second of the process's CPU time (all threads), since the machine may be shared.
Reads are repeated ``--repeat`` times and the fastest kept (the machine is shared).

Readers hand their arrays to the ServoLog without a copy (Parquet and CSV: the Arrow
buffers themselves, sealed read-only), so a read's peak is about the raw arrays once.

What each side does. ``read_log`` sniffs the content, parses, validates (finite values,
time base, sample period) and computes the SHA-256 of the file's bytes (in a second
thread while it parses, for files of 4 MiB or more when the process may use two cores;
for Parquet and MCAP from the bytes the reader read, while they are in the CPU's cache);
``pandas.read_parquet`` only decodes into a DataFrame. Every read is timed in rotation with pandas (one call of each per
round, so all see the same load; pandas alone right after is printed for information),
and the Parquet read is printed twice: the whole
``read_log`` and, to compare like with like, parse + validation without the hash; the hash
alone is printed too (on a loaded machine it bounds the first figure from below: SHA-256
runs at about 1.4 GB/s per core). The CPU budget line compares the two halves' CPU
times with pandas' wall time: with the hash and the parse + validation overlapped on two
cores, ``read_log`` cannot take less than the larger of the two.

Targets on the 2-core machine: MCAP read >= 10 M rows/s, Parquet read >= 0.9x
``pandas.read_parquet`` (the baseline, timed in the same run; ``pyarrow.parquet.read_table``
is printed too), dbbkit CSV >= 2 M rows/s, peak memory of an MCAP or Parquet read <= 1.5x
the raw arrays. Ends with one JSON line ``{"benchmark": "ingest", "figures": {...}}``.
"""
from __future__ import annotations

import argparse
import gc
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dbbkit import read_log, write_log  # noqa: E402
from dbbkit.log.registry import formats  # noqa: E402
from dbbkit.log.validate import validate_log  # noqa: E402
from dbbkit.log.model import Metadata, ServoLog  # noqa: E402

FORMATS = [("mcap", ".mcap", {}), ("mcap-zstd", ".mcap", {"compression": "zstd"}),
           ("parquet", ".parquet", {}), ("dbbkit-csv", ".csv", {}), ("pmc6000", ".pmc", {})]
TARGETS = {"mcap": 10e6, "dbbkit-csv": 2e6}     # read rows/s
PANDAS_TARGETS = {"parquet": 0.9}                # read speed / pandas.read_parquet
PEAK_TARGETS = {"mcap": 1.5, "mcap-zstd": 1.5, "parquet": 1.5}  # peak memory / raw


def make_log(n: int, seed: int = 0) -> ServoLog:
    """A simulator-like 2-axis circle log (R50, F3000, repeated) with every signal."""
    rng = np.random.default_rng(seed)
    ts = 1e-3
    t = np.arange(n) * ts
    radius, feed = 50.0, 3000.0
    w = feed / 60.0 / radius
    th = w * t
    lag = 2e-3
    cols = {"t": t, "x_cmd": radius * np.cos(th), "y_cmd": radius * np.sin(th)}
    for a, f in (("x", np.cos), ("y", np.sin)):
        fb = radius * f(th - w * lag) + rng.normal(0, 3e-4, n)
        cols[f"{a}_fb"] = np.round(fb * 1000.0) / 1000.0          # 1 um encoder
        v = np.gradient(cols[f"{a}_cmd"], ts) * 60.0 / 10.0        # rpm, 10 mm lead
        cols[f"{a}_vcmd"] = v + rng.normal(0, 0.2, n)
        cols[f"{a}_vel"] = v + rng.normal(0, 0.5, n)
        cols[f"{a}_cur"] = 0.3 * np.sign(v) + 1e-3 * v + rng.normal(0, 0.02, n)
    md = Metadata.from_mapping({"sample_period_s": ts, "machine": "bench", "test": "circle",
                                "controller": "P+VFF", "feed_mm_min": feed,
                                "radius_mm": radius, "center_x_mm": 0.0, "center_y_mm": 0.0,
                                "direction": "ccw", "lead_mm": 10.0})
    return ServoLog(columns=cols, metadata=md)


def _rss_kb(field: str) -> int | None:
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith(field + ":"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def child_peak(path: str, fmt: str, tiny: str) -> None:
    """(In a fresh process) print the extra peak RSS of one ``read_log(path)`` in bytes.

    A tiny file of the same format is read first so that imports and allocator pools
    are in place; the high-water mark is then reset through ``/proc/self/clear_refs``.
    """
    read_log(tiny)
    gc.collect()
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        before = _rss_kb("VmRSS")
        log = read_log(path)
        peak = _rss_kb("VmHWM")
        print(json.dumps({"peak_bytes": (peak - before) * 1024.0, "method": "rss"}))
    except (OSError, TypeError):
        import tracemalloc
        tracemalloc.start()
        log = read_log(path)
        print(json.dumps({"peak_bytes": float(tracemalloc.get_traced_memory()[1]),
                          "method": "tracemalloc (numpy only)"}))
    del log


def peak_bytes(path: Path, fmt: str, tmp: str) -> tuple[float, str]:
    """Extra peak memory [bytes] of reading ``path``, measured in a fresh process."""
    import subprocess
    tiny = Path(tmp) / f"tiny{path.suffix}"
    if not tiny.exists():
        write_log(make_log(100), tiny, format=fmt)
    out = subprocess.run([sys.executable, __file__, "--child-peak", str(path), fmt, str(tiny)],
                         capture_output=True, text=True, check=True).stdout
    res = json.loads(out.strip().splitlines()[-1])
    return float(res["peak_bytes"]), res["method"]


def best_times(fns: dict, repeat: int, walls: dict | None = None
               ) -> dict[str, tuple[float, float]]:
    """Fastest wall-clock and process-CPU time [s] of each of ``fns``, called in rotation
    (one call of each per round) so that every one sees the same load; ``walls``, if
    given, receives every round's wall time per key."""
    best = {k: [float("inf"), float("inf")] for k in fns}
    for _ in range(repeat):
        for key, fn in fns.items():
            gc.collect()
            c0, t0 = time.process_time(), time.perf_counter()
            out = fn()
            wall = time.perf_counter() - t0
            best[key][0] = min(best[key][0], wall)
            best[key][1] = min(best[key][1], time.process_time() - c0)
            if walls is not None:
                walls.setdefault(key, []).append(wall)
            del out
    return {k: (w, c) for k, (w, c) in best.items()}


def paired_ratio(walls: dict, key: str, base: str = "pandas") -> float:
    """Median over rounds of ``base`` time / ``key`` time in the same round (speed ratio)."""
    return float(np.median([b / a for a, b in zip(walls[key], walls[base])]))


def sha256_only(path: Path) -> str:
    """The SHA-256 of a file as read_log's hash thread computes it (the same code, 1 MiB
    reads into a reused block), nothing else."""
    from dbbkit.log.registry import _FileHash
    digest = _FileHash(path)
    try:
        digest.start()
        return digest.hexdigest()
    except BaseException:
        digest.cancel()
        raise


def sha256_in_cache_mb_per_s(total_mb: float = 64.0, repeat: int = 5) -> float:
    """Speed [MB/s] of SHA-256 on bytes already in the CPU's cache (one 1 MiB block
    hashed over and over, best of ``repeat``): the ceiling of any hash of a file, to
    compare with the hash of the file (which copies the bytes out of the page cache
    first) and with ``openssl speed -evp sha256``."""
    import hashlib
    block = np.random.default_rng(1).bytes(1 << 20)
    rounds = max(1, int(total_mb))
    best = float("inf")
    for _ in range(repeat):
        digest = hashlib.sha256()
        t0 = time.perf_counter()
        for _ in range(rounds):
            digest.update(block)
        best = min(best, time.perf_counter() - t0)
    return rounds * len(block) / 1e6 / best


def _schedstat() -> tuple[float, float, float]:
    """(wall, on-CPU, run-queue wait) of the calling thread [ms] (Linux schedstat)."""
    with open("/proc/thread-self/schedstat") as fh:
        on, wait, _ = fh.read().split()
    return time.perf_counter() * 1e3, int(on) / 1e6, int(wait) / 1e6


def trace(path: Path, rounds: int) -> None:
    """Per-thread trace of ``rounds`` Parquet reads, each followed by ``pandas.read_parquet``.

    For the hash thread, the parse and the validation: start and end [ms after the call],
    time on a CPU, time waiting for one in the run queue (other processes) and the rest,
    asleep (waiting for the interpreter lock or the disk).
    """
    import pandas as pd

    from dbbkit.log import registry
    seg: dict[str, tuple] = {}
    t0 = [0.0]

    def traced(name, fn):
        def run(*args, **kwargs):
            w0, c0, q0 = _schedstat()
            try:
                return fn(*args, **kwargs)
            finally:
                w1, c1, q1 = _schedstat()
                seg[name] = (w0 - t0[0], w1 - t0[0], c1 - c0, q1 - q0,
                             (w1 - w0) - (c1 - c0) - (q1 - q0))
        return run
    registry._FileHash._run = traced("hash", registry._FileHash._run)
    registry._parse = traced("parse", registry._parse)
    registry.validate_log = traced("validate", registry.validate_log)
    read_log(path), pd.read_parquet(path)
    print("trace: start-end [ms from the call], on CPU / run-queue wait / asleep [ms]")
    ratios = []
    for _ in range(rounds):
        gc.collect()
        seg.clear()
        t0[0] = time.perf_counter() * 1e3
        read_log(path)
        wall = time.perf_counter() * 1e3 - t0[0]
        gc.collect()
        p0 = time.perf_counter()
        pd.read_parquet(path)
        pw = (time.perf_counter() - p0) * 1e3
        ratios.append(pw / wall)
        parts = "  ".join(f"{k} {a:5.1f}-{b:5.1f} ({c:4.1f}/{q:4.1f}/{z:4.1f})"
                          for k, (a, b, c, q, z) in sorted(seg.items(), key=lambda i: i[1][0]))
        print(f"read_log {wall:6.1f} ms, pandas {pw:6.1f} ms ({pw / wall:.2f}x)  {parts}")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"median ratio {np.median(ratios):.2f}x over {rounds} rounds, load average {load:.2f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--trace", type=int, default=0, metavar="ROUNDS",
                    help="only trace ROUNDS Parquet reads thread by thread (Linux)")
    ap.add_argument("--child-peak", nargs=3, metavar=("PATH", "FORMAT", "TINY"),
                    help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child_peak:
        child_peak(args.child_peak[0], args.child_peak[1], args.child_peak[2])
        return 0
    if args.trace:
        with tempfile.TemporaryDirectory() as tmp:
            p = Path(tmp) / "trace.parquet"
            write_log(make_log(args.samples), p)
            trace(p, args.trace)
        return 0
    import pandas as pd

    load_start = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    n = args.samples
    log = make_log(n)
    raw_bytes = sum(a.nbytes for a in log.columns.values())
    print(f"ingest benchmark: {n} samples x {len(log.columns)} signals "
          f"(raw {raw_bytes / 1e6:.1f} MB), repeat {args.repeat}, best kept\n")
    figures: dict[str, float] = {"samples": n, "raw_mb": round(raw_bytes / 1e6, 3)}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        import pyarrow.parquet as pq
        paths, write_rates = {}, {}
        for name, suffix, options in FORMATS:
            p = Path(tmp) / f"bench_{name}{suffix}"
            t0 = time.perf_counter()
            write_log(log, p, format=name.split("-zstd")[0], **options)
            write_rates[name] = n / (time.perf_counter() - t0)
            paths[name] = p
        pqt = paths["parquet"]
        parse = formats()["parquet"].read
        # every read and the baselines in rotation (one call of each per round), so that all
        # see the same load and the ratios to pandas compare like with like
        rotation = {name: (lambda p=p: read_log(p)) for name, p in paths.items()}
        rotation.update({
            "pandas": lambda: pd.read_parquet(pqt),
            "no_hash": lambda: validate_log(parse(pqt)),
            "sha256": lambda: sha256_only(pqt),
            "arrow": lambda: pq.read_table(pqt),
        })
        for fn in rotation.values():
            fn()  # warm-up: imports, page cache
        walls: dict[str, list[float]] = {}
        timed = best_times(rotation, args.repeat, walls)
        for name, suffix, options in FORMATS:
            p = paths[name]
            read_s, read_cpu = timed[name]
            peak, method = peak_bytes(p, name.split("-zstd")[0], tmp)
            rows.append((name, p.stat().st_size / 1e6, write_rates[name], n / read_s,
                         peak / raw_bytes, n / read_cpu))
        # pandas once more on its own, for information: measured at another moment, so under
        # another load, it is not the baseline
        pandas_alone_s = best_times({"pandas": rotation["pandas"]}, args.repeat)["pandas"][0]
        pandas_s = timed["pandas"][0]
        arrow_s = timed["arrow"][0]
        nohash_s, nohash_cpu = timed["no_hash"]
        sha_s, sha_cpu = timed["sha256"]
        parquet_mb = pqt.stat().st_size / 1e6
    pandas_rate = n / pandas_s
    print(f"{'format':<11} {'MB':>8} {'write rows/s':>14} {'read rows/s':>14} "
          f"{'vs pandas':>10} {'peak/raw':>9} {'targets':>20} {'rows/CPU-s':>12}")
    for name, mb, wr, rr, mem, rc in rows:
        marks = []
        if name in TARGETS:
            marks.append(f">={TARGETS[name] / 1e6:g}M " + ("ok" if rr >= TARGETS[name] else "MISS"))
        if name in PANDAS_TARGETS:
            ok = rr / pandas_rate >= PANDAS_TARGETS[name]
            marks.append(f">={PANDAS_TARGETS[name]:g}x " + ("ok" if ok else "MISS"))
        if name in PEAK_TARGETS:
            marks.append(f"mem " + ("ok" if mem <= PEAK_TARGETS[name] else "MISS"))
        mark = ", ".join(marks)
        print(f"{name:<11} {mb:8.1f} {wr:14,.0f} {rr:14,.0f} {rr / pandas_rate:9.2f}x "
              f"{mem:8.2f}x {mark:>20} {rc:12,.0f}")
        key = name.replace("-", "_")
        figures[f"{key}_mb"] = round(mb, 3)
        figures[f"{key}_write_rows_per_s"] = round(wr)
        figures[f"{key}_read_rows_per_s"] = round(rr)
        figures[f"{key}_read_rows_per_cpu_s"] = round(rc)
        figures[f"{key}_ratio_vs_pandas_read_parquet"] = round(rr / pandas_rate, 3)
        figures[f"{key}_peak_memory_ratio_vs_raw"] = round(mem, 3)
    print(f"{'pandas.read_parquet':<20} {pandas_rate:14,.0f} rows/s (same Parquet file; the "
          f"baseline, in rotation with every read; alone right after: {n / pandas_alone_s:,.0f}, "
          f"under that moment's load)")
    print(f"{'paired ratios':<20} median over rounds of pandas time / dbbkit time in the "
          f"same round: read_log {paired_ratio(walls, 'parquet'):.2f}x, without hash "
          f"{paired_ratio(walls, 'no_hash'):.2f}x, mcap {paired_ratio(walls, 'mcap'):.2f}x")
    print(f"{'parquet without hash':<20} {n / nohash_s:14,.0f} rows/s ({pandas_s / nohash_s:.2f}x "
          f"pandas; {n / nohash_cpu:,.0f} rows/CPU-s): parse + validation, what read_log does "
          f"apart from the SHA-256")
    print(f"{'SHA-256 of the file':<20} {n / sha_s:14,.0f} rows/s ({pandas_s / sha_s:.2f}x pandas; "
          f"{parquet_mb / sha_s:,.0f} MB/s): the hash alone, which read_log overlaps with parsing when a core is free")
    in_cache = sha256_in_cache_mb_per_s()
    print(f"{'SHA-256 in cache':<20} {in_cache:14,.0f} MB/s: the same hash on bytes already in the "
          f"CPU's cache (the ceiling; the file's hash reads them from the page cache)")
    figures["sha256_in_cache_mb_per_s"] = round(in_cache, 1)
    bound = max(sha_cpu, nohash_cpu)
    print(f"{'CPU budget':<20} SHA-256 {sha_cpu * 1e3:.1f} ms CPU, parse + validation "
          f"{nohash_cpu * 1e3:.1f} ms CPU (fastest rounds), pandas {pandas_s * 1e3:.1f} ms wall: "
          f"perfectly overlapped on two cores read_log takes at least {bound * 1e3:.1f} ms, "
          f"at best {pandas_s / bound:.2f}x pandas; it took {timed['parquet'][0] * 1e3:.1f} ms")
    figures["sha256_cpu_ms"] = round(sha_cpu * 1e3, 2)
    figures["parquet_no_hash_cpu_ms"] = round(nohash_cpu * 1e3, 2)
    figures["parquet_overlap_bound_ratio_vs_pandas_read_parquet"] = round(pandas_s / bound, 3)
    print(f"{'pyarrow read_table':<20} {n / arrow_s:14,.0f} rows/s ({n / arrow_s / pandas_rate:.2f}x "
          f"pandas; Arrow table only, no numpy arrays, no validation)")
    print("rows/s: wall clock, best of --repeat; rows/CPU-s: per second of this process's "
          "CPU time (all its threads), the figure to read when the machine is shared")
    print(f"peak memory: extra {method} high-water mark of one read in a fresh process; "
          f"every read includes sniffing, validation and the SHA-256")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"load average (1 min) at the start {load_start:.2f}, at the end {load:.2f} on "
          f"{os.cpu_count()} cores (other processes share the CPU; figures are wall-clock)")
    figures["load_average"] = round(load, 2)
    figures["load_average_start"] = round(load_start, 2)
    figures["pandas_read_parquet_rows_per_s"] = round(pandas_rate)
    figures["pandas_read_parquet_alone_rows_per_s"] = round(n / pandas_alone_s)
    figures["pandas_read_parquet_in_rotation_rows_per_s"] = round(n / timed["pandas"][0])
    figures["pyarrow_read_table_rows_per_s"] = round(n / arrow_s)
    figures["parquet_no_hash_read_rows_per_s"] = round(n / nohash_s)
    figures["parquet_paired_ratio_vs_pandas_read_parquet"] = round(paired_ratio(walls, "parquet"), 3)
    figures["parquet_no_hash_paired_ratio_vs_pandas_read_parquet"] = round(
        paired_ratio(walls, "no_hash"), 3)
    figures["mcap_paired_ratio_vs_pandas_read_parquet"] = round(paired_ratio(walls, "mcap"), 3)
    figures["parquet_no_hash_ratio_vs_pandas_read_parquet"] = round(pandas_s / nohash_s, 3)
    figures["sha256_mb_per_s"] = round(parquet_mb / sha_s, 1)
    print(json.dumps({"benchmark": "ingest", "figures": figures}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
