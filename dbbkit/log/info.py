"""Summaries for ``dbbkit info``: of a log (:func:`log_info`), and of a file that is
not a log yet (:func:`file_info`): the signals of a dSPACE capture, to write its map.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from dbbkit.log.model import ServoLog
from dbbkit.log.validate import timing


def file_info(path: str | os.PathLike, map: str | os.PathLike | None = None, *,
              allow_time_jumps: bool = False) -> dict[str, Any]:
    """What ``dbbkit info`` shows: :func:`log_info` of the log read from ``path``, or,
    for a file that needs a map to be a log (a dSPACE capture), what it holds
    (:func:`capture_info`).

    Raises
    ------
    DbbkitError
        The file cannot be read.
    """
    from dbbkit.log.registry import read_log, sniff_format
    if map is None and sniff_format(path).name == "dspace":
        return capture_info(path)
    return log_info(read_log(path, map=map, allow_time_jumps=allow_time_jumps))


def capture_info(path: str | os.PathLike) -> dict[str, Any]:
    """The signals of a dSPACE ControlDesk capture, JSON-ready.

    Keys: ``path``, ``format`` (``"dspace"``), ``variable`` (the top-level struct),
    ``samples``, ``sample_period_s`` (median step of ``X.Data``), ``duration_s``, ``needs_map``
    (True) and ``signals``: a list of ``{"name", "unit", "samples", "min", "max",
    "x_index"}`` in capture order (names are cleaned block paths).
    """
    from dbbkit.log.formats.dspace import capture
    cap = capture(path)
    t = cap.times[0]
    steps = np.diff(t)
    signals = []
    for s in cap.signals:
        finite = s.data[np.isfinite(s.data)]
        signals.append({"name": s.name, "unit": s.unit, "samples": int(s.data.size),
                        "min": float(finite.min()) if finite.size else None,
                        "max": float(finite.max()) if finite.size else None,
                        "x_index": s.x_index})
    return {"path": str(path), "format": "dspace", "variable": cap.variable,
            "samples": int(t.size),
            "sample_period_s": float(np.median(steps)) if steps.size else None,
            "duration_s": float(t[-1] - t[0]) if t.size else 0.0,
            "needs_map": True, "signals": signals}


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
    """Human-readable form of :func:`log_info` or :func:`capture_info`."""
    if isinstance(info.get("signals"), list):
        return _format_contents(info)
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
                 f"(docs/formats.md, \"Reading real captures\")")
    return "\n".join(lines)
