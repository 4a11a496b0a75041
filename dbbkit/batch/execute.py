"""Running the analysis of many entries: in-process, on a local process pool, or on
a Dask cluster.

A *task* is a plain dict ``{"id", "kind", "files": [{"rel", "path", "format"}],
"report"}`` (``kind`` is ``"log"`` or ``"pair"``; ``report`` is the per-log HTML
page to write, or None; an optional ``analysis`` holds a result computed
elsewhere, so only the report is rendered). :func:`run_task` reads the files, hashes them, analyses them with the
analysis function and returns a plain, JSON-ready *record*; every failure is
caught and becomes the record's ``error`` (stage ``read`` or ``analyze``), so
one bad file never stops the others (a file whose worker process dies too:
:func:`run_local`); a per-log report that cannot be rendered
is a ``report_error`` (a warning: the numbers stand without the page).

Local runs use :class:`concurrent.futures.ProcessPoolExecutor` with a per-worker
initializer (imports the readers and the analysis once, keeps the analysis
function in a global) and chunks of several tasks per submission, so the
per-file scheduling overhead stays far below the analysis time. Dask runs ship
the file *bytes* with the task (no shared file system needed); the worker
writes them to a private temporary file, which is how the same code runs on a
remote machine. Records never contain absolute or temporary paths, so a Dask
run gives exactly the records of a local run.
"""
from __future__ import annotations

import multiprocessing
import os
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import replace
from pathlib import Path
from typing import Any

from dbbkit._blas import single_threaded_blas
from dbbkit.batch.checks import stable
from dbbkit.dbb.result import CircleAnalysis, PathAnalysis
from dbbkit.errors import DbbkitError, UsageError
from dbbkit.log.registry import formats

AnalysisFn = Callable[[list], dict]

_ANALYSIS: AnalysisFn | None = None
#: Seconds to wait for a Dask scheduler before giving up.
DASK_CONNECT_TIMEOUT_S = 10.0


def default_analysis(logs: list, *, allow_partial_arc: bool = False) -> Any:
    """The real analysis: :func:`dbbkit.dbb.analyze.analyze`.

    Parameters
    ----------
    logs : list of ServoLog
        One entry's logs (one log, or both directions of a circle).
    allow_partial_arc : bool
        Evaluate circles of less than one revolution (flagged).

    Returns
    -------
    CircleAnalysis or PathAnalysis
        The result; :func:`run_task` keeps its ``to_json()`` (DESIGN.md "JSON results").
    """
    from dbbkit.dbb.analyze import analyze
    return analyze(logs, allow_partial_arc=allow_partial_arc)


def _error(stage: str, exc: BaseException, rel: str | None) -> dict[str, str]:
    if isinstance(exc, DbbkitError):
        if rel is not None:
            exc.path = rel  # relative, never a temporary or absolute path
        return {"stage": stage, "type": type(exc).__name__, "message": str(exc)}
    where = f"{rel}: " if rel else ""
    return {"stage": stage, "type": type(exc).__name__,
            "message": f"{where}internal error in {stage}: {type(exc).__name__}: {exc}"}


def _read_file(spec: dict[str, Any], tmpdir: Path | None):
    """(log, sha256 hex, size) of one task file; bytes come from ``spec['data']`` on Dask.

    The SHA-256 is the one :func:`~dbbkit.log.registry.read_log` computes while reading
    (the file is not read a second time to hash it).
    """
    from dbbkit.log.registry import read_log
    data = spec.get("data")
    if data is None:
        path = Path(spec["path"])
        try:
            size = path.stat().st_size
        except OSError as exc:
            raise DbbkitError(f"cannot read: {exc.strerror or exc}", path=spec["rel"]) from None
    else:
        assert tmpdir is not None
        path = tmpdir / Path(spec["rel"]).name
        path.write_bytes(data)
        size = len(data)
    log = read_log(path, format=spec.get("format"))
    return log, log.sha256, size


def run_task(task: dict[str, Any], analysis: AnalysisFn | None = None) -> dict[str, Any]:
    """Read, hash and analyse one task; never raises for bad input (see module docstring).

    Parameters
    ----------
    task : dict
        ``{"id", "kind", "files": [{"rel", "path" or "data", "format"}], "report",
        "report_rel", "force"}`` and optionally ``analysis`` (computed elsewhere).
    analysis : callable, optional
        The analysis function (default: the worker's, else :func:`default_analysis`).

    Returns
    -------
    dict
        ``{"id", "kind", "paths", "sha256", "bytes", "formats", "samples", "metadata",
        "warnings", "analysis", "error", "report", "seconds"}``; ``analysis`` is the
        result object (log paths relative), or the stable JSON dict an injected analysis
        returned, None when ``error`` is set. ``seconds`` is the wall time [s] (kept out
        of results.json).
    """
    fn = analysis or _ANALYSIS or default_analysis
    t0 = time.perf_counter()
    rec: dict[str, Any] = {"id": task["id"], "kind": task["kind"],
                           "paths": [f["rel"] for f in task["files"]], "sha256": [],
                           "bytes": [], "formats": [], "samples": [], "metadata": [],
                           "warnings": [], "analysis": None, "error": None, "report": None}
    logs = []
    tmp = tempfile.TemporaryDirectory(prefix="dbbkit-batch-") \
        if any("data" in f for f in task["files"]) else None
    try:
        for spec in task["files"]:
            try:
                log, digest, size = _read_file(spec, Path(tmp.name) if tmp else None)
            except Exception as exc:  # noqa: BLE001 -- reported, never fatal
                rec["error"] = _error("read", exc, spec["rel"])
                return rec
            logs.append(log)
            rec["sha256"].append(digest)
            rec["bytes"].append(size)
            rec["formats"].append(log.source_format)
            rec["samples"].append(log.n_samples)
            rec["metadata"].append(stable(log.metadata.to_mapping()))
            rec["warnings"].extend(f"{spec['rel']}: {w}" for w in log.warnings)
        rel0 = "+".join(rec["paths"])
        try:
            result = task["analysis"] if task.get("analysis") is not None else fn(logs)
        except Exception as exc:  # noqa: BLE001
            rec["error"] = _error("analyze", exc, rel0)
            return rec
        if not (isinstance(result, (CircleAnalysis, PathAnalysis)) or isinstance(result, dict)):
            rec["error"] = _error("analyze", TypeError(
                f"analysis returned {type(result).__name__}, not dict"), rel0)
            return rec
        # relative paths only (relocatable, Dask)
        rec["analysis"] = _with_log_paths(result, rec["paths"])
        if task.get("report"):
            try:
                _write_report(task, logs, rec["analysis"], rec["sha256"])
                rec["report"] = task["report_rel"]
            except Exception as exc:  # noqa: BLE001 -- the numbers stand without the page
                rec["report_error"] = _error("report", exc, rel0)["message"]
        return rec
    finally:
        if tmp is not None:
            tmp.cleanup()
        rec["seconds"] = time.perf_counter() - t0


def _with_log_paths(analysis: Any, paths: Sequence[str]) -> Any:
    """``analysis`` with its ``logs[].path`` replaced by ``paths``, in order.

    A result object stays an object (:func:`dataclasses.replace` of its log entries); a
    mapping (an injected analysis function's) becomes a stable JSON dict.
    """
    if isinstance(analysis, (CircleAnalysis, PathAnalysis)):
        logs = tuple(replace(e, path=paths[i]) if i < len(paths) else e
                     for i, e in enumerate(analysis.logs))
        return replace(analysis, logs=logs)
    result = dict(analysis)
    if isinstance(result.get("logs"), list):
        result["logs"] = [{**entry, "path": rel} if isinstance(entry, dict) else entry
                          for entry, rel in zip(result["logs"], paths)]
    return stable(result)


def _write_report(task: dict[str, Any], logs: list, analysis: Any, sha256: list[str]) -> None:
    """The per-log HTML page (see :func:`dbbkit.batch.reports.write_log_report`).

    The report gets the analysis with the logs' real paths and hashes, so that it
    recognises the logs as analysed and does not analyse them again.
    """
    from dbbkit.batch.reports import write_log_report
    files = task["files"]
    if isinstance(analysis, (CircleAnalysis, PathAnalysis)):
        analysis = replace(analysis, logs=tuple(
            replace(e, path=files[i]["path"], sha256=sha256[i]) if i < len(files) else e
            for i, e in enumerate(analysis.logs)))
    else:
        given = analysis.get("logs") if isinstance(analysis.get("logs"), list) else []
        entries = [{**(given[i] if i < len(given) and isinstance(given[i], dict) else {}),
                    "path": f["path"], "sha256": sha256[i]} for i, f in enumerate(files)]
        analysis = {**analysis, "logs": entries}
    write_log_report([f["path"] for f in files], logs, analysis, Path(task["report"]),
                     force=bool(task.get("force")),
                     entry={"id": task["id"], "paths": [f["rel"] for f in task["files"]]})


def run_chunk(tasks: Sequence[dict[str, Any]], analysis: AnalysisFn | None = None
              ) -> list[dict[str, Any]]:
    """:func:`run_task` over a chunk (one submission to a pool or cluster), one BLAS thread.

    Parameters
    ----------
    tasks : sequence of dict
        The chunk's tasks.
    analysis : callable, optional
        As :func:`run_task`.

    Returns
    -------
    list of dict
        The records, in the order of ``tasks``.
    """
    with single_threaded_blas():
        return [run_task(t, analysis) for t in tasks]


def _init_worker(analysis: AnalysisFn | None) -> None:
    """Per-worker set-up: keep the analysis function, import readers and analysis once."""
    global _ANALYSIS
    _ANALYSIS = analysis
    formats()
    if analysis is None or analysis is default_analysis:
        import dbbkit.dbb.analyze  # noqa: F401  (warm the worker before its first task)


def chunk_size(n_tasks: int, workers: int) -> int:
    """Tasks per submission: at least 16 chunks per worker (load balance), at most 8 tasks.

    A submission costs about a millisecond (pickling a small dict and the record back),
    a log's analysis typically hundreds: chunks only pay off for many small files, while
    the tail of a large chunk idles the other workers.

    Parameters
    ----------
    n_tasks : int
        Number of tasks.
    workers : int
        Number of worker processes.

    Returns
    -------
    int
        Tasks per chunk, 1 to 8.
    """
    if n_tasks <= 0:
        return 1
    return max(1, min(8, n_tasks // (16 * max(1, workers))))


def _task_bytes(task: dict[str, Any]) -> int:
    total = 0
    for f in task["files"]:
        try:
            total += os.stat(f["path"]).st_size
        except (OSError, KeyError):
            pass
    return total


def chunks(tasks: Sequence[dict[str, Any]], size: int) -> list[list[dict[str, Any]]]:
    """Chunks of ``size`` tasks, largest files first.

    Longest-processing-time-first scheduling: the big logs do not end up alone at the
    tail of the run.

    Parameters
    ----------
    tasks : sequence of dict
        The tasks.
    size : int
        Tasks per chunk.

    Returns
    -------
    list of list of dict
    """
    order = sorted(tasks, key=lambda t: (-_task_bytes(t), t["id"]))
    return [order[i:i + size] for i in range(0, len(order), size)]


def resolve_jobs(jobs: int | None) -> int:
    """``jobs`` checked, defaulting to :func:`os.cpu_count`.

    Parameters
    ----------
    jobs : int or None
        Worker processes asked for.

    Returns
    -------
    int
        At least 1.

    Raises
    ------
    UsageError
        Not a whole number >= 1.
    """
    if jobs is None:
        return max(1, os.cpu_count() or 1)
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise UsageError(f"--jobs must be a whole number >= 1, got {jobs!r}", field="--jobs")
    return jobs


def run_local(tasks: Sequence[dict[str, Any]], *, jobs: int, analysis: AnalysisFn | None
              ) -> Iterator[dict[str, Any]]:
    """Yield a record per task as they finish: in-process for one job, else a process pool.

    Parameters
    ----------
    tasks : sequence of dict
        The tasks (:func:`run_task`).
    jobs : int
        Worker processes.
    analysis : callable or None
        As :func:`run_task` (picklable).

    Yields
    ------
    dict
        A record per task (results pickled back from the workers hold the result objects).

    Notes
    -----
    A worker process that dies (a crash of compiled code, a signal, the system ending it
    for lack of memory) breaks the pool and loses
    the records of every chunk not yet returned. Those tasks run again on a fresh pool of
    one worker, one task per submission, in order; if it breaks too, the first task lost
    is the one that was running: its record is an error of its own (type ``WorkerDied``,
    stage ``analyze``, :data:`WORKER_DIED`) and the rest go back to a pool of full width.
    So one file that kills its worker costs that file only.
    """
    if jobs == 1 or len(tasks) <= 1:
        _init_worker(analysis)
        for t in tasks:
            with single_threaded_blas():
                rec = run_task(t, analysis)
            yield rec
        return
    workers = min(jobs, len(tasks))
    try:
        ctx = multiprocessing.get_context("fork")
    except ValueError:  # not on POSIX
        ctx = multiprocessing.get_context("spawn")
    pending = chunks(tasks, chunk_size(len(tasks), workers))
    while pending:
        lost = yield from _run_pool(pending, workers, ctx, analysis)
        if not lost:
            return
        # A worker died: the culprit is one of the tasks whose chunks did not come back.
        # Those run again on one worker, one task per submission, in order: if the pool
        # breaks again, the first task lost is the one that was running.
        lost = yield from _run_pool([[t] for c in lost for t in c], 1, ctx, analysis)
        if not lost:
            return
        yield _worker_died(lost[0][0])
        rest = [c[0] for c in lost[1:]]  # back to a pool of full width
        pending = chunks(rest, chunk_size(len(rest), workers)) if rest else []


#: what a record says of a task whose worker process ended while it ran
WORKER_DIED = ("the worker process ended abnormally while reading or analysing this file "
               "(a crash of compiled code, a signal, or the system ending it for lack of "
               "memory); the other files were analysed")


def _worker_died(task: dict[str, Any]) -> dict[str, Any]:
    """The record of a task whose worker process died (stage ``analyze``)."""
    rel0 = "+".join(f["rel"] for f in task["files"])
    return {"id": task["id"], "kind": task["kind"], "paths": [f["rel"] for f in task["files"]],
            "sha256": [], "bytes": [], "formats": [], "samples": [], "metadata": [],
            "warnings": [], "analysis": None, "report": None, "seconds": 0.0,
            "error": {"stage": "analyze", "type": "WorkerDied",
                      "message": f"{rel0}: {WORKER_DIED}"}}


def _run_pool(pending: list[list[dict[str, Any]]], workers: int, ctx,
              analysis: AnalysisFn | None):
    """Run the chunks on a fresh pool, yielding each record; return the chunks whose
    records were lost because a worker process died (the pool is then broken), else []."""
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                               initargs=(analysis,))
    lost: list[list[dict[str, Any]]] = []
    try:
        futures = {pool.submit(run_chunk, c): i for i, c in enumerate(pending)}
        waiting = set(futures)
        while waiting:
            done, waiting = wait(waiting, return_when=FIRST_COMPLETED)
            for fut in sorted(done, key=futures.__getitem__):
                try:
                    records = fut.result()
                except BrokenProcessPool:
                    lost.append(futures[fut])
                    continue
                yield from records
    except BaseException:
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True, cancel_futures=True)
    return [pending[i] for i in sorted(lost)]


def _with_bytes(task: dict[str, Any]) -> dict[str, Any]:
    files = []
    for f in task["files"]:
        try:
            data = Path(f["path"]).read_bytes()
        except OSError:
            data = None  # the worker reports it as a read error
        files.append({"rel": f["rel"], "format": f.get("format"),
                      **({"data": data} if data is not None else {"path": f["path"]})})
    return {**task, "files": files, "report": None}


def run_dask(tasks: Sequence[dict[str, Any]], *, address: str, analysis: AnalysisFn | None
             ) -> Iterator[dict[str, Any]]:
    """Yield a record per task, computed on the Dask cluster at ``address``.

    The file bytes travel with the tasks (a bounded number in flight); per-log
    reports are not written by the cluster (the caller renders them locally).

    Parameters
    ----------
    tasks : sequence of dict
        The tasks (:func:`run_task`).
    address : str
        The scheduler's address (``tcp://host:8786``).
    analysis : callable or None
        As :func:`run_task` (picklable).

    Yields
    ------
    dict
        A record per task.

    Raises
    ------
    UsageError
        dask.distributed is not installed, or the scheduler cannot be reached.
    """
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise UsageError("--dask needs the optional dependency dask[distributed]: "
                         "pip install 'dbbkit[dask]'", field="--dask") from None
    try:
        client = Client(address, timeout=f"{DASK_CONNECT_TIMEOUT_S}s", set_as_default=False)
    except Exception as exc:  # noqa: BLE001 -- OSError, TimeoutError, ValueError...
        raise UsageError(f"cannot connect to the Dask scheduler at {address!r}: {exc}",
                         field="--dask") from None
    try:
        nthreads = max(1, sum(client.nthreads().values()))
        pending = chunks(tasks, chunk_size(len(tasks), nthreads))[::-1]  # pop(): largest first
        fn = analysis or default_analysis
        if not pending:
            return
        window = as_completed([client.submit(run_chunk, [_with_bytes(t) for t in pending.pop()],
                                             fn, pure=False)
                               for _ in range(min(2 * nthreads, len(pending)))],
                              loop=client.loop)
        for fut in window:
            records = fut.result()
            fut.release()
            if pending:
                window.add(client.submit(run_chunk, [_with_bytes(t) for t in pending.pop()], fn,
                                         pure=False))
            yield from records
    finally:
        client.close()
