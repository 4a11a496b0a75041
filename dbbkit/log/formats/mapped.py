"""Mapped files: any CSV, TSV or MATLAB ``.mat`` (or a PMC6000-style trace with other
names and scales) read through a TOML column map (``--map``; docs/formats.md).

A map::

    format = "csv"     # "csv" | "tsv" | "mat" | "dspace" | "pmc6000"; default from suffix
    [read]             # optional, text files only
    delimiter = ","    # default "," (csv) or "\\t" (tsv); ";", "whitespace", any 1 char
    decimal = "."      # or ","
    comment = "#"      # lines starting with it are skipped (default: none)
    skip_rows = 0      # lines before the header row (or the first data row)
    header = true      # false: no header row; sources are { column = N }
    [time]
    period_s = 0.1     # fixed period: t = start_s + i * period_s ...
    # column = "Time"; scale = 1e-3; offset = 0.0     ... or a time source (scaled to s)
    [columns]          # canonical name = source (+ scale, offset)
    x_cmd = { source = "X1_CommandPosition", scale = 1.0, offset = 0.0 }
    x_fb  = "X1_ActualPosition"    # shorthand: scale 1, offset 0
    x_cur = { column = 7 }         # 1-based column (text), or column of a matrix (.mat)
    [metadata]                     # fixed metadata (DESIGN.md keys, or extra keys)
    machine = "umich-smart-mill"
    [units]                        # optional unit overrides, e.g. x_cur = "Nm"

Every signal is ``canonical = raw * scale + offset``; every source (the time included)
is a name, ``{ source = ..., column = N, scale = ..., offset = ... }`` or a bare column
number. For ``.mat`` files a source is a path (:mod:`dbbkit.log.formats._matfile`:
``trace.Y(2).Data``, ``*.X.Data``), with ``column`` for a matrix column; for
``dspace`` a signal name (:func:`dbbkit.log.formats.dspace.find_signal`). A ``[pmc]`` table
(``pmc6000`` maps) renames sections, keys and column patterns (:class:`PmcLayout`).

Errors in the map (malformed TOML, unknown keys, a source that the data file lacks)
are :class:`~dbbkit.errors.MapError` naming the map file and the key.
"""
from __future__ import annotations

import io
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from dbbkit.errors import LogParseError, MapError, excerpt
from dbbkit.log.formats import _matfile as mf
from dbbkit.log.formats._spec import ColumnSpec
from dbbkit.log.formats._text import TextLayout, data_line_number, first_rows
from dbbkit.log.logformat import LogFormat
from dbbkit.log.model import CANONICAL_COLUMNS, Metadata, ServoLog, seal_array

FORMATS_ = ("csv", "tsv", "mat", "pmc6000", "dspace")
TOP_KEYS = {"format", "read", "time", "columns", "metadata", "units", "pmc", "description"}
READ_KEYS = {"delimiter", "skip_rows", "encoding", "header", "decimal", "comment"}
TIME_KEYS = {"column", "scale", "offset", "period_s", "start_s"}
COLUMN_KEYS = {"source", "column", "scale", "offset"}
PMC_KEYS = {"section", "data_section", "index_column", "period_key", "period_unit_s", "signals",
            "keys"}


# ---- the map ------------------------------------------------------------------------
class ColumnMap:
    """A parsed, checked TOML column map (the layout in the module docstring).

    Parameters
    ----------
    path : pathlib.Path
        The map file (named in every error).
    data : mapping
        The parsed TOML.

    Attributes
    ----------
    path : pathlib.Path
        The map file.
    format : str or None
        ``"csv"``, ``"tsv"``, ``"mat"``, ``"dspace"`` or ``"pmc6000"``; None: from the data
        file's suffix.
    read : dict
        The ``[read]`` table (text files).
    columns : dict of str to ColumnSpec
        Canonical signal name -> its source, scale and offset.
    time : ColumnSpec or None
        The time source (scaled to s), or None with a fixed period.
    period_s, start_s : float
        Fixed sample period and first time [s] (``period_s`` None with a time column).
    metadata : dict
        Fixed metadata.
    units : dict of str to str
        Unit overrides per canonical column.
    pmc : dict
        The ``[pmc]`` table (``pmc6000`` maps).

    Raises
    ------
    MapError
        An unknown key, a bad value, no time base or no signal; naming the key.
    """

    def __init__(self, path: Path, data: Mapping[str, Any]):
        self.path = path
        for key in data:
            if key not in TOP_KEYS:
                self._err(f"unknown key (allowed: {', '.join(sorted(TOP_KEYS))})", key)
        fmt = data.get("format")
        if fmt is not None and fmt not in FORMATS_:
            self._err(f"must be one of {', '.join(FORMATS_)}, got {excerpt(fmt)}", "format")
        self.format: str | None = fmt
        self.read = self._table(data, "read", READ_KEYS)
        self.metadata = dict(self._table(data, "metadata", None))
        self.units = {str(k): str(v) for k, v in self._table(data, "units", None).items()}
        self.pmc = dict(self._table(data, "pmc", PMC_KEYS))
        self.columns: dict[str, ColumnSpec] = {}
        for name, spec in self._table(data, "columns", None).items():
            if name not in CANONICAL_COLUMNS or name == "t":
                self._err("not a canonical signal name (x_cmd, x_fb, x_vcmd, x_vel, x_cur, "
                          "y_..., z_...; the time base goes in [time])", f"columns.{name}")
            self.columns[name] = self._spec(spec, f"columns.{name}")
        time = self._table(data, "time", TIME_KEYS)
        self.time: ColumnSpec | None = None
        self.period_s: float | None = None
        self.start_s = 0.0
        if "column" in time and "period_s" in time:
            self._err("give either 'column' or 'period_s', not both", "time")
        if "column" in time:
            spec = time["column"]
            if isinstance(spec, dict):
                for k in ("scale", "offset"):
                    if k in spec and k in time:
                        self._err(f"'{k}' is given twice (inside and beside 'column')",
                                  f"time.{k}")
                spec = {k: v for k, v in time.items() if k in ("scale", "offset")} | spec
            else:
                spec = {k: v for k, v in time.items() if k in ("scale", "offset")} | (
                    {"column": spec} if isinstance(spec, int) and not isinstance(spec, bool)
                    else {"source": spec})
            self.time = self._spec(spec, "time.column")
        elif "period_s" in time:
            self.period_s = self._number(time["period_s"], "time.period_s", positive=True)
            self.start_s = self._number(time.get("start_s", 0.0), "time.start_s")
        elif self.format not in ("pmc6000", "dspace"):
            self._err("the map needs a time base: [time] column = \"...\" or period_s = ...",
                      "time")
        if not self.columns and self.format != "pmc6000":
            self._err("the map names no signals; add e.g. x_cmd = { source = \"...\" }",
                      "columns")

    def _err(self, message: str, key: str) -> None:
        raise MapError(message, path=self.path, field=key)

    def _table(self, data: Mapping[str, Any], key: str, allowed: set[str] | None
               ) -> dict[str, Any]:
        table = data.get(key, {})
        if not isinstance(table, dict):
            self._err("must be a table ([...] section)", key)
        if allowed is not None:
            for k in table:
                if k not in allowed:
                    self._err(f"unknown key (allowed: {', '.join(sorted(allowed))})",
                              f"{key}.{k}")
        return table

    def _number(self, value: Any, key: str, *, positive: bool = False,
                nonzero: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self._err(f"must be a number, got {excerpt(value)}", key)
        v = float(value)
        if not np.isfinite(v) or (positive and v <= 0) or (nonzero and v == 0):
            self._err(f"must be a finite{' positive' if positive else ''}"
                      f"{' non-zero' if nonzero else ''} number, got {excerpt(value)}", key)
        return v

    def _spec(self, spec: Any, key: str) -> ColumnSpec:
        if isinstance(spec, str):
            spec = {"source": spec}
        elif isinstance(spec, int) and not isinstance(spec, bool):
            spec = {"column": spec}
        if not isinstance(spec, dict):
            self._err("must be a source name, a column number, or { source = \"...\", "
                      "column = N, scale = ..., offset = ... }", key)
        for k in spec:
            if k not in COLUMN_KEYS:
                self._err(f"unknown key '{k}' (allowed: source, column, scale, offset)", key)
        source = spec.get("source")
        column = spec.get("column")
        if source is not None and (not isinstance(source, str) or not source):
            self._err("'source' must be a non-empty string (a column, variable or signal "
                      "name)", key)
        if column is not None and (isinstance(column, bool) or not isinstance(column, int)
                                   or column < 1):
            self._err(f"'column' must be a column number >= 1 (1-based), got "
                      f"{excerpt(column)}", f"{key}.column")
        if source is None and column is None:
            self._err("needs a 'source' naming a column or variable, or a 'column' number",
                      key)
        scale = spec.get("scale")
        scale = None if scale is None else self._number(scale, f"{key}.scale", nonzero=True)
        offset = self._number(spec.get("offset", 0.0), f"{key}.offset")
        return ColumnSpec(source=source, scale=scale, offset=offset, column=column)

    def absent(self, key: str, spec: ColumnSpec, data_path: Path, available: list[str]
               ) -> MapError:
        """The error for a source that the data file lacks.

        Parameters
        ----------
        key : str
            The map key naming the source (e.g. ``columns.x_fb``).
        spec : ColumnSpec
            The source.
        data_path : pathlib.Path
            The data file.
        available : list of str
            The names the data file has (the first 12 are quoted).

        Returns
        -------
        MapError
            To be raised by the caller.
        """
        shown = ", ".join(excerpt(a, 30, quote=False) for a in available[:12]) + (
            " ..." if len(available) > 12 else "")
        return MapError(f"source {spec.label} is not in {data_path.name} (it has: {shown})",
                        path=self.path, field=key)


MAPS_DIR = Path(__file__).resolve().parents[2] / "maps"


def shipped_maps() -> dict[str, Path]:
    """The maps shipped with dbbkit (``dbbkit/maps/*.toml``), by name.

    Returns
    -------
    dict of str to pathlib.Path
        Map name (file stem, e.g. ``"umich_mill"``) -> its file, sorted by name.
    """
    return {p.stem: p for p in sorted(MAPS_DIR.glob("*.toml"))}


def load_map(path: str | Path) -> ColumnMap:
    """Parse and check a TOML column map.

    Parameters
    ----------
    path : str or pathlib.Path
        A map file, or the name of a shipped map (``"umich_mill"``, see
        :func:`shipped_maps`) when no such file exists.

    Returns
    -------
    ColumnMap
        The checked map.

    Raises
    ------
    MapError
        Missing file, not UTF-8, TOML syntax error, unknown keys or bad values.
    """
    p = Path(path)
    if not p.exists() and str(path) in shipped_maps():
        p = shipped_maps()[str(path)]
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise MapError("no such map file", path=p) from None
    except OSError as exc:
        raise MapError(f"cannot read map: {exc.strerror}", path=p) from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise MapError("map is not UTF-8 text", path=p) from None
    except tomllib.TOMLDecodeError as exc:
        raise MapError(f"malformed TOML: {exc}", path=p) from None
    return ColumnMap(p, data)


# ---- readers ------------------------------------------------------------------------
def _build(cmap: ColumnMap, raw: Mapping[str, np.ndarray], n: int, path: Path,
           fmt: str, header: Mapping[str, str]) -> ServoLog:
    columns: dict[str, np.ndarray] = {}
    for name, spec in cmap.columns.items():
        scale = 1.0 if spec.scale is None else spec.scale
        columns[name] = raw[f"columns.{name}"] * scale + spec.offset
    meta = dict(cmap.metadata)
    if cmap.time is not None:
        scale = 1.0 if cmap.time.scale is None else cmap.time.scale
        columns["t"] = raw["time.column"] * scale + cmap.time.offset
    else:
        columns["t"] = cmap.start_s + np.arange(n, dtype=np.float64) * cmap.period_s
        meta.setdefault("sample_period_s", cmap.period_s)
    meta.setdefault("source", path.name)
    metadata = Metadata.from_mapping(meta, path=str(cmap.path))
    # every column is a fresh result of the scaling above: handed over, not copied
    columns = {k: seal_array(v, k) for k, v in columns.items()}
    return ServoLog(columns=columns, metadata=metadata, units=cmap.units,
                    source_format=f"mapped-{fmt}", source_path=str(path), header=dict(header))


def _sources(cmap: ColumnMap) -> dict[str, ColumnSpec]:
    out = dict((f"columns.{k}", s) for k, s in cmap.columns.items())
    if cmap.time is not None:
        out["time.column"] = cmap.time
    return out


def text_layout(cmap: ColumnMap, fmt: str) -> TextLayout:
    """The ``[read]`` table of a map as a :class:`~dbbkit.log.formats._text.TextLayout`.

    Parameters
    ----------
    cmap : ColumnMap
        The map.
    fmt : {'csv', 'tsv'}
        The text format (sets the default delimiter).

    Returns
    -------
    TextLayout
        Delimiter, decimal mark, comment prefix, rows to skip, header flag, encoding.

    Raises
    ------
    MapError
        A bad value, naming the key.
    """
    r = cmap.read
    delimiter = r.get("delimiter", "\t" if fmt == "tsv" else ",")
    if not isinstance(delimiter, str) or not (len(delimiter) == 1 or delimiter == "whitespace"):
        raise MapError(f"must be one character (\",\", \";\", \"\\t\", ...) or \"whitespace\", "
                       f"got {excerpt(delimiter)}", path=cmap.path, field="read.delimiter")
    if delimiter in (" ", "\n", "\r", '"'):
        raise MapError(f"{excerpt(delimiter)} cannot separate fields; for blanks use "
                       f"\"whitespace\"", path=cmap.path, field="read.delimiter")
    decimal = r.get("decimal", ".")
    if decimal not in (".", ","):
        raise MapError(f"must be \".\" or \",\", got {excerpt(decimal)}", path=cmap.path,
                       field="read.decimal")
    if decimal == delimiter:
        raise MapError("a decimal comma needs another delimiter (e.g. \";\")", path=cmap.path,
                       field="read.decimal")
    comment = r.get("comment")
    if comment is not None and (not isinstance(comment, str) or len(comment) != 1
                                or comment in (delimiter, decimal) or comment.isalnum()
                                or comment.isspace()):
        raise MapError(f"must be one character that is not a digit, letter, delimiter or "
                       f"decimal mark (e.g. \"#\"), got {excerpt(comment)}", path=cmap.path,
                       field="read.comment")
    skip = r.get("skip_rows", 0)
    if isinstance(skip, bool) or not isinstance(skip, int) or skip < 0:
        raise MapError(f"must be an integer >= 0, got {excerpt(skip)}", path=cmap.path,
                       field="read.skip_rows")
    header = r.get("header", True)
    if not isinstance(header, bool):
        raise MapError(f"must be true or false, got {excerpt(header)}", path=cmap.path,
                       field="read.header")
    encoding = r.get("encoding", "utf-8")
    if not isinstance(encoding, str):
        raise MapError("must be a string", path=cmap.path, field="read.encoding")
    return TextLayout(delimiter=delimiter, decimal=decimal, comment=comment, skip_rows=skip,
                      header=header, encoding=encoding)


def _read_text(cmap: ColumnMap, path: Path, fmt: str) -> ServoLog:
    import pandas as pd
    layout = text_layout(cmap, fmt)
    try:
        "".encode(layout.encoding)
    except LookupError:
        raise MapError(f"unknown encoding {excerpt(layout.encoding)}", path=cmap.path,
                       field="read.encoding") from None
    data = path.read_bytes()
    text = None
    if len(data) <= HEAD_BYTES:
        text = _decode(data, layout.encoding, path)
        lines = text.split("\n")
    else:  # the header is near the top: split only the head (its last line may be cut)
        lines = data[:HEAD_BYTES].decode(layout.encoding, errors="ignore").lstrip(
            "\ufeff").split("\n")[:-1]
    first = first_rows(lines, layout)
    if not first and text is None:
        text = _decode(data, layout.encoding, path)
        lines = text.split("\n")
        first = first_rows(lines, layout)
    if not first:
        what = "no header row" if layout.header else "no data rows"
        raise LogParseError(f"file is empty ({what} after {layout.skip_rows} skipped "
                            f"line(s))", path=path, line=layout.skip_rows + 1)
    top, top_line = first[0]
    fields = layout.split(top_line)
    names = fields if layout.header else [f"column {i + 1}" for i in range(len(fields))]
    sources = _sources(cmap)
    index: dict[str, int] = {}
    for key, spec in sources.items():
        if spec.column is not None and spec.source is not None:
            raise MapError("give 'source' (a header name) or 'column' (a number), not both, "
                           "for a text file", path=cmap.path, field=key)
        if spec.column is not None:
            if spec.column > len(fields):
                raise MapError(f"column {spec.column} is beyond the {len(fields)} columns of "
                               f"{path.name} (line {top + 1})", path=cmap.path, field=key)
            index[key] = spec.column - 1
        elif not layout.header:
            raise MapError(f"with [read] header = false a source is a column number: "
                           f"{{ column = N }} (1-based), not {spec.label}", path=cmap.path,
                           field=key)
        elif spec.source in fields:
            index[key] = fields.index(spec.source)
        else:
            raise cmap.absent(key, spec, path, [f for f in fields if f])
    start = top + 1 if layout.header else top   # first line index of the data
    wanted = sorted(set(index.values()))
    sep = r"\s+" if layout.delimiter == "whitespace" else layout.delimiter
    common = dict(sep=sep, skiprows=start, header=None, usecols=wanted, engine="c",
                  comment=layout.comment, skip_blank_lines=True)
    fast = _parse_floats(io.BytesIO(data), common | {"encoding": layout.encoding},
                         layout.decimal)
    if fast is not None:  # every value a finite number: no need for the exact rescan
        raw = {key: fast[c] for key, c in index.items()}
        n = len(next(iter(fast.values())))
        return _build(cmap, raw, n, path, fmt, {"map": str(cmap.path)})
    if text is None:
        text = _decode(data, layout.encoding, path)
        lines = text.split("\n")
    try:
        df = pd.read_csv(io.StringIO(text), dtype=str, keep_default_na=False, **common)
    except pd.errors.EmptyDataError:
        df = pd.DataFrame({i: pd.Series([], dtype=str) for i in wanted})
    except Exception as exc:  # pandas ParserError carries "line N"
        raise LogParseError(f"cannot parse {fmt.upper()}: "
                            f"{excerpt(str(exc).strip(), 160, quote=False)}",
                            path=path) from None
    if len(df) == 0:
        raise LogParseError("header only: no data rows" if layout.header else "no data rows",
                            path=path, line=start + 1)
    raw: dict[str, np.ndarray] = {}
    for key, c in index.items():
        col = df[c]
        strs = col.astype(str).str.strip()
        if layout.decimal == ",":
            strs = strs.str.replace(",", ".", regex=False)
        vals = pd.to_numeric(strs, errors="coerce").to_numpy(dtype=np.float64)
        missing = col.isna().to_numpy() | (strs == "").to_numpy()
        bad = ~np.isfinite(vals) | missing
        if bad.any():
            i = int(np.argmax(bad))
            line = data_line_number(lines, layout, start, i)
            what = "empty or missing value" if missing[i] else \
                f"not a finite number: {excerpt(col.iloc[i])}"
            raise LogParseError(f"{what} (dbbkit does not fill gaps)", path=path, line=line,
                                field=names[c] if c < len(names) else f"column {c + 1}")
        raw[key] = vals
    return _build(cmap, raw, len(df), path, fmt, {"map": str(cmap.path)})


HEAD_BYTES = 1 << 20


def _decode(data: bytes, encoding: str, path: Path) -> str:
    try:
        return data.decode(encoding).lstrip("\ufeff")
    except UnicodeDecodeError as exc:
        raise LogParseError(f"cannot decode as {excerpt(encoding, quote=False)}: "
                            f"{excerpt(str(exc), 120, quote=False)}", path=path) from None


def _parse_floats(source: Any, options: dict[str, Any], decimal: str
                  ) -> dict[int, np.ndarray] | None:
    """The mapped columns parsed straight to float64 (pandas' C parser), or None when
    anything is off (text, empty fields, NaN, inf, ragged rows, no rows): the caller then
    parses as text to name the offending line and column."""
    import pandas as pd
    try:
        df = pd.read_csv(source, dtype=np.float64, decimal=decimal, **options)
    except Exception:
        return None
    if len(df) == 0:
        return None
    out = {}
    for c in df.columns:
        arr = df[c].to_numpy(dtype=np.float64)
        if not np.isfinite(arr).all():
            return None
        out[int(c)] = arr
    return out


def _read_mat(cmap: ColumnMap, path: Path) -> ServoLog:
    tree = mf.load(path)
    raw: dict[str, np.ndarray] = {}
    n = None
    first = None
    for key, spec in _sources(cmap).items():
        where = spec.source or "*"
        try:
            node = mf.resolve(tree, where, path.name)
            arr = mf.vector(node, where, spec.column)
        except mf.PathError as exc:
            raise MapError(f"source {spec.label}: {exc}", path=cmap.path, field=key) from None
        if n is not None and arr.size != n:
            raise LogParseError(f"{spec.label} has {arr.size} samples, {first} {n}",
                                path=path, field=where)
        n, first = arr.size, spec.label
        bad = ~np.isfinite(arr)
        if bad.any():
            raise LogParseError(f"{spec.label}: non-finite value at sample "
                                f"{int(np.argmax(bad)) + 1} (dbbkit does not fill gaps)",
                                path=path, field=where)
        raw[key] = arr
    mf.forget()
    return _build(cmap, raw, n or 0, path, "mat", {"map": str(cmap.path)})


def _read_dspace(cmap: ColumnMap, path: Path) -> ServoLog:
    from dbbkit.log.formats.dspace import capture, find_signal
    cap = capture(path)
    raw: dict[str, np.ndarray] = {}
    header = {"map": str(cmap.path), "dspace.variable": cap.variable}
    names: dict[str, str] = {}
    x_index = None
    for key, spec in _sources(cmap).items():
        if spec.column is not None or spec.source is None:
            raise MapError("a dSPACE signal is named by 'source' (its block path or a unique "
                           "part of it); 'column' is for matrices and text files",
                           path=cmap.path, field=key)
        try:
            sig = find_signal(cap, spec.source)
        except LookupError as exc:
            raise MapError(f"{exc} [{path.name}]", path=cmap.path, field=key) from None
        if x_index is not None and sig.x_index != x_index:
            raise MapError(f"signal '{sig.name}' is sampled on time base X({sig.x_index}), the "
                           f"others on X({x_index}); map signals of one raster", path=cmap.path,
                           field=key)
        x_index = sig.x_index
        raw[key] = sig.data
        label = key.split(".", 1)[1] if key.startswith("columns.") else "t"
        header[f"dspace.{label}"] = sig.name
        if sig.unit:
            header[f"dspace.unit.{label}"] = sig.unit
        names[key] = sig.name
    t = cap.times[(x_index or 1) - 1]
    n = t.size
    for key, arr in raw.items():
        if arr.size != n:
            raise LogParseError(f"signal '{names[key]}' has {arr.size} samples, its "
                                f"time base X.Data {n}", path=path, field=key)
        bad = ~np.isfinite(arr)
        if bad.any():
            raise LogParseError(f"signal '{names[key]}': non-finite value at "
                                f"sample {int(np.argmax(bad)) + 1}", path=path, field=key)
    if cmap.time is None and cmap.period_s is None:
        if not np.all(np.isfinite(t)):
            raise LogParseError(f"non-finite time at sample {int(np.argmax(~np.isfinite(t))) + 1}",
                                path=path, field=f"{cap.variable}.X.Data")
        raw["time.column"] = t
        cmap = _with_time(cmap)
    mf.forget()
    return _build(cmap, raw, n, path, "dspace", header)


def _with_time(cmap: ColumnMap) -> ColumnMap:
    """A copy of ``cmap`` whose time base is the capture's own ``X.Data``."""
    import copy
    out = copy.copy(cmap)
    out.time = ColumnSpec(source="X.Data")
    return out


def _read_pmc(cmap: ColumnMap, path: Path) -> ServoLog:
    from dbbkit.log.formats.pmc6000 import DEFAULT_KEYS, DEFAULT_SIGNALS, PmcLayout, read
    opts: dict[str, Any] = {}
    for key in ("section", "data_section", "index_column", "period_key"):
        if key in cmap.pmc:
            if not isinstance(cmap.pmc[key], str):
                raise MapError("must be a string", path=cmap.path, field=f"pmc.{key}")
            opts[key] = cmap.pmc[key]
    if "period_unit_s" in cmap.pmc:
        opts["period_unit_s"] = cmap._number(cmap.pmc["period_unit_s"], "pmc.period_unit_s",
                                             positive=True)
    for key, default in (("signals", DEFAULT_SIGNALS), ("keys", DEFAULT_KEYS)):
        table = cmap.pmc.get(key, {})
        if not isinstance(table, dict) or not all(isinstance(v, str) for v in table.values()):
            raise MapError("must be a table of strings", path=cmap.path, field=f"pmc.{key}")
        bad = [k for k in table if k not in default]
        if bad:
            raise MapError(f"unknown key (allowed: {', '.join(default)})", path=cmap.path,
                           field=f"pmc.{key}.{bad[0]}")
        opts[key] = {**default, **table}
    for key, spec in _sources(cmap).items():
        if spec.column is not None or spec.source is None:
            raise MapError("a PMC-style trace names its columns by header name ('source'); "
                           "'column' numbers are for other text files", path=cmap.path,
                           field=key)
    columns = dict(cmap.columns)
    if cmap.time is not None:
        columns["t"] = cmap.time
    layout = PmcLayout(columns=columns, period_s=cmap.period_s, metadata=cmap.metadata, **opts)
    try:
        log = read(path, layout)
    except LogParseError as exc:
        if exc.field is not None and "map names column" in exc.message:
            raise MapError(exc.message, path=cmap.path, field=exc.field) from None
        raise
    return log.replace(units={**dict(log.units), **cmap.units})


def read(path: Path, map_path: Path | str) -> ServoLog:
    """Read ``path`` through the TOML map at ``map_path`` (see the module docstring).

    Parameters
    ----------
    path : pathlib.Path
        The data file (CSV, TSV, ``.mat``, ControlDesk capture or PMC6000-style trace).
    map_path : pathlib.Path or str
        The map file, or the name of a shipped map.

    Returns
    -------
    ServoLog
        Every mapped signal as ``raw * scale + offset`` in its canonical unit, time [s].

    Raises
    ------
    MapError
        A bad map, or a source the data file lacks.
    LogParseError
        The data file is malformed (with its line, where known).
    """
    cmap = load_map(map_path)
    fmt = cmap.format
    if fmt is None:
        suffix = path.suffix.lower()
        fmt = {".tsv": "tsv", ".tab": "tsv", ".mat": "mat", ".pmc": "pmc6000"}.get(suffix, "csv")
    if fmt == "mat":
        return _read_mat(cmap, path)
    if fmt == "pmc6000":
        return _read_pmc(cmap, path)
    if fmt == "dspace":
        return _read_dspace(cmap, path)
    return _read_text(cmap, path, fmt)


#: this module's entry in the registry's table (:data:`dbbkit.log.registry.BUILTIN`)
FORMAT = LogFormat("mapped", (".csv", ".tsv", ".mat"), lambda head, path: False, read, None,
                   "mapped CSV/TSV/MATLAB .mat (or renamed PMC6000 layout) via a TOML map",
                   needs_map=True)
