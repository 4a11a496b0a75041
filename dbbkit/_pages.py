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
"""
from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

_ENV = "NUMPY_MADVISE_HUGEPAGE"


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
