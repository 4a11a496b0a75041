"""The report made from dbbkit's objects (:class:`Report`, after MNE-Python's ``Report``).

A notebook user, the main job and the ``dbbkit report`` loader all build the same
report the same way: create a :class:`Report`, hand it the objects with its
``add_*`` methods, then :meth:`Report.save` (or :meth:`Report.render` for the text)::

    rep = Report(command_line="my study")
    rep.add_logs(logs)                        # ServoLog objects: analysed, or identified
    rep.add_analysis(analyze(pair))           # CircleAnalysis / PathAnalysis / AnalysisDetails
    rep.add_identification(identify(ident))   # IdentificationResult
    rep.add_design(design(profile))           # ControllerDesign (a tuned one adds its tuning)
    rep.add_replay(comparison, folder=out)    # a replay's comparison.json object
    rep.save("study.html")

Each ``add_*`` checks its argument's type (a wrong one raises
:class:`~dbbkit.errors.DbbkitError` naming the method and the type it got) and only
records the object; the sections are built when the report is rendered, from what was
added, in a fixed order (Inputs when short, Notes, Summary, Feed sweeps, Replay,
Tuning, Circle tests, Identification, Controller design, Inputs when long, Ballbar
tests), followed by any section added with the generic
:meth:`~dbbkit.report.document.Document.add_section` family. The independent pieces
of work (analysing each group of logs and drawing its page, identifying the machine,
drawing each replayed log's page) run in worker processes (``jobs``); the HTML is the
same either way.

Every ``add_*`` takes ``source`` (the file the object was read from or written to) and
``sha256`` (that file's SHA-256): both are listed under *Inputs*. A log carries its own
(:attr:`ServoLog.source_path`, :attr:`ServoLog.sha256`); an object without a source is
listed as held in memory.
"""
from __future__ import annotations

import datetime as _dt
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from dbbkit import __version__
from dbbkit.errors import DbbkitError
from dbbkit.log.model import ServoLog
from dbbkit.report.document import Document
from dbbkit.report.inputs import InputFile, Inputs
from dbbkit.report.records import Cell, Paragraph, Section, Table

#: up to this many input files are listed right under the header, more at the end
HEADER_INPUTS = 10


def _items(obj: Any) -> list[Any]:
    """``obj`` as a list: a single object, or the items of a list or tuple."""
    return list(obj) if isinstance(obj, (list, tuple)) else [obj]


def _wrong(method: str, wanted: str, got: Any) -> DbbkitError:
    return DbbkitError(f"Report.{method} needs {wanted}, got {type(got).__name__}",
                       field=method)


def _source(source: str | os.PathLike | None) -> Path | None:
    return None if source is None else Path(source)


def log_note(log: ServoLog) -> str:
    """The *content* column of a log under Inputs: samples, test, controller, feed...

    Parameters
    ----------
    log : ServoLog

    Returns
    -------
    str
        E.g. ``'24000 samples; circle P+VFF F3000 R50 CCW'``.
    """
    md = log.metadata
    bits = [md.test or "", md.controller or "",
            f"F{md.feed_mm_min:g}" if md.feed_mm_min else "",
            f"R{md.radius_mm:g}" if md.radius_mm else "", (md.direction or "").upper()]
    return f"{log.n_samples} samples; " + " ".join(b for b in bits if b)


class Report(Document):
    """A report of dbbkit objects: logs, analyses, identification, design, replay, ballbar.

    Parameters
    ----------
    title : str, optional
        Default "Motion accuracy report · <machines>".
    subtitle : str, optional
        Default: what the report holds (test results, replays, identification logs).
    meta : sequence of (str, str), optional
        Header fields shown after the report's own (machine, date, dbbkit, inputs).
    command_line : str, optional
        The command that produced the report (shown verbatim, escaped).
    jobs : int, optional
        Worker processes for the analyses and figures (default one per core; 1 = in this
        process). The HTML is the same either way.
    allow_partial_arc : bool
        Evaluate circles with less than 360 deg at constant feed (flagged), as
        ``dbbkit analyze --allow-partial-arc``.

    Examples
    --------
    >>> from dbbkit import Report, simulate                        # doctest: +SKIP
    >>> rep = Report(title="Simulated circle")
    >>> rep.add_logs(simulate("paper-vmc", "circle", controller="P+ZPETC", radius_mm=50,
    ...                       feed_mm_min=3000))
    >>> rep.save("circle.html")
    """

    def __init__(self, title: str | None = None, *, subtitle: str | None = None,
                 meta: Sequence[tuple[str, str]] = (), command_line: str | None = None,
                 jobs: int | None = None, allow_partial_arc: bool = False):
        super().__init__(title or "Motion accuracy report", subtitle=subtitle or "", meta=meta,
                         command_line=command_line)
        self._title = title
        self._subtitle = subtitle
        self.jobs = jobs
        self.allow_partial_arc = bool(allow_partial_arc)
        self._inp = Inputs()
        self._given_analyses: list[Any] = []   # analyses without a source file
        self._ballbar: list[Any] = []
        self._recorded: list[ServoLog] = []   # the recordings replay results hold
        self._built: list[Section] | None = None

    # ---- adding objects -----------------------------------------------------------------
    def _changed(self) -> None:
        self._built = None

    def add_logs(self, logs: ServoLog | Iterable[ServoLog]) -> None:
        """Add recorded (or simulated) logs.

        Test logs (circle, line, path) are analysed with
        :func:`dbbkit.dbb.analyze.analyze_details`, the two directions of one circle
        together; identification runs (``test`` = sweep, prbs, chirp) are identified with
        :func:`dbbkit.ident.identify.identify` unless an identification was added
        (:meth:`add_identification`). A log that an added analysis covers (same SHA-256,
        path or object) is not analysed again.

        Parameters
        ----------
        logs : ServoLog or iterable of ServoLog
            Listed under Inputs by their ``source_path`` and ``sha256``.

        Raises
        ------
        DbbkitError
            An item is not a :class:`~dbbkit.log.model.ServoLog`.
        """
        items = [logs] if isinstance(logs, ServoLog) else (
            list(logs) if isinstance(logs, Iterable) and not isinstance(logs, (str, bytes,
                                                                                Mapping))
            else [logs])
        for lg in items:
            if not isinstance(lg, ServoLog):
                raise _wrong("add_logs", "ServoLog objects", lg)
        for lg in items:
            self._inp.logs.append(lg)
            self._inp.files.append(InputFile(_source(lg.source_path), "log", lg.sha256 or "",
                                             log_note(lg)))
        self._changed()

    def add_analysis(self, analysis: Any, *, source: str | os.PathLike | None = None,
                     sha256: str | None = None) -> None:
        """Add analysis results (the logs they cover are not analysed again).

        Parameters
        ----------
        analysis : CircleAnalysis, PathAnalysis, AnalysisDetails, or a list of them
            :func:`dbbkit.analyze` results (shown as they are, paired with the added logs
            they name by SHA-256 or path), or :func:`dbbkit.analyze_details` results
            (which hold their logs and per-sample arrays, so the circle pages are drawn
            without analysing again).
        source : path, optional
            The analysis JSON they were read from (listed under Inputs); without one
            they are counted as passed in by the caller.
        sha256 : str, optional
            SHA-256 of ``source``.

        Raises
        ------
        DbbkitError
            An item of another type.
        """
        from dbbkit.dbb.analyze import AnalysisDetails
        from dbbkit.dbb.result import CircleAnalysis, PathAnalysis
        items = _items(analysis)
        for a in items:
            if not isinstance(a, (CircleAnalysis, PathAnalysis, AnalysisDetails)):
                raise _wrong("add_analysis", "a CircleAnalysis, PathAnalysis or "
                             "AnalysisDetails", a)
        self._inp.analyses.extend(items)
        if source is None:
            self._given_analyses.extend(items)
        else:
            self._inp.files.append(InputFile(Path(source), "analysis", sha256 or "",
                                             f"{len(items)} analysis result(s)"))
        self._changed()

    def add_identification(self, result: Any, *, source: str | os.PathLike | None = None,
                           sha256: str | None = None) -> None:
        """Add an identification: its section (friction, ARX fits, Bode, residual tests).

        The identification logs among the added logs are then not identified again, and
        the result's profile designs the controller when no design is added.

        Parameters
        ----------
        result : IdentificationResult
            :func:`dbbkit.identify`'s result.
        source : path, optional
            The profile file written from it (listed under Inputs as a profile).
        sha256 : str, optional
            SHA-256 of ``source``.

        Raises
        ------
        DbbkitError
            Not an :class:`~dbbkit.ident.identify.IdentificationResult`, or a report that
            has one already.
        """
        from dbbkit.ident.identify import IdentificationResult
        if not isinstance(result, IdentificationResult):
            raise _wrong("add_identification", "an IdentificationResult", result)
        if self._inp.identification is not None:
            raise DbbkitError("Report.add_identification: the report has an identification "
                              "already (one machine identification per report)",
                              field="add_identification")
        self._inp.identification = result
        self._inp.profiles.append((_source(source), result.profile))
        self._inp.files.append(InputFile(_source(source), "profile", sha256 or "",
                                         result.profile.machine))
        self._changed()

    def add_profile(self, profile: Any, *, source: str | os.PathLike | None = None,
                    sha256: str | None = None) -> None:
        """Add a machine profile: its models are shown when no identification logs are
        added, and it is designed for (default options) when no design is added.

        Parameters
        ----------
        profile : MachineProfile
        source : path, optional
            The profile JSON it was read from.
        sha256 : str, optional
            SHA-256 of ``source``.

        Raises
        ------
        DbbkitError
            Not a :class:`~dbbkit.ident.profile.MachineProfile`.
        """
        from dbbkit.ident.profile import MachineProfile
        if not isinstance(profile, MachineProfile):
            raise _wrong("add_profile", "a MachineProfile", profile)
        self._inp.profiles.append((_source(source), profile))
        self._inp.files.append(InputFile(_source(source), "profile", sha256 or "",
                                         profile.machine))
        self._changed()

    def add_design(self, design: Any, *, source: str | os.PathLike | None = None,
                   sha256: str | None = None) -> None:
        """Add a controller design: its gains and coefficients in the paper's printed form;
        a tuned design (``dbbkit tune``, carrying its tuning record) also gets the tuning
        section.

        Parameters
        ----------
        design : ControllerDesign
        source : path, optional
            The design JSON it was read from or written to.
        sha256 : str, optional
            SHA-256 of ``source``.

        Raises
        ------
        DbbkitError
            Not a :class:`~dbbkit.control.design.ControllerDesign`.
        """
        from dbbkit.control.design import ControllerDesign
        if not isinstance(design, ControllerDesign):
            raise _wrong("add_design", "a ControllerDesign", design)
        self._inp.designs.append((_source(source), design))
        self._inp.files.append(InputFile(_source(source), "design", sha256 or "",
                                         design.machine))
        self._changed()

    def add_tuning(self, result: Any, *, source: str | os.PathLike | None = None,
                   sha256: str | None = None) -> None:
        """Add a tuning (:func:`dbbkit.sim.tuning.tune`): the tuned design and its tuning
        section (paper against tuned parameters, margins, predicted contour errors).

        Parameters
        ----------
        result : TuneResult
        source : path, optional
            The tuned design JSON written from it.
        sha256 : str, optional
            SHA-256 of ``source``.

        Raises
        ------
        DbbkitError
            Not a :class:`~dbbkit.sim.tuning.TuneResult`.
        """
        from dbbkit.sim.tuning import TuneResult
        if not isinstance(result, TuneResult):
            raise _wrong("add_tuning", "a TuneResult", result)
        self.add_design(result.design, source=source, sha256=sha256)

    def add_replay(self, replay: Any, *, profile: Any = None,
                   folder: str | os.PathLike | None = None,
                   files: Mapping[str, Any] | None = None,
                   source: str | os.PathLike | None = None,
                   sha256: str | None = None) -> None:
        """Add a replay: model validation, predicted contour errors per configuration, the
        paper's Table 1, and per log the replayed against recorded traces.

        Parameters
        ----------
        replay : mapping, ReplayResult or list of ReplayResult
            The ``comparison.json`` object (what :func:`dbbkit.sim.replay.replay_to_folder`
            returns and writes), or the results of :func:`dbbkit.sim.replay.replay`
            (their simulated logs and analyses are used as they are).
        profile : MachineProfile, optional
            The machine the results were replayed on (needed with ReplayResult objects:
            the comparison names it).
        folder : path, optional
            The replay folder of a comparison: the simulated logs and analyses the per-log
            figures need are read from it when ``files`` does not hold them (a missing one
            leaves its figure out, with a note).
        files : mapping of str to object, optional
            The simulated :class:`~dbbkit.log.model.ServoLog` objects and analyses of a
            comparison held in memory, keyed by their names relative to the folder as
            ``comparison.json`` gives them (``"<log>/<configuration>.mcap"``).
        source : path, optional
            The ``comparison.json`` file (default ``folder/comparison.json``).
        sha256 : str, optional
            SHA-256 of ``source``.

        Raises
        ------
        DbbkitError
            ``replay`` is neither a replay comparison (with ``dbbkit_replay``) nor
            ReplayResult objects, or ReplayResult objects come without ``profile``.
        """
        from dbbkit.sim.replay import ReplayResult
        if not isinstance(replay, Mapping):
            items = _items(replay)
            if not items or not all(isinstance(r, ReplayResult) for r in items):
                raise _wrong("add_replay", "a replay comparison (the comparison.json object "
                             "of replay_to_folder) or ReplayResult objects",
                             next((r for r in items if not isinstance(r, ReplayResult)),
                                  replay))
            from dbbkit.ident.profile import MachineProfile
            if not isinstance(profile, MachineProfile):
                raise DbbkitError("Report.add_replay of ReplayResult objects needs profile=, "
                                  "the MachineProfile they were replayed on", field="profile")
            replay, files = _comparison_of(items, profile)
            self._recorded.extend(r.source for r in items)
        elif "dbbkit_replay" not in replay:
            raise _wrong("add_replay", "a replay comparison (the comparison.json object of "
                         "replay_to_folder, with 'dbbkit_replay') or ReplayResult objects",
                         replay)
        if files is not None and not isinstance(files, Mapping):
            raise _wrong("add_replay", "files as a mapping of relative name to object", files)
        fold = _source(folder)
        src = _source(source) if source is not None else (
            fold / "comparison.json" if fold is not None else None)
        self._inp.replays.append((fold, replay, dict(files or {})))
        self._inp.files.append(InputFile(src, "replay", sha256 or "", "replay comparison"))
        self._changed()

    def add_ballbar(self, ballbar: Any) -> None:
        """Add a ballbar test (:func:`dbbkit.dbb.ballbar.analyze_ballbar`): its circle page
        and, when fused with encoder logs, the page comparing what the loop saw with what
        the ballbar measured.

        Parameters
        ----------
        ballbar : BallbarAnalysis or list of them

        Raises
        ------
        DbbkitError
            An item of another type.
        """
        from dbbkit.dbb.ballbar import BallbarAnalysis
        items = _items(ballbar)
        for b in items:
            if not isinstance(b, BallbarAnalysis):
                raise _wrong("add_ballbar", "a BallbarAnalysis", b)
        self._ballbar.extend(items)
        self._changed()

    def add_skipped(self, paths: str | os.PathLike | Iterable[str | os.PathLike],
                    reason: str = "not a log") -> None:
        """List files that were looked at but not used (named under Inputs).

        Parameters
        ----------
        paths : path or iterable of paths
        reason : str
            Why they were not used.
        """
        items = [paths] if isinstance(paths, (str, os.PathLike)) else list(paths)
        for p in items:
            self._inp.files.append(InputFile(Path(p), "skipped", "", reason))
        self._changed()

    # ---- building -----------------------------------------------------------------------
    @property
    def has_content(self) -> bool:
        """True when an object was added (else the report is only its generic sections)."""
        inp = self._inp
        return bool(inp.files or inp.logs or inp.analyses or self._ballbar)

    def _machines(self, runs: Sequence[Any]) -> list[str]:
        inp = self._inp
        names = [lg.metadata.machine for lg in inp.logs if lg.metadata.machine]
        names += [str(r.meta("machine")) for r in runs if r.meta("machine")]
        names += [p.machine for _, p in inp.profiles if getattr(p, "machine", None)]
        return list(dict.fromkeys(names))

    def _build(self) -> tuple[list[Section], str, str, list[tuple[str, str]]]:
        """(sections, title, subtitle, meta) built from the added objects."""
        from dbbkit.report import parallel
        from dbbkit.report.analysis import IDENT_TESTS, build_runs
        from dbbkit.report.circle import circle_sections
        from dbbkit.report.design import design_sections
        from dbbkit.report.feed_sweep import feed_sweep_sections
        from dbbkit.report.fusion import ballbar_sections
        from dbbkit.report.identification import identification_sections
        from dbbkit.report.replay import replay_sections
        from dbbkit.report.summary import comparison_sections
        from dbbkit.report.tuning import tuning_sections
        inp = self._inp
        if not (inp.files or inp.logs or inp.analyses):  # a ballbar test alone
            machines = sorted({ba.test.machine for ba in self._ballbar if ba.test.machine})
            title = self._title or ("Ballbar test · " + ", ".join(machines) if machines
                                    else "Ballbar test")
            return (self._ballbar_sections(ballbar_sections), title, self._subtitle or "",
                    list(self.meta))
        ident_logs = [lg for lg in inp.logs if lg.metadata.test in IDENT_TESTS]
        n_tasks = len(inp.logs) + sum(len(c.get("logs") or []) for _, c, _ in inp.replays)
        with parallel.executor(self.jobs, n_tasks) as ex:
            # submitted first so they overlap the analyses
            by_sha = {lg.sha256: lg for lg in [*self._recorded, *inp.logs] if lg.sha256}
            replay = replay_sections(inp.replays, by_sha, ex)
            ident = identification_sections(inp, ident_logs, ex)
            plan = build_runs(inp, executor=ex, allow_partial_arc=self.allow_partial_arc)
            replay = parallel.resolve(replay)
            ident = parallel.resolve(ident)
        if plan.failed and not (plan.summary_runs or plan.circle_runs or ident_logs
                                or inp.replays or inp.profiles or inp.designs
                                or self._ballbar):
            _nothing_analysed(plan.failed, self.allow_partial_arc)
        ident = [s for x in ident for s in (x if isinstance(x, list) else [x])]
        machines = self._machines(plan.summary_runs)
        used = [f for f in inp.files if f.kind != "skipped"]
        skipped = [f for f in inp.files if f.kind == "skipped"]
        meta = [("machine", ", ".join(machines) or "—"),
                ("date", _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z").strip()),
                ("dbbkit", __version__),
                ("inputs", f"{len(used)} file(s)"
                           + (f", {len(skipped)} skipped" if skipped else "")
                           + " · names and SHA-256 under Inputs"), *self.meta]
        title = self._title or (f"Motion accuracy report · {', '.join(machines)}"
                                if machines else "Motion accuracy report")
        subtitle = self._subtitle if self._subtitle is not None else _subtitle(inp, plan)
        sections: list[Section] = []
        if plan.notes:
            notes = Section("Notes")
            notes.blocks.extend(Paragraph(n, kind="warning") for n in plan.notes)
            sections.append(notes)
        sections += [*comparison_sections(plan.summary_runs),
                     *feed_sweep_sections(plan.circle_runs), *replay, *tuning_sections(inp),
                     *circle_sections(plan.circle_runs), *ident, *design_sections(inp)]
        isec = Section("Inputs")
        # a short list belongs under the header; a long one (a whole folder) at the end
        if len(used) <= HEADER_INPUTS:
            sections.insert(0, isec)
        else:
            sections.append(isec)
        if self._given_analyses:
            isec.blocks.append(Paragraph(f"{len(self._given_analyses)} analysis result(s) "
                                         "passed in by the caller.", kind="note"))
        isec.blocks.append(_inputs_table(used))
        if skipped:
            isec.blocks.append(Paragraph("Skipped (not logs or dbbkit JSON): " +
                                         ", ".join(f.path.name for f in skipped
                                                   if f.path is not None), kind="note"))
        sections += self._ballbar_sections(ballbar_sections)
        return sections, title, subtitle, meta

    def _ballbar_sections(self, ballbar_sections: Any) -> list[Section]:
        secs = ballbar_sections(self._ballbar)
        if secs:
            files = []
            for ba in self._ballbar:
                files.append(str(ba.logs[0].source_path))
                files.append(str(ba.test.path))
                if ba.fusion is not None:
                    files.extend(str(a.path) for a in ba.fusion.alignments if a.path)
            secs[0].blocks.append(Paragraph("Inputs: " + ", ".join(files) + ".", kind="note"))
        return secs

    # ---- output -------------------------------------------------------------------------
    def render(self) -> str:
        """The HTML document of everything added, as a string.

        The sections are built (logs analysed, machine identified, figures drawn) on the
        first call after an ``add_*`` and kept for the next.

        Returns
        -------
        str
            One self-contained HTML document.

        Raises
        ------
        AnalysisError
            No added log could be analysed and there is nothing else to show (the
            message names each log and its reason).
        """
        if not self.has_content:
            return super().render()
        if self._built is None:
            self._built = self._build()
        sections, title, subtitle, meta = self._built
        page = Document(title, subtitle=subtitle, meta=meta, command_line=self.command_line)
        page.date = self.date
        page.sections = [*sections, *self.sections]
        return page.render()

    def save(self, path: str | os.PathLike, *, force: bool = False) -> Path:
        """Write the report to ``path`` atomically (:mod:`dbbkit._io`).

        Parameters
        ----------
        path : path
            The HTML file.
        force : bool
            Overwrite an existing file (else :class:`~dbbkit.errors.OutputError`, checked
            before the work).

        Returns
        -------
        Path
            ``path``.

        Raises
        ------
        OutputError
            ``path`` exists and ``force`` is False, or it cannot be written.
        """
        from dbbkit._io import check_writable, write_text
        check_writable(path, force=force)  # fail before the (long) work
        return write_text(path, self.render(), force=force)


def _comparison_of(results: Sequence[Any], profile: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    """The comparison of replay results, and its simulated logs and analyses by the names
    the comparison gives them (names only: nothing is written)."""
    from dbbkit.sim.replay import build_comparison
    fmaps: list[dict[Any, dict[str, str]]] = []
    held: dict[str, Any] = {}
    for i, r in enumerate(results):
        runs = list(r.runs.items())
        if r.validation is not None:
            runs.append(("__validation__", r.validation.run))
        fmap: dict[Any, dict[str, str]] = {}
        for key, run in runs:
            base = f"{i + 1}-{r.name}/{key}"
            fmap[key] = {"log": f"{base}.log", "analysis": f"{base}.analysis"}
            held[f"{base}.log"] = run.log
            held[f"{base}.analysis"] = run.analysis
        fmaps.append(fmap)
    return build_comparison(list(results), profile, files=fmaps), held


def _inputs_table(files: Sequence[InputFile]) -> Table:
    rows = [[Cell(f.path.name, title=str(f.path)) if f.path is not None else
             Cell("(in memory)"), Cell(f.kind), Cell(f.note), Cell(f.sha256 or "—")]
            for f in files]
    return Table(columns=["file", "kind", "content", "SHA-256"], rows=rows,
                 caption=f"{len(files)} input file(s)")


def _nothing_analysed(failed: Sequence[tuple[str, str]], allow_partial_arc: bool) -> None:
    """Raise the one-line error of a report for which no input could be analysed."""
    from dbbkit.errors import AnalysisError
    shown = "; ".join(f"{path}: {_short(why)}" for path, why in failed[:3])
    more = f"; and {len(failed) - 3} more" if len(failed) > 3 else ""
    hint = ("" if allow_partial_arc or not any("revolution" in w for _, w in failed)
            else " (--allow-partial-arc evaluates a partial arc)")
    raise AnalysisError(f"no input could be analysed, no report written: {shown}{more}{hint}")


def _short(text: str, limit: int = 160) -> str:
    """The first clause of a reason (up to '; '), at most ``limit`` characters."""
    text = " ".join(str(text).split()).split("; ")[0]
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _subtitle(inp: Inputs, plan: Any) -> str:
    bits = []
    if plan.summary_runs:
        n_ctrl = len({r.controller for r in plan.summary_runs})
        bits.append(f"{len(plan.summary_runs)} test result(s), {n_ctrl} controller "
                    f"configuration(s)")
    if inp.replays:
        bits.append(f"{len(inp.replays)} replay comparison(s)")
    if plan.ident_logs:
        bits.append(f"{len(plan.ident_logs)} identification log(s)")
    return "; ".join(bits)
