"""The description of one log file format, :class:`LogFormat`.

Each module of :mod:`dbbkit.log.formats` defines one module-level ``FORMAT``; the
registry (:mod:`dbbkit.log.registry`) lists those modules in a static table and never
the other way round, so a format module imports only the recording model.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from dbbkit.log.model import ServoLog

#: how many leading bytes of a file a ``sniff`` function sees
SNIFF_BYTES = 65536


@dataclass(frozen=True)
class LogFormat:
    """One file format.

    Attributes
    ----------
    name : str
        Registry key (``'dbbkit-csv'``, ``'pmc6000'``, ``'mcap'``...).
    suffixes : tuple of str
        File suffixes, lower case with the dot; the first is the default for writing.
    sniff : callable(head: bytes, path: Path) -> bool
        True if ``head`` (the first :data:`SNIFF_BYTES` of the file) is this format.
        Must not raise.
    read : callable(path: Path, **options) -> ServoLog, or None if write-only
        Parses the file (reader options such as ``map`` or ``ballbar_test``).
    write : callable(log: ServoLog, path: Path, **options) -> None, or None if read-only
        Writes to exactly ``path`` (the registry handles atomicity and ``force``).
    description : str
        One line for ``dbbkit info --formats`` and the docs' format table.
    needs_map : bool
        Read only through a column map (``--map``); never chosen by sniffing.
    offers_bytes : bool
        ``read`` takes the keyword ``sink`` (given by :func:`dbbkit.log.registry.read_log`)
        and calls ``sink.offer(offset, data)`` with bytes it read from the file, at their
        file offset [bytes] (any order, overlaps allowed; ``data`` is not modified
        afterwards), so that the file's SHA-256 is computed from them instead of a
        second read of the file.
    """

    name: str
    suffixes: tuple[str, ...]
    sniff: Callable[[bytes, Path], bool]
    read: Callable[..., ServoLog] | None
    write: Callable[..., None] | None
    description: str
    needs_map: bool = False
    offers_bytes: bool = False
