"""Finding the logs in a folder tree.

Every regular file under the folder is sniffed with the format registry
(:mod:`dbbkit.log.registry`), so a log is found by its content whatever its
name. A file no format recognises is either

* *skipped* quietly (``README.md``, ``baseline.json``, pictures, notes...), or
* *suspect*: it looks like a log but cannot be one, so the batch reports it as a
  bad input (exit 2). A file is suspect when it is empty or unrecognised and its
  suffix is one only logs use (``.mcap``, ``.parquet``, ``.pmc``), or when its
  head carries a dbbkit or PMC6000 marker that the sniffers did not accept
  (a damaged header).

Hidden files and folders (name starting with ``.``), ``__pycache__`` and the
batch's own output folder are not searched. The order is the sorted relative
POSIX path, so discovery is deterministic.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from dbbkit.errors import DbbkitError, UsageError
from dbbkit.log.registry import SNIFF_BYTES, formats

#: Suffixes that only logs use: an unrecognised file with one of them is reported.
LOG_ONLY_SUFFIXES = (".mcap", ".parquet", ".pmc")
#: Byte markers of dbbkit's own text formats and of the PMC6000 trace.
LOG_MARKERS = (b"dbbkit-log", b"dbbkit-polar", b"[PMC6000")


@dataclass(frozen=True)
class Found:
    """One file found under the batch folder.

    Attributes
    ----------
    rel : str
        Path relative to the batch folder, POSIX separators (the identity's path part).
    path : Path
        The file on disk.
    format : str or None
        Registry name of the format that sniffed it; None for a suspect file.
    problem : str or None
        Why a suspect file cannot be a log (None for a log).
    """

    rel: str
    path: Path
    format: str | None
    problem: str | None = None


@dataclass(frozen=True)
class Discovery:
    """The result of :func:`discover_logs`: logs, suspect files, skipped files.

    Attributes
    ----------
    logs : tuple of Found
        Files a format recognised, sorted by relative path.
    suspect : tuple of Found
        Files that look like logs but cannot be one (bad inputs), with the problem.
    skipped : tuple of str
        Relative paths of the other files (not logs), sorted.
    """

    logs: tuple[Found, ...]
    suspect: tuple[Found, ...]
    skipped: tuple[str, ...]


def _classify(path: Path) -> tuple[str | None, str | None]:
    """(format name, None) for a log, (None, problem) for a suspect, (None, None) to skip."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(SNIFF_BYTES)
    except OSError as exc:
        return None, f"cannot read: {exc.strerror or exc}"
    for fmt in formats().values():
        if fmt.needs_map or fmt.read is None:
            continue
        try:
            if fmt.sniff(head, path):
                return fmt.name, None
        except Exception:  # a sniffer must not decide by crashing
            continue
    suffix = path.suffix.lower()
    if suffix in LOG_ONLY_SUFFIXES:
        if not head:
            return None, "file is empty"
        return None, f"a '{suffix}' file that no log reader recognises (damaged or truncated?)"
    if any(marker in head[:4096] for marker in LOG_MARKERS):
        return None, "has a log marker but its header is not recognised (damaged header?)"
    return None, None


def discover_logs(root: str | os.PathLike, *, exclude: tuple[Path, ...] = ()) -> Discovery:
    """Every log under ``root``, recursively, found by content sniffing.

    Parameters
    ----------
    root : path-like
        The batch folder.
    exclude : tuple of Path
        Folders not to search (the batch output folder when it lies inside ``root``).

    Returns
    -------
    Discovery
        ``logs`` and ``suspect`` sorted by relative path; ``skipped`` relative paths.

    Raises
    ------
    UsageError
        ``root`` is not a folder.
    """
    base = Path(root)
    if not base.is_dir():
        if base.exists():
            raise UsageError("is not a folder; dbbkit batch takes a folder of logs", path=base)
        raise DbbkitError("no such folder", path=base)
    excluded = {p.resolve() for p in exclude}
    logs: list[Found] = []
    suspect: list[Found] = []
    skipped: list[str] = []
    for dirpath, dirnames, filenames in os.walk(base):
        here = Path(dirpath)
        dirnames[:] = sorted(d for d in dirnames if not d.startswith(".") and d != "__pycache__"
                             and (here / d).resolve() not in excluded)
        for name in sorted(filenames):
            if name.startswith("."):
                continue
            path = here / name
            if not path.is_file():
                continue
            rel = path.relative_to(base).as_posix()
            fmt, problem = _classify(path)
            if fmt is not None:
                logs.append(Found(rel, path, fmt))
            elif problem is not None:
                suspect.append(Found(rel, path, None, problem))
            else:
                skipped.append(rel)
    key = lambda f: f.rel  # noqa: E731
    return Discovery(tuple(sorted(logs, key=key)), tuple(sorted(suspect, key=key)),
                     tuple(sorted(skipped)))
