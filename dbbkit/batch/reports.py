"""Per-log HTML pages written under the batch output folder.

The full report of the report layer (:func:`dbbkit.report.html.render_report`:
polar plot, contour error against angle, tracking error, diagnosis table) is
used when it is installed; otherwise a plain page of the metadata and every
analysis value (:func:`dbbkit.report.batch_index.render_log_page`). Both are
written atomically.
"""
from __future__ import annotations

import importlib.util
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any


def full_report_available() -> bool:
    """Whether :mod:`dbbkit.report.html` (the full report) can be imported.

    Returns
    -------
    bool
    """
    try:
        return importlib.util.find_spec("dbbkit.report.html") is not None
    except (ImportError, ValueError):
        return False


def write_log_report(paths: Sequence[str], logs: Sequence[Any], analysis: Any,
                     out: Path, *, force: bool = False, entry: Mapping[str, Any] | None = None
                     ) -> Path:
    """Write the report of one entry to ``out`` (parent folders created).

    Parameters
    ----------
    paths : sequence of str
        The entry's log files.
    logs : sequence of ServoLog
        The logs read from them.
    analysis : CircleAnalysis, PathAnalysis or mapping
        Their analysis, whose ``logs`` name ``paths`` and their SHA-256 (so that the
        report does not analyse them again).
    out : Path
        The HTML file to write.
    force : bool
        Overwrite an existing file.
    entry : mapping, optional
        ``id`` and ``paths`` of the entry, for the plain page.

    Returns
    -------
    Path
        ``out``.
    """
    out.parent.mkdir(parents=True, exist_ok=True)
    if full_report_available():  # the logs and analysis in hand: nothing is read again
        from dbbkit.dbb.result import analysis_from_json
        from dbbkit.report.report import Report
        rep = Report()
        rep.add_analysis(analysis if hasattr(analysis, "to_json")
                         else analysis_from_json(dict(analysis)))
        rep.add_logs(list(logs))
        rep.save(out, force=force)
        return out
    from dbbkit._io import write_text
    from dbbkit.batch.entry import analysis_json
    from dbbkit.report.batch_index import render_log_page
    info = dict(entry or {})
    info.setdefault("paths", [Path(p).name for p in paths])
    info.setdefault("sha256", [])
    info.setdefault("metadata", [log.metadata.to_mapping() for log in logs])
    info["analysis"] = analysis_json(analysis)
    write_text(out, render_log_page(info), force=force)
    return out
