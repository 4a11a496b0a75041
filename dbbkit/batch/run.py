"""``dbbkit batch``: analyse a folder of logs, compare with a baseline.

:func:`run_batch` finds every log under a folder (:mod:`~dbbkit.batch.discover`),
analyses each one in parallel (:mod:`~dbbkit.batch.execute`), analyses each
complete CCW/CW pair of a circle together for the bidirectional ISO 230-4
numbers, groups the logs by machine, test, radius, feed, direction and
controller, compares the checked metrics with a baseline
(:mod:`~dbbkit.batch.checks`, :mod:`~dbbkit.batch.baseline`) and writes, all
atomically: the per-log reports under ``OUTDIR/logs/``, ``OUTDIR/index.html``,
the JUnit XML, the baseline (with ``update_baseline``) and, last,
``OUTDIR/results.json``. Nothing existing is overwritten without ``force``;
the check happens before any work starts.

Exit code (``BatchResult.exit_code``): 2 if any input was bad (after all the
others were processed), else 1 if any metric regressed (not when updating the
baseline), else 0.
"""
from __future__ import annotations

import datetime as _dt
import json
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from dbbkit import __version__
from dbbkit._io import check_writable, write_text
from dbbkit.batch.baseline import (BaselineEntry, baseline_text, is_baseline_file, load_baseline,
                                   match_entries)
from dbbkit.batch.checks import (CHECKED, Comparison, Tolerance, checked_metrics, compare_metrics,
                                 parse_tolerances, stable, stable_float)
from dbbkit.batch.discover import discover_logs
from dbbkit.batch.entry import GROUP_KEYS, BatchEntry
from dbbkit.batch.execute import AnalysisFn, resolve_jobs, run_dask, run_local
from dbbkit.batch.junit import junit_xml
from dbbkit.batch.progress import Progress
from dbbkit.errors import DbbkitError, OutputError, UsageError
from dbbkit.log.testkey import TestKey, pair_directions

RESULTS_VERSION = 1


@dataclass
class BatchResult:
    """What a batch run found. A regression is a value here, not an exception.

    Attributes
    ----------
    root, outdir : Path
        The folder searched and the output folder.
    entries : list of BatchEntry
        One per log (``kind='log'``) and per direction pair (``kind='pair'``), sorted by
        id, holding the analysis as a result object (:class:`~dbbkit.batch.entry.BatchEntry`;
        ``to_json()`` is its ``results.json`` entry; read access ``e["id"]`` as to that
        dict).
    errors : list of dict
        Bad inputs: ``{"entry", "stage", "type", "message"}``.
    comparisons : list of Comparison
        Every checked metric compared with the baseline.
    new, missing : list of str
        Entry ids not in the baseline; baseline ids not found.
    missing_entries : list of dict
        ``{"id", "name", "paths"}`` of the missing baseline entries.
    skipped : list of str
        Files that are not logs.
    warnings : list of str
        What the run noticed (unpaired circles, reports not written...).
    outputs : dict of str to Path
        ``results``, ``index``, ``junit``, ``baseline`` (those written).
    baseline_path : Path or None
        The baseline compared with (or written).
    baseline_updated : bool
        The baseline file was written by this run.
    exit_code : int
        0 ok, 1 a regression, 2 a bad input (module docstring).
    """

    root: Path
    outdir: Path
    entries: list[BatchEntry] = field(default_factory=list)
    errors: list[dict[str, Any]] = field(default_factory=list)
    comparisons: list[Comparison] = field(default_factory=list)
    new: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    missing_entries: list[dict[str, Any]] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    outputs: dict[str, Path] = field(default_factory=dict)
    baseline_path: Path | None = None
    baseline_updated: bool = False
    exit_code: int = 0

    @property
    def regressions(self) -> list[Comparison]:
        """The comparisons with status ``regressed``."""
        return [c for c in self.comparisons if c.status == "regressed"]

    @property
    def improvements(self) -> list[Comparison]:
        """The comparisons with status ``improved``."""
        return [c for c in self.comparisons if c.status == "improved"]

    @property
    def logs(self) -> list[BatchEntry]:
        """The per-log entries (not the pairs)."""
        return [e for e in self.entries if e.kind == "log"]


# ---- naming and grouping ---------------------------------------------------------------
def _num(v: Any) -> str:
    return f"{v:g}" if isinstance(v, (int, float)) else str(v)


def readable_name(metadata: Sequence[Mapping[str, Any]], paths: Sequence[str]) -> str:
    """``machine test R50 F3000 ccw P+VFF`` from the metadata (directions joined for a pair).

    Parameters
    ----------
    metadata : sequence of mapping
        Each log's metadata.
    paths : sequence of str
        The logs' paths (their stems name an entry without metadata).

    Returns
    -------
    str
    """
    md = metadata[0] if metadata else {}
    dirs = "+".join(str(m.get("direction")) for m in metadata if m.get("direction"))
    parts = [md.get("machine"), md.get("test"),
             f"R{_num(md['radius_mm'])}" if md.get("radius_mm") is not None else None,
             f"F{_num(md['feed_mm_min'])}" if md.get("feed_mm_min") is not None else None,
             dirs or None, md.get("controller")]
    parts = [str(p) for p in parts if p]
    return " ".join(parts) if parts else " + ".join(Path(p).stem for p in paths)


def _sort_key(key: Mapping[str, Any]) -> tuple:
    out = []
    for k in GROUP_KEYS:
        v = key.get(k)
        out.append((v is not None, v if isinstance(v, (int, float)) else 0,
                    "" if v is None else str(v)))
    return tuple(out)


def find_pairs(records: Iterable[Mapping[str, Any]]) -> tuple[list[tuple[str, str]], list[str]]:
    """CCW/CW pairs of the same circle (docs/batch.md, "Direction pairs").

    Two successfully read single-direction circle logs form a pair when they sit in the
    same folder and :func:`dbbkit.log.testkey.pair_directions` pairs them (the same rule
    as ``dbbkit analyze`` and the report: equal :class:`~dbbkit.log.testkey.TestKey`, one
    log of each direction). Ambiguous sets are not paired (a warning says so).

    Parameters
    ----------
    records : iterable of mapping
        The task records (:func:`dbbkit.batch.execute.run_task`).

    Returns
    -------
    pairs : list of (ccw id, cw id), sorted
    warnings : list of str
    """
    cands = []
    for r in records:
        if r.get("error") or r["kind"] != "log":
            continue
        if len(_directions(r.get("analysis"))) > 1:  # one log holds both directions
            continue
        cands.append(r)
    pairing = pair_directions([r["metadata"][0] for r in cands],
                              scopes=[str(Path(r["id"]).parent) for r in cands],
                              names=[r["id"] for r in cands])
    pairs = []
    for grp in pairing.groups:
        if len(grp) == 2:
            a, b = (cands[k] for k in grp)
            if a["metadata"][0].get("direction") == "cw":
                a, b = b, a
            pairs.append((a["id"], b["id"]))
    return sorted(pairs), sorted(pairing.warnings)


def _directions(analysis: Any) -> tuple[str, ...]:
    """The directions of a circle analysis (object or mapping); () for anything else."""
    if analysis is None:
        return ()
    if isinstance(analysis, Mapping):
        return tuple((analysis.get("circle") or {}).get("directions") or ())
    circle = getattr(analysis, "circle", None)
    return tuple(circle.directions) if circle is not None else ()


# ---- the run ---------------------------------------------------------------------------
def _require_analysis() -> None:
    """Fail once, before any work, when the analysis module is absent (not per file)."""
    import importlib.util
    try:
        ok = importlib.util.find_spec("dbbkit.dbb.analyze") is not None
    except (ImportError, ValueError):
        ok = False
    if not ok:
        raise DbbkitError("the analysis module dbbkit.dbb.analyze is not installed; "
                          "reinstall dbbkit (pip install -e .)")


def _now_utc() -> str:
    return _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()


def _report_rel(entry_id: str) -> str:
    return f"logs/{entry_id}.html"


def _prepare_outputs(out: Path, *, junit: Path | None, baseline: Path | None,
                     update_baseline: bool, report_rels: Sequence[str], force: bool) -> None:
    """Refuse existing outputs (without ``force``) before any work starts."""
    if out.exists() and not out.is_dir():
        raise OutputError("output folder is a file", path=out)
    if not out.exists():
        parent = out.parent if str(out.parent) else Path(".")
        if not parent.is_dir():
            raise OutputError(f"folder '{parent}' does not exist", path=out)
    else:
        for name in ("results.json", "index.html"):
            check_writable(out / name, force=force)
        for rel in report_rels:
            if (out / rel).exists():
                check_writable(out / rel, force=force)
    if junit is not None:
        if out.resolve() in junit.resolve().parents:  # its folder is made with OUTDIR
            if junit.exists():
                check_writable(junit, force=force)
        else:
            check_writable(junit, force=force)
    if update_baseline and baseline is not None and baseline.exists() and not force \
            and not is_baseline_file(baseline):
        raise OutputError("exists and is not a dbbkit baseline; refusing to replace it "
                          "(pass --force)", path=baseline)


def run_batch(dir: str | os.PathLike, out: str | os.PathLike, *,
              baseline: str | os.PathLike | None = None, update_baseline: bool = False,
              tolerance: str | Iterable[str] | Mapping[str, Any] | None = None,
              junit: str | os.PathLike | None = None, jobs: int | None = None,
              dask: str | None = None, force: bool = False, reports: bool = True,
              pairs: bool = True, progress: bool | None = None,
              analysis: AnalysisFn | None = None, allow_partial_arc: bool = False
              ) -> BatchResult:
    """Analyse every log under ``dir`` and compare with a baseline.

    Parameters
    ----------
    dir : path-like
        Folder searched recursively; logs are recognised by content (any format).
    out : path-like
        Output folder (created): ``results.json``, ``index.html``, ``logs/<path>.html``.
    baseline : path-like, optional
        Baseline file to compare with (or to write with ``update_baseline``).
    update_baseline : bool
        Write ``baseline`` from this run (not when an input was bad). An existing
        baseline is replaced: this flag is the permission; a file there that is not a
        dbbkit baseline still needs ``force``.
    tolerance : str, list of str or mapping, optional
        Overrides of the default tolerances, e.g. ``'contour_um.max=abs:0.5,rel:5%'``
        (:func:`dbbkit.batch.checks.parse_tolerances`).
    junit : path-like, optional
        Also write a JUnit XML file.
    jobs : int, optional
        Worker processes (default :func:`os.cpu_count`); 1 runs in-process.
    dask : str, optional
        Address of a Dask scheduler: run the analysis on that cluster instead.
    force : bool
        Overwrite existing outputs.
    reports : bool
        Write the per-log HTML reports (default True).
    pairs : bool
        Also analyse each CCW/CW pair of a circle together (default True).
    progress : bool, optional
        Progress on stderr (default: on; a bar on a terminal, lines otherwise).
    analysis : callable, optional
        ``f(list[ServoLog]) -> dict`` in place of :func:`dbbkit.dbb.analyze.analyze`
        (must be picklable for processes and Dask: a module-level function).
    allow_partial_arc : bool
        Evaluate circles with less than 360 deg at constant feed (flagged) with the
        default analysis (``dbbkit analyze --allow-partial-arc``).

    Returns
    -------
    BatchResult

    Raises
    ------
    DbbkitError
        Bad options, a missing or malformed baseline, or an output that exists
        (without ``force``): before any analysis starts. Bad *log files* are never
        raised: they are reported in the result (exit code 2).
    """
    root = Path(dir)
    outdir = Path(out)
    njobs = resolve_jobs(jobs)
    overrides = parse_tolerances(tolerance)
    bpath = Path(baseline) if baseline is not None else None
    junit_path = Path(junit) if junit is not None else None
    if update_baseline and bpath is None:
        raise UsageError("--update-baseline needs --baseline FILE (where to write it)",
                         field="--baseline")
    old_baseline: dict[str, BaselineEntry] | None = None
    if bpath is not None and (not update_baseline or bpath.exists()):
        if update_baseline and not is_baseline_file(bpath):
            old_baseline = None
        else:
            old_baseline = load_baseline(bpath)

    if analysis is None:
        _require_analysis()
        if allow_partial_arc:
            import functools
            from dbbkit.batch.execute import default_analysis
            analysis = functools.partial(default_analysis, allow_partial_arc=True)
    elif allow_partial_arc:
        raise UsageError("allow_partial_arc applies to the default analysis; pass it to your "
                         "own analysis function instead", field="allow_partial_arc")
    found = discover_logs(root, exclude=(outdir,))
    report_rels = [_report_rel(f.rel) for f in found.logs] if reports else []
    _prepare_outputs(outdir, junit=junit_path, baseline=bpath, update_baseline=update_baseline,
                     report_rels=report_rels, force=force)
    outdir.mkdir(exist_ok=True)
    if junit_path is not None and outdir.resolve() in junit_path.resolve().parents:
        junit_path.parent.mkdir(parents=True, exist_ok=True)

    result = BatchResult(root=root, outdir=outdir, skipped=list(found.skipped),
                         baseline_path=bpath)
    records: dict[str, dict[str, Any]] = {}
    for f in found.suspect:
        records[f.rel] = {"id": f.rel, "kind": "log", "paths": [f.rel], "sha256": [],
                          "metadata": [{}], "analysis": None, "report": None, "warnings": [],
                          "error": {"stage": "read", "type": "UnknownFormatError",
                                    "message": f"{f.rel}: {f.problem}"}}
    local_reports = reports and dask is None
    tasks = [{"id": f.rel, "kind": "log", "files": [{"rel": f.rel, "path": str(f.path),
                                                     "format": f.format}],
              "report": str(outdir / _report_rel(f.rel)) if local_reports else None,
              "report_rel": _report_rel(f.rel), "force": force} for f in found.logs]

    bar = Progress(len(tasks) + len(found.suspect), enabled=progress)
    for f in found.suspect:
        bar.update(f.rel, "BAD")

    def execute(task_list: list[dict[str, Any]], show: bool) -> Iterable[dict[str, Any]]:
        if dask is not None:
            it = run_dask(task_list, address=dask, analysis=analysis)
        else:
            it = run_local(task_list, jobs=njobs, analysis=analysis)
        for rec in it:
            if show:
                bar.update(rec["id"], "BAD" if rec["error"] else "ok")
            yield rec

    try:
        for rec in execute(tasks, True):
            records[rec["id"]] = rec
        if pairs:
            pair_ids, pair_warnings = find_pairs(records.values())
            result.warnings.extend(pair_warnings)
            by_rel = {f.rel: f for f in found.logs}
            ptasks = [{"id": f"pair:{a}+{b}", "kind": "pair",
                       "files": [{"rel": r, "path": str(by_rel[r].path),
                                  "format": by_rel[r].format} for r in (a, b)],
                       "report": None} for a, b in pair_ids]
            for rec in execute(ptasks, False):
                if rec["error"]:  # each log was fine alone: a warning, not a bad input
                    result.warnings.append(f"{rec['id']}: not analysed together: "
                                           f"{rec['error']['message']}")
                else:
                    records[rec["id"]] = rec
        if reports and dask is not None:  # the cluster cannot write here: render locally
            rtasks = [{**t, "report": str(outdir / t["report_rel"]),
                       "analysis": records[t["id"]]["analysis"]}
                      for t in tasks if not records[t["id"]]["error"]]
            for rec in run_local(rtasks, jobs=njobs, analysis=analysis):
                records[rec["id"]]["report"] = rec["report"]
                if rec.get("report_error") or rec["error"]:
                    records[rec["id"]]["report_error"] = rec.get("report_error") or \
                        rec["error"]["message"]
    finally:
        bar.close()

    _assemble(result, records, old_baseline, overrides, update_baseline)
    doc = results_document(result, overrides, root=root, version=__version__,
                           generated_utc=_now_utc())
    from dbbkit.report.batch_index import render_batch_index
    write_text(outdir / "index.html", render_batch_index(doc), force=force)
    result.outputs["index"] = outdir / "index.html"
    if junit_path is not None:
        write_text(junit_path, junit_xml(result.entries, result.errors, result.comparisons,
                                         doc["missing"]), force=force)
        result.outputs["junit"] = junit_path
    if update_baseline and bpath is not None:
        if result.errors:
            result.warnings.append(f"baseline not updated: {len(result.errors)} bad input(s); "
                                   f"fix or remove them first")
        else:
            entries = {e.id: BaselineEntry(e.id, e.name, e.paths, e.sha256, e.metrics)
                       for e in result.entries}
            write_text(bpath, baseline_text(entries, version=__version__,
                                            created_utc=doc["generated_utc"]), force=True)
            result.outputs["baseline"] = bpath
            result.baseline_updated = True
    doc["warnings"] = list(result.warnings)
    write_text(outdir / "results.json", results_json(doc), force=force)
    result.outputs["results"] = outdir / "results.json"
    return result


def _assemble(result: BatchResult, records: Mapping[str, dict[str, Any]],
              old: Mapping[str, BaselineEntry] | None, overrides: Mapping[str, Tolerance],
              update_baseline: bool) -> None:
    """Entries, errors, comparisons, statuses and the exit code from the records."""
    entries: list[BatchEntry] = []
    for rid in sorted(records):
        r = records[rid]
        result.warnings.extend(r.get("warnings") or [])
        if r.get("report_error"):
            result.warnings.append(f"report not written: {r['report_error']}")
        if r["error"]:
            result.errors.append({"entry": rid, **r["error"]})
            if r["kind"] == "pair":
                continue
        # a pair checks only the metrics that need both directions (the registry's
        # ``on_pair``); the per-direction ones are checked on each log
        metrics = {k: stable_float(v) for k, v in checked_metrics(
            r["analysis"], pair=r["kind"] == "pair").items()} if r["analysis"] else {}
        md = r["metadata"] or [{}]
        entries.append(BatchEntry(
            id=rid, kind=r["kind"], name=readable_name(md, r["paths"]), paths=tuple(r["paths"]),
            sha256=tuple(r["sha256"]), formats=tuple(r.get("formats") or ()),
            samples=tuple(r.get("samples") or ()), metadata=tuple(md),
            key=None if r["error"] and r["error"]["stage"] == "read" else
            TestKey.from_metadata(md[0]),
            analysis=r["analysis"], metrics=metrics, report=r.get("report"),
            status="error" if r["error"] else "ok"))
    good = {e.id: BaselineEntry(e.id, e.name, e.paths, e.sha256, e.metrics)
            for e in entries if e.status != "error"}
    if old is not None:
        matches, missing = match_entries(good, old)
        index = {e.id: i for i, e in enumerate(entries)}
        bad_ids = {e.id for e in entries if e.status == "error"}
        for m in matches:
            i = index[m.entry]
            e = entries[i]
            if m.baseline is None:
                result.new.append(m.entry)
                entries[i] = replace(e, baseline_match=m.note, status="new")
                continue
            comps = compare_metrics(m.entry, e.name, m.baseline.metrics, e.metrics, overrides)
            result.comparisons.extend(comps)
            statuses = {c.status for c in comps}
            entries[i] = replace(e, baseline_match=m.note, status=(
                "regressed" if "regressed" in statuses else
                "improved" if "improved" in statuses else "unchanged"))
        # a bad file whose id is in the baseline is reported as bad, not as missing
        result.missing = [b.id for b in missing if b.id not in bad_ids]
        result.missing_entries = [{"id": b.id, "name": b.name, "paths": list(b.paths)}
                                  for b in missing if b.id not in bad_ids]
    result.entries = entries
    if result.errors:
        result.exit_code = 2
    elif result.regressions and not update_baseline:
        result.exit_code = 1
    else:
        result.exit_code = 0


def results_document(result: BatchResult, overrides: Mapping[str, Tolerance], *, root: Path,
                     version: str, generated_utc: str) -> dict[str, Any]:
    """The ``results.json`` document (docs/batch.md); ``generated_utc`` is its one timestamp.

    The entries become JSON here (:meth:`~dbbkit.batch.entry.BatchEntry.to_json`), once.

    Parameters
    ----------
    result : BatchResult
        The assembled run.
    overrides : mapping of str to Tolerance
        The tolerance overrides used.
    root : Path
        The folder searched.
    version : str
        The dbbkit version.
    generated_utc : str
        ISO 8601 time stamp (UTC).

    Returns
    -------
    dict
        JSON-ready, floats made stable.
    """
    entries = [e.to_json() for e in result.entries]  # the one conversion to JSON
    groups: dict[str, dict[str, Any]] = {}
    for e in entries:
        if e["kind"] != "log":
            continue
        k = json.dumps(e["group"], sort_keys=True)
        groups.setdefault(k, {"key": e["group"], "entries": []})["entries"].append(e["id"])
    group_list = sorted(groups.values(), key=lambda g: _sort_key(g["key"]))
    tolerances = {pat: tol.spec() for pat, tol in CHECKED}
    tolerances.update({pat: tol.spec() for pat, tol in overrides.items()})
    n_logs = sum(1 for e in entries if e["kind"] == "log")
    summary = {"logs": n_logs, "pairs": len(result.entries) - n_logs,
               "errors": len(result.errors), "regressions": len(result.regressions),
               "improvements": len(result.improvements), "new": len(result.new),
               "missing": len(result.missing), "skipped": len(result.skipped),
               "exit_code": result.exit_code}
    return stable({
        "dbbkit_batch": RESULTS_VERSION, "dbbkit_version": version,
        "generated_utc": generated_utc, "dir": str(root),
        "baseline": None if result.baseline_path is None else {
            "path": str(result.baseline_path), "updated": bool(result.baseline_updated)},
        "tolerances": tolerances, "summary": summary, "groups": group_list,
        "entries": entries, "errors": result.errors,
        "comparisons": [c.to_json() for c in result.comparisons],
        "new": result.new, "missing": result.missing_entries, "skipped": result.skipped,
        "warnings": result.warnings, "feed_sweeps": feed_sweeps(entries)})


def feed_sweeps(entries: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Joint feed fits of the circles analysed at two or more feeds.

    :func:`dbbkit.dbb.feed_sweep.feed_sweep` on the direction pairs where the circle has
    them, else on the single-direction logs.

    Parameters
    ----------
    entries : sequence of mapping
        ``results.json`` entries (``id``, ``kind``, ``status``, ``analysis``).

    Returns
    -------
    list of dict
        One feed sweep per circle, with ``entries`` (the ids used) added.
    """
    from dbbkit.dbb.feed_sweep import feed_sweep, group_sweeps, sweep_key
    from dbbkit.errors import DbbkitError
    ok = [e for e in entries if e.get("status") != "error" and e.get("analysis")]
    paired = {sweep_key(e["analysis"]) for e in ok if e["kind"] == "pair"}
    chosen = [e for e in ok if e["kind"] == "pair" or sweep_key(e["analysis"]) not in paired]
    out = []
    for idx in group_sweeps([e["analysis"] for e in chosen]):
        try:
            sw = feed_sweep([chosen[i]["analysis"] for i in idx])
        except DbbkitError:
            continue
        out.append({"entries": [chosen[i]["id"] for i in idx], **sw})
    return out


def results_json(doc: Mapping[str, Any]) -> str:
    """Deterministic JSON text: sorted keys, stable floats, one trailing newline.

    Parameters
    ----------
    doc : mapping
        The document (:func:`results_document`).

    Returns
    -------
    str
    """
    return json.dumps(doc, indent=1, sort_keys=True, allow_nan=False, ensure_ascii=False) + "\n"
