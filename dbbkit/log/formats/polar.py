"""Polar trace (``.csv`` with ``# dbbkit-polar: 1``): an external ballbar's record of
angle [deg] and radial deviation [µm] per sample (DESIGN.md, Formats)::

    # dbbkit-polar: 1
    # radius_mm: 150
    # feed_mm_min: 1000
    # direction: ccw
    angle_deg,radial_deviation_um
    0.0,1.23

Reading places the samples on the nominal circle so that the circular-test analysis
treats them like any circle (ISO 230-4 evaluates the radial deviation from the
nominal path):

* ``x_cmd, y_cmd = centre + R (cos θ, sin θ)`` (the nominal point at angle θ);
* ``x_fb, y_fb = centre + (R + dr) (cos θ, sin θ)`` with ``dr`` in mm;
* ``t`` = arc length ``R |θ - θ0|`` / feed when ``feed_mm_min`` is given (angles
  unwrapped), else ``i * sample_period_s``; with neither it is an error;
* metadata ``feedback = ballbar``, ``test = circle``; ``direction`` is taken from the
  header, else from the sense of the angles; centre defaults to (0, 0).

Writing does the inverse from a circle log (angle of the feedback point about the
centre, deviation of its radius from ``radius_mm``).
"""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from dbbkit.errors import LogParseError, LogValidationError, excerpt
from dbbkit.log.formats._text import rescan
from dbbkit.log.formats.dbbcsv import _encode_value, _fast, _split_header
from dbbkit.log.logformat import LogFormat
from dbbkit.log.model import Metadata, ServoLog

MAGIC = "# dbbkit-polar:"
COLUMNS = ("angle_deg", "radial_deviation_um")


def sniff(head: bytes, path: Path) -> bool:
    """True when the file starts with ``# dbbkit-polar:`` (after a BOM).

    Parameters
    ----------
    head : bytes
        The first bytes of the file.
    path : pathlib.Path
        The file (not read again).

    Returns
    -------
    bool
        Whether this is a polar trace.
    """
    return head.lstrip(b"\xef\xbb\xbf").startswith(MAGIC.encode())


def read(path: Path) -> ServoLog:
    """Read a polar trace as a ServoLog on the nominal circle (module docstring).

    Parameters
    ----------
    path : pathlib.Path
        The ``.polar.csv`` file (angle [deg], radial deviation [µm]).

    Returns
    -------
    ServoLog
        ``x_cmd, y_cmd`` on the nominal circle and ``x_fb, y_fb`` at ``R + dr`` [mm]; time
        from the arc length and ``feed_mm_min``, or from ``sample_period_s`` [s];
        metadata ``feedback = ballbar``, ``test = circle``.

    Raises
    ------
    LogParseError
        An unsupported version, wrong columns, no rows, a non-numeric value.
    LogValidationError
        No ``radius_mm``, or neither ``feed_mm_min`` nor ``sample_period_s``.
    """
    data = path.read_bytes()
    meta, hdr_line, header, body_at = _split_header(data, path)
    version = meta.pop("dbbkit-polar", None)
    if version != "1":
        raise LogParseError(f"unsupported dbbkit-polar version {excerpt(version)} "
                            f"(this dbbkit reads "
                            f"1)", path=path, line=1, field="dbbkit-polar")
    names = [c.strip() for c in header.split(",")]
    if sorted(names) != sorted(COLUMNS):
        raise LogParseError(f"header must name the columns {', '.join(COLUMNS)}, got "
                            f"{excerpt(header.strip())}", path=path, line=hdr_line)
    body = memoryview(data)[body_at:]
    if not bytes(body).strip():
        raise LogParseError("header only: no data rows", path=path, line=hdr_line + 1)
    cols = _fast(body, names)
    if cols is None:
        text = bytes(body).decode("utf-8", errors="replace")
        mat = rescan(text.splitlines(), hdr_line + 1, names, path, lambda s: s.split(","))
        cols = {n: mat[:, i] for i, n in enumerate(names)}
    angle = cols["angle_deg"]
    dev_um = cols["radial_deviation_um"]
    md = Metadata.from_mapping(meta, path=str(path))
    if md.radius_mm is None:
        raise LogValidationError("a polar trace needs '# radius_mm: R' (the nominal radius)",
                                 path=path, field="radius_mm")
    r = md.radius_mm
    cx = md.center_x_mm or 0.0
    cy = md.center_y_mm or 0.0
    theta = np.unwrap(np.radians(angle))
    changes: dict = {"feedback": "ballbar", "test": "circle", "center_x_mm": cx,
                     "center_y_mm": cy}
    if md.feed_mm_min is not None:
        t = r * np.abs(theta - theta[0]) / (md.feed_mm_min / 60.0)
        changes["sample_period_s"] = None
    elif md.sample_period_s is not None:
        t = np.arange(angle.size, dtype=np.float64) * md.sample_period_s
    else:
        raise LogValidationError("a polar trace needs '# feed_mm_min' (time from arc length) "
                                 "or '# sample_period_s'", path=path, field="feed_mm_min")
    if md.direction is None and angle.size > 1:
        changes["direction"] = "ccw" if theta[-1] >= theta[0] else "cw"
    mapping = {**md.to_mapping(), **changes}
    metadata = Metadata.from_mapping({k: v for k, v in mapping.items() if v is not None},
                                     path=str(path))
    c, s = np.cos(theta), np.sin(theta)
    rf = r + dev_um * 1e-3
    columns = {"t": t, "x_cmd": cx + r * c, "y_cmd": cy + r * s, "x_fb": cx + rf * c,
               "y_fb": cy + rf * s}
    return ServoLog(columns=columns, metadata=metadata, source_format="polar",
                    source_path=str(path), header={**meta, "dbbkit-polar": version})


def write(log: ServoLog, path: Path) -> None:
    """Write the feedback of a circle log as a polar trace (needs ``radius_mm``).

    Parameters
    ----------
    log : ServoLog
        A circle log with ``x_fb``, ``y_fb`` [mm] and metadata ``radius_mm``.
    path : pathlib.Path
        The file written.

    Raises
    ------
    LogValidationError
        No ``radius_mm`` metadata or no ``x_fb``/``y_fb`` columns.
    """
    md = log.metadata
    if md.radius_mm is None:
        raise LogValidationError("writing a polar trace needs metadata 'radius_mm'",
                                 field="radius_mm")
    if "x_fb" not in log.columns or "y_fb" not in log.columns:
        raise LogValidationError("writing a polar trace needs x_fb and y_fb", field="x_fb")
    cx = md.center_x_mm or 0.0
    cy = md.center_y_mm or 0.0
    dx = log["x_fb"] - cx
    dy = log["y_fb"] - cy
    angle = np.degrees(np.unwrap(np.arctan2(dy, dx)))
    dev = (np.hypot(dx, dy) - md.radius_mm) * 1e3
    meta = {k: v for k, v in md.to_mapping().items() if k not in ("test", "feedback")}
    if md.feed_mm_min is not None:
        meta.pop("sample_period_s", None)
    elif "sample_period_s" not in meta:
        meta["sample_period_s"] = log.sample_period_s
    lines = ["# dbbkit-polar: 1"]
    for key, value in meta.items():
        text = repr(value) if isinstance(value, float) else str(value)
        lines.append(f"# {key}: {_encode_value(text)}")
    lines.append(",".join(COLUMNS))
    buf = io.StringIO()
    buf.write("\n".join(lines) + "\n")
    for a, d in zip(angle.tolist(), dev.tolist()):
        buf.write(f"{a!r},{d!r}\n")
    path.write_text(buf.getvalue(), encoding="utf-8")


#: this module's entry in the registry's table (:data:`dbbkit.log.registry.BUILTIN`)
FORMAT = LogFormat("polar", (".polar.csv",), sniff, read, write,
                   "polar trace (ballbar): '# dbbkit-polar: 1', angle_deg, radial_deviation_um")
