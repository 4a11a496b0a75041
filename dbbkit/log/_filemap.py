"""Read-only memory maps of an open file, with every page faulted in before it is used.

Reading a file through a memory map skips the copy out of the page cache that ``read``
makes (Arrow's Parquet decoding reads the page-cache pages in place, and the SHA-256
takes the chunks it decoded). A plain map has a hazard a ``read`` has not: a page that cannot be read (an
I/O error, or a file cut shorter by another program meanwhile) is a ``SIGBUS`` on first
access, which ends the process. So no byte of a map is touched before its pages are
populated with ``madvise(MADV_POPULATE_READ)`` (Linux 5.14 and later), which fails with
an ``OSError`` instead; the caller then reads that part with ``read`` and gets the
ordinary error. Where the system cannot populate pages, :func:`map_file` returns None
and callers read as before.

Populated pages of a file map count in the process' resident set (as file pages) until
they are released (:func:`release`), so readers populate and release region by region.
"""
from __future__ import annotations

import mmap

#: ``madvise`` advice that faults pages in and reports failure (Linux 5.14+); Python
#: 3.11's mmap module does not name it
MADV_POPULATE_READ = getattr(mmap, "MADV_POPULATE_READ", 22)
_PAGE = mmap.PAGESIZE
_supported: bool | None = None  # learnt from the first map


def map_file(fd: int, size: int, offset: int = 0) -> mmap.mmap | None:
    """A read-only shared map of ``size`` bytes of the open file ``fd`` from ``offset``.

    No page is populated yet (:func:`populate` before reading a region).

    Parameters
    ----------
    fd : int
        An open file descriptor.
    size : int
        Bytes to map [bytes], at least 1 and within the file.
    offset : int
        Start in the file [bytes], a multiple of ``mmap.ALLOCATIONGRANULARITY``.

    Returns
    -------
    mmap.mmap or None
        None where the file cannot be mapped (a pipe, a special file) or the system
        cannot populate pages safely.
    """
    global _supported
    if _supported is False or size <= 0 or not hasattr(mmap, "MAP_SHARED"):
        return None
    try:
        mm = mmap.mmap(fd, size, flags=mmap.MAP_SHARED, prot=mmap.PROT_READ, offset=offset)
    except (OSError, ValueError, OverflowError):
        return None
    if _supported is None:
        try:
            mm.madvise(MADV_POPULATE_READ, 0, min(size, _PAGE))
            _supported = True
        except OSError as exc:
            import errno
            if exc.errno == errno.EINVAL:  # the kernel does not know the advice
                _supported = False
            mm.close()
            return None
        except (AttributeError, ValueError):  # no madvise on this platform
            _supported = False
            mm.close()
            return None
    return mm


def populate(mm: mmap.mmap, offset: int, length: int) -> None:
    """Fault in the pages of ``mm[offset:offset + length]`` (read from disk if needed).

    Parameters
    ----------
    mm : mmap.mmap
        A map from :func:`map_file`.
    offset, length : int
        The region [bytes]; clipped to the map.

    Raises
    ------
    OSError
        A page cannot be read (an I/O error, or the file is now shorter than the region):
        touching it would have been a ``SIGBUS``.
    """
    start = max(0, offset) // _PAGE * _PAGE
    end = min(len(mm), offset + length)
    if end > start:
        mm.madvise(MADV_POPULATE_READ, start, end - start)


def release(mm: mmap.mmap, offset: int, length: int) -> None:
    """Drop the pages of ``mm[offset:offset + length]`` from the process (not from the
    page cache): a file map's populated pages count in the resident set until then.

    Parameters
    ----------
    mm : mmap.mmap
        A map from :func:`map_file`.
    offset, length : int
        The region [bytes]; widened to whole pages, clipped to the map.
    """
    start = max(0, offset) // _PAGE * _PAGE
    end = min(len(mm), offset + length)
    if end > start:
        try:
            mm.madvise(mmap.MADV_DONTNEED, start, end - start)
        except (OSError, ValueError):
            pass


def close(mm: mmap.mmap | None) -> None:
    """Unmap ``mm`` unless a buffer of it is still exported (then it is unmapped when the
    last view of it goes).

    Parameters
    ----------
    mm : mmap.mmap or None
        The map (None: nothing to do).
    """
    if mm is None:
        return
    try:
        mm.close()
    except BufferError:
        pass
