"""Self-contained HTML reports of files: :func:`render_report`, a thin loader over :class:`Report`.

:func:`render_report` reads each input once (:func:`dbbkit.report.inputs.load_inputs`:
logs, folders, analysis JSON, profiles, designs, replay folders), hands the objects to
a :class:`~dbbkit.report.report.Report` and saves it. A caller that holds the objects
(the main job, a notebook) builds the :class:`~dbbkit.report.report.Report` itself.
The page itself (templates, escaping, inline SVG) is :mod:`dbbkit.report.document`.
"""
from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from dbbkit._io import check_writable
from dbbkit.report.document import Document
from dbbkit.report.inputs import load_inputs
from dbbkit.report.report import Report

__all__ = ["Document", "Report", "build_report", "render_ballbar_report", "render_report"]


def _as_objects(analyses: Sequence[Any] | None) -> list[Any]:
    from dbbkit.dbb.result import analysis_from_json
    return [analysis_from_json(a) if isinstance(a, dict) else a for a in analyses or []]


def build_report(inputs: Iterable[str | os.PathLike], *,
                 analyses: Sequence[Any] | None = None,
                 command_line: str | None = None, title: str | None = None,
                 map: str | None = None, jobs: int | None = None,
                 allow_partial_arc: bool = False) -> Report:
    """The :class:`~dbbkit.report.report.Report` of the input files (not yet rendered).

    Parameters
    ----------
    inputs, analyses, command_line, title, map, jobs, allow_partial_arc
        As :func:`render_report`.

    Returns
    -------
    Report
        With every input added (:func:`dbbkit.report.inputs.load_inputs`).

    Raises
    ------
    DbbkitError
        An input that does not exist, or an explicit file that is not usable.
    """
    rep = Report(title, command_line=command_line, jobs=jobs,
                 allow_partial_arc=allow_partial_arc)
    if analyses:  # before the files' own: the comparison lists them first
        rep.add_analysis(_as_objects(analyses))
    return load_inputs(rep, inputs, map=map)


def render_report(inputs: Iterable[str | os.PathLike], output: str | os.PathLike, *,
                  analyses: Sequence[Any] | None = None, force: bool = False,
                  command_line: str | None = None, title: str | None = None,
                  map: str | None = None, jobs: int | None = None,
                  allow_partial_arc: bool = False) -> Path:
    """Write one self-contained HTML report of the input files.

    Parameters
    ----------
    inputs : iterable of path
        Logs (any format), folders of logs (searched recursively), analysis JSON
        (``dbbkit analyze --json``), machine profiles, design JSON, replay output
        folders (holding ``comparison.json``); see :mod:`dbbkit.report.inputs` for how
        each file's kind is found.
    output : path
        The HTML file to write (atomically).
    analyses : sequence, optional
        Analysis results already computed for (some of) the logs (CircleAnalysis /
        PathAnalysis objects, or their JSON dicts); logs they cover (matched by SHA-256
        or path) are not analysed again.
    force : bool
        Overwrite an existing ``output``.
    command_line : str, optional
        Shown in the header.
    title : str, optional
        Defaults to "Motion accuracy report · <machine>".
    map : path, optional
        Column map for logs of a foreign layout.
    jobs : int, optional
        Processes for analysing the logs and drawing their pages (default: one per
        core; 1 = in this process). The report is the same either way.
    allow_partial_arc : bool
        Evaluate circles with less than 360 deg at constant feed (flagged), as
        ``dbbkit analyze --allow-partial-arc``.

    Returns
    -------
    Path
        ``output``.

    Raises
    ------
    DbbkitError
        Unusable input, or an output that exists (without ``force``) or cannot be written.
    AnalysisError
        No input could be analysed (every log failed and there is nothing else to
        show): the message names each file and its reason; nothing is written.
    """
    check_writable(output, force=force)  # fail before the (long) work
    rep = build_report(inputs, analyses=analyses, command_line=command_line, title=title,
                       map=map, jobs=jobs, allow_partial_arc=allow_partial_arc)
    return rep.save(output, force=force)


def render_ballbar_report(inputs: Sequence[str | os.PathLike], output: str | os.PathLike,
                          ballbar: Sequence[Any], *, force: bool = False,
                          command_line: str | None = None, title: str | None = None,
                          **options: Any) -> Path:
    """:func:`render_report` of ``inputs`` (may be empty) with the ballbar pages appended.

    Parameters
    ----------
    inputs : sequence of path
        As :func:`render_report` (may be empty: a report of the ballbar test alone).
    output : path
        The HTML file to write (atomically).
    ballbar : sequence of BallbarAnalysis
        :func:`dbbkit.dbb.ballbar.analyze_ballbar` results (fused or not).
    force : bool
        Overwrite an existing ``output``.
    command_line : str, optional
        Shown in the header.
    title : str, optional
        Default "Ballbar test · <machine>" without other inputs.
    **options
        ``map``, ``jobs``, ``allow_partial_arc`` as :func:`render_report`.

    Returns
    -------
    Path
        ``output``.
    """
    check_writable(output, force=force)
    if inputs:
        rep = build_report(list(inputs), command_line=command_line, title=title, **options)
    else:
        rep = Report(title, command_line=command_line)
    rep.add_ballbar(list(ballbar))
    return rep.save(output, force=force)
