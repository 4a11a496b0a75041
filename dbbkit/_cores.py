"""Whether a second thread of this process would find a core of its own at this instant.

Used by the readers (hashing a file while it is parsed) and by a long analysis (two
independent stages at once). The test is the instant count of threads running or
runnable on the machine (Linux ``/proc/loadavg``, field 4), not the 1-minute load
average: a read or an analysis lasts tens to hundreds of milliseconds and the other jobs
of a shared machine (test runs, benchmarks) last seconds, so what runs now predicts the
next moment; the average still remembers a minute ago. A busy core gives a second thread
nothing: the kernel shares CPU time between sessions (autogroup), not threads, so the
thread only adds the hand-overs of the interpreter lock (a hashing thread made a read
11 % slower at load 7-8 on 2 cores, measured).
"""
from __future__ import annotations

import os


def running_threads() -> int | None:
    """The threads running or runnable on the machine at this instant, the caller included.

    Returns
    -------
    int or None
        Field 4 of Linux ``/proc/loadavg`` (before the slash), or None where that is not
        readable.
    """
    try:
        with open("/proc/loadavg", "rb") as fh:
            return int(fh.read().split()[3].split(b"/")[0])
    except (OSError, ValueError, IndexError):
        return None


def idle_core(running: int | None, *, unknown: bool) -> bool:
    """Whether a second thread would find an idle core.

    Parameters
    ----------
    running : int or None
        Threads running now, the caller included (:func:`running_threads`).
    unknown : bool
        The answer when ``running`` is None (not readable on this platform).

    Returns
    -------
    bool
        False when the process' CPU affinity allows fewer than two cores; else
        ``running < os.cpu_count()`` (``unknown`` when ``running`` is None).
    """
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # no affinity on this platform
        cores = os.cpu_count() or 1
    if cores < 2:
        return False
    if running is None:
        return unknown
    return running < (os.cpu_count() or cores)
