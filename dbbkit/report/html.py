"""Self-contained HTML reports: :class:`Report` and :func:`render_report`.

A :class:`Report` is a list of small section records (after MNE-Python's
``Report``): :meth:`Report.add_section`, :meth:`Report.add_figure`,
:meth:`Report.add_table`, :meth:`Report.add_text`, then :meth:`Report.save`.
Rendering goes through the jinja2 templates shipped in
``dbbkit/report/templates`` (package data, ``PackageLoader("dbbkit.report")``)
with autoescaping on: every piece of text, metadata included, is escaped; only
the SVG of :mod:`dbbkit.report.svg` is inserted as markup. The output is one
HTML file with inline CSS and inline SVG, no script and no network access.

:func:`render_report` builds the whole report from inputs (logs, folders,
analysis JSON, profiles, designs, replay folders): see :mod:`dbbkit.report.inputs`.
"""
from __future__ import annotations

import datetime as _dt
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from markupsafe import Markup

from dbbkit import __version__
from dbbkit._io import check_writable, write_text
from dbbkit.report.inputs import InputFile, Inputs, collect_inputs
from dbbkit.report.records import (Cell, FigureBlock, Paragraph, Preformatted, Section,
                                   Table, slug)

_ENV = None
#: up to this many input files are listed right under the header, more at the end
HEADER_INPUTS = 10


def _env():
    global _ENV
    if _ENV is None:
        from jinja2 import Environment, PackageLoader, StrictUndefined, select_autoescape
        _ENV = Environment(loader=PackageLoader("dbbkit.report", "templates"),
                           autoescape=select_autoescape(["html", "jinja", "html.jinja"],
                                                        default_for_string=True, default=True),
                           undefined=StrictUndefined, trim_blocks=True, lstrip_blocks=True)
    return _ENV


def _css() -> Markup:
    env = _env()
    source, _, _ = env.loader.get_source(env, "report.css")
    if "</" in source:  # cannot close the <style> element
        raise RuntimeError("report.css must not contain '</'")
    return Markup(source)


class Report:
    """An HTML report built from sections of figures, tables and text.

    Parameters
    ----------
    title : str
        The report's title (escaped).
    subtitle : str, optional
    meta : sequence of (str, str), optional
        Header fields shown under the title (machine, date...).
    command_line : str, optional
        The command that produced the report (shown verbatim, escaped).

    Examples
    --------
    >>> rep = Report("Circle tests, machine 3")                    # doctest: +SKIP
    >>> sec = rep.add_section("Results")
    >>> rep.add_figure(fig, "Polar plot", section=sec)
    >>> rep.save("reports/machine3.html")
    """

    def __init__(self, title: str, *, subtitle: str = "",
                 meta: Sequence[tuple[str, str]] = (), command_line: str | None = None):
        self.title = str(title)
        self.subtitle = str(subtitle)
        self.meta: list[tuple[str, str]] = [(str(k), str(v)) for k, v in meta]
        self.command_line = command_line
        self.sections: list[Section] = []
        self.date = _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z").strip()

    # ---- building ---------------------------------------------------------------------
    def add_section(self, title: str | Section, *, level: int = 2) -> Section:
        """Append a section (a new one titled ``title``, or a :class:`Section` record)."""
        sec = title if isinstance(title, Section) else Section(str(title), level=level)
        self.sections.append(sec)
        return sec

    def _target(self, section: Section | str | None) -> Section:
        if isinstance(section, Section):
            if section not in self.sections:
                self.sections.append(section)
            return section
        if isinstance(section, str):
            for s in self.sections:
                if s.title == section:
                    return s
            return self.add_section(section)
        if not self.sections:
            return self.add_section("Results")
        return self.sections[-1]

    def add_figure(self, fig: Any, caption: str = "", *, section: Section | str | None = None,
                   width: str = "full") -> FigureBlock:
        """Append a figure: a matplotlib Figure or an SVG string from :mod:`dbbkit.report.svg`."""
        from matplotlib.figure import Figure
        from dbbkit.report.svg import figure_to_svg
        if isinstance(fig, Figure):
            svg = Markup(figure_to_svg(fig))
        elif isinstance(fig, Markup) or (isinstance(fig, str) and fig.lstrip().startswith("<svg")):
            svg = Markup(str(fig))
        else:
            raise TypeError(f"add_figure needs a matplotlib Figure or an SVG string, got "
                            f"{type(fig).__name__}")
        block = FigureBlock(svg, caption=caption, width=width)
        self._target(section).blocks.append(block)
        return block

    def add_table(self, table: Table | Mapping[str, Sequence[Any]], caption: str = "", *,
                  section: Section | str | None = None) -> Table:
        """Append a :class:`Table`, or a table built from ``{column: values}``."""
        if not isinstance(table, Table):
            cols = list(table)
            n = max((len(v) for v in table.values()), default=0)
            rows = [[Cell(_cell_text(table[c][i]) if i < len(table[c]) else "",
                          numeric=_is_number(table[c][i]) if i < len(table[c]) else False)
                     for c in cols] for i in range(n)]
            table = Table(columns=cols, rows=rows, caption=caption)
        self._target(section).blocks.append(table)
        return table

    def add_text(self, text: str, *, section: Section | str | None = None,
                 kind: str = "text") -> Paragraph:
        """Append a paragraph (escaped; ``kind`` 'text', 'note' or 'warning')."""
        block = Paragraph(str(text), kind=kind)
        self._target(section).blocks.append(block)
        return block

    def add_preformatted(self, text: str, caption: str = "", *,
                         section: Section | str | None = None) -> Preformatted:
        """Append monospace text shown verbatim (escaped)."""
        block = Preformatted(str(text), caption=caption)
        self._target(section).blocks.append(block)
        return block

    # ---- output -----------------------------------------------------------------------
    @property
    def n_figures(self) -> int:
        return sum(s.n_figures for s in self.sections)

    def render(self) -> str:
        """The HTML document as a string."""
        taken: set[str] = set()
        for s in self.sections:
            s.anchor = s.anchor if s.anchor and s.anchor not in taken else slug(s.title, taken)
            taken.add(s.anchor)
        _renumber_figures(self.sections)
        toc = [s for s in self.sections if s.level == 2]
        template = _env().get_template("report.html.jinja")
        return template.render(title=self.title, subtitle=self.subtitle, meta=self.meta,
                               command_line=self.command_line, sections=self.sections,
                               toc=toc, version=__version__, date=self.date, css=_css())

    def save(self, path: str | os.PathLike, *, force: bool = False) -> Path:
        """Write the report atomically; refuses to overwrite unless ``force``."""
        check_writable(path, force=force)
        return write_text(path, self.render(), force=force)


_SVG_ID_PREFIX = re.compile(r'(id="|#)[fg][0-9]+-')


def _renumber_figures(sections: Sequence[Section]) -> None:
    """Give every figure's ids the prefix ``gK-`` (K = its place in the document), so ids
    are unique even when figures were drawn in several processes, and deterministic."""
    k = 0
    for sec in sections:
        for i, b in enumerate(sec.blocks):
            if isinstance(b, FigureBlock):
                k += 1
                svg = _SVG_ID_PREFIX.sub(lambda m, k=k: f"{m.group(1)}g{k}-", str(b.svg))
                sec.blocks[i] = FigureBlock(Markup(svg), caption=b.caption, width=b.width)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _cell_text(v: Any) -> str:
    from dbbkit.report.records import fmt_num
    return fmt_num(v) if _is_number(v) else str(v)


# ---- the full report --------------------------------------------------------------------
def _inputs_table(files: Sequence[InputFile]) -> Table:
    rows = [[Cell(f.path.name, title=str(f.path)), Cell(f.kind), Cell(f.note),
             Cell(f.sha256)] for f in files]
    return Table(columns=["file", "kind", "content", "SHA-256"], rows=rows,
                 caption=f"{len(files)} input file(s)")


def _machines(inp: Inputs, runs) -> list[str]:
    names = [lg.metadata.machine for lg in inp.logs if lg.metadata.machine]
    names += [str(r.meta("machine")) for r in runs if r.meta("machine")]
    names += [p.machine for _, p in inp.profiles if getattr(p, "machine", None)]
    return list(dict.fromkeys(names))


def build_report(inputs: Iterable[str | os.PathLike], *,
                 analyses: Sequence[Mapping[str, Any]] | None = None,
                 command_line: str | None = None, title: str | None = None,
                 map: str | None = None, jobs: int | None = None,
                 allow_partial_arc: bool = False,
                 loaded: Mapping[str | os.PathLike, Any] | None = None) -> Report:
    """Load the inputs, analyse what needs analysing, and assemble the :class:`Report`.

    See :func:`render_report` for the parameters and the errors.
    """
    from dbbkit.report import parallel
    from dbbkit.report.analysis import IDENT_TESTS, build_runs
    from dbbkit.report.circle import circle_sections
    from dbbkit.report.design import design_sections
    from dbbkit.report.identification import identification_sections
    from dbbkit.report.summary import comparison_sections
    from dbbkit.report.tuning import tuning_sections
    inp = collect_inputs(inputs, map=map, loaded=loaded)
    ident_logs = [lg for lg in inp.logs if lg.metadata.test in IDENT_TESTS]
    n_tasks = len(inp.logs) + sum(len(c.get("logs") or []) for _, c in inp.replays)
    with parallel.executor(jobs, n_tasks) as ex:
        # submitted first so they overlap the analyses
        replay = _replay_sections(inp, ex)
        ident = identification_sections(inp, ident_logs, ex)
        plan = build_runs(inp, analyses=list(analyses or []), executor=ex,
                          allow_partial_arc=allow_partial_arc)
        replay = parallel.resolve(replay)
        ident = parallel.resolve(ident)
    if plan.failed and not (plan.summary_runs or plan.circle_runs or ident_logs or inp.replays
                            or inp.profiles or inp.designs):
        _nothing_analysed(plan.failed, allow_partial_arc)
    ident = [s for x in ident for s in (x if isinstance(x, list) else [x])]
    machines = _machines(inp, plan.summary_runs)
    meta = [("machine", ", ".join(machines) or "—"),
            ("date", _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z").strip()),
            ("dbbkit", __version__),
            ("inputs", f"{sum(f.kind != 'skipped' for f in inp.files)} file(s)"
                       + (f", {len(inp.skipped)} skipped" if inp.skipped else "")
                       + " · names and SHA-256 under Inputs")]
    rep = Report(title or (f"Motion accuracy report · {', '.join(machines)}" if machines
                           else "Motion accuracy report"),
                 subtitle=_subtitle(inp, plan), meta=meta, command_line=command_line)
    if plan.notes:
        notes = rep.add_section("Notes")
        for note in plan.notes:
            rep.add_text(note, section=notes, kind="warning")
    from dbbkit.report.feed_sweep import feed_sweep_sections
    for sec in [*comparison_sections(plan.summary_runs),
                *feed_sweep_sections(plan.circle_runs), *replay, *tuning_sections(inp),
                *circle_sections(plan.circle_runs), *ident, *design_sections(inp)]:
        rep.add_section(sec)
    used = [f for f in inp.files if f.kind != "skipped"]
    isec = Section("Inputs")
    # a short list belongs under the header; a long one (a whole folder) at the end
    if len(used) <= HEADER_INPUTS:
        rep.sections.insert(0, isec)
    else:
        rep.add_section(isec)
    if analyses:
        isec.blocks.append(Paragraph(f"{len(analyses)} analysis result(s) passed in by the "
                                     "caller.", kind="note"))
    isec.blocks.append(_inputs_table(used))
    if inp.skipped:
        isec.blocks.append(Paragraph("Skipped (not logs or dbbkit JSON): " +
                                     ", ".join(f.path.name for f in inp.skipped), kind="note"))
    return rep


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


def _subtitle(inp: Inputs, plan) -> str:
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


def _replay_sections(inp: Inputs, executor) -> list:
    """Replay pages (futures while the executor draws them)."""
    from dbbkit.report.replay import replay_sections
    sha = {str(f.path): f.sha256 for f in inp.files if f.kind == "log"}
    by_sha = {sha[str(lg.source_path)]: lg for lg in inp.logs if str(lg.source_path) in sha}
    return replay_sections(inp.replays, by_sha, executor, loaded=inp.loaded)


def render_report(inputs: Iterable[str | os.PathLike], output: str | os.PathLike, *,
                  analyses: Sequence[Mapping[str, Any]] | None = None, force: bool = False,
                  command_line: str | None = None, title: str | None = None,
                  map: str | None = None, jobs: int | None = None,
                  allow_partial_arc: bool = False,
                  loaded: Mapping[str | os.PathLike, Any] | None = None) -> Path:
    """Write one self-contained HTML report of the inputs.

    Parameters
    ----------
    inputs : iterable of path
        Logs (any format), folders of logs (searched recursively), analysis JSON
        (``dbbkit analyze --json``), machine profiles, design JSON, replay output
        folders (holding ``comparison.json``).
    output : path
        The HTML file to write (atomically).
    analyses : sequence of dict, optional
        Analysis results already computed for (some of) the logs; logs they cover
        (matched by SHA-256 or path) are not analysed again.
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
    loaded : mapping of path to object, optional
        Objects already in memory standing for input files (or files inside input
        folders), keyed by path: ServoLog, MachineProfile, IdentificationResult,
        ControllerDesign, analysis results, replay JSON objects, each bare or as a
        :class:`dbbkit.report.inputs.Loaded` with the file's SHA-256. Those files are
        not read again (the main job passes what it has just read and written).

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
                       map=map, jobs=jobs, allow_partial_arc=allow_partial_arc,
                       loaded=loaded)
    return rep.save(output, force=force)
