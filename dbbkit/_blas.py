"""One BLAS thread per worker process.

dbbkit parallelises over files or logs, one core per worker. A multi-threaded BLAS inside
each worker only adds spinning threads that fight the other workers (measured on the
sample logs, 2 cores: 3.5x slower analyses in wall time), so workers pin BLAS and OpenMP
to one thread with :mod:`threadpoolctl`.
"""
from __future__ import annotations

import contextlib
import os
import sys
from typing import Any

_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
#: the thread variables :func:`single_threaded_blas_for_process` set itself (not the user)
_SET_HERE: dict[str, str] = {}
#: how many of this module's contexts that limit BLAS to one thread are open
_PINNED = [0]


@contextlib.contextmanager
def _counted(ctx: Any, pinned: bool) -> Any:
    """``ctx``, counted in :data:`_PINNED` while open when it limits BLAS to one thread."""
    with ctx:
        _PINNED[0] += pinned
        try:
            yield
        finally:
            _PINNED[0] -= pinned


def one_blas_thread() -> bool:
    """Whether BLAS runs one thread now because a context of this module limits it.

    Returns
    -------
    bool
        True inside :func:`single_threaded_blas` (with threadpoolctl) or
        :func:`single_threaded_blas_for_process` when it limited BLAS to one thread.
    """
    return _PINNED[0] > 0


def single_threaded_blas() -> Any:
    """A context manager limiting BLAS/OpenMP thread pools to one thread (null if
    threadpoolctl is absent)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return contextlib.nullcontext()
    import scipy.linalg  # noqa: F401  (scipy loads its own BLAS on import: load it first)
    import scipy.optimize  # noqa: F401
    return _counted(threadpool_limits(limits=1), True)


def single_threaded_blas_for_process() -> Any:
    """One BLAS thread for this process, cheaply: before numpy is loaded the thread-count
    environment variables suffice (read when each BLAS loads, and inherited by worker
    processes), so a command that never does linear algebra pays no scipy import; once
    numpy is loaded, its BLAS is limited with :mod:`threadpoolctl`, and a BLAS loaded
    later (scipy's) still reads the variables, so scipy is not imported for it. A thread
    count the user set is kept (then :func:`single_threaded_blas`, as before)."""
    # the variables this function set on an earlier call are not the user's (a second
    # call in the same process, e.g. ``cli.main`` called twice, would else import scipy)
    user_set = any(os.environ.get(var) != _SET_HERE.get(var) for var in _THREAD_VARS
                   if var in os.environ)
    for var in _THREAD_VARS:
        if var not in os.environ:
            os.environ[var] = _SET_HERE[var] = "1"
    if "numpy" in sys.modules:
        if user_set:
            return single_threaded_blas()
        try:
            from threadpoolctl import threadpool_limits
        except ImportError:
            return contextlib.nullcontext()
        return _counted(threadpool_limits(limits=1), True)
    # numpy not loaded: every BLAS loads with the variables' thread count
    return _counted(contextlib.nullcontext(),
                    all(os.environ[var] == "1" for var in _THREAD_VARS))
