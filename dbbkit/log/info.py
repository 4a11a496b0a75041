"""Summaries for ``dbbkit info``: of a log (:func:`log_info`), and of a file that is
not a log yet (:func:`file_info`): the signals of a dSPACE capture, to write its map.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from dbbkit.errors import excerpt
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


def format_info(info: dict[str, Any]) -> str:
    """Human-readable form of :func:`file_info` (a log, or what a foreign file holds)."""
    if isinstance(info.get("signals"), list):
        return _format_contents(info)
    if "variables" in info:
        return _format_variables(info)
    if "columns" in info:
        return _format_columns(info)
    lines = [f"{info['path']}  ({info['format']})",
             f"  samples      {info['samples']}",
             f"  period       {info['sample_period_s'] * 1e3:.6g} ms",
             f"  duration     {info['duration_s']:.6g} s",
             f"  axes         {', '.join(info['axes'])}"]
    tb = info.get("timing")
    if tb:
        lines.append(f"  jitter       max {tb['jitter_max_s'] * 1e6:.3g} us, "
                     f"RMS {tb['jitter_rms_s'] * 1e6:.3g} us; {tb['jumps']} jump(s), "
                     f"{tb['dropped_samples']} dropped sample(s)")
    lines.append("  signals")
    for name, s in info["signals"].items():
        lines.append(f"    {name:<7} [{s['unit']}]  {s['min']:.6g} .. {s['max']:.6g}")
    if info["metadata"]:
        lines.append("  metadata")
        for k, v in info["metadata"].items():
            lines.append(f"    {k:<16} {v}")
    for w in info["warnings"]:
        lines.append(f"  warning: {w}")
    return "\n".join(lines)


def _num(v: Any) -> str:
    return "-" if v is None else f"{v:.6g}"


def _format_contents(info: dict[str, Any]) -> str:
    name = Path(info["path"]).name
    lines = [f"{info['path']}  ({info['format']}: struct '{info['variable']}', "
             f"{len(info['signals'])} signals)"]
    if info.get("sample_period_s"):
        lines.append(f"  samples      {info['samples']}, period "
                     f"{info['sample_period_s'] * 1e3:.6g} ms, duration "
                     f"{info['duration_s']:.6g} s (X.Data)")
    width = max([len(s["name"]) for s in info["signals"]] + [6])
    lines.append(f"  {'signal':<{width}}  {'unit':<6} {'samples':>8} {'min':>12} {'max':>12}")
    for s in info["signals"]:
        lines.append(f"  {s['name']:<{width}}  {s['unit'] or '-':<6} {s['samples']:>8} "
                     f"{_num(s['min']):>12} {_num(s['max']):>12}")
    lines.append(f"  read {name} through a map with format = \"dspace\" naming these signals "
                 f"(dbbkit info {name} --suggest-map prints a starter map)")
    return "\n".join(lines)


def _format_variables(info: dict[str, Any]) -> str:
    lines = [f"{info['path']}  (MATLAB file, not a log: {len(info['variables'])} value(s))"]
    width = max([len(v["path"]) for v in info["variables"]] + [4])
    for v in info["variables"]:
        first = ""
        if "first" in v:
            vals = ", ".join(f"{x:.6g}" for x in v["first"][:5])
            first = f"  first: {vals}" + (" (row 1)" if len(v["shape"]) == 2
                                          and min(v["shape"]) > 1 else "")
        lines.append(f"  {v['path']:<{width}}  {v['what']}{first}")
    return "\n".join(lines)


def _format_columns(info: dict[str, Any]) -> str:
    lay = info["layout"]
    delim = {"\t": "tab", "whitespace": "whitespace"}.get(lay["delimiter"],
                                                          repr(lay["delimiter"]))
    bits = [f"delimiter {delim}", f"decimal {lay['decimal']!r}",
            "header row" if lay["header"] else "no header"]
    if lay["comment"]:
        bits.append(f"comments {lay['comment']!r}")
    if lay["skip_rows"]:
        bits.append(f"{lay['skip_rows']} line(s) before the "
                    f"{'header' if lay['header'] else 'data'}")
    lines = [f"{info['path']}  (text, not a log: {len(info['columns'])} columns, "
             f"{info['rows']} rows; {', '.join(bits)}; data from line "
             f"{lay['first_data_line']})"]
    for c in info["columns"]:
        name = excerpt(c["name"], 30) if c["name"] is not None else "-"
        vals = ", ".join(f"{x:.6g}" for x in c["first"][:5])
        lines.append(f"  column {c['column']:<3} {name:<24} {vals}"
                     f"{'  (increasing)' if c['increasing'] else ''}")
    return "\n".join(lines)
