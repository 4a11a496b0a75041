"""Batch regression over folders of logs (``dbbkit batch``).

>>> from dbbkit.batch import run_batch                     # doctest: +SKIP
>>> from dbbkit.report.text import format_batch
>>> result = run_batch("sample_logs", "out", baseline="sample_logs/baseline.json")
>>> print(format_batch(result)); result.exit_code

Modules: :mod:`~dbbkit.batch.discover` (finding logs), :mod:`~dbbkit.batch.execute`
(process pool and Dask), :mod:`~dbbkit.batch.checks` (metrics and tolerances),
:mod:`~dbbkit.batch.baseline`, :mod:`~dbbkit.batch.junit`,
:mod:`~dbbkit.batch.progress`, :mod:`~dbbkit.batch.reports`, :mod:`~dbbkit.batch.run`.
"""
from dbbkit.batch.run import BatchResult, run_batch

__all__ = ["BatchResult", "run_batch"]
