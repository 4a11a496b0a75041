"""Parquet (``.parquet``): canonical float64 columns; metadata and units in the file's
key-value metadata under the key ``dbbkit`` as JSON (DESIGN.md, Formats)::

    {"dbbkit_parquet": 1, "metadata": {"feed_mm_min": 3000.0, ...},
     "units": {"x_fb": "mm", ...}}

Values are stored as IEEE doubles, so round trips are exact. A Parquet file without
the ``dbbkit`` key is read if its columns carry canonical names.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from dbbkit.errors import LogParseError
from dbbkit.log.formats._arrow import sealed_column
from dbbkit.log.logformat import LogFormat
from dbbkit.log.model import CANONICAL_COLUMNS, Metadata, ServoLog

MAGIC = b"PAR1"
KEY = b"dbbkit"


def sniff(head: bytes, path: Path) -> bool:
    """True when the file starts with the Parquet magic ``PAR1``.

    Parameters
    ----------
    head : bytes
        The file's first bytes.
    path : Path
        The file (unused).

    Returns
    -------
    bool
    """
    return head.startswith(MAGIC)


def read(path: Path) -> ServoLog:
    """Read a Parquet log written by dbbkit (or any with canonical column names).

    Parameters
    ----------
    path : Path
        The file.

    Returns
    -------
    ServoLog
        Its signals are the Arrow buffers the columns were decoded into (sealed read-only
        views, no copy) when a column is float64 in one row group; others are converted.

    Raises
    ------
    LogParseError
        Corrupt or truncated file, bad ``dbbkit`` metadata, an unknown, repeated,
        non-numeric or null-holding column (the message names the field).
    """
    import pyarrow as pa
    import pyarrow.parquet as pq
    try:
        # column chunks streamed in 1 MiB reads (no pre-buffering of the compressed file)
        pf = pq.ParquetFile(path, pre_buffer=False, buffer_size=1 << 20)
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise LogParseError(f"corrupt or truncated Parquet ({exc})", path=path) from None
    try:
        try:
            schema = pf.schema_arrow
        except (pa.ArrowException, OSError, ValueError) as exc:
            raise LogParseError(f"corrupt or truncated Parquet ({exc})", path=path) from None
        kv = schema.metadata or {}
        info = _info(kv, path)
        columns = _read_columns(pf, schema, path)
    finally:
        pf.close()
    metadata = Metadata.from_mapping(info.get("metadata", {}), path=str(path))
    units = info.get("units", {})
    if not isinstance(units, dict):
        units = {}
    return ServoLog(columns=columns, metadata=metadata,
                    units={str(k): str(v) for k, v in units.items() if k in columns},
                    source_format="parquet", source_path=str(path),
                    header={k.decode("utf-8", "replace"): v.decode("utf-8", "replace")
                            for k, v in kv.items()})


def _info(kv: dict, path: Path) -> dict:
    """The ``dbbkit`` JSON object of the key-value metadata ``kv`` (empty if absent)."""
    if KEY not in kv:
        return {}
    try:
        info = json.loads(kv[KEY].decode("utf-8"))
    except (ValueError, UnicodeDecodeError):
        raise LogParseError("Parquet key-value metadata 'dbbkit' is not valid JSON",
                            path=path, field="dbbkit") from None
    if not isinstance(info, dict) or not isinstance(info.get("metadata", {}), dict):
        raise LogParseError("Parquet key-value metadata 'dbbkit' must be a JSON object",
                            path=path, field="dbbkit")
    return info


def _read_columns(pf, schema, path: Path) -> dict[str, np.ndarray]:
    """``{name: sealed float64 array}`` of the open ``ParquetFile`` ``pf``."""
    import pyarrow as pa
    names = [n for n in schema.names if not n.startswith("__index_level_")]  # pandas index
    for name in names:
        if name not in CANONICAL_COLUMNS:
            raise LogParseError(f"unknown column '{name}' (canonical names: "
                                f"{', '.join(CANONICAL_COLUMNS)})", path=path, field=name)
        if names.count(name) > 1:
            raise LogParseError(f"column '{name}' appears {names.count(name)} times",
                                path=path, field=name)
        typ = schema.field(name).type
        if not pa.types.is_floating(typ) and not pa.types.is_integer(typ):
            raise LogParseError(f"column must be numeric, got {typ}", path=path, field=name)
    columns: dict[str, np.ndarray] = {}
    for name in names:
        # one column at a time in this thread: the memory of a read peaks near the decoded
        # arrays plus one column's pages, and read_log hashes the file meanwhile in another
        try:
            col = pf.read(columns=[name], use_threads=False).column(0)
        except (pa.ArrowException, OSError, ValueError) as exc:
            raise LogParseError(f"corrupt or truncated Parquet ({exc})", path=path,
                                field=name) from None
        if col.null_count:
            raise LogParseError(f"column has {col.null_count} null value(s); dbbkit does not "
                                f"fill gaps", path=path, field=name)
        # the signal is the Arrow buffer itself (sealed read-only view, no copy)
        columns[name] = sealed_column(col, name)
        del col
    return columns


def write(log: ServoLog, path: Path, *, compression: str = "lz4") -> None:
    """Write ``log`` as Parquet (one float64 column per signal).

    LZ4 without dictionary encoding: on servo data it is within 15 % of zstd's size
    and reads 2-3x faster than snappy with dictionaries (benchmarks/bench_ingest.py).
    The columns are ``required`` (a signal has no nulls): no definition levels are
    written or decoded, which takes about a quarter off Arrow's decoding of a read.

    Parameters
    ----------
    log : ServoLog
        The log; metadata and units go to the key-value metadata ``dbbkit``.
    path : Path
        The file to write (the registry handles atomicity and ``force``).
    compression : str
        A Parquet codec name (``'lz4'``, ``'zstd'``, ``'snappy'``, ``'none'``...).
    """
    import pyarrow as pa
    import pyarrow.parquet as pq
    schema = pa.schema([pa.field(n, pa.float64(), nullable=False) for n in log.columns])
    table = pa.table({n: log.columns[n] for n in log.columns}, schema=schema)
    info = {"dbbkit_parquet": 1, "metadata": log.metadata.to_mapping(),
            "units": dict(log.units)}
    table = table.replace_schema_metadata(
        {KEY: json.dumps(info, ensure_ascii=False, allow_nan=False).encode("utf-8")})
    pq.write_table(table, path, compression=compression, use_dictionary=False)


#: this module's entry in the registry's table (:data:`dbbkit.log.registry.BUILTIN`)
FORMAT = LogFormat("parquet", (".parquet", ".pq"), sniff, read, write,
                   "Parquet: canonical float64 columns, metadata as JSON key-value metadata")
