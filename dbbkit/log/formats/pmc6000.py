"""PMC6000 trace (``.pmc``, ``.txt``): the motion card's recorder export (DESIGN.md, Formats).

No public specification of the card's export exists, so dbbkit defines the layout
and makes every name and scale configurable (:class:`PmcLayout`, or a TOML map with
``format = "pmc6000"``, docs/formats.md)::

    [PMC6000 TRACE]
    Ts_us=1000
    Axes=X,Y
    CountsPerMM=1000
    RpmPerCount=0.01
    AmpsPerCount=0.001
    Feed=3000
    ...
    [DATA]
    N X.CMD X.FB X.VCMD X.VEL X.IQ Y.CMD ...
    0 50000 50000 0 0 120 0 ...

Scaling: positions ``mm = counts / CountsPerMM`` (``X.CountsPerMM`` overrides per
axis), ``rpm = counts * RpmPerCount``, ``A = counts * AmpsPerCount``; time
``t = N * Ts_us / 1e6`` s. Columns may come in any order and optional ones may be
absent. The writer quantises to integer counts, so a round trip gives
``round(value * scale) / scale``; write -> read -> write is byte-identical.
"""
from __future__ import annotations

import io
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from dbbkit.errors import LogParseError, LogValidationError, excerpt
from dbbkit.log.formats._spec import ColumnSpec
from dbbkit.log.formats._text import rescan
from dbbkit.log.logformat import LogFormat
from dbbkit.log.model import AXES, METADATA_KEYS, Metadata, ServoLog, seal_array

#: canonical metadata key -> header key
DEFAULT_KEYS: Mapping[str, str] = MappingProxyType({
    "machine": "Machine", "test": "Test", "controller": "Controller", "feed_mm_min": "Feed",
    "radius_mm": "Radius", "center_x_mm": "CenterX", "center_y_mm": "CenterY",
    "direction": "Direction", "plane": "Plane", "lead_mm": "Lead", "feedback": "Feedback",
    "source": "Source", "notes": "Notes"})
#: canonical signal suffix -> column name pattern ({AXIS} = upper-case axis letter)
DEFAULT_SIGNALS: Mapping[str, str] = MappingProxyType({
    "cmd": "{AXIS}.CMD", "fb": "{AXIS}.FB", "vcmd": "{AXIS}.VCMD", "vel": "{AXIS}.VEL",
    "cur": "{AXIS}.IQ"})
#: signal suffix -> (scale header key, divide?) : positions divide by counts per mm
SCALE_KEYS: Mapping[str, tuple[str, bool]] = MappingProxyType({
    "cmd": ("CountsPerMM", True), "fb": ("CountsPerMM", True), "vcmd": ("RpmPerCount", False),
    "vel": ("RpmPerCount", False), "cur": ("AmpsPerCount", False)})
DEFAULT_SCALES = {"CountsPerMM": 1000.0, "RpmPerCount": 0.01, "AmpsPerCount": 0.001}
RESERVED = ("Ts_us", "Axes", "CountsPerMM", "RpmPerCount", "AmpsPerCount")
MAX_COUNTS = 2.0 ** 53


@dataclass(frozen=True)
class PmcLayout:
    """Names and scales of a PMC6000-style trace; the defaults are DESIGN.md's layout.

    Attributes
    ----------
    section, data_section : str
        Section titles (without brackets).
    index_column : str
        Sample counter column; ``t = N * period``. Absent -> row number.
    period_key : str
        Header key of the sample period, in units of ``period_unit_s`` seconds.
    period_unit_s : float
        Seconds per unit of the header's sample period (1e-6: microseconds).
    signals : mapping
        Signal suffix -> column name pattern with ``{AXIS}``.
    keys : mapping
        Canonical metadata key -> header key.
    columns : mapping of str to ColumnSpec
        Per canonical column overrides (source column, scale from raw to canonical
        unit, offset); a spec with ``scale=None`` keeps the header's scale.
    period_s : float, optional
        Fixed sample period overriding the header.
    metadata : mapping
        Fixed metadata overriding the header's.
    """

    section: str = "PMC6000 TRACE"
    data_section: str = "DATA"
    index_column: str = "N"
    period_key: str = "Ts_us"
    period_unit_s: float = 1e-6
    signals: Mapping[str, str] = field(default_factory=lambda: dict(DEFAULT_SIGNALS))
    keys: Mapping[str, str] = field(default_factory=lambda: dict(DEFAULT_KEYS))
    columns: Mapping[str, ColumnSpec] = field(default_factory=dict)
    period_s: float | None = None
    metadata: Mapping[str, Any] = field(default_factory=dict)


DEFAULT_LAYOUT = PmcLayout()


def sniff(head: bytes, path: Path) -> bool:
    """True when the text starts with the ``[PMC6000 TRACE]`` section (after a BOM and blanks).

    Parameters
    ----------
    head : bytes
        The first bytes of the file.
    path : pathlib.Path
        The file (not read again).

    Returns
    -------
    bool
        Whether this is a PMC6000 trace.
    """
    text = head.lstrip(b"\xef\xbb\xbf").lstrip()
    return text.upper().startswith(b"[PMC6000 TRACE]")


def _split_sections(text: str, layout: PmcLayout, path: Path
                    ) -> tuple[dict[str, str], int, list[str], str, int]:
    """Header dict, data-header line number, column names, body text, body first line."""
    sec = f"[{layout.section}]".upper()
    dsec = f"[{layout.data_section}]".upper()
    header: dict[str, str] = {}
    pos = 0
    lineno = 0
    seen_section = False
    n = len(text)
    while pos < n:
        end = text.find("\n", pos)
        end = n if end < 0 else end
        line = text[pos:end].strip()
        pos = end + 1
        lineno += 1
        if not line or line.startswith(";") or line.startswith("#"):
            continue
        up = line.upper()
        if up == sec:
            seen_section = True
            continue
        if up == dsec:
            break
        if not seen_section:
            raise LogParseError(f"expected the '[{layout.section}]' section first, got "
                                f"{excerpt(line, 40)}", path=path, line=lineno)
        key, sep, value = line.partition("=")
        if not sep or not key.strip():
            raise LogParseError(f"header line must be Key=Value, got {excerpt(line, 60)}",
                                path=path,
                                line=lineno)
        header[key.strip()] = value.strip()
    else:
        raise LogParseError(f"no '[{layout.data_section}]' section (file truncated?)",
                            path=path, line=lineno)
    # column header line
    while pos < n:
        end = text.find("\n", pos)
        end = n if end < 0 else end
        line = text[pos:end].strip()
        pos = end + 1
        lineno += 1
        if line:
            names = line.split()
            return header, lineno, names, text[pos:], lineno + 1
    raise LogParseError(f"no column header line after '[{layout.data_section}]'", path=path,
                        line=lineno + 1)


def _hget(header: Mapping[str, str], key: str) -> str | None:
    if key in header:
        return header[key]
    low = key.lower()
    for k, v in header.items():
        if k.lower() == low:
            return v
    return None


def _hfloat(header: Mapping[str, str], key: str, path: Path) -> float | None:
    raw = _hget(header, key)
    if raw is None or raw == "":
        return None
    try:
        v = float(raw)
    except ValueError:
        raise LogParseError(f"header key '{key}' must be a number, got {excerpt(raw)}", path=path,
                            field=key) from None
    if not np.isfinite(v) or v <= 0:
        raise LogParseError(f"header key '{key}' must be a positive number, got {excerpt(raw)}",
                            path=path, field=key)
    return v


def _parse_body(body: str, first_line: int, names: list[str], path: Path) -> np.ndarray:
    """Integer rows -> float array (rows, columns). Fast paths: pyarrow for single-space
    separated rows (what dbbkit writes), pandas' C engine for any whitespace; on failure
    a line-by-line re-scan names the bad line and column."""
    ncol = len(names)
    if not body or body.isspace():  # (no copy of the body, unlike strip())
        raise LogParseError("header only: no data rows", path=path, line=first_line)
    data = _fast_single_space(body, ncol)
    if data is not None:
        return data
    import pandas as pd
    try:
        df = pd.read_csv(io.StringIO(body), sep=r"\s+", header=None, names=range(ncol),
                         dtype=np.int64, engine="c", skip_blank_lines=True)
        data = df.to_numpy(dtype=np.float64)
        if data.shape[1] != ncol:
            raise ValueError("column count")
        return data
    except Exception:
        pass
    return rescan(body.splitlines(), first_line, names, path, str.split, integer=True)


def _fast_single_space(body: str, ncol: int) -> np.ndarray | None:
    import pyarrow as pa
    import pyarrow.csv as pc
    names = [f"c{i}" for i in range(ncol)]
    try:
        table = pc.read_csv(
            pa.py_buffer(body.encode("ascii")),
            read_options=pc.ReadOptions(column_names=names, block_size=1 << 23),
            parse_options=pc.ParseOptions(delimiter=" ", quote_char=False),
            convert_options=pc.ConvertOptions(column_types={n: pa.int64() for n in names},
                                              null_values=[], strings_can_be_null=False))
    except (pa.ArrowException, ValueError, UnicodeEncodeError):
        return None
    if table.num_rows == 0 or table.num_columns != ncol:
        return None
    out = np.empty((table.num_rows, ncol))
    for i in range(ncol):
        col = table.column(i)
        if col.null_count:
            return None
        # each chunk's int64 buffer viewed and cast into the column (Arrow's to_numpy
        # would import pandas, about 0.3 s per process)
        row = 0
        for chunk in col.chunks:
            n = len(chunk)
            out[row:row + n, i] = np.frombuffer(chunk.buffers()[1], dtype="<i8", count=n,
                                                offset=chunk.offset * 8)
            row += n
        if row != table.num_rows:
            return None
    return out


def read(path: Path, layout: PmcLayout | None = None) -> ServoLog:
    """Read a PMC6000 trace; see the module docstring for the layout and scaling.

    Parameters
    ----------
    path : pathlib.Path
        The trace file.
    layout : PmcLayout, optional
        Section, column and key names and scales (default: DESIGN.md's layout; a column
        map builds another).

    Returns
    -------
    ServoLog
        Positions [mm], velocities [mm/min], currents [A] scaled from the integer counts
        by the header's ``CountsPerMM``, ``RpmPerCount``, ``AmpsPerCount`` (or the map's
        scales); time ``N * Ts`` [s].

    Raises
    ------
    LogParseError
        Not UTF-8, a missing section or header key, an unknown or duplicate column, a
        non-integer value (with its line), no data rows.
    """
    layout = layout or DEFAULT_LAYOUT
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise LogParseError(f"not UTF-8/ASCII text (byte {exc.start})", path=path) from None
    header, hdr_line, names, body, first = _split_sections(text, layout, path)
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise LogParseError(f"duplicate column '{dup}' in the column header", path=path,
                            line=hdr_line, field=dup)
    data = _parse_body(body, first, names, path)
    if data.shape[0] == 0:
        raise LogParseError("header only: no data rows", path=path, line=first)
    index = {n: i for i, n in enumerate(names)}
    index_upper = {n.upper(): i for i, n in enumerate(names)}

    def col(name: str) -> int | None:
        return index.get(name, index_upper.get(name.upper()))

    columns: dict[str, np.ndarray] = {}
    # time base
    if layout.period_s is not None:
        period_s = float(layout.period_s)
        ts_raw = period_s / layout.period_unit_s
    else:
        ts_raw = _hfloat(header, layout.period_key, path)
        if ts_raw is None:
            raise LogParseError(f"header key '{layout.period_key}' (sample period) is missing; "
                                f"add it or give [time] period_s in a map", path=path,
                                field=layout.period_key)
        period_s = ts_raw * layout.period_unit_s
    tspec = layout.columns.get("t")
    if tspec is not None:
        c = col(tspec.source)
        if c is None:
            raise LogParseError(f"time column '{tspec.source}' not in the column header",
                                path=path, line=hdr_line, field=tspec.source)
        scale = period_s if tspec.scale is None else tspec.scale
        columns["t"] = data[:, c] * scale + tspec.offset
    else:
        c = col(layout.index_column)
        nvec = data[:, c] if c is not None else np.arange(data.shape[0], dtype=np.float64)
        if layout.period_unit_s == 1e-6:  # exact inverse of the writer's N = t / (Ts_us / 1e6)
            columns["t"] = nvec * ts_raw / 1e6
        else:
            columns["t"] = nvec * (ts_raw * layout.period_unit_s)
    used = {c} if tspec is None and c is not None else set()
    # signals
    for a in AXES:
        for suffix, pattern in layout.signals.items():
            canon = f"{a}_{suffix}"
            spec = layout.columns.get(canon)
            source = spec.source if spec is not None else pattern.replace("{AXIS}", a.upper())
            c = col(source)
            if c is None:
                if spec is not None:
                    raise LogParseError(f"map names column '{source}' for {canon}, but the "
                                        f"trace has only {', '.join(names)}", path=path,
                                        line=hdr_line, field=source)
                continue
            used.add(c)
            raw = data[:, c]
            if spec is not None and spec.scale is not None:
                columns[canon] = raw * spec.scale + spec.offset
                continue
            key, divide = SCALE_KEYS[suffix]
            s = _hfloat(header, f"{a.upper()}.{key}", path) or _hfloat(header, key, path)
            if s is None:
                raise LogParseError(f"header key '{key}' is missing (needed to scale "
                                    f"'{source}')", path=path, field=key)
            val = raw / s if divide else raw * s
            columns[canon] = val + spec.offset if spec is not None else val
    unknown = [n for i, n in enumerate(names) if i not in used]
    if unknown and not layout.columns:
        raise LogParseError(f"unknown column(s) {', '.join(unknown)} (expected N and "
                            f"{{AXIS}}.CMD/FB/VCMD/VEL/IQ; map other names with --map)",
                            path=path, line=hdr_line, field=unknown[0])
    # metadata
    meta: dict[str, Any] = {"sample_period_s": period_s}
    reverse = {v.lower(): k for k, v in layout.keys.items()}
    reserved = {layout.period_key.lower()} | {r.lower() for r in RESERVED}
    for k, v in header.items():
        kl = k.lower()
        if kl in reverse:
            meta[reverse[kl]] = v
        elif kl in reserved or any(kl == f"{a}.{r}".lower() for a in AXES for r in RESERVED):
            continue
        else:
            meta[k] = v
    meta.update(layout.metadata)
    metadata = Metadata.from_mapping(meta, path=str(path))
    # every column is a fresh result of the scaling above: handed over, not copied
    columns = {k: seal_array(v, k) for k, v in columns.items()}
    return ServoLog(columns=columns, metadata=metadata, source_format="pmc6000",
                    source_path=str(path), header=header)


def _num(v: float) -> str:
    v = float(v)
    if v.is_integer() and abs(v) < 1e15:
        return str(int(v))
    return repr(v)


def _scale(log: ServoLog, key: str, given: float | None) -> float:
    if given is not None:
        return float(given)
    if log.source_format == "pmc6000":
        raw = log.header.get(key)
        try:
            if raw is not None and float(raw) > 0:
                return float(raw)
        except ValueError:
            pass
    return DEFAULT_SCALES[key]


def _counts(values: np.ndarray, scale: float, divide: bool, name: str) -> np.ndarray:
    raw = values * scale if divide else values / scale
    if not np.all(np.isfinite(raw)) or np.any(np.abs(raw) >= MAX_COUNTS):
        raise LogValidationError(f"values of '{name}' do not fit integer counts at this scale "
                                 f"(|value / resolution| must stay below 2**53)", field=name)
    return np.round(raw).astype(np.int64)


def write(log: ServoLog, path: Path, *, counts_per_mm: float | None = None,
          rpm_per_count: float | None = None, amps_per_count: float | None = None) -> None:
    """Write a PMC6000 trace (integer counts, DESIGN.md's layout).

    Scales default to the source trace's (if it was one) or 1000 counts/mm, 0.01
    rpm/count, 0.001 A/count.

    Parameters
    ----------
    log : ServoLog
        The log to write; its time must advance by whole sample periods.
    path : pathlib.Path
        The file written (the registry's ``write_log`` makes the write atomic).
    counts_per_mm : float, optional
        Position resolution [counts/mm].
    rpm_per_count : float, optional
        Velocity resolution [rpm/count].
    amps_per_count : float, optional
        Current resolution [A/count].

    Raises
    ------
    LogValidationError
        Time not on whole sample periods, a value beyond 2**53 counts, or metadata a
        ``Key=Value`` header cannot hold.
    """
    scales = {"CountsPerMM": _scale(log, "CountsPerMM", counts_per_mm),
              "RpmPerCount": _scale(log, "RpmPerCount", rpm_per_count),
              "AmpsPerCount": _scale(log, "AmpsPerCount", amps_per_count)}
    t = log["t"]
    ts = log.sample_period_s
    ts_us = ts * 1e6
    if abs(ts_us - round(ts_us)) < 1e-6 * max(1.0, ts_us):
        ts_us = float(round(ts_us))
    n = np.round(t / (ts_us / 1e6)).astype(np.int64)
    if n.size > 1 and np.any(np.diff(n) <= 0):
        i = int(np.argmax(np.diff(n) <= 0))
        raise LogValidationError(f"time at sample {i + 2} does not advance by a whole sample "
                                 f"period ({ts} s); cannot write sample numbers", field="t")
    axes = [a for a in AXES if any(f"{a}_{s}" in log.columns for s in DEFAULT_SIGNALS)]
    lines = [f"[{DEFAULT_LAYOUT.section}]", f"Ts_us={_num(ts_us)}",
             f"Axes={','.join(a.upper() for a in axes)}"]
    lines += [f"{k}={_num(v)}" for k, v in scales.items()]
    md = log.metadata.to_mapping()
    for key in METADATA_KEYS:
        if key == "sample_period_s" or key not in md:
            continue
        val = md[key]
        text = _num(val) if isinstance(val, float) else str(val)
        if key == "direction":
            text = text.upper()
        lines.append(f"{DEFAULT_KEYS[key]}={_clean(text, key)}")
    for key, val in log.metadata.extra.items():
        if "=" in key or key.strip() != key or not key or key.startswith(("[", ";", "#")):
            raise LogValidationError("metadata key cannot be written to a PMC6000 header "
                                     "(no '=', brackets or surrounding spaces)", field=key)
        lines.append(f"{key}={_clean(str(val), key)}")
    lines.append(f"[{DEFAULT_LAYOUT.data_section}]")
    names = ["N"]
    mats = [n]
    for a in axes:
        for suffix, pattern in DEFAULT_SIGNALS.items():
            canon = f"{a}_{suffix}"
            if canon not in log.columns:
                continue
            key, divide = SCALE_KEYS[suffix]
            names.append(pattern.replace("{AXIS}", a.upper()))
            mats.append(_counts(log.columns[canon], scales[key], divide, canon))
    lines.append(" ".join(names))
    body = _format_int_rows(np.column_stack(mats))
    with open(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write("\n".join(lines) + "\n")
        fh.write(body)


def _clean(text: str, key: str) -> str:
    if "\n" in text or "\r" in text:
        raise LogValidationError("metadata value contains a line break, which a PMC6000 "
                                 "header cannot hold", field=key)
    return text.strip()


def _format_int_rows(mat: np.ndarray) -> str:
    import pandas as pd
    if mat.shape[0] == 0:
        return ""
    return pd.DataFrame(mat).to_csv(sep=" ", header=False, index=False, lineterminator="\n")


#: this module's entry in the registry's table (:data:`dbbkit.log.registry.BUILTIN`)
FORMAT = LogFormat("pmc6000", (".pmc", ".txt"), sniff, read, write,
                   "PMC6000 trace: [PMC6000 TRACE] Key=Value header, [DATA], integer counts")
