"""The one error family of dbbkit.

Every error that a user can cause (bad input, bad options, unwritable output) is a
:class:`DbbkitError`. The CLI maps it to exit code 2 and prints one line; the
library never calls ``sys.exit``. Subclasses mix in the matching builtin so that
``except ValueError`` in user code keeps working (scikit-learn's ``NotFittedError``
idiom).
"""
from __future__ import annotations

from os import PathLike
from typing import Any

#: longest message an error keeps; a longer one is cut in the middle (a backstop:
#: readers quote offending values through :func:`excerpt`)
MAX_MESSAGE_CHARS = 1000


def excerpt(value: Any, limit: int = 40, *, quote: bool = True) -> str:
    """A short, printable excerpt of an offending value for an error message.

    Parameters
    ----------
    value : object
        The value (a str is used as is, anything else through ``str``).
    limit : int
        Most characters of the value that are kept; a longer value keeps its start and
        end around ``...`` and states its full length.
    quote : bool
        Return the ``repr`` of the excerpt (quotes, control characters escaped).

    Returns
    -------
    str
        At most about ``limit + 40`` characters, on one line.
    """
    text = value if isinstance(value, str) else str(value)
    n = len(text)
    if n > limit:
        head = max(1, limit * 2 // 3)
        tail = max(1, limit - head - 3)
        short = f"{text[:head]}...{text[-tail:]}"
        shown = repr(short) if quote else short.replace("\n", " ")
        return f"{shown} ({n} characters)"
    return repr(text) if quote else text.replace("\n", " ")


class DbbkitError(Exception):
    """Base class of every error that dbbkit raises on bad input.

    Parameters
    ----------
    message : str
        What is wrong and, where possible, what to do about it.
    path : str or path-like, optional
        The file concerned.
    line : int, optional
        1-based line number in that file, where known.
    field : str, optional
        Column, key or field name, where known.
    """

    def __init__(self, message: str, *, path: str | PathLike | None = None,
                 line: int | None = None, field: str | None = None):
        if len(message) > MAX_MESSAGE_CHARS:
            keep = MAX_MESSAGE_CHARS // 2
            message = (f"{message[:keep]} [... {len(message) - 2 * keep} characters "
                       f"omitted ...] {message[-keep:]}")
        super().__init__(message)
        self.message = message
        self.path = None if path is None else str(path)
        self.line = line
        self.field = field

    def __str__(self) -> str:
        where = []
        if self.path is not None:
            where.append(self.path if self.line is None else f"{self.path}:{self.line}")
        elif self.line is not None:
            where.append(f"line {self.line}")
        if self.field is not None:
            field = self.field if len(self.field) <= 80 else excerpt(self.field, 60, quote=False)
            where.append(f"field '{field}'")
        prefix = ", ".join(where)
        return f"{prefix}: {self.message}" if prefix else self.message


class UnknownFormatError(DbbkitError, ValueError):
    """No registered format recognises the file."""


class LogParseError(DbbkitError, ValueError):
    """A log file is malformed: syntax, column count, non-numeric text, truncation."""


class LogValidationError(DbbkitError, ValueError):
    """A log parsed but is inconsistent: missing signals, NaN, time base jumps, bad metadata."""


class MapError(DbbkitError, ValueError):
    """A TOML column map is malformed or names columns the data file lacks."""


class OutputError(DbbkitError, OSError):
    """An output cannot be written (unwritable, or exists and ``force`` is not set)."""


class AnalysisError(DbbkitError, ValueError):
    """The data cannot support the requested analysis (e.g. not a circle, < 1 revolution)."""


class IdentificationError(DbbkitError, ValueError):
    """The data cannot identify a model (poor excitation, too few samples, no plateaus)."""


class DesignError(DbbkitError, ValueError):
    """A controller cannot be designed from the profile (unstable model, unrealisable inverse)."""


class ProfileError(DbbkitError, ValueError):
    """A machine profile file is malformed or inconsistent."""


class SimulationError(DbbkitError, ValueError):
    """A simulation or replay request is inconsistent (unknown controller, sample-period mismatch)."""


class ConfigurationError(SimulationError):
    """A controller configuration name is not blocks of DESIGN.md joined by ``+`` with ``P``."""


class NotFittedError(DbbkitError, AttributeError):
    """An estimator was used before ``fit``."""


class UsageError(DbbkitError, ValueError):
    """A command-line or API argument is invalid."""
