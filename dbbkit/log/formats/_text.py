"""Shared helpers of the text readers: fast numeric parsing with precise error lines.

The fast paths (pyarrow.csv, pandas' C engine) do not say *which* line is bad in a
way we can rely on, so on any failure (or a suspicious result such as NaN from a
short row) :func:`rescan` walks the lines in Python and raises a
:class:`~dbbkit.errors.LogParseError` naming the 1-based line and the column.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dbbkit.errors import LogParseError, excerpt


def rescan(lines: Sequence[str], first_line: int, names: Sequence[str], path: Path,
           split: Callable[[str], list[str]], *, integer: bool = False) -> np.ndarray:
    """Parse ``lines`` slowly and exactly; raise on the first bad line.

    Parameters
    ----------
    lines : sequence of str
        The data lines (blank lines are skipped).
    first_line : int
        1-based file line number of ``lines[0]``.
    names : sequence of str
        Column names, for the error message's field.
    split : callable
        Splits one line into its fields.
    integer : bool
        Accept only integers (PMC6000 counts).

    Returns
    -------
    ndarray, shape (rows, len(names))
    """
    ncol = len(names)
    out = np.empty((len(lines), ncol))
    k = 0
    kind = "an integer" if integer else "a number"
    for j, line in enumerate(lines):
        if not line.strip():
            continue
        parts = split(line)
        lineno = first_line + j
        if len(parts) != ncol:
            raise LogParseError(f"expected {ncol} fields ({', '.join(names)}), got {len(parts)}",
                                path=path, line=lineno)
        for c, p in enumerate(parts):
            tok = p.strip()
            try:
                v = int(tok) if integer else float(tok)
            except ValueError:
                raise LogParseError(f"not {kind}: {excerpt(tok)}", path=path, line=lineno,
                                    field=names[c]) from None
            if not integer and not math.isfinite(v):
                raise LogParseError(f"non-finite value {excerpt(tok)}; dbbkit does not fill gaps "
                                    f"(remove or repair the row)", path=path, line=lineno,
                                    field=names[c])
            out[k, c] = v
        k += 1
    return out[:k]



# ---- layouts of foreign text files ---------------------------------------------------
@dataclass(frozen=True)
class TextLayout:
    """How a delimited text file is laid out (a map's ``[read]`` table).

    Attributes
    ----------
    delimiter : str
        One character (``","``, ``";"``, ``"\\t"``, ``"|"``...) or ``"whitespace"`` (runs
        of spaces and tabs, leading ones ignored).
    decimal : str
        ``"."`` or ``","`` (decimal comma, e.g. ``1,5``; needs another delimiter).
    comment : str or None
        Lines whose first non-blank character is this are skipped (also at the end of
        a data line: the rest of the line is ignored).
    skip_rows : int
        Lines skipped at the start of the file, before anything else.
    header : bool
        The first line after ``skip_rows`` that is neither blank nor a comment names
        the columns; without a header, sources are column numbers.
    encoding : str
    """

    delimiter: str = ","
    decimal: str = "."
    comment: str | None = None
    skip_rows: int = 0
    header: bool = True
    encoding: str = "utf-8"

    def split(self, line: str) -> list[str]:
        """The fields of one line, stripped of blanks and surrounding double quotes."""
        if self.comment:
            line = line.split(self.comment, 1)[0]
        parts = line.split() if self.delimiter == "whitespace" else \
            line.rstrip("\r\n").split(self.delimiter)
        return [p.strip().strip('"').strip() for p in parts]

    def is_skipped(self, line: str) -> bool:
        """A blank line or a comment line."""
        s = line.strip()
        return not s or bool(self.comment and s.startswith(self.comment))

    def number(self, token: str) -> float:
        """One field as a float (``decimal`` applied); raises ValueError."""
        tok = token.strip()
        if self.decimal == ",":
            tok = tok.replace(",", ".")
        return float(tok)


def first_rows(lines: Sequence[str], layout: TextLayout, count: int = 1
               ) -> list[tuple[int, str]]:
    """The first ``count`` lines after ``skip_rows`` that are not blank or comments, as
    ``(0-based line index, line)``."""
    out = []
    for i in range(layout.skip_rows, len(lines)):
        if not layout.is_skipped(lines[i]):
            out.append((i, lines[i]))
            if len(out) >= count:
                break
    return out


def data_line_number(lines: Sequence[str], layout: TextLayout, start: int, row: int) -> int:
    """1-based file line of data row ``row`` (0-based) counted from line index ``start``,
    skipping blank and comment lines as the parser does."""
    k = -1
    for i in range(start, len(lines)):
        if not layout.is_skipped(lines[i]):
            k += 1
            if k == row:
                return i + 1
    return len(lines)
