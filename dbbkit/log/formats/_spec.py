"""Column specifications shared by the configurable readers (PMC6000 and mapped files)."""
from __future__ import annotations

from dataclasses import dataclass

from dbbkit.errors import excerpt


@dataclass(frozen=True)
class ColumnSpec:
    """Where a canonical signal comes from: ``canonical = raw * scale + offset``.

    Attributes
    ----------
    source : str or None
        Column name (text files), variable or path into a MATLAB file (``trace.Y(2).Data``,
        ``*`` for the file's only variable), or dSPACE signal name. None with ``column``:
        the column by number (text files) or of the only variable (MATLAB).
    scale : float or None
        Multiplier to the canonical unit; None means the format's default scale.
    offset : float
        Added after scaling, in the canonical unit.
    column : int or None
        1-based column: of a text file's rows (as ``cut -f`` and ``awk``), or of the
        MATLAB matrix named by ``source`` (as ``data(:, column)``).
    """

    source: str | None
    scale: float | None = None
    offset: float = 0.0
    column: int | None = None

    @property
    def label(self) -> str:
        """How messages name this source: ``'X1_Pos'``, ``'data' column 3``, ``column 3``."""
        if self.column is None:
            return excerpt(self.source, 60)
        if self.source is None:
            return f"column {self.column}"
        return f"{excerpt(self.source, 60)} column {self.column}"
