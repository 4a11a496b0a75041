"""Parquet (``.parquet``): canonical float64 columns; metadata and units in the file's
key-value metadata under the key ``dbbkit`` as JSON (DESIGN.md, Formats)::

    {"dbbkit_parquet": 1, "metadata": {"feed_mm_min": 3000.0, ...},
     "units": {"x_fb": "mm", ...}}

Values are stored as IEEE doubles, so round trips are exact. A Parquet file without
the ``dbbkit`` key is read if its columns carry canonical names.
"""
from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any

import numpy as np

from dbbkit.errors import LogParseError
from dbbkit.log import _filemap
from dbbkit.log.formats._arrow import sealed_column
from dbbkit.log.logformat import LogFormat
from dbbkit.log.model import CANONICAL_COLUMNS, Metadata, ServoLog

MAGIC = b"PAR1"
#: the end of a file Arrow reads first for the footer [bytes] (its default)
FOOTER_READ_BYTES = 64 << 10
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


def read(path: Path, *, sink: Any = None, mapped: Any = None) -> ServoLog:
    """Read a Parquet log written by dbbkit (or any with canonical column names).

    Parameters
    ----------
    path : Path
        The file.
    sink : object, optional
        Receives the bytes of each column chunk once decoded, ``sink.offer(offset,
        data)`` (the registry's SHA-256 of the file, :attr:`LogFormat.offers_bytes`),
        when the file is read from ``mapped``.
    mapped : mmap.mmap, optional
        A read-only map of the whole file (:attr:`LogFormat.maps_file`): Arrow decodes
        each column chunk in place (no copy into read buffers), its pages populated just
        before and released just after (:mod:`dbbkit.log._filemap`). Any failure on the
        map is read again from ``path``, which raises the error a read by path raises.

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
    if mapped is not None:
        try:
            return _read(path, mapped, sink)
        except Exception:  # the same error, or the log, from a read by path
            pass
    return _read(path, None, None)


def _read(path: Path, mapped: Any, sink: Any) -> ServoLog:
    """:func:`read` from ``mapped`` when given, else by path."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    if mapped is not None:
        _populate_footer(mapped)
        source = pa.BufferReader(pa.py_buffer(mapped))
        chunk = None  # column chunks are zero-copy slices of the map
    else:
        source, chunk = path, 1 << 20  # column chunks streamed in 1 MiB reads
    try:
        # no pre-buffering of the compressed file
        pf = pq.ParquetFile(source, pre_buffer=False, **({"buffer_size": chunk} if chunk else {}))
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise LogParseError(f"corrupt or truncated Parquet ({exc})", path=path) from None
    try:
        try:
            schema = pf.schema_arrow
        except (pa.ArrowException, OSError, ValueError) as exc:
            raise LogParseError(f"corrupt or truncated Parquet ({exc})", path=path) from None
        kv = schema.metadata or {}
        info = _info(kv, path)
        columns = _read_columns(pf, schema, path, mapped, sink)
    finally:
        pf.close()
        del pf, source
    metadata = Metadata.from_mapping(info.get("metadata", {}), path=str(path))
    units = info.get("units", {})
    if not isinstance(units, dict):
        units = {}
    return ServoLog(columns=columns, metadata=metadata,
                    units={str(k): str(v) for k, v in units.items() if k in columns},
                    source_format="parquet", source_path=str(path),
                    header={k.decode("utf-8", "replace"): v.decode("utf-8", "replace")
                            for k, v in kv.items()})


def _populate_footer(mapped: Any) -> None:
    """Populate the end of the map, which Arrow reads first: its first read of the
    footer (the last 64 KiB), then the whole footer (file metadata) the last 8 bytes
    announce."""
    size = len(mapped)
    _filemap.populate(mapped, size - FOOTER_READ_BYTES, FOOTER_READ_BYTES)
    if size >= 8:
        (footer,) = struct.unpack_from("<I", mapped, size - 8)
        _filemap.populate(mapped, size - 8 - footer, footer + 8)


def _chunk_ranges(pf, index: int, mapped: Any) -> list[tuple[int, int]]:
    """(offset, bytes) in the file of column ``index``'s chunk in every row group (within
    the map ``mapped``)."""
    md = pf.metadata
    out = []
    for rg in range(md.num_row_groups):
        cc = md.row_group(rg).column(index)
        start = cc.data_page_offset
        if cc.dictionary_page_offset is not None and 0 < cc.dictionary_page_offset < start:
            start = cc.dictionary_page_offset
        if 0 <= start < len(mapped):  # (a corrupt offset: Arrow reports it)
            out.append((start, min(cc.total_compressed_size, len(mapped) - start)))
    return out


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


def _read_columns(pf, schema, path: Path, mapped: Any = None,
                  sink: Any = None) -> dict[str, np.ndarray]:
    """``{name: sealed float64 array}`` of the open ``ParquetFile`` ``pf`` (on ``mapped``:
    each chunk's pages populated before and released after it is decoded, and offered to
    ``sink``)."""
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
    index = {n: i for i, n in enumerate(pf.schema_arrow.names)}
    for name in names:
        ranges = _chunk_ranges(pf, index[name], mapped) if mapped is not None else ()
        for offset, size in ranges:
            _filemap.populate(mapped, offset, size)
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
        for offset, size in ranges:
            if sink is not None:
                with memoryview(mapped) as mv:
                    sink.offer(offset, mv[offset:offset + size])
            _filemap.release(mapped, offset, size)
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
                   "Parquet: canonical float64 columns, metadata as JSON key-value metadata",
                   offers_bytes=True, maps_file=True)
