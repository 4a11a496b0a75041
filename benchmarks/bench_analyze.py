"""Benchmark: analysis speed (ISO 230-4 + diagnosis), long and short logs.

1. **Stages of a 10^6-sample log, in process.** A circle test (R 50 mm, 10 kHz, feed
   ramps and overshoot arcs, both axes with lag mismatch, backlash, a centre offset and
   noise) is written to a temporary Parquet file (and, with ``--csv``, a dbbkit CSV), then
   timed stage by stage: read (``dbbkit.read_log`` incl. validation) -> path (nominal
   circle) -> metrics (tracking and contour error) -> ISO 230-4 (evaluation arc, LSC,
   minimum zone, F) -> diagnosis -> result -> JSON. Best of three runs.
2. **Whole process.** ``python -m dbbkit analyze LOG --json OUT`` in a fresh process
   (interpreter start and imports included) against the baseline, a bare Parquet read of
   the same file in a fresh process (``pyarrow.parquet.read_table``); best of three of
   each, interleaved; wall and CPU seconds and their ratios (target: wall <= 2x).
   ``read_table`` goes through ``pyarrow.dataset``, which imports pandas (about 0.3 s of
   that baseline), so the ratio to a leaner read, ``ParquetFile(...).read()`` of the same
   columns without either import, is printed too (``whole_process_*_vs_lean_read``). All
   load every module as bytecode from a cache the warm-up runs fill (as an installed
   package has it; the cost of compiling dbbkit's sources in every process, as a tree
   without ``__pycache__`` under PYTHONDONTWRITEBYTECODE does, is printed apart). The run
   is split into interpreter start, imports (+ first-call warm-ups) and the analysis
   proper, and the heavy packages the process loaded are listed with their import cost.
3. **Short logs, per core.** Full analyses per CPU second of 6 000-sample circle logs
   (R 50 mm at F 4000, 1 kHz, combined injected errors, noise and a 1 µm encoder
   quantum; what a replay or a fleet batch analyses), one job, one BLAS thread, glibc
   keeping freed arrays for the next ones as every ``dbbkit`` command does
   (``dbbkit._pages.reuse_freed_memory``), against
   the baseline of a bare Parquet read of the same logs (target: >= 50 per s). The 16
   recorded ``*_P-VFF.pmc`` logs of ``sample_logs/`` (~17k samples) are timed as well,
   against a bare Parquet read of the same logs. The short logs' CPU time is also split
   by stage (``analyze_details``: path, metrics, ISO 230-4, diagnosis, result). The
   in-process stages of section 1 print the analysis as a ratio to their own read stage.

Prints tables, the load average, and ends with one JSON line
``{"benchmark": "analyze", "figures": {...}}``.

Run: ``python benchmarks/bench_analyze.py [--samples N] [--csv] [--accuracy] [--sample-dir D]``

``--accuracy`` also sweeps the combined-error synthetic circles of the test suite
(``tests/dbb/synth.py``) over radii, feeds and start angles and prints the worst
error of each diagnosis figure against the injected truth.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def make_log(n_target: int):
    """A circle log of about ``n_target`` samples with known injected errors."""
    from dbbkit.log.model import Metadata, ServoLog
    ts = 1e-4
    r = 50.0
    overshoot = np.radians(20.0) * r
    total_s = n_target * ts
    arc = 2 * np.pi * r + 2 * overshoot
    # each ramp covers half an overshoot arc (t_r = ov / v): arc = v (T - t_r) = v T - ov
    v = (arc + overshoot) / total_s  # mm/s
    t_r = overshoot / v
    acc = v / t_r
    t = np.arange(n_target) * ts
    s = np.where(t < t_r, 0.5 * acc * t ** 2, 0.5 * v * t_r + v * (t - t_r))
    t3 = t - (total_s - t_r)
    s = np.where(t3 > 0, 0.5 * v * t_r + v * (total_s - 2 * t_r) + v * t3 - 0.5 * acc * t3 ** 2,
                 s)
    phi = -np.radians(20.0) + s / r
    lag_x, lag_y = 2e-3, 1.9e-3
    xc, yc = r * np.cos(phi), r * np.sin(phi)
    rng = np.random.default_rng(1)
    phx = phi - lag_x * v / r
    phy = phi - lag_y * v / r
    x = r * np.cos(phx) + 0.002 - 0.0015 * np.sign(-np.sin(phx)) + rng.normal(0, 2e-4, t.size)
    y = r * np.sin(phy) - 0.001 - 0.001 * np.sign(np.cos(phy)) + rng.normal(0, 2e-4, t.size)
    md = Metadata.from_mapping({"sample_period_s": ts, "test": "circle", "radius_mm": r,
                                "center_x_mm": 0, "center_y_mm": 0, "direction": "ccw",
                                "feed_mm_min": v * 60, "feedback": "linear_scale",
                                "machine": "bench", "lead_mm": 10})
    return ServoLog(columns={"t": t, "x_cmd": xc, "y_cmd": yc, "x_fb": x, "y_fb": y},
                    metadata=md)


def run(path: Path) -> tuple[dict[str, float], dict]:
    from dbbkit.dbb.analyze import analyze_details
    from dbbkit.log.registry import read_log
    stages: dict[str, float] = {}
    c0 = time.process_time()
    t0 = time.perf_counter()
    log = read_log(path)
    stages["read"] = time.perf_counter() - t0
    details = analyze_details([log], timings=stages)
    t1 = time.perf_counter()
    text = json.dumps(details.result.to_json(), allow_nan=False)
    stages["json"] = time.perf_counter() - t1
    stages["total"] = time.perf_counter() - t0
    stages["total_cpu"] = time.process_time() - c0
    return stages, json.loads(text)


def accuracy() -> dict[str, float]:
    """Worst error against truth over R 50/150 mm, F 1000..8000, two seeds (see docstring)."""
    import sys
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "dbb"))
    from synth import Errors, circle_pair  # the test suite's generator

    from dbbkit.dbb.analyze import analyze
    truth = Errors(ox_mm=0.003, oy_mm=-0.002, kx=20e-6, ky=-10e-6, alpha_rad=30e-6,
                   tau_x_s=0.0012, tau_y_s=0.001, backlash_x_mm=0.004, backlash_y_mm=0.002,
                   spike_x_mm=0.003, spike_y_mm=0.002, cyclic_x_mm=0.0005, noise_mm=2e-4)
    worst: dict[str, float] = {}
    print(f"\n{'R mm':>6}{'F':>6}{'seed':>5}  errors against truth")
    for r, f, ts in [(50, 1000, 0.002), (50, 3000, 0.001), (50, 5000, 0.001), (50, 8000, 0.001),
                     (150, 1000, 0.004), (150, 3000, 0.002), (150, 8000, 0.001)]:
        for seed in (0, 7):
            d = analyze(circle_pair(r, f, truth, sample_period_s=ts, seed=seed,
                                    start_deg=13 * seed)).diagnosis
            err = {"backlash_um": max(abs(d["backlash_um"]["x"] - 4), abs(d["backlash_um"]["y"] - 2)),
                   "servo_mismatch_ms": abs(d["servo_mismatch_ms"] - 0.2),
                   "squareness_percent": abs(d["squareness_urad"] - 30) / 30 * 100,
                   "scale_mismatch_percent": abs(d["scale_mismatch_ppm"] - 30) / 30 * 100,
                   "center_offset_um": max(abs(d["center_offset_um"]["x"] - 3),
                                           abs(d["center_offset_um"]["y"] + 2)),
                   "reversal_spike_x_percent": abs(d["reversal_spike_um"]["x"] - 3) / 3 * 100,
                   "cyclic_x_percent": abs(d["cyclic_error_um"]["x"] - 0.5) / 0.5 * 100}
            print(f"{r:>6}{f:>6}{seed:>5}  " + ", ".join(f"{k} {v:.3f}" for k, v in err.items()))
            for k, v in err.items():
                worst[k] = max(worst.get(k, 0.0), v)
    print("worst: " + ", ".join(f"{k} {v:.3f}" for k, v in worst.items()))
    return {f"worst_{k}": round(v, 4) for k, v in worst.items()}


def _synth():
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "dbb"))
    import synth  # the test suite's generator
    return synth


def short_circle_logs(n_logs: int = 16) -> list:
    """``n_logs`` 6 000-sample circle logs (R 50, F 4000, 1 kHz, 30 deg overshoot arcs),
    both directions, with combined injected errors, noise and a 1 um encoder quantum."""
    s = _synth()
    logs = []
    for i in range(n_logs):
        err = s.Errors(ox_mm=0.002 * (i % 3), oy_mm=-0.001, kx=10e-6 * (i % 4), ky=-5e-6,
                       alpha_rad=20e-6, tau_x_s=0.0011 + 1e-4 * (i % 2), tau_y_s=0.001,
                       backlash_x_mm=0.003, backlash_y_mm=0.002, spike_x_mm=0.002,
                       spike_y_mm=0.0015, cyclic_x_mm=0.0004, noise_mm=3e-4, quantum_mm=1e-3)
        logs.append(s.circle_log(50.0, 4000.0, "ccw" if i % 2 == 0 else "cw", err,
                                 overshoot_deg=30.0, seed=i, start_deg=11.0 * i,
                                 feedback="encoder"))
    return logs


def _cpu_best(fn, repeat: int = 3) -> float:
    best = np.inf
    for _ in range(repeat):
        c0 = time.process_time()
        fn()
        best = min(best, time.process_time() - c0)
    return best


def _cpu_stages(log, sink: dict[str, float]) -> None:
    """Add the CPU seconds of each stage of one analysis to ``sink`` (the stages of
    ``analyze_details(timings=...)``, its clock switched to CPU time)."""
    import dbbkit.dbb.analyze as an
    clock = getattr(an, "_Clock", None)
    if clock is None:  # (the stage clock moved: wall seconds then)
        an.analyze_details([log], timings=sink)
        return

    class CpuClock(clock):
        """The analysis' stage clock on process CPU time."""

        def __init__(self, sink):
            super().__init__(sink)
            self._now = time.process_time
            self.t = self._now()
    try:
        an._Clock = CpuClock
        an.analyze_details([log], timings=sink)
    finally:
        an._Clock = clock


def short_logs(sample_dir: str = "sample_logs") -> dict[str, float]:
    """Analyses per CPU second of short logs, one job, one BLAS thread, best of three passes
    after a warm-up; baseline: a bare Parquet read of the same logs."""
    import glob

    import pyarrow.parquet as pq

    from dbbkit import read_log, write_log
    from dbbkit._blas import single_threaded_blas
    from dbbkit._pages import reuse_freed_memory  # as every dbbkit command runs
    from dbbkit.dbb.analyze import analyze
    out: dict[str, float] = {}
    logs = short_circle_logs()
    with tempfile.TemporaryDirectory() as tmp, single_threaded_blas(), reuse_freed_memory():
        files = []
        for i, lg in enumerate(logs):
            files.append(Path(tmp) / f"short{i}.parquet")
            write_log(lg, files[-1])
        logs = [read_log(f) for f in files]
        analyze(logs[0])
        n = len(logs)
        best = _cpu_best(lambda: [analyze(lg) for lg in logs])
        [pq.read_table(f) for f in files]
        base = _cpu_best(lambda: [pq.read_table(f) for f in files])
        full = _cpu_best(lambda: [analyze(read_log(f)) for f in files])
        # where an analysis spends it: CPU seconds per stage (analyze_details' stages,
        # each stage's wall lap replaced by the CPU time of the same span), the least of
        # three passes per stage
        split: dict[str, float] = {}
        for _ in range(3):
            one: dict[str, float] = {}
            for lg in logs:
                _cpu_stages(lg, one)
            split = {k: min(v, split.get(k, np.inf)) for k, v in one.items()}
    samples = sum(lg.n_samples for lg in logs) / n
    rate = n / best
    print(f"\nshort logs: {n} synthetic circle logs of {samples:.0f} samples (R 50, F 4000, "
          f"1 kHz), jobs 1, one BLAS thread, CPU time:")
    print(f"  analysis            {best / n * 1e3:7.2f} ms per log  {rate:7.1f} per s  "
          f"(target >= 50 per s: {'ok' if rate >= 50 else 'MISS'})")
    print(f"  read + analysis     {full / n * 1e3:7.2f} ms per log  {n / full:7.1f} per s")
    print(f"  baseline: bare read {base / n * 1e3:7.2f} ms per log; analysis = "
          f"{best / base:.0f}x the bare read")
    print("  split (analyze_details, CPU ms per log, least of 3 passes per stage): " +
          ", ".join(f"{k} {v / n * 1e3:.2f}" for k, v in split.items()))
    out.update({"short_log_samples": round(samples), "short_log_analyses_per_s": round(rate, 2),
                "short_log_cpu_seconds_per_analysis": round(best / n, 5),
                "short_log_read_and_analyses_per_s": round(n / full, 2),
                "short_log_bare_read_cpu_seconds": round(base / n, 6),
                "short_log_analysis_ratio_vs_bare_read": round(best / base, 1)})
    out.update({f"short_log_{k}_cpu_seconds": round(v / n, 6) for k, v in split.items()})
    paths = sorted(glob.glob(os.path.join(sample_dir, "*_P-VFF.pmc")))
    if not paths:
        print(f"recorded short logs skipped: no *_P-VFF.pmc in {sample_dir}")
        return out
    recorded = [read_log(p) for p in paths]
    with tempfile.TemporaryDirectory() as tmp, single_threaded_blas(), reuse_freed_memory():
        rec_files = []
        for i, lg in enumerate(recorded):
            rec_files.append(Path(tmp) / f"recorded{i}.parquet")
            write_log(lg, rec_files[-1])
        analyze(recorded[0])
        best = _cpu_best(lambda: [analyze(lg) for lg in recorded])
        [pq.read_table(f) for f in rec_files]
        rec_base = _cpu_best(lambda: [pq.read_table(f) for f in rec_files])
    n = len(recorded)
    samples = sum(lg.n_samples for lg in recorded) / n
    print(f"recorded: {n} sample-log circles (~{samples:.0f} samples each): "
          f"{best / n * 1e3:.1f} ms CPU per analysis, {n / best:.1f} per s; baseline: bare "
          f"Parquet read of the same logs {rec_base / n * 1e3:.2f} ms: an analysis is "
          f"{best / rec_base:.0f}x that")
    out.update({"short_logs": n, "recorded_log_samples": round(samples),
                "recorded_log_cpu_seconds_per_analysis": round(best / n, 5),
                "recorded_log_analyses_per_s": round(n / best, 2),
                "recorded_log_bare_read_cpu_seconds": round(rec_base / n, 6),
                "recorded_log_analysis_ratio_vs_bare_read": round(best / rec_base, 1)})
    return out


_CHILD = r"""
import sys, time, json
t0 = time.perf_counter()
from dbbkit.cli import main
main(["analyze", sys.argv[1], "--json", sys.argv[2], "--force"])
t1 = time.perf_counter()
# what the one analysis of a CLI process loaded
heavy = [m for m in ("pandas", "scipy.optimize", "scipy.ndimage", "scipy.fft",
                     "scipy.spatial", "scipy.sparse", "scipy.linalg", "matplotlib", "numba",
                     "jinja2", "h5py", "pyarrow.dataset") if m in sys.modules]
main(["analyze", sys.argv[1], "--json", sys.argv[2], "--force"])
t2 = time.perf_counter()
print(json.dumps({"cold": t1 - t0, "warm": t2 - t1, "heavy": heavy}))
"""


#: the children's bytecode cache, set by :func:`whole_process`: with it every module
#: (dbbkit's, numpy's, pyarrow's) is compiled once, by the warm-up, and then loaded as
#: bytecode, as an installed package is; without it a tree without ``__pycache__`` under
#: PYTHONDONTWRITEBYTECODE compiles dbbkit's sources in every process
_PYCACHE: dict[str, str] = {}


def _child_env(bytecode: bool = True) -> dict[str, str]:
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    if bytecode and _PYCACHE:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        env["PYTHONPYCACHEPREFIX"] = _PYCACHE["dir"]
    return env


def _child_times(cmd: list[str], bytecode: bool = True) -> tuple[float, float, str]:
    """Wall and CPU seconds (user + sys, children) of one fresh process, and its stdout."""
    r0 = os.times()
    t0 = time.perf_counter()
    out = subprocess.run(cmd, capture_output=True, text=True, check=True,
                         env=_child_env(bytecode)).stdout
    wall = time.perf_counter() - t0
    r1 = os.times()
    cpu = (r1.children_user - r0.children_user) + (r1.children_system - r0.children_system)
    return wall, cpu, out


def whole_process(path: Path, tmp: str) -> dict[str, float]:
    """``dbbkit analyze`` in a fresh process against a bare Parquet read in a fresh process."""
    out_json = Path(tmp) / "whole.json"
    analyze_cmd = [sys.executable, "-m", "dbbkit", "analyze", str(path), "--json",
                   str(out_json), "--force"]
    bare_cmd = [sys.executable, "-c", "import sys, pyarrow.parquet as pq; "
                "pq.read_table(sys.argv[1])", str(path)]
    # read_table goes through pyarrow.dataset, which imports pandas (~0.3 s of the bare
    # read); ParquetFile.read decodes the same columns without either: the leaner baseline
    lean_cmd = [sys.executable, "-c", "import sys, pyarrow.parquet as pq; "
                "pq.ParquetFile(sys.argv[1]).read()", str(path)]
    empty_cmd = [sys.executable, "-c", "pass"]
    _PYCACHE["dir"] = str(Path(tmp) / "pycache")
    _child_times(bare_cmd)
    _child_times(analyze_cmd)  # warm-up (page cache, bytecode of every module)
    runs: dict[str, list[tuple[float, float]]] = {"analyze": [], "bare": [], "lean": [],
                                                  "empty": []}
    for _ in range(3):
        for name, cmd in (("analyze", analyze_cmd), ("bare", bare_cmd), ("lean", lean_cmd),
                          ("empty", empty_cmd)):
            w, c, _ = _child_times(cmd)
            runs[name].append((w, c))
    best = {k: (min(w for w, _ in v), min(c for _, c in v)) for k, v in runs.items()}
    _, _, txt = _child_times([sys.executable, "-c", _CHILD, str(path), str(out_json)])
    split = json.loads(txt.strip().splitlines()[-1])
    aw, ac = best["analyze"]
    bw, bc = best["bare"]
    lw, lc = best["lean"]
    ew = best["empty"][0]
    startup = ew
    imports = max(0.0, split["cold"] - split["warm"])
    print(f"\nwhole process, {path.stat().st_size / 1e6:.1f} MB Parquet (best of 3, fresh "
          f"processes):")
    print(f"  dbbkit analyze --json     {aw:6.2f} s wall  {ac:6.2f} s CPU")
    print(f"  baseline: bare read       {bw:6.2f} s wall  {bc:6.2f} s CPU   "
          f"(python -c 'pyarrow.parquet.read_table(...)')")
    print(f"  ratio to the bare read    {aw / bw:6.2f}x wall {ac / bc:6.2f}x CPU   "
          f"(target <= 2x: {'ok' if aw / bw <= 2 else 'MISS'})")
    print(f"  leaner baseline           {lw:6.2f} s wall  {lc:6.2f} s CPU   "
          f"(python -c 'pyarrow.parquet.ParquetFile(...).read()': no pyarrow.dataset, "
          f"no pandas import)")
    print(f"  ratio to the leaner read  {aw / lw:6.2f}x wall {ac / lc:6.2f}x CPU")
    print(f"  split: interpreter start {startup:.2f} s, imports + first-call warm-up "
          f"{imports:.2f} s, analysis (second run in the same process) {split['warm']:.2f} s")
    print(f"  heavy packages loaded: {', '.join(split['heavy']) or 'none'}")
    # what compiling dbbkit's sources adds to every process when nothing caches bytecode
    # (PYTHONDONTWRITEBYTECODE set, no __pycache__ in the tree: the development setup)
    imp = [sys.executable, "-c", "import dbbkit.cli, dbbkit.dbb.analyze, "
           "dbbkit.log.registry, dbbkit.report.text, dbbkit.log.formats.parquet"]
    env_src = _child_env(False)
    env_src["PYTHONDONTWRITEBYTECODE"] = "1"
    src_cpu, pyc_cpu = [], []
    for _ in range(3):
        r0 = os.times()
        subprocess.run(imp, check=True, env=env_src)
        r1 = os.times()
        src_cpu.append(r1.children_user + r1.children_system - r0.children_user
                       - r0.children_system)
        pyc_cpu.append(_child_times(imp)[1])
    compile_cpu = max(0.0, min(src_cpu) - min(pyc_cpu))
    print(f"  every module loads bytecode (a cache the warm-up filled, as an installed package "
          f"has); compiling dbbkit's sources in every process instead (PYTHONDONTWRITEBYTECODE, "
          f"no __pycache__) adds {compile_cpu:.2f} s CPU")
    costs = {}
    for mod in split["heavy"]:
        code = (f"import numpy, time; t = time.perf_counter(); import {mod}; "
                f"print(time.perf_counter() - t)")
        costs[mod] = min(float(_child_times([sys.executable, "-c", code])[2]) for _ in range(2))
    if costs:
        print("  their import cost (after numpy, fresh process): " +
              ", ".join(f"{m} {c:.2f} s" for m, c in costs.items()))
    fig = {"whole_process_seconds": round(aw, 3), "whole_process_cpu_seconds": round(ac, 3),
           "bare_read_process_seconds": round(bw, 3),
           "bare_read_process_cpu_seconds": round(bc, 3),
           "whole_process_ratio_vs_bare_read": round(aw / bw, 3),
           "whole_process_cpu_ratio_vs_bare_read": round(ac / bc, 3),
           "lean_read_process_seconds": round(lw, 3),
           "lean_read_process_cpu_seconds": round(lc, 3),
           "whole_process_ratio_vs_lean_read": round(aw / lw, 3),
           "whole_process_cpu_ratio_vs_lean_read": round(ac / lc, 3),
           "interpreter_start_seconds": round(startup, 3),
           "imports_and_warmup_seconds": round(imports, 3),
           "in_process_analysis_seconds": round(split["warm"], 3),
           "source_compile_cpu_seconds": round(compile_cpu, 3)}
    fig.update({f"import_{m.replace('.', '_')}_seconds": round(c, 3) for m, c in costs.items()})
    return fig


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=1_000_000)
    ap.add_argument("--csv", action="store_true", help="also time the dbbkit CSV reader")
    ap.add_argument("--accuracy", action="store_true",
                    help="also sweep the synthetic truth cases (worst errors)")
    ap.add_argument("--sample-dir", default="sample_logs",
                    help="recorded logs for the short-log section (skipped when missing)")
    args = ap.parse_args()
    from dbbkit.log.registry import write_log
    import dbbkit.dbb.analyze  # noqa: F401  (import time is not analysis time)
    import scipy.optimize  # noqa: F401
    import scipy.spatial  # noqa: F401
    log = make_log(args.samples)
    figures: dict[str, float] = {"samples": float(log.n_samples)}
    with tempfile.TemporaryDirectory() as tmp:
        formats = [("parquet", Path(tmp) / "bench.parquet")]
        if args.csv:
            formats.append(("csv", Path(tmp) / "bench.csv"))
        for name, p in formats:
            write_log(log, p)
            run(p)  # warm-up (page cache, lazy imports)
            stages, result = min((run(p) for _ in range(3)), key=lambda sr: sr[0]["total"])
            print(f"\n{name}: {log.n_samples} samples, {p.stat().st_size / 1e6:.1f} MB")
            print(f"{'stage':<12}{'seconds':>10}")
            for k, v in stages.items():
                print(f"{k:<12}{v:>10.3f}")
            ratio = (stages["total"] - stages["read"]) / stages["read"]
            print(f"baseline: the read stage; analysis after it = {ratio:.1f}x the read")
            figures[f"{name}_analysis_ratio_vs_read"] = round(ratio, 2)
            for k, v in stages.items():
                figures[f"{name}_{k}_seconds"] = round(v, 4)
            figures[f"{name}_rows_per_s"] = round(log.n_samples / stages["total"])
            if name == "parquet":
                figures.update(whole_process(p, tmp))
    circ = result["circle"]
    dg = result["diagnosis"]
    print(f"\nG_lsc {circ['G_lsc_um']['ccw']:.3f} um, G_mz {circ['G_mz_um']['ccw']:.3f} um, "
          f"backlash x {dg['backlash_um']['x']:.3f} um (injected 3.0), "
          f"y {dg['backlash_um']['y']:.3f} um (injected 2.0), centre "
          f"{dg['center_offset_um']['x']:.3f}, {dg['center_offset_um']['y']:.3f} um "
          f"(injected 2, -1)")
    figures.update(short_logs(args.sample_dir))
    if args.accuracy:
        figures.update(accuracy())
    load = os.getloadavg()[0]
    print(f"\nload average at the end: {load:.2f} on {os.cpu_count()} cores (shared machine: "
          f"read the ratios and the CPU figures)")
    figures["load_average"] = round(load, 2)
    print(json.dumps({"benchmark": "analyze", "figures": figures}))


if __name__ == "__main__":
    main()
