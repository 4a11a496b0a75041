"""Run the report's independent pieces of work in worker processes.

Analysing a group of logs and drawing its circle-test page, identifying the
machine, and drawing each replayed log's page do not depend on each other, so
:func:`executor` hands them to a :class:`~concurrent.futures.ProcessPoolExecutor`
(``fork`` start method, so workers start in milliseconds) when there are
enough of them, else to :class:`Inline`, which runs each task at once in this
process. Results, and so the report, are identical either way.

Logs travel to the workers as :class:`~dbbkit.log.model.ServoLog` objects (they pickle).
"""
from __future__ import annotations

import contextlib
import multiprocessing
import os
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from typing import Any


#: fewer tasks than this run inline (a pool costs more than it saves)
MIN_TASKS = 4


class Inline(Executor):
    """An executor that runs each task immediately, in this process."""

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        """Run ``fn(*args, **kwargs)`` now.

        Parameters
        ----------
        fn : callable
            The task.
        *args, **kwargs
            Its arguments.

        Returns
        -------
        Future
            Done: holding the result, or the exception (re-raised by ``.result()``).
        """
        fut: Future = Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # re-raised by .result(), as a pool would
            fut.set_exception(exc)
        return fut


@contextlib.contextmanager
def executor(jobs: int | None, n_tasks: int) -> Iterator[Executor]:
    """A process pool of ``jobs`` workers (None: one per core), or :class:`Inline` when
    there is one worker, few tasks, no ``fork``, or this is itself a daemonic pool worker
    (such as a ``dbbkit batch`` worker rendering per-log reports).

    Parameters
    ----------
    jobs : int or None
        Worker processes (None: one per core).
    n_tasks : int
        How many tasks will be submitted.

    Yields
    ------
    Executor
        The pool (shut down on exit) or an :class:`Inline`.
    """
    n = (os.cpu_count() or 1) if jobs is None else int(jobs)
    n = min(n, max(n_tasks, 1))
    if (n <= 1 or n_tasks < MIN_TASKS or "fork" not in multiprocessing.get_all_start_methods()
            or multiprocessing.current_process().daemon):  # a pool worker cannot fork a pool
        yield Inline()
        return
    with ProcessPoolExecutor(max_workers=n,
                             mp_context=multiprocessing.get_context("fork")) as pool:
        yield pool


def resolve(items: list) -> list:
    """Replace every :class:`~concurrent.futures.Future` in ``items`` by its result.

    Parameters
    ----------
    items : list
        Results and futures.

    Returns
    -------
    list
        The results, in order (a task's exception is raised here).
    """
    return [x.result() if isinstance(x, Future) else x for x in items]
