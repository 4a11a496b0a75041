"""Mapped files: any CSV, TSV or MATLAB ``.mat`` (or a PMC6000-style trace with other
names and scales) read through a TOML column map (``--map``; docs/formats.md).

A map::

    format = "csv"                 # "csv" | "tsv" | "mat" | "pmc6000"; default from suffix
    [read]                         # optional, text files only
    delimiter = ","                # default "," (csv) or "\\t" (tsv)
    skip_rows = 0                  # lines before the header row
    [time]
    period_s = 0.1                 # fixed period: t = start_s + i * period_s ...
    # column = "Time"; scale = 1e-3; offset = 0.0     ... or a time column (scaled to s)
    [columns]                      # canonical name = source (+ scale, offset)
    x_cmd = { source = "X1_CommandPosition", scale = 1.0, offset = 0.0 }
    x_fb  = "X1_ActualPosition"    # shorthand: scale 1, offset 0
    [metadata]                     # fixed metadata (DESIGN.md keys, or extra keys)
    machine = "umich-smart-mill"
    [units]                        # optional unit overrides, e.g. x_cur = "Nm"

Every signal is ``canonical = raw * scale + offset``. For ``.mat`` files a source is a
variable name or a dotted path into a struct (``trace.x.fb``). A ``[pmc]`` table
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

from dbbkit.errors import LogParseError, MapError
from dbbkit.log.formats._spec import ColumnSpec
from dbbkit.log.logformat import LogFormat
from dbbkit.log.model import CANONICAL_COLUMNS, Metadata, ServoLog, seal_array

FORMATS_ = ("csv", "tsv", "mat", "pmc6000", "dspace")
TOP_KEYS = {"format", "read", "time", "columns", "metadata", "units", "pmc", "description"}
READ_KEYS = {"delimiter", "skip_rows", "encoding"}
TIME_KEYS = {"column", "scale", "offset", "period_s", "start_s"}
COLUMN_KEYS = {"source", "scale", "offset"}
PMC_KEYS = {"section", "data_section", "index_column", "period_key", "period_unit_s", "signals",
            "keys"}


# ---- the map ------------------------------------------------------------------------
class ColumnMap:
    """A parsed, checked TOML column map.

    Attributes
    ----------
    path : Path
    format : str or None
    read : dict
    columns : dict of str to ColumnSpec
    time : ColumnSpec or None (time column) ; period_s, start_s : float or None
    metadata, units, pmc : dict
    """

    def __init__(self, path: Path, data: Mapping[str, Any]):
        self.path = path
        for key in data:
            if key not in TOP_KEYS:
                self._err(f"unknown key (allowed: {', '.join(sorted(TOP_KEYS))})", key)
        fmt = data.get("format")
        if fmt is not None and fmt not in FORMATS_:
            self._err(f"must be one of {', '.join(FORMATS_)}, got {fmt!r}", "format")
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
            self.time = self._spec({k: v for k, v in time.items()
                                    if k in ("scale", "offset")} | {"source": time["column"]},
                                   "time.column")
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
            self._err(f"must be a number, got {value!r}", key)
        v = float(value)
        if not np.isfinite(v) or (positive and v <= 0) or (nonzero and v == 0):
            self._err(f"must be a finite{' positive' if positive else ''}"
                      f"{' non-zero' if nonzero else ''} number, got {value!r}", key)
        return v

    def _spec(self, spec: Any, key: str) -> ColumnSpec:
        if isinstance(spec, str):
            spec = {"source": spec}
        if not isinstance(spec, dict):
            self._err("must be a source name or { source = \"...\", scale = ..., offset = ... }",
                      key)
        for k in spec:
            if k not in COLUMN_KEYS:
                self._err(f"unknown key '{k}' (allowed: source, scale, offset)", key)
        source = spec.get("source")
        if not isinstance(source, str) or not source:
            self._err("needs a 'source' naming a column or variable", key)
        scale = spec.get("scale")
        scale = None if scale is None else self._number(scale, f"{key}.scale", nonzero=True)
        offset = self._number(spec.get("offset", 0.0), f"{key}.offset")
        return ColumnSpec(source=source, scale=scale, offset=offset)

    def absent(self, key: str, source: str, data_path: Path, available: list[str]) -> MapError:
        shown = ", ".join(available[:12]) + (" ..." if len(available) > 12 else "")
        return MapError(f"source '{source}' is not in {data_path.name} (it has: {shown})",
                        path=self.path, field=key)


MAPS_DIR = Path(__file__).resolve().parents[2] / "maps"


def shipped_maps() -> dict[str, Path]:
    """The maps shipped with dbbkit (``dbbkit/maps/*.toml``), by name."""
    return {p.stem: p for p in sorted(MAPS_DIR.glob("*.toml"))}


def load_map(path: str | Path) -> ColumnMap:
    """Parse and check a TOML column map: a file, or the name of a shipped map
    (``"umich_mill"``, see :func:`shipped_maps`).

    Raises
    ------
    MapError
        Missing file, TOML syntax error, unknown keys or bad values.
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


def _sources(cmap: ColumnMap) -> dict[str, str]:
    out = {f"columns.{k}": s.source for k, s in cmap.columns.items()}
    if cmap.time is not None:
        out["time.column"] = cmap.time.source
    return out


def _read_text(cmap: ColumnMap, path: Path, fmt: str) -> ServoLog:
    import pandas as pd
    delimiter = cmap.read.get("delimiter", "\t" if fmt == "tsv" else ",")
    skip = cmap.read.get("skip_rows", 0)
    if not isinstance(delimiter, str) or not delimiter:
        raise MapError("must be a non-empty string", path=cmap.path, field="read.delimiter")
    if isinstance(skip, bool) or not isinstance(skip, int) or skip < 0:
        raise MapError("must be an integer >= 0", path=cmap.path, field="read.skip_rows")
    encoding = cmap.read.get("encoding", "utf-8")
    try:
        text = path.read_bytes().decode(encoding)
    except (UnicodeDecodeError, LookupError) as exc:
        raise LogParseError(f"cannot decode as {encoding}: {exc}", path=path) from None
    lines = text.split("\n", skip + 1)[:skip + 1]  # only the lines up to the header
    if len(lines) <= skip or not lines[skip].strip():
        raise LogParseError("file is empty (no header row)", path=path, line=skip + 1)
    header_names = [c.strip().strip('"') for c in lines[skip].rstrip("\r").split(delimiter)]
    sources = _sources(cmap)
    for key, source in sources.items():
        if source not in header_names:
            raise cmap.absent(key, source, path, [h for h in header_names if h])
    wanted = sorted(set(sources.values()), key=header_names.index)
    try:
        df = pd.read_csv(io.StringIO(text), sep=delimiter, skiprows=skip, header=0,
                         usecols=wanted, dtype=str, keep_default_na=False, engine="c")
    except Exception as exc:  # pandas ParserError carries "line N"
        raise LogParseError(f"cannot parse {fmt.upper()}: {exc}", path=path) from None
    if len(df) == 0:
        raise LogParseError("header only: no data rows", path=path, line=skip + 2)
    raw: dict[str, np.ndarray] = {}
    for key, source in sources.items():
        col = df[source]
        vals = pd.to_numeric(col.str.strip(), errors="coerce").to_numpy(dtype=np.float64)
        bad = ~np.isfinite(vals)
        if bad.any():
            i = int(np.argmax(bad))
            raise LogParseError(f"not a finite number: {col.iloc[i]!r} (dbbkit does not fill "
                                f"gaps)", path=path, line=skip + 2 + i, field=source)
        raw[key] = vals
    return _build(cmap, raw, len(df), path, fmt, {"map": str(cmap.path)})


def _mat_lookup(root: Mapping[str, Any], dotted: str) -> Any:
    parts = dotted.split(".")
    obj: Any = root.get(parts[0])
    if obj is None:
        return None
    for part in parts[1:]:
        if isinstance(obj, np.ndarray) and obj.dtype.names and part in obj.dtype.names:
            obj = obj[part]
            while isinstance(obj, np.ndarray) and obj.dtype == object and obj.size == 1:
                obj = obj.item()
        elif hasattr(obj, "_fieldnames") and part in obj._fieldnames:
            obj = getattr(obj, part)
        else:
            return None
    return obj


def _read_mat(cmap: ColumnMap, path: Path) -> ServoLog:
    import scipy.io
    try:
        root = scipy.io.loadmat(path, squeeze_me=True, struct_as_record=False)
    except NotImplementedError:
        raise LogParseError("MATLAB v7.3 (HDF5) files are not supported; save with "
                            "save(..., '-v7')", path=path) from None
    except Exception as exc:
        raise LogParseError(f"not a readable MATLAB .mat file ({exc})", path=path) from None
    names = [k for k in root if not k.startswith("__")]
    raw: dict[str, np.ndarray] = {}
    n = None
    for key, source in _sources(cmap).items():
        obj = _mat_lookup(root, source)
        if obj is None:
            raise cmap.absent(key, source, path, names)
        try:
            arr = np.asarray(obj, dtype=np.float64)
        except (TypeError, ValueError):
            raise LogParseError(f"variable '{source}' is not numeric", path=path,
                                field=source) from None
        if arr.ndim > 1 and sorted(arr.shape)[:-1] == [1] * (arr.ndim - 1):
            arr = arr.reshape(-1)
        if arr.ndim != 1:
            raise LogParseError(f"variable '{source}' must be a vector, got shape {arr.shape}",
                                path=path, field=source)
        if n is not None and arr.size != n:
            raise LogParseError(f"variable '{source}' has {arr.size} samples, others {n}",
                                path=path, field=source)
        n = arr.size
        bad = ~np.isfinite(arr)
        if bad.any():
            raise LogParseError(f"non-finite value at sample {int(np.argmax(bad)) + 1}",
                                path=path, field=source)
        raw[key] = arr
    return _build(cmap, raw, n or 0, path, "mat", {"map": str(cmap.path)})


def _read_dspace(cmap: ColumnMap, path: Path) -> ServoLog:
    from dbbkit.log.formats.dspace import capture, find_signal
    cap = capture(path)
    raw: dict[str, np.ndarray] = {}
    header = {"map": str(cmap.path), "dspace.variable": cap.variable}
    names: dict[str, str] = {}
    x_index = None
    for key, source in _sources(cmap).items():
        try:
            sig = find_signal(cap, source)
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
    """Read ``path`` through the TOML map at ``map_path`` (see the module docstring)."""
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
