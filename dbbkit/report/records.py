"""The records a report is made of (after MNE's ``Report``: a list of small sections).

A :class:`Section` holds an ordered list of blocks: :class:`Paragraph`,
:class:`FigureBlock` (an inline SVG with a caption), :class:`Table`
(cells may be marked as the best of their row) and :class:`Preformatted`
(monospace text such as coefficients in the paper's printed form). The
template renders each kind; all text is autoescaped, only SVG produced by
:mod:`dbbkit.report.svg` is trusted markup.
"""
from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Union

from markupsafe import Markup


@dataclass(frozen=True)
class Paragraph:
    """Plain text (escaped).

    Attributes
    ----------
    text : str
    kind : str
        ``'text'``, ``'note'`` or ``'warning'``.
    """

    text: str
    kind: str = "text"


@dataclass(frozen=True)
class FigureBlock:
    """An inline SVG figure.

    Attributes
    ----------
    svg : Markup
        From :func:`dbbkit.report.svg.figure_to_svg` (inserted as markup).
    caption : str
    width : str
        ``'full'``, ``'half'`` or ``'third'`` of the page width.
    """

    svg: Markup
    caption: str = ""
    width: str = "full"  # 'full' | 'half' | 'third'

    def __post_init__(self) -> None:
        if not isinstance(self.svg, Markup):
            object.__setattr__(self, "svg", Markup(str(self.svg)))
        if self.width not in ("full", "half", "third"):
            raise ValueError(f"width must be 'full', 'half' or 'third', got {self.width!r}")


@dataclass(frozen=True)
class Cell:
    """One table cell.

    Attributes
    ----------
    text : str
        Escaped.
    best : bool
        The best value of its row (highlighted and marked ◆).
    numeric : bool
        Right-aligned, tabular figures.
    title : str or None
        Hover text.
    href : str or None
        An in-page anchor (``'#...'``) only.
    muted : bool
        Greyed out (e.g. a source that is not significant).
    """

    text: str
    best: bool = False
    numeric: bool = False
    title: str | None = None
    href: str | None = None  # an in-page anchor ('#...') only
    muted: bool = False  # greyed out (e.g. a source that is not significant)


@dataclass(frozen=True)
class Table:
    """A table: column headers, rows of cells; the leading column(s) are row headers.

    Attributes
    ----------
    columns : sequence of str
    rows : sequence of sequence of Cell
    caption : str
    notes : sequence of str
        Lines under the table.
    group_rows : sequence of int
        Indices of rows that start a new group (ruled above).
    label_columns : int
        Leading columns rendered as row headers.
    """

    columns: Sequence[str]
    rows: Sequence[Sequence[Cell]]
    caption: str = ""
    notes: Sequence[str] = ()
    group_rows: Sequence[int] = ()  # indices of rows that start a new group (ruled above)
    label_columns: int = 1  # leading columns rendered as row headers


@dataclass(frozen=True)
class Preformatted:
    """Monospace text shown verbatim (escaped).

    Attributes
    ----------
    text : str
    caption : str
    """

    text: str
    caption: str = ""


Block = Union[Paragraph, FigureBlock, Table, Preformatted]


@dataclass
class Section:
    """A titled part of the report.

    Attributes
    ----------
    title : str
    blocks : list of Paragraph, FigureBlock, Table or Preformatted
    level : int
        2 for top-level sections (in the contents), 3 for subsections.
    anchor : str
        Its HTML id (made unique when the page is rendered).
    """

    title: str
    blocks: list[Block] = field(default_factory=list)
    level: int = 2
    anchor: str = ""

    def __post_init__(self) -> None:
        if self.level not in (2, 3):
            raise ValueError(f"level must be 2 or 3, got {self.level}")

    @property
    def n_figures(self) -> int:
        """The number of figures among the blocks."""
        return sum(isinstance(b, FigureBlock) for b in self.blocks)


def slug(text: str, taken: set[str]) -> str:
    """A unique HTML id made from ``text`` (ASCII letters, digits and dashes).

    Parameters
    ----------
    text : str
    taken : set of str
        Ids used already; the new one is added.

    Returns
    -------
    str
    """
    base = re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "section"
    out, k = base, 2
    while out in taken:
        out, k = f"{base}-{k}", k + 1
    taken.add(out)
    return out


def fmt_num(value: float | None, digits: int = 3) -> str:
    """A number for a table: ``digits`` significant figures, '—' when missing or not finite.

    Parameters
    ----------
    value : float or None
    digits : int
        Significant figures (large numbers are written whole, with thousands commas).

    Returns
    -------
    str
    """
    if value is None:
        return "—"
    try:
        v = float(value)
    except (TypeError, ValueError):
        return str(value)
    if v != v or v in (float("inf"), float("-inf")):
        return "—"
    if v == 0:
        return "0"
    if abs(v) >= 10 ** digits:
        return f"{v:,.0f}"
    return f"{v:.{digits}g}" if abs(v) >= 1e-3 else f"{v:.2e}"
