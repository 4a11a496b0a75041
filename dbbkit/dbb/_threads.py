"""A second thread for the independent stages of one long analysis, when a core is idle.

numpy releases the interpreter lock inside its large array operations, so two stages that
do not depend on each other (the diagnosis and the ISO 230-4 figures; two halves of the
bootstrap's blocks) can run at once on two cores. That pays only when

* the analysis is long (:data:`MIN_SAMPLES`): on a short log the hand-overs of the lock
  cost more than the thread saves;
* a core is idle at this instant: the threads running or runnable on the machine
  (``/proc/loadavg``, field 4, the caller included) are fewer than its cores. ``dbbkit
  batch --jobs N`` already fills the cores with processes, and a busy core gives the
  thread nothing (the kernel shares CPU time between sessions, not threads);
* BLAS runs one thread (:mod:`dbbkit._blas`, as the CLI and the batch workers set it): a
  multi-threaded BLAS in one stage and a second stage beside it would oversubscribe.

The work each thread does is exactly the work of the serial run, on its own arrays (no
shared mutable state), so the results are the same bits either way; the tests run both.
"""
from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from dbbkit import _blas, _cores

#: samples (all evaluation windows together) from which a second thread pays
MIN_SAMPLES = 200_000

#: None: decide by :func:`spare_core`; True/False: force (tests)
FORCE: bool | None = None


def spare_core(samples: int) -> bool:
    """Whether a second thread pays for an analysis of ``samples`` samples now.

    Parameters
    ----------
    samples : int
        Samples of the evaluation windows of the analysis.

    Returns
    -------
    bool
        :data:`FORCE` when it is set; else True when ``samples >= MIN_SAMPLES``, BLAS is
        limited to one thread, the process may run on two cores or more and fewer threads
        than cores run on the machine at this instant (module docstring).
    """
    if FORCE is not None:
        return FORCE
    if samples < MIN_SAMPLES or not _blas.one_blas_thread():
        return False
    return _cores.idle_core(_cores.running_threads(), unknown=False)


class Job:
    """``fn(*args, **kwargs)`` in a thread of its own (``parallel``) or, else, called by
    :meth:`result` (where the serial code would call it).

    Parameters
    ----------
    fn : callable
        The work; it must not write anything the caller reads or writes meanwhile.
    *args, **kwargs
        Its arguments.
    parallel : bool
        Start a thread now.
    """

    def __init__(self, fn: Callable[..., Any], *args: Any, parallel: bool,
                 **kwargs: Any) -> None:
        self._call = (fn, args, kwargs)
        self._done = False
        self._value: Any = None
        self._error: BaseException | None = None
        self._thread: threading.Thread | None = None
        if parallel:
            self._thread = threading.Thread(target=self._run, name="dbbkit-analysis",
                                            daemon=True)
            self._thread.start()

    def _run(self) -> None:
        fn, args, kwargs = self._call
        try:
            self._value = fn(*args, **kwargs)
        except BaseException as exc:  # handed to the caller by result()
            self._error = exc
        self._done = True

    def result(self) -> Any:
        """The value of the call (raising what it raised); waits for the thread.

        Returns
        -------
        object
            What ``fn`` returned.
        """
        if self._thread is not None:
            self._thread.join()
        elif not self._done:
            self._run()
        if self._error is not None:
            raise self._error
        return self._value

    def wait(self) -> None:
        """Wait for the thread, if any, without raising (cleanup after the caller failed).

        Returns
        -------
        None
        """
        if self._thread is not None:
            self._thread.join()
