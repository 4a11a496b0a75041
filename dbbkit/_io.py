"""Atomic, no-clobber output: the one way dbbkit writes files.

A writer gets a temporary path in the destination folder; on success it is
renamed over the destination with :func:`os.replace` (atomic on POSIX), on any
error it is removed. An existing destination is refused unless ``force``.
"""
from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from dbbkit.errors import OutputError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def check_writable(path: str | os.PathLike, *, force: bool = False) -> Path:
    """Raise :class:`OutputError` if ``path`` exists (without ``force``) or its folder is unusable.

    Parameters
    ----------
    path : str or path-like
        The destination file.
    force : bool
        Replace an existing file.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    OutputError
        The file exists (without ``force``), is a directory, or its folder is missing or
        not writable.
    """
    p = Path(path)
    if p.exists() and not force:
        raise OutputError("output already exists; pass --force (force=True) to overwrite",
                          path=p)
    if p.exists() and p.is_dir():
        raise OutputError("output is a directory", path=p)
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise OutputError(f"folder '{parent}' does not exist", path=p)
    if not os.access(parent, os.W_OK):
        raise OutputError(f"folder '{parent}' is not writable", path=p)
    return p


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, *, force: bool = False) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; move it into place when the block succeeds.

    The temporary file is removed on any error; a destination that appeared meanwhile is
    not overwritten without ``force``.

    Parameters
    ----------
    path : str or path-like
        The destination file.
    force : bool
        Replace an existing file.

    Yields
    ------
    pathlib.Path
        The temporary file to write (created empty, with the usual permissions).

    Raises
    ------
    OutputError
        The file exists (without ``force``), is a directory, or its folder is missing or
        not writable; or the temporary file cannot be made or moved.

    Examples
    --------
    >>> with atomic_path("out.csv", force=True) as tmp:   # doctest: +SKIP
    ...     tmp.write_text("...")
    """
    p = check_writable(path, force=force)
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent or ".")
    except OSError as exc:
        raise OutputError(f"cannot create a file: {exc.strerror}", path=p) from None
    os.close(fd)
    tmp = Path(tmp_name)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; outputs get the usual mode
    try:
        yield tmp
        if p.exists() and not force:  # appeared meanwhile
            raise OutputError("output already exists; pass --force to overwrite", path=p)
        os.replace(tmp, p)
    except OSError as exc:
        if isinstance(exc, OutputError):
            raise
        raise OutputError(f"cannot write: {exc.strerror or exc}", path=p) from None
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def write_text(path: str | os.PathLike, text: str, *, force: bool = False) -> Path:
    """Atomically write UTF-8 text.

    Parameters
    ----------
    path : str or path-like
        The destination file.
    text : str
        The content.
    force : bool
        Replace an existing file.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    OutputError
        The file exists (without ``force``), is a directory, or its folder is missing or
        not writable.
    """
    with atomic_path(path, force=force) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_bytes(path: str | os.PathLike, data: bytes, *, force: bool = False) -> Path:
    """Atomically write bytes.

    Parameters
    ----------
    path : str or path-like
        The destination file.
    data : bytes
        The content.
    force : bool
        Replace an existing file.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    OutputError
        The file exists (without ``force``), is a directory, or its folder is missing or
        not writable.
    """
    with atomic_path(path, force=force) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def sha256_file(path: str | os.PathLike | None) -> str | None:
    """Hex SHA-256 of a file's bytes, streamed; None when there is no readable file.

    Parameters
    ----------
    path : str or path-like or None
        The file.

    Returns
    -------
    str or None
        64 hex digits, or None for no path or an unreadable file.
    """
    import hashlib
    if not path:
        return None
    h = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 22), b""):
                h.update(chunk)
    except OSError:
        return None
    return h.hexdigest()


def sha256_text(text: str) -> str:
    """Hex SHA-256 of the file :func:`write_text` writes for ``text`` (its UTF-8 bytes).

    Parameters
    ----------
    text : str
        The text.

    Returns
    -------
    str
        64 hex digits.
    """
    import hashlib
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def json_safe(obj):
    """Plain JSON values: mappings and sequences recursed, numpy scalars to int/float/bool,
    NaN and inf to None (JSON has no NaN; dbbkit writes ``null``).

    Parameters
    ----------
    obj : object
        A value made of mappings, sequences, numpy arrays and scalars, str, None.

    Returns
    -------
    object
        The same structure of dict, list, int, float, bool, str and None.
    """
    import math
    from collections.abc import Mapping

    import numpy as np
    isfinite = math.isfinite

    def plain(obj):
        kind = type(obj)  # the plain Python types first (most of an analysis' values)
        if kind is float:
            return obj if isfinite(obj) else None
        if kind is str or obj is None or kind is bool or kind is int:
            return obj
        if kind is dict or isinstance(obj, Mapping):
            return {k if type(k) is str else str(k): plain(v) for k, v in obj.items()}
        if kind is list or isinstance(obj, (list, tuple)):
            return [plain(v) for v in obj]
        if isinstance(obj, (bool, np.bool_)):
            return bool(obj)
        if isinstance(obj, (int, np.integer)):
            return int(obj)
        if isinstance(obj, (float, np.floating)):
            v = float(obj)
            return v if isfinite(v) else None
        return obj
    return plain(obj)
