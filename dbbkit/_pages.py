"""No transparent-huge-page advice for the large arrays of a command-line process.

numpy advises the Linux kernel to back every array of 4 MiB or more with transparent
huge pages (``madvise(MADV_HUGEPAGE)``). Under the common setting ``defrag = madvise``
(``/sys/kernel/mm/transparent_hugepage/defrag``), a page fault in such an array then
compacts memory on the spot to find 2 MiB of contiguous memory whenever none is free.
A ``dbbkit analyze`` of 10^6 samples touches a few hundred MB of fresh arrays once each,
so it pays that stall and gains nothing from fewer TLB misses. Measured on the 2-core
development machine (a virtual machine with fragmented memory), the same command took
1.4-2.5 s of system time with the advice and 0.3-0.4 s without it, at the same user
time (1.6-2.0 s); wall time fell from 2.7-3.3 s to 1.5-1.7 s. A user who sets
``NUMPY_MADVISE_HUGEPAGE`` keeps numpy's behaviour under their own setting.

Without the advice the same arrays are faulted in 4 KiB pages, and glibc's allocator hands
most of them back to the kernel when they are freed: an array of 128 KiB or more is
``mmap``-ed on its own, and a freed block at the top of the heap is returned once it
exceeds 128 KiB. The next array of that size is then faulted in, page by page, and zeroed
by the kernel again: ~137 000 minor faults for that analysis against ~16 000 for a bare
read of its log. :func:`reuse_freed_memory` tells glibc (``mallopt``) to serve arrays up
to 32 MiB from the heap and to keep freed memory for the next one; the command then
faults ~58 000 pages, its system time halves (0.21-0.25 s to 0.10-0.13 s) and its user
time stays the same, with the same JSON. The analysis' second thread (:mod:`dbbkit.dbb._threads`)
would get an allocator arena of its own, which keeps its own freed memory apart: with
one arena for every thread the threaded command faults ~64 000 pages instead of ~80 000.
"""
from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

_ENV = "NUMPY_MADVISE_HUGEPAGE"
#: glibc's ``mallopt`` parameters (malloc.h) and their defaults
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD, _M_ARENA_MAX = -1, -3, -8
_DEFAULT_THRESHOLD = 128 * 1024
#: arrays up to this size come from the heap (glibc's largest mmap threshold on 64 bits)
MMAP_THRESHOLD_BYTES = 32 * 1024 * 1024
#: freed memory kept at the top of the heap before any is returned to the kernel
TRIM_THRESHOLD_BYTES = 1024 * 1024 * 1024
#: a user's own allocator settings, which :func:`reuse_freed_memory` leaves alone
_MALLOC_ENV = ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "MALLOC_TOP_PAD_",
               "MALLOC_MMAP_MAX_", "MALLOC_ARENA_MAX", "GLIBC_TUNABLES")


def _multiarray():
    try:
        from numpy._core import multiarray
    except ImportError:  # pragma: no cover - numpy < 2
        from numpy.core import multiarray
    if not hasattr(multiarray, "_set_madvise_hugepage"):  # pragma: no cover
        return None
    return multiarray


@contextlib.contextmanager
def no_hugepage_advice() -> Iterator[None]:
    """Within the block, numpy gives no huge-page advice for new arrays (module docstring),
    and worker processes started in it (``NUMPY_MADVISE_HUGEPAGE=0``) neither.

    Nothing changes when the user set ``NUMPY_MADVISE_HUGEPAGE`` or this numpy has no
    such switch; on leaving, the previous setting is restored.

    Yields
    ------
    None
    """
    ma = _multiarray()
    if _ENV in os.environ or ma is None:
        yield
        return
    before = ma._set_madvise_hugepage(False)  # returns the previous setting
    os.environ[_ENV] = "0"
    try:
        yield
    finally:
        os.environ.pop(_ENV, None)
        ma._set_madvise_hugepage(before)


def _mallopt():
    """glibc's ``mallopt`` (None on another C library or when it cannot be loaded)."""
    try:
        if not os.confstr("CS_GNU_LIBC_VERSION"):
            return None
        import ctypes
        fn = ctypes.CDLL(None).mallopt
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not glibc
        return None
    fn.argtypes = (ctypes.c_int, ctypes.c_int)
    fn.restype = ctypes.c_int
    return fn


@contextlib.contextmanager
def reuse_freed_memory() -> Iterator[None]:
    """Within the block, glibc keeps freed arrays of up to 32 MiB for the next ones
    instead of handing them back to the kernel (module docstring).

    Sets ``M_MMAP_THRESHOLD`` to :data:`MMAP_THRESHOLD_BYTES` and ``M_TRIM_THRESHOLD`` to
    :data:`TRIM_THRESHOLD_BYTES` with ``mallopt``, and ``M_ARENA_MAX`` to 1 (threads
    started from then on share the main arena and its freed memory). Nothing changes
    when the user set one of glibc's malloc variables (``MALLOC_MMAP_THRESHOLD_``,
    ``MALLOC_TRIM_THRESHOLD_``, ``MALLOC_TOP_PAD_``, ``MALLOC_MMAP_MAX_``,
    ``MALLOC_ARENA_MAX``, ``GLIBC_TUNABLES``) or the C library is not glibc. On leaving,
    both thresholds return to glibc's default of 128 KiB (glibc then keeps that fixed
    value instead of adapting its mmap threshold to the sizes freed); the arena limit
    stays, as glibc fixes it when it first needs a new arena. Worker processes forked
    inside the block inherit the setting.

    Yields
    ------
    None
    """
    fn = None if any(k in os.environ for k in _MALLOC_ENV) else _mallopt()
    if fn is None:
        yield
        return
    fn(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)
    fn(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES)
    fn(_M_ARENA_MAX, 1)
    try:
        yield
    finally:
        fn(_M_MMAP_THRESHOLD, _DEFAULT_THRESHOLD)
        fn(_M_TRIM_THRESHOLD, _DEFAULT_THRESHOLD)
