"""The format registry and the one entry point, :func:`read_log` (ObsPy's ``read``).

The built-in formats are a static table, :data:`BUILTIN` (format name -> module, in
sniffing order); each module of :mod:`dbbkit.log.formats` defines one ``FORMAT`` and never
imports this registry. A module is imported when a file needs it: sniffing stops at the
first format that recognises the file, and a format given by name imports only its own,
so reading an MCAP file imports no other reader (the MATLAB and ballbar readers, last in
the table, cost about 10 ms of start-up); :func:`formats` imports them all.
:func:`read_log` sniffs the file's content (not only its suffix) to choose the
format, parses it, validates it (:mod:`dbbkit.log.validate`) and returns a
:class:`~dbbkit.log.model.ServoLog`. Any unexpected exception raised by a
parser becomes a :class:`~dbbkit.errors.LogParseError` naming the file, so bad
input never escapes as a traceback.
"""
from __future__ import annotations

import hashlib
import importlib
import os
import threading
from pathlib import Path
from typing import Any

from dbbkit import _cores
from dbbkit._io import atomic_path
from dbbkit.errors import DbbkitError, LogParseError, UnknownFormatError, UsageError
from dbbkit.log.logformat import SNIFF_BYTES, LogFormat
from dbbkit.log.model import ServoLog
from dbbkit.log.validate import validate_log

#: The built-in formats as (name, module) in sniffing order. Every sniffer tests a magic
#: prefix no other format's files start with (binary magics first, then the text magics),
#: so the order matters only for speed; ``mapped`` is never sniffed (it needs ``--map``).
BUILTIN: tuple[tuple[str, str], ...] = (
    ("mcap", "dbbkit.log.formats.mcapfmt"),          # b"\x89MCAP0\r\n"
    ("parquet", "dbbkit.log.formats.parquet"),       # b"PAR1"
    ("dbbkit-csv", "dbbkit.log.formats.dbbcsv"),     # "# dbbkit-log:"
    ("polar", "dbbkit.log.formats.polar"),           # "# dbbkit-polar:"
    ("pmc6000", "dbbkit.log.formats.pmc6000"),       # "[PMC6000 TRACE]"
    ("dspace", "dbbkit.log.formats.dspace"),         # MATLAB file: one struct with X, Y(k)
    ("qc20", "dbbkit.log.formats.qc20"),             # "sample_index,time_s,length_delta_um,..."
    ("mapped", "dbbkit.log.formats.mapped"),         # never sniffed (--map)
)

#: Every known format by name, in sniffing order: :data:`BUILTIN` (filled on first use by
#: :func:`formats`), then those added with :func:`register`.
FORMATS: dict[str, LogFormat] = {}
_EXTRA: dict[str, LogFormat] = {}
#: the built-in formats whose modules are imported so far (by :func:`_builtin`)
_LOADED: dict[str, LogFormat] = {}


def register(fmt: LogFormat) -> LogFormat:
    """Add a format not in :data:`BUILTIN` (a plugin), sniffed after the built-in ones.

    Parameters
    ----------
    fmt : LogFormat
        The format; one of the same name is replaced.

    Returns
    -------
    LogFormat
        ``fmt``.
    """
    _EXTRA[fmt.name] = fmt
    FORMATS.clear()
    return fmt


def _builtin(name: str, module: str) -> LogFormat:
    """The built-in format ``name`` of :data:`BUILTIN`, its module imported on first use."""
    fmt = _LOADED.get(name)
    if fmt is None:
        fmt = importlib.import_module(module).FORMAT
        if fmt.name != name:
            raise RuntimeError(f"{module}.FORMAT is named {fmt.name!r}, table says {name!r}")
        _LOADED[name] = fmt
    return fmt


def formats() -> dict[str, LogFormat]:
    """The known formats, by name, in sniffing order.

    Returns
    -------
    dict of str to LogFormat
        The built-in formats (their modules imported on first use) then the registered
        plugins.
    """
    if not FORMATS:
        table: dict[str, LogFormat] = {name: _builtin(name, module) for name, module in BUILTIN}
        table.update(_EXTRA)
        FORMATS.update(table)
    return FORMATS


def _in_order():
    """The formats in sniffing order, as :func:`formats` lists them, each built-in module
    imported only when the walk reaches it (a caller that stops at the first match
    imports no format after it)."""
    if FORMATS:
        yield from list(FORMATS.values())
        return
    for name, module in BUILTIN:
        yield _EXTRA[name] if name in _EXTRA else _builtin(name, module)
    builtin = {name for name, _ in BUILTIN}
    yield from [fmt for name, fmt in _EXTRA.items() if name not in builtin]


def _lookup(name: str) -> LogFormat | None:
    """The format named ``name`` (as ``formats().get(name)``), importing only its module."""
    if FORMATS or name in _EXTRA:
        return formats().get(name)
    module = dict(BUILTIN).get(name)
    return None if module is None else _builtin(name, module)


def sniff_format(path: str | os.PathLike) -> LogFormat:
    """The format whose ``sniff`` accepts the file's head.

    Parameters
    ----------
    path : str or path-like
        The file.

    Returns
    -------
    LogFormat
        The first format, in sniffing order, that recognises the content.

    Raises
    ------
    UnknownFormatError
        No format recognises the content.
    """
    p = Path(path)
    return _sniff(_head(p), p)


def _sniff(head: bytes, p: Path) -> LogFormat:
    """The format whose ``sniff`` accepts ``head`` (see :func:`sniff_format`)."""
    for fmt in _in_order():
        if fmt.needs_map or fmt.read is None:
            continue
        try:
            if fmt.sniff(head, p):
                return fmt
        except Exception:  # a sniffer must not decide by crashing
            continue
    if not head:
        raise UnknownFormatError("file is empty", path=p)
    fmts = formats()
    names = ", ".join(f.name for f in fmts.values() if f.read is not None and not f.needs_map)
    raise UnknownFormatError(f"unknown log format (recognised: {names}; for another layout "
                             f"pass a column map with --map)", path=p)


def _open(p: Path):
    """``p`` opened for binary reading; a missing or unreadable file is a DbbkitError."""
    try:
        return open(p, "rb")
    except FileNotFoundError:
        raise DbbkitError("no such file", path=p) from None
    except IsADirectoryError:
        raise DbbkitError("is a directory, not a log file", path=p) from None
    except OSError as exc:
        raise DbbkitError(f"cannot read: {exc.strerror}", path=p) from None


def _head(p: Path) -> bytes:
    """The first :data:`SNIFF_BYTES` of the file."""
    with _open(p) as fh:
        try:
            return fh.read(SNIFF_BYTES)
        except OSError as exc:
            raise DbbkitError(f"cannot read: {exc.strerror}", path=p) from None


#: files of at least this many bytes are hashed in a second thread while they are parsed
#: and validated (file reads and hashlib release the GIL) when a core is idle; smaller
#: ones at once, where a thread would cost more than it overlaps
OVERLAP_BYTES = 4 << 20
#: read block of the hash [bytes]: it stays in the core's cache between the copy out of
#: the page cache and the hash, is reused (no fresh pages per block), and is large enough
#: that the thread takes the interpreter lock only about 80 times for 80 MB
HASH_BLOCK_BYTES = 1 << 20
#: offered bytes the hash may keep ahead of its position (a chunk another of the
#: reader's threads read first): a few chunks, and at most 1/32 of the file
#: (:data:`MIN_HELD_BYTES` at least), so that they add little to the memory of a read;
#: beyond it the hash reads up to them itself
MAX_HELD_BYTES = 4 << 20
MIN_HELD_BYTES = 1 << 18
#: a gap of at most this many bytes before offered bytes (records the reader skipped,
#: such as MCAP message indexes between chunks) is read at once by the hash
GAP_READ_BYTES = 1 << 16


def _core_free() -> bool:
    """True when a second thread of this process would find a core of its own now
    (:func:`dbbkit._cores.idle_core`; where the running threads cannot be read, the hash
    takes a thread)."""
    return _cores.idle_core(_running_threads(), unknown=True)


_running_threads = _cores.running_threads


class _FileHash:
    """The head of a file for sniffing and the SHA-256 of all its bytes, from one opening.

    :meth:`start` chooses how the bytes after the head are hashed: in a thread that
    reads them while the caller parses (a large file, a core idle), or at once. In the
    latter case a reader that offers the bytes it reads (:attr:`LogFormat.offers_bytes`)
    has them hashed from :meth:`offer`, in its own threads, while they are still in the
    CPU's cache; the hash then reads only what the reader did not read. The hash always
    runs over the file's bytes in file order. :meth:`hexdigest` waits for it (and hashes
    what is left), :meth:`cancel` stops it.
    """

    def __init__(self, p: Path) -> None:
        self.path = p
        self._sha = hashlib.sha256()
        self._error: OSError | None = None
        self._stop = False
        self._thread: threading.Thread | None = None
        self._shared = False
        self._fh = _open(p)
        try:
            self.head = self._fh.read(SNIFF_BYTES)
            self._stat = os.fstat(self._fh.fileno())
            self._size = self._stat.st_size
        except OSError as exc:
            self._fh.close()
            raise DbbkitError(f"cannot read: {exc.strerror}", path=p) from None
        self._sha.update(self.head)
        self._pos = len(self.head)  # bytes hashed so far, from the start of the file
        self._parked: dict[int, memoryview] = {}  # offered bytes ahead of the hash
        self._parked_bytes = 0
        self._held = min(MAX_HELD_BYTES, max(MIN_HELD_BYTES, self._size // 32))
        self._lock = threading.Lock()

    def start(self, offers: bool = False) -> None:
        """Start hashing the bytes after the head.

        Parameters
        ----------
        offers : bool
            The reader will pass the bytes it reads to :meth:`offer`.
        """
        big = (len(self.head) == SNIFF_BYTES and self._size >= OVERLAP_BYTES
               and _core_free())
        if big:
            # a thread of its own reads the file: coupled to the reader's offers it made
            # MCAP reads slower (1.2x, the threads waiting on each other and the lock)
            self._thread = threading.Thread(target=self._run, daemon=True,
                                            name="dbbkit-sha256")
            self._thread.start()
        elif offers:
            self._shared = True
        else:
            self._run()
            self._raise()

    def _run(self) -> None:
        """Hash the rest of the file, reading it here."""
        try:
            self._hash_until(None)
        except OSError as exc:
            self._error = exc

    def offer(self, offset: int, data: Any) -> None:
        """Bytes the reader read from the file, for the hash (in any order, may overlap).

        Hashed at once in the caller's thread when they continue the hash (after a small
        gap the hash reads itself); ignored while a hash thread reads the file.

        Parameters
        ----------
        offset : int
            Their position in the file [bytes].
        data : bytes-like
            The bytes; not modified afterwards, and not kept once hashed.
        """
        if not self._shared or self._stop:
            return
        with self._lock:  # readers may offer from several threads
            try:
                self._consume(offset, data)
            except OSError as exc:
                self._error = self._error or exc

    def _consume(self, offset: int, data: Any) -> None:
        """Hash the part of ``data`` (at file ``offset``) that continues the hash.

        After a small gap (records the reader skipped, such as MCAP message indexes) the
        hash reads the gap itself. Bytes further ahead (a chunk another thread read
        first) wait while the held-bytes budget allows; else the hash reads up to them
        itself."""
        data = memoryview(data).cast("B")
        end = offset + len(data)
        if end <= self._pos:
            return
        if offset - self._pos > GAP_READ_BYTES:
            if self._parked_bytes + len(data) <= self._held:
                self._parked[offset] = data
                self._parked_bytes += len(data)
                return
            while self._parked and min(self._parked) < offset:  # the parked ones first
                if not self._hash_until(min(self._parked)):
                    return
                self._unpark()
        if offset > self._pos and not self._hash_until(offset):
            return  # the file ended before offset
        if end <= self._pos:
            return
        self._sha.update(data[self._pos - offset:])
        self._pos = end
        self._unpark()

    def _unpark(self) -> None:
        """Hash the parked bytes that now continue the hash (after a small gap, read)."""
        while self._parked:
            offset = min(self._parked)
            if offset - self._pos > GAP_READ_BYTES:
                return
            if offset > self._pos and not self._hash_until(offset):
                return
            data = self._parked.pop(offset)
            self._parked_bytes -= len(data)
            if offset + len(data) > self._pos:
                self._sha.update(data[self._pos - offset:])
                self._pos = offset + len(data)

    def _hash_until(self, stop: int | None) -> bool:
        """Read and hash the file from the hash's position to ``stop`` (None: the end);
        False when the file ended first."""
        # a gap gets a block of its size, dropped after it (no memory held meanwhile)
        need = HASH_BLOCK_BYTES if stop is None else min(HASH_BLOCK_BYTES, stop - self._pos)
        block = memoryview(bytearray(need))
        self._fh.seek(self._pos)
        while stop is None or self._pos < stop:
            if self._stop:
                return False
            want = block if stop is None else block[:min(len(block), stop - self._pos)]
            n = self._fh.readinto(want)
            if not n:
                return False
            self._sha.update(block[:n])
            self._pos += n
        return True

    def _hash_rest(self) -> None:
        """Hash what no offer covered: the parked bytes and the gaps, to the end."""
        self._unpark()
        while self._parked:
            if not self._hash_until(min(self._parked)):
                self._parked.clear()  # the file is shorter than the reader saw it
                break
            self._unpark()
        self._hash_until(None)

    def _raise(self) -> None:
        if self._error is not None:
            raise DbbkitError(f"cannot read: {self._error.strerror}", path=self.path)

    def hexdigest(self) -> str:
        """The hex SHA-256 of the file's bytes (waits for the hashing thread).

        Called after the parse: the file must not have changed since the opening (its
        size and modification time, from this opening: any write moves the latter), so
        that the digest is of the bytes the log was parsed from.

        Returns
        -------
        str
            64 hex digits.

        Raises
        ------
        DbbkitError
            The file cannot be read, or it changed while it was read.
        """
        try:
            if self._thread is not None:
                self._thread.join()
                self._thread = None
            elif self._shared and self._error is None:
                with self._lock:
                    try:
                        self._hash_rest()
                    except OSError as exc:
                        self._error = exc
                self._shared = False
            self._raise()
            try:
                now = os.fstat(self._fh.fileno())
            except OSError as exc:
                raise DbbkitError(f"cannot read: {exc.strerror}", path=self.path) from None
            if (now.st_size, now.st_mtime_ns) != (self._stat.st_size, self._stat.st_mtime_ns):
                raise DbbkitError("the file changed while it was read (another program "
                                  "writes it); read it again once it is complete",
                                  path=self.path)
        finally:
            self._parked.clear()
            self._fh.close()
        return self._sha.hexdigest()

    def cancel(self) -> None:
        """Stop hashing (the read failed) and wait for the thread to end."""
        self._stop = True
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        self._fh.close()


def read_log(path: str | os.PathLike, map: str | os.PathLike | None = None, *,
             format: str | None = None, validate: bool = True,
             allow_time_jumps: bool = False) -> ServoLog:
    """Read a servo log of any registered format.

    Parameters
    ----------
    path : str or path-like
        The log file.
    map : str or path-like, optional
        A TOML column map (docs/formats.md) for a foreign CSV, TSV or MATLAB file.
    format : str, optional
        A registry name, to skip sniffing.
    validate : bool
        Run :func:`dbbkit.log.validate.validate_log` (default True).
    allow_time_jumps : bool
        Accept gaps in the time base (reported as warnings instead of an error).

    Returns
    -------
    ServoLog
        With ``sha256`` set to the SHA-256 of the file's bytes, hashed from the same
        opening that reads the head for sniffing (a file of :data:`OVERLAP_BYTES` or more
        in a second thread while it is parsed and validated, when a core is idle;
        otherwise, for a format that offers the bytes it reads,
        :attr:`LogFormat.offers_bytes`, from those bytes, so the file is read once), so
        no part of the program hashes it again. A file whose size or modification time
        moved before the read ended is an error (the hash and the parse may have seen
        different bytes).

    Raises
    ------
    DbbkitError
        Unknown format, malformed or inconsistent content; the message names the
        file and, where known, the line or field.
    """
    p = Path(path)
    options: dict[str, Any] = {}
    if map is not None:
        fmt = _lookup("mapped")
        if fmt is None:
            raise UnknownFormatError("no column-map reader is registered", path=p)
        options = {"map_path": Path(map)}
    elif format is not None:
        fmt = _lookup(format)
        if fmt is None or fmt.read is None:
            readable = ", ".join(n for n, f in formats().items() if f.read is not None)
            raise UsageError(f"unknown format '{format}'; readable formats: {readable}",
                             field="format")
        if fmt.needs_map:
            raise UsageError(f"format '{format}' reads only through a column map; pass "
                             f"map= (--map MAP.toml)", field="map")
    digest = _FileHash(p)
    try:
        if map is None and format is None:
            fmt = _sniff(digest.head, p)
        if fmt.offers_bytes:
            options["sink"] = digest
        digest.start(offers=fmt.offers_bytes)
        log = _parse(fmt, p, options)
        if validate:
            log = validate_log(log, allow_time_jumps=allow_time_jumps)
        sha256 = digest.hexdigest()
    except BaseException:
        digest.cancel()
        raise
    return log.replace(sha256=sha256)


def _parse(fmt: LogFormat, p: Path, options: dict[str, Any]) -> ServoLog:
    """``fmt.read(p, **options)``; an unexpected exception becomes a LogParseError."""
    try:
        return fmt.read(p, **options)
    except DbbkitError as exc:
        if exc.path is None:
            exc.path = str(p)
        raise
    except MemoryError:
        raise
    except Exception as exc:  # a parser bug or exotic corruption: still one clear line
        raise LogParseError(f"cannot parse as {fmt.name}: {type(exc).__name__}: {exc}",
                            path=p) from exc


def format_for_output(path: str | os.PathLike, format: str | None = None) -> LogFormat:
    """The writable format named ``format``, or the one owning the path's suffix.

    Parameters
    ----------
    path : str or path-like
        The file to write.
    format : str, optional
        A writable registry name; default from the suffix of ``path``.

    Returns
    -------
    LogFormat
        A format with a writer.

    Raises
    ------
    UsageError
        The name is not a writable format, or the suffix belongs to none.
    """
    p = Path(path)
    if format is not None:
        fmt = _lookup(format)
        if fmt is None or fmt.write is None:
            writable = ", ".join(n for n, f in formats().items() if f.write is not None)
            raise UsageError(f"cannot write format '{format}'; writable formats: {writable}",
                             field="format")
        return fmt
    suffix = p.suffix.lower()
    for fmt in _in_order():
        if fmt.write is not None and suffix in fmt.suffixes:
            return fmt
    fmts = formats()
    writable = ", ".join(f"{f.suffixes[0]} ({n})" for n, f in fmts.items() if f.write is not None)
    raise UsageError(f"cannot tell the output format from suffix '{suffix}'; use one of "
                     f"{writable}", path=p)


def write_log(log: ServoLog, path: str | os.PathLike, *, format: str | None = None,
              force: bool = False, **options: Any) -> Path:
    """Write ``log`` atomically; the format follows ``format`` or the suffix.

    Parameters
    ----------
    log : ServoLog
        The log to write.
    path : str or path-like
        The file to write.
    format : str, optional
        A writable registry name; default from the suffix.
    force : bool
        Overwrite an existing file.
    **options
        Passed to the format's writer.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    OutputError
        The file exists (and ``force`` is False) or cannot be written.
    """
    fmt = format_for_output(path, format)
    with atomic_path(path, force=force) as tmp:
        fmt.write(log, tmp, **options)
    return Path(path)
