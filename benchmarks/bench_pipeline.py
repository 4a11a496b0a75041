"""The main job (``dbbkit pipeline sample_logs``): wall time per stage and file reads per input.

Runs :func:`dbbkit.pipeline.run_pipeline` on ``sample_logs/`` into a temporary folder (timed,
as the CLI runs it), then once more with the report's worker pool made serial (same tasks,
same files) and every way dbbkit opens a file for reading counted per path
(``open``/``io.open`` -- which
``Path.read_bytes``/``read_text`` use --, ``pyarrow.OSFile``/``memory_map``, ``h5py.File``).
A *read* is one opening of the file for reading, whatever part of it is read (a 64 KiB
sniff counts as one, like a whole parse or a hash).

Stages are timed from the pipeline's progress lines (read, identify, design, replay,
report). The baseline, measured in the same process, is analysing every sample log once
(no figures, no replay); ``ratio_vs_analyze_all`` is the main job's time over it. A second
baseline is the same report rendered from the job's files alone (``render_report(paths)``,
reading and hashing every log, identifying again, reading the replay folder back):
``report_from_memory_ratio_vs_from_files`` is what the hand-over saves. BLAS runs
single-threaded, as in the CLI.

Usage::

    python benchmarks/bench_pipeline.py [--jobs N]

Prints a table, then one JSON line ``{"benchmark": "pipeline", "figures": {...}}``.
"""
from __future__ import annotations

import argparse
import builtins
import contextlib
import io
import json
import statistics
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_logs"


class ReadCounter:
    """Counts openings for reading per resolved path while active (this process only:
    the counted run is made serial, see :func:`_serial`)."""

    def __init__(self) -> None:
        self.counts: Counter[str] = Counter()
        self._undo: list = []

    def _note(self, path, mode="r") -> None:
        if isinstance(path, int) or any(c in str(mode) for c in "wax+"):
            return
        try:
            self.counts[str(Path(path).resolve())] += 1
        except (TypeError, ValueError, OSError):
            pass

    def _wrap(self, owner, name, mode_arg: int | None = 1) -> None:
        orig = getattr(owner, name)
        counter = self

        def wrapped(*args, **kw):
            path = args[0] if args else kw.get("file") or kw.get("path")
            mode = (args[mode_arg] if mode_arg is not None and len(args) > mode_arg
                    else kw.get("mode", "r"))
            counter._note(path, mode)
            return orig(*args, **kw)

        setattr(owner, name, wrapped)
        self._undo.append((owner, name, orig))

    def __enter__(self) -> "ReadCounter":
        self._wrap(builtins, "open")
        self._wrap(io, "open")
        import pyarrow as pa
        self._wrap(pa, "OSFile")
        self._wrap(pa, "memory_map")
        try:
            import h5py
            self._wrap(h5py, "File")
        except ImportError:
            pass
        return self

    def __exit__(self, *exc) -> None:
        for owner, name, orig in reversed(self._undo):
            setattr(owner, name, orig)


@contextlib.contextmanager
def _serial():
    """The report's task pool replaced by in-process execution (same tasks, same files),
    so that every opening happens in this process and is counted."""
    from dbbkit.report import parallel

    @contextlib.contextmanager
    def inline(jobs, n_tasks):
        yield parallel.Inline()

    orig = parallel.executor
    parallel.executor = inline
    try:
        yield
    finally:
        parallel.executor = orig


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args(argv)
    from dbbkit._blas import single_threaded_blas
    from dbbkit.dbb.analyze import analyze
    from dbbkit.pipeline import discover_logs, run_pipeline
    figures: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp, single_threaded_blas():
        tmp = Path(tmp)
        logs, _ = discover_logs(SAMPLES)  # warm-up: imports, numba, page cache
        t0 = time.perf_counter()
        for lg in logs:
            analyze(lg)
        base = time.perf_counter() - t0
        figures["baseline_analyze_all_seconds"] = base
        marks: list[tuple[str, float]] = []

        def progress(line: str) -> None:
            marks.append((line.split()[0], time.perf_counter()))

        t0 = time.perf_counter()
        run_pipeline(SAMPLES, tmp / "out", jobs=args.jobs, progress=progress)
        total = time.perf_counter() - t0
        # the same report from the files alone (every log read, hashed and the machine
        # identified again, the replay folder read back): what the job did before it
        # handed its objects over
        from dbbkit.report.html import render_report
        out = tmp / "out"
        t1 = time.perf_counter()
        render_report([SAMPLES, out / "profile.json", out / "design.json", out / "replay"],
                      tmp / "from_files.html")
        figures["report_from_files_seconds"] = time.perf_counter() - t1
        with _serial(), ReadCounter() as rc:  # the same job again, serial, counting reads
            run_pipeline(SAMPLES, tmp / "counted", jobs=1)
    figures["main_job_seconds"] = total
    figures["ratio_vs_analyze_all"] = total / base
    prev = t0
    stages = []
    for word, t in marks:
        name = {"read": "read", "identified": "identify", "designed": "design",
                "replayed": "replay", "no": "replay", "wrote": "report"}.get(word, word)
        stages.append((name, t - prev))
        figures[f"stage_{name}_seconds"] = t - prev
        prev = t
    samples = sorted(str(p.resolve()) for p in SAMPLES.iterdir() if p.is_file())
    per_input = [rc.counts.get(p, 0) for p in samples]
    out_root = str((tmp / "counted").resolve())  # gone now; the path string stays
    written = {p: n for p, n in rc.counts.items() if p.startswith(out_root)}
    figures["report_from_memory_ratio_vs_from_files"] = (
        figures["stage_report_seconds"] / figures["report_from_files_seconds"])
    figures["sample_files"] = len(samples)
    figures["reads_per_input_median"] = statistics.median(per_input)
    figures["reads_per_input_max"] = max(per_input)
    figures["reads_of_inputs_total"] = sum(per_input)
    figures["reads_of_own_outputs_total"] = sum(written.values())
    print(f"{'stage':<12}{'seconds':>10}")
    for name, sec in stages:
        print(f"{name:<12}{sec:>10.2f}")
    print(f"{'total':<12}{total:>10.2f}   ({total / base:.2f}x analysing every sample log "
          f"once: {base:.2f} s)")
    print(f"report from memory {figures['stage_report_seconds']:.2f} s vs the same report "
          f"from the files {figures['report_from_files_seconds']:.2f} s: "
          f"{figures['report_from_memory_ratio_vs_from_files']:.2f}x")
    print(f"file reads per input ({len(samples)} files in sample_logs/): median "
          f"{figures['reads_per_input_median']:g}, max {figures['reads_per_input_max']:g}, "
          f"total {figures['reads_of_inputs_total']:g}")
    print(f"reads of files the job itself wrote (profile, design, replay/): "
          f"{figures['reads_of_own_outputs_total']:g}")
    for p, n in sorted(written.items(), key=lambda kv: -kv[1])[:4]:
        print(f"  {n:>3}  {Path(p).relative_to(out_root)}")
    print("most-read inputs:")
    worst = sorted(zip(per_input, samples), reverse=True)[:3]
    for n, p in worst:
        print(f"  {n:>3}  {Path(p).name}")
    print(json.dumps({"benchmark": "pipeline",
                      "figures": {k: round(v, 3) for k, v in figures.items()}}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
