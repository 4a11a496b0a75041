"""Summaries for ``dbbkit info``: of a log (:func:`log_info`), and of a file that is
not a log yet (:func:`file_info`): the signals of a dSPACE capture, to write its map.
"""
from __future__ import annotations

import os
from typing import Any

import numpy as np

from dbbkit.log.model import ServoLog
from dbbkit.log.validate import timing


def file_info(path: str | os.PathLike, map: str | os.PathLike | None = None, *,
              allow_time_jumps: bool = False) -> dict[str, Any]:
    """What ``dbbkit info`` shows: :func:`log_info` of the log read from ``path``, or,
    for a file that needs a map to be a log, what it holds: the signals of a dSPACE
    capture (:func:`dbbkit.log.survey.capture_info`), the variables of a MATLAB file or
    the columns of a delimited text file (:func:`dbbkit.log.survey.survey`). Such a
    summary has ``needs_map`` True.

    Parameters
    ----------
    path : str or path-like
        The file.
    map : str or path-like, optional
        A TOML column map.
    allow_time_jumps : bool
        Accept gaps in the time base.

    Returns
    -------
    dict
        What ``dbbkit info --json`` prints.

    Raises
    ------
    DbbkitError
        The file cannot be read.
    """
    from dbbkit.errors import UnknownFormatError
    from dbbkit.log.registry import read_log, sniff_format
    if map is None:
        try:
            fmt = sniff_format(path)
        except UnknownFormatError as exc:
            from dbbkit.log.survey import survey
            try:
                return survey(path)
            except UnknownFormatError:
                raise exc from None
        if fmt.name == "dspace":
            from dbbkit.log.survey import capture_info
            return capture_info(path)
    return log_info(read_log(path, map=map, allow_time_jumps=allow_time_jumps))


def log_info(log: ServoLog) -> dict[str, Any]:
    """A JSON-ready summary of ``log``.

    Keys: ``path``, ``format``, ``samples``, ``sample_period_s``, ``duration_s``,
    ``axes``, ``signals`` (per signal ``unit``, ``min``, ``max``), ``timing``
    (:class:`~dbbkit.log.validate.Timing` as a dict: jitter, jumps, dropped samples),
    ``metadata`` (set keys only) and ``warnings`` (from validation).

    Parameters
    ----------
    log : ServoLog
        A log as read (its ``source_path`` gives ``path``).

    Returns
    -------
    dict
        The summary, JSON-ready (times in s, signals in their units).
    """
    signals = {}
    for name, arr in log.columns.items():
        signals[name] = {"unit": log.units[name], "min": float(np.min(arr)),
                         "max": float(np.max(arr))}
    tb = timing(log.t, log.metadata.sample_period_s).to_dict() if log.n_samples > 1 else None
    return {"path": log.source_path, "format": log.source_format, "samples": log.n_samples,
            "sample_period_s": log.sample_period_s, "duration_s": log.duration_s,
            "axes": list(log.axes), "signals": signals, "timing": tb,
            "metadata": log.metadata.to_mapping(), "warnings": list(log.warnings)}
