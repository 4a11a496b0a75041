"""dbbkit CSV: ``# key: value`` metadata comments (first ``# dbbkit-log: 1``), a header
row of canonical names, then data rows (DESIGN.md, Formats).

Floats are written in the shortest form that reads back to the same double
(pyarrow's formatter) and parsed with a correctly rounded parser (pyarrow.csv),
so a write -> read round trip is exact bit for bit, ``-0.0`` included.

Metadata values that a plain comment cannot hold exactly (line breaks, surrounding
spaces, a leading ``"``) are written as a JSON string: ``# notes: "two\\nlines"``.
A signal whose unit differs from the canonical one is noted as ``# unit.x_cur: Nm``.

Reading takes the fast path (pyarrow, multi-threaded); if it fails, or yields a
non-finite value, the data are re-scanned line by line so that the error names the
exact line and column.
"""
from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from dbbkit.errors import LogParseError, LogValidationError, excerpt
from dbbkit.log.formats._arrow import sealed_column
from dbbkit.log.formats._text import rescan
from dbbkit.log.logformat import LogFormat
from dbbkit.log.model import CANONICAL_COLUMNS, Metadata, ServoLog, unit_of

MAGIC = "# dbbkit-log:"
UNIT_PREFIX = "unit."


def sniff(head: bytes, path: Path) -> bool:
    """True when the file starts with the dbbkit CSV magic line ``# dbbkit-log:`` (after a BOM).

    Parameters
    ----------
    head : bytes
        The first bytes of the file.
    path : pathlib.Path
        The file (not read again).

    Returns
    -------
    bool
        Whether this is a dbbkit CSV log.
    """
    return head.lstrip(b"\xef\xbb\xbf").startswith(MAGIC.encode())


def _decode_value(value: str) -> str:
    if value.startswith('"'):
        try:
            out = json.loads(value)
        except ValueError:
            return value
        if isinstance(out, str):
            return out
    return value


def _encode_value(text: str) -> str:
    if (text != text.strip() or text.startswith('"')
            or any(ord(ch) < 32 or ch == "\x7f" for ch in text)):
        return json.dumps(text, ensure_ascii=False)
    return text


def _split_header(data: bytes, path: Path) -> tuple[dict[str, str], int, str, int]:
    """Metadata, header line number (1-based), header text, byte offset of the body."""
    meta: dict[str, str] = {}
    pos = 3 if data.startswith(b"\xef\xbb\xbf") else 0
    lineno = 0
    n = len(data)
    while pos < n:
        end = data.find(b"\n", pos)
        end = n if end < 0 else end
        raw = data[pos:end]
        pos = end + 1
        lineno += 1
        try:
            line = raw.decode("utf-8").rstrip("\r")
        except UnicodeDecodeError:
            raise LogParseError("not UTF-8 text", path=path, line=lineno) from None
        if not line.startswith("#"):
            if not line.strip():
                continue
            return meta, lineno, line, pos
        body = line[1:].strip()
        if not body:
            continue
        key, sep, value = body.partition(":")
        if not sep:
            raise LogParseError("metadata comment must be '# key: value', got "
                                f"{excerpt(line.strip())}",
                                path=path, line=lineno)
        meta[key.strip()] = _decode_value(value.strip())
    raise LogParseError("no header row after the metadata comments", path=path,
                        line=lineno + 1)


def _fast(source, names: list[str]) -> dict[str, np.ndarray] | None:
    """Columns parsed by pyarrow from ``source`` (a buffer or a file positioned at the
    first data row), or None if anything is off (then the caller re-scans)."""
    import pyarrow as pa
    import pyarrow.csv as pc
    if isinstance(source, memoryview):
        source = pa.BufferReader(pa.py_buffer(source))
    try:
        table = pc.read_csv(
            source,
            read_options=pc.ReadOptions(column_names=names, block_size=1 << 23),
            parse_options=pc.ParseOptions(delimiter=",", quote_char=False),
            convert_options=pc.ConvertOptions(column_types={n: pa.float64() for n in names},
                                              null_values=[], strings_can_be_null=False,
                                              quoted_strings_can_be_null=False))
    except (pa.ArrowInvalid, pa.ArrowException, ValueError):
        return None
    if table.num_columns != len(names) or table.num_rows == 0:
        return None
    out: dict[str, np.ndarray] = {}
    for name in names:  # convert column by column, releasing each Arrow column
        col = table.column(0)
        table = table.remove_column(0)
        if col.null_count:
            return None
        arr = sealed_column(col, name)  # the Arrow buffer, or one copy of several chunks
        del col
        with np.errstate(all="ignore"):
            if not np.isfinite(arr.sum()) and not np.isfinite(arr).all():
                return None
        out[name] = arr
    return out


def _read_head(path: Path) -> bytes:
    """The file's leading bytes, enough to hold the comments and the header row."""
    size = 1 << 16
    with open(path, "rb") as fh:
        while True:
            fh.seek(0)
            head = fh.read(size)
            if len(head) < size:
                return head
            # stop once a non-comment line is complete
            pos = 3 if head.startswith(b"\xef\xbb\xbf") else 0
            while True:
                end = head.find(b"\n", pos)
                if end < 0:
                    break
                if not head[pos:end].startswith(b"#") and head[pos:end].strip():
                    return head
                pos = end + 1
            size *= 4


def read(path: Path) -> ServoLog:
    """Read a dbbkit CSV log (see the module docstring).

    The data rows are streamed from the file by pyarrow (the file is never held in
    memory whole); only on a parse failure is it read as text and re-scanned.

    Parameters
    ----------
    path : pathlib.Path
        The CSV file.

    Returns
    -------
    ServoLog
        Columns in their canonical units (DESIGN.md), or those the ``# unit.<column>``
        lines name; metadata from the ``# key: value`` lines.

    Raises
    ------
    LogParseError
        A bad header, a non-numeric or missing value (with its line), a duplicate column.
    LogValidationError
        The columns or metadata fail the log's checks (``ServoLog``).
    """
    import pyarrow as pa
    head = _read_head(path)
    meta, hdr_line, header, body_at = _split_header(head, path)
    version = meta.pop("dbbkit-log", None)
    if version != "1":
        raise LogParseError(f"unsupported dbbkit-log version {excerpt(version)} "
                            f"(this dbbkit reads 1)",
                            path=path, line=1, field="dbbkit-log")
    names = [c.strip() for c in header.split(",")]
    for name in names:
        if name not in CANONICAL_COLUMNS:
            raise LogParseError(f"unknown column {excerpt(name)} in header (canonical names: "
                                f"{', '.join(CANONICAL_COLUMNS)})", path=path, line=hdr_line,
                                field=name)
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise LogParseError(f"duplicate column {excerpt(dup)} in header", path=path, line=hdr_line,
                            field=dup)
    with pa.OSFile(str(path), "rb") as fh:
        fh.seek(body_at)
        cols = _fast(fh, names)
    if cols is None:
        body = path.read_bytes()[body_at:]
        if not body.strip():
            raise LogParseError("header only: no data rows", path=path, line=hdr_line + 1)
        try:
            text = body.decode("utf-8")
        except UnicodeDecodeError as exc:
            line = hdr_line + 1 + body[:exc.start].count(b"\n")
            raise LogParseError("not UTF-8 text", path=path, line=line) from None
        mat = rescan(text.splitlines(), hdr_line + 1, names, path, lambda s: s.split(","))
        cols = {n: mat[:, i] for i, n in enumerate(names)}
    units = {}
    for key in [k for k in meta if k.startswith(UNIT_PREFIX)]:
        units[key[len(UNIT_PREFIX):]] = meta.pop(key)
    metadata = Metadata.from_mapping(meta, path=str(path))
    return ServoLog(columns=cols, metadata=metadata,
                    units={k: v for k, v in units.items() if k in names},
                    source_format="dbbkit-csv", source_path=str(path), header=meta)


def _check_key(key: str) -> None:
    if (not key or key != key.strip() or ":" in key or key.startswith("#")
            or any(ord(ch) < 32 for ch in key)):
        raise LogValidationError("metadata key cannot be written as a '# key: value' comment "
                                 "(no ':', '#' first, line breaks or surrounding spaces)",
                                 field=key)


def write(log: ServoLog, path: Path) -> None:
    """Write ``log`` as dbbkit CSV (exact shortest float text).

    Parameters
    ----------
    log : ServoLog
        The log to write.
    path : pathlib.Path
        The file written (the registry's ``write_log`` makes the write atomic).

    Raises
    ------
    LogValidationError
        A metadata key that cannot be written (a line break, a reserved ``unit.`` prefix).
    """
    import pyarrow as pa
    import pyarrow.csv as pc
    head = ["# dbbkit-log: 1"]
    for key, value in log.metadata.to_mapping().items():
        _check_key(key)
        if key.startswith(UNIT_PREFIX):
            raise LogValidationError(f"metadata keys starting with '{UNIT_PREFIX}' are reserved "
                                     f"for units in dbbkit CSV", field=key)
        text = repr(value) if isinstance(value, float) else str(value)
        head.append(f"# {key}: {_encode_value(text)}")
    names = list(log.columns)
    for name in names:
        if log.units[name] != unit_of(name):
            head.append(f"# {UNIT_PREFIX}{name}: {_encode_value(log.units[name])}")
    head.append(",".join(names))
    with open(path, "wb") as fh:
        fh.write(("\n".join(head) + "\n").encode("utf-8"))
        if log.n_samples:
            table = pa.table({n: log.columns[n] for n in names})
            buf = io.BytesIO()
            pc.write_csv(table, buf, pc.WriteOptions(include_header=False, quoting_style="none",
                                                     batch_size=1 << 16))
            fh.write(buf.getvalue())


#: this module's entry in the registry's table (:data:`dbbkit.log.registry.BUILTIN`)
FORMAT = LogFormat("dbbkit-csv", (".csv",), sniff, read, write,
                   "dbbkit CSV: '# key: value' metadata, canonical header, one row per sample")
