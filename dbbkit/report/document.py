"""The HTML document of a report: sections of figures, tables and text (:class:`Document`).

A :class:`Document` is a list of small section records (after MNE-Python's
``Report``): :meth:`Document.add_section`, :meth:`Document.add_figure`,
:meth:`Document.add_table`, :meth:`Document.add_text`, then :meth:`Document.save`.
Rendering goes through the jinja2 templates shipped in
``dbbkit/report/templates`` (package data, ``PackageLoader("dbbkit.report")``)
with autoescaping on: every piece of text, metadata included, is escaped; only
the SVG of :mod:`dbbkit.report.svg` is inserted as markup. The output is one
HTML file with inline CSS and inline SVG, no script and no network access.

:class:`dbbkit.report.report.Report` builds on it: the report made from dbbkit's
objects (logs, analyses, identification, design, replay).
"""
from __future__ import annotations

import datetime as _dt
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from markupsafe import Markup

from dbbkit import __version__
from dbbkit._io import check_writable, write_text
from dbbkit.report.records import (Cell, FigureBlock, Paragraph, Preformatted, Section,
                                   Table, slug)

_ENV = None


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


class Document:
    """An HTML page built from sections of figures, tables and text.

    Parameters
    ----------
    title : str
        The report's title (escaped).
    subtitle : str, optional
        A line under the title.
    meta : sequence of (str, str), optional
        Header fields shown under the title (machine, date...).
    command_line : str, optional
        The command that produced the report (shown verbatim, escaped).

    Examples
    --------
    >>> rep = Document("Circle tests, machine 3")                  # doctest: +SKIP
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
        """Append a section (a new one titled ``title``, or a :class:`Section` record).

        Parameters
        ----------
        title : str or Section
            The new section's title, or a section record to append as it is.
        level : int
            2 for a top-level section (listed in the contents), 3 for a subsection.

        Returns
        -------
        Section
            The appended section (add blocks to it, or pass it as ``section=``).
        """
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
        """Append a figure: a matplotlib Figure or an SVG string from :mod:`dbbkit.report.svg`.

        Parameters
        ----------
        fig : matplotlib.figure.Figure or str
            The figure (converted with :func:`dbbkit.report.svg.figure_to_svg`), or SVG
            markup made by that function.
        caption : str
            Shown under the figure (escaped).
        section : Section or str, optional
            The section (by record or title; a new title appends a section); default the
            last section.
        width : str
            ``'full'``, ``'half'`` or ``'third'`` of the page width.

        Returns
        -------
        FigureBlock
            The appended block.

        Raises
        ------
        TypeError
            ``fig`` is neither a Figure nor SVG markup.
        """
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
        """Append a :class:`Table`, or a table built from ``{column: values}``.

        Parameters
        ----------
        table : Table or mapping of str to sequence
            A table record, or columns of values (numbers are formatted with
            :func:`dbbkit.report.records.fmt_num`; short columns are padded).
        caption : str
            Shown above the table (escaped).
        section : Section or str, optional
            As :meth:`add_figure`.

        Returns
        -------
        Table
            The appended table.
        """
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
        """Append a paragraph (escaped).

        Parameters
        ----------
        text : str
            The paragraph.
        section : Section or str, optional
            As :meth:`add_figure`.
        kind : str
            ``'text'``, ``'note'`` or ``'warning'`` (styled as such).

        Returns
        -------
        Paragraph
            The appended block.
        """
        block = Paragraph(str(text), kind=kind)
        self._target(section).blocks.append(block)
        return block

    def add_preformatted(self, text: str, caption: str = "", *,
                         section: Section | str | None = None) -> Preformatted:
        """Append monospace text shown verbatim (escaped).

        Parameters
        ----------
        text : str
            The text, line breaks kept.
        caption : str
            Shown above it (escaped).
        section : Section or str, optional
            As :meth:`add_figure`.

        Returns
        -------
        Preformatted
            The appended block.
        """
        block = Preformatted(str(text), caption=caption)
        self._target(section).blocks.append(block)
        return block

    # ---- output -----------------------------------------------------------------------
    @property
    def n_figures(self) -> int:
        """The number of figures in the sections added so far."""
        return sum(s.n_figures for s in self.sections)

    def render(self) -> str:
        """The HTML document as a string.

        Returns
        -------
        str
            One self-contained HTML document (inline CSS and SVG, no script).
        """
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
        """Write the page to ``path`` atomically (:mod:`dbbkit._io`).

        Parameters
        ----------
        path : path
            The HTML file.
        force : bool
            Overwrite an existing file.

        Returns
        -------
        Path
            ``path``.

        Raises
        ------
        OutputError
            ``path`` exists and ``force`` is False, or it cannot be written.
        """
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
