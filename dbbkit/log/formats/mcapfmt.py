"""MCAP (``.mcap``): the simulator's native output, readable in bulk and openable in Foxglove.

Layout (DESIGN.md, Formats), schema encoding ``protobuf`` (descriptors built in code,
no ``protoc`` step), LZ4-compressed chunks by default (``compression="zstd"`` gives
files about 15 % smaller on servo data and reads about 2x slower):

``/dbbkit/blocks`` (schema ``dbbkit.SampleBlock``)
    The bulk data: one message per block of :data:`BLOCK_SAMPLES` samples. Each
    canonical signal is a packed ``repeated double`` field (field number = position
    in :data:`~dbbkit.log.model.CANONICAL_COLUMNS` + 1), so the payload of a field
    is the raw little-endian float64 array and the reader takes it with
    ``numpy.frombuffer`` without a per-value decode. ``first_index`` (field 20) is the
    0-based index of the block's first sample, ``count`` (21) its length.
    ``log_time`` is the time of the first sample.
``/dbbkit/preview`` (schema ``dbbkit.Sample``)
    One message per preview sample for plotting in Foxglove: every signal as a
    ``double`` plus the tracking error ``<axis>_err_um`` [µm]. Decimated
    to at most ``preview_hz`` samples per second of log time (default
    :data:`PREVIEW_HZ` = 100 Hz, every 10th sample at 1 kHz; ``preview_hz=None`` writes
    every sample, ``0`` writes no preview).
Metadata record ``dbbkit``
    The test metadata as ``key: value`` strings (numbers in ``repr`` form, exact),
    plus ``dbbkit.format`` (``1``), ``dbbkit.samples``, ``dbbkit.columns`` and one
    ``dbbkit.unit.<column>`` per signal.

Bulk and preview messages live in separate chunks, so reading the bulk data never
decompresses the preview. A file whose footer or summary is missing (truncated) is
a :class:`~dbbkit.errors.LogParseError`.
"""
from __future__ import annotations

import io
import os
import struct
from pathlib import Path
from typing import Any

import numpy as np

from dbbkit.errors import LogParseError, LogValidationError
from dbbkit.log.logformat import LogFormat
from dbbkit.log.model import AXES, CANONICAL_COLUMNS, Metadata, ServoLog, seal_array

MAGIC = b"\x89MCAP0\r\n"
BLOCK_TOPIC = "/dbbkit/blocks"
PREVIEW_TOPIC = "/dbbkit/preview"
BLOCK_SCHEMA = "dbbkit.SampleBlock"
PREVIEW_SCHEMA = "dbbkit.Sample"
BLOCK_SAMPLES = 4096
PREVIEW_HZ = 100.0
FIELD_FIRST_INDEX = 20
FIELD_COUNT = 21
ERR_FIELD_BASE = 30  # x_err_um = 30, y_err_um = 31, z_err_um = 32
FORMAT_VERSION = "1"
PREFIX = "dbbkit."


def sniff(head: bytes, path: Path) -> bool:
    """True when the file starts with the MCAP magic.

    Parameters
    ----------
    head : bytes
        The file's first bytes.
    path : Path
        The file (unused).

    Returns
    -------
    bool
        Whether this is an MCAP file (dbbkit's own or not: :func:`read` checks).
    """
    return head.startswith(MAGIC)


# ---- protobuf descriptors -------------------------------------------------------------
def _descriptor_set(names: list[str], *, preview: bool) -> bytes:
    """Serialized ``FileDescriptorSet`` of the block or preview message for ``names``."""
    from google.protobuf import descriptor_pb2 as d
    fds = d.FileDescriptorSet()
    f = fds.file.add()
    f.name = "dbbkit/preview.proto" if preview else "dbbkit/sample_block.proto"
    f.package = "dbbkit"
    f.syntax = "proto3"
    m = f.message_type.add()
    m.name = PREVIEW_SCHEMA.split(".")[1] if preview else BLOCK_SCHEMA.split(".")[1]
    label = d.FieldDescriptorProto.LABEL_OPTIONAL if preview else \
        d.FieldDescriptorProto.LABEL_REPEATED
    for name in names:
        fld = m.field.add()
        fld.name = name
        fld.number = CANONICAL_COLUMNS.index(name) + 1
        fld.type = d.FieldDescriptorProto.TYPE_DOUBLE
        fld.label = label
        fld.json_name = name
    if preview:
        for a in _axes(names):
            fld = m.field.add()
            fld.name = f"{a}_err_um"
            fld.number = ERR_FIELD_BASE + AXES.index(a)
            fld.type = d.FieldDescriptorProto.TYPE_DOUBLE
            fld.label = label
            fld.json_name = fld.name
    else:
        for name, num in (("first_index", FIELD_FIRST_INDEX), ("count", FIELD_COUNT)):
            fld = m.field.add()
            fld.name = name
            fld.number = num
            fld.type = d.FieldDescriptorProto.TYPE_UINT64
            fld.label = d.FieldDescriptorProto.LABEL_OPTIONAL
            fld.json_name = name
    return fds.SerializeToString()


def _axes(names: list[str]) -> list[str]:
    return [a for a in AXES if f"{a}_cmd" in names and f"{a}_fb" in names]


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        b = value & 0x7F
        value >>= 7
        if value:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _tag(number: int, wire: int) -> bytes:
    return _varint((number << 3) | wire)


def _read_varint(buf: bytes, pos: int) -> tuple[int, int]:
    result = 0
    shift = 0
    while True:
        if pos >= len(buf):
            raise LogParseError("truncated protobuf varint in an MCAP message")
        b = buf[pos]
        pos += 1
        result |= (b & 0x7F) << shift
        if not b & 0x80:
            return result, pos
        shift += 7
        if shift > 63:
            raise LogParseError("malformed protobuf varint in an MCAP message")


def _encode_block(cols: list[tuple[int, np.ndarray]], first: int, count: int) -> bytes:
    parts = []
    for number, arr in cols:
        raw = np.ascontiguousarray(arr, dtype="<f8").tobytes()
        parts += [_tag(number, 2), _varint(len(raw)), raw]
    parts += [_tag(FIELD_FIRST_INDEX, 0), _varint(first), _tag(FIELD_COUNT, 0), _varint(count)]
    return b"".join(parts)


def _decode_block(buf: bytes | memoryview) -> tuple[dict[int, memoryview], int, int]:
    """Fields of a SampleBlock: {number: payload}, first_index, count."""
    mv = memoryview(buf)
    pos = 0
    n = len(buf)
    fields: dict[int, memoryview] = {}
    first = count = -1
    while pos < n:
        tag, pos = _read_varint(buf, pos)
        number, wire = tag >> 3, tag & 7
        if wire == 2:
            length, pos = _read_varint(buf, pos)
            if pos + length > n:
                raise LogParseError("truncated block message in MCAP")
            fields[number] = mv[pos:pos + length]
            pos += length
        elif wire == 0:
            value, pos = _read_varint(buf, pos)
            if number == FIELD_FIRST_INDEX:
                first = value
            elif number == FIELD_COUNT:
                count = value
        elif wire == 1:
            pos += 8
        elif wire == 5:
            pos += 4
        else:
            raise LogParseError(f"unsupported protobuf wire type {wire} in an MCAP block")
    return fields, first, count


def _log_times(t: np.ndarray) -> np.ndarray:
    base = min(float(t[0]), 0.0) if t.size else 0.0
    with np.errstate(all="ignore"):
        ns = np.round((t - base) * 1e9)
    ns = np.where(np.isfinite(ns), ns, 0.0)
    return np.clip(ns, 0, 2.0 ** 62).astype(np.uint64)


def _meta_strings(log: ServoLog, names: list[str]) -> dict[str, str]:
    out: dict[str, str] = {}
    for key, val in log.metadata.to_mapping().items():
        if key.startswith(PREFIX):
            raise LogValidationError(f"metadata keys starting with '{PREFIX}' are reserved in "
                                     f"MCAP", field=key)
        out[key] = repr(float(val)) if isinstance(val, float) else str(val)
    out[PREFIX + "format"] = FORMAT_VERSION
    out[PREFIX + "samples"] = str(log.n_samples)
    out[PREFIX + "columns"] = ",".join(names)
    for name in names:
        out[PREFIX + "unit." + name] = log.units[name]
    return out


def write(log: ServoLog, path: Path, *, block_samples: int = BLOCK_SAMPLES,
          preview_hz: float | None = PREVIEW_HZ, compression: str = "lz4",
          chunk_bytes: int = 1 << 20) -> None:
    """Write ``log`` as MCAP (see the module docstring for the layout).

    Parameters
    ----------
    log : ServoLog
        The log (at least ``t``); metadata and units go to the ``dbbkit`` metadata record.
    path : Path
        The file to write (the registry handles atomicity and ``force``).
    block_samples : int
        Samples per bulk message.
    preview_hz : float or None
        Maximum preview rate [samples per second of log time]; None = every sample,
        0 = no preview channel.
    compression : {'lz4', 'zstd', 'none'}
        Chunk compression; lz4 (default) decompresses about 4x faster than zstd,
        zstd makes smaller files (use it where size matters, e.g. sample logs).
    chunk_bytes : int
        Uncompressed chunk size.
    """
    from mcap.writer import CompressionType, Writer

    from dbbkit import __version__
    comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE}.get(compression)
    if comp is None:
        raise LogValidationError(f"compression must be zstd, lz4 or none, got {compression!r}",
                                 field="compression")
    if block_samples < 1:
        raise LogValidationError("block_samples must be >= 1", field="block_samples")
    names = list(log.columns)
    if "t" not in names:
        raise LogValidationError("a log without 't' cannot be written", field="t")
    n = log.n_samples
    t = log.columns["t"]
    times = _log_times(t)
    with open(path, "wb") as fh:
        w = Writer(fh, compression=comp, chunk_size=chunk_bytes)
        w.start(profile="", library=f"dbbkit {__version__}")
        units = {f"unit.{k}": v for k, v in log.units.items()}
        sid = w.register_schema(name=BLOCK_SCHEMA, encoding="protobuf",
                                data=_descriptor_set(names, preview=False))
        cid = w.register_channel(topic=BLOCK_TOPIC, message_encoding="protobuf", schema_id=sid,
                                 metadata=units)
        cols = [(CANONICAL_COLUMNS.index(k) + 1, log.columns[k]) for k in names]
        for start in range(0, n, block_samples):
            stop = min(n, start + block_samples)
            data = _encode_block([(num, a[start:stop]) for num, a in cols], start, stop - start)
            lt = int(times[start])
            w.add_message(cid, log_time=lt, data=data, publish_time=lt, sequence=start)
        w.flush()  # preview goes in chunks of its own
        if preview_hz is None or preview_hz > 0:
            _write_preview(w, log, names, times, preview_hz)
        w.add_metadata("dbbkit", _meta_strings(log, names))
        w.finish()


def _preview_step(log: ServoLog, preview_hz: float | None) -> int:
    if preview_hz is None or log.n_samples < 2:
        return 1
    try:
        period = log.sample_period_s
    except LogValidationError:
        return 1
    if not np.isfinite(period) or period <= 0:
        return 1
    with np.errstate(all="ignore"):
        step = np.ceil(1.0 / (preview_hz * period) - 1e-9)
    if not np.isfinite(step) or step >= log.n_samples:
        return max(1, log.n_samples)
    return max(1, int(step))


def _write_preview(w: Any, log: ServoLog, names: list[str], times: np.ndarray,
                   preview_hz: float | None) -> None:
    sid = w.register_schema(name=PREVIEW_SCHEMA, encoding="protobuf",
                            data=_descriptor_set(names, preview=True))
    cid = w.register_channel(topic=PREVIEW_TOPIC, message_encoding="protobuf", schema_id=sid,
                             metadata={"decimation": str(_preview_step(log, preview_hz))})
    step = _preview_step(log, preview_hz)
    idx = np.arange(0, log.n_samples, step)
    fields = [(CANONICAL_COLUMNS.index(k) + 1, log.columns[k][idx]) for k in names]
    with np.errstate(all="ignore"):
        for a in _axes(names):
            err = (log.columns[f"{a}_cmd"][idx] - log.columns[f"{a}_fb"][idx]) * 1000.0
            fields.append((ERR_FIELD_BASE + AXES.index(a), err))
    # every message has the same layout: (tag, double) per field -> one packed record array
    dtype = []
    for number, _ in fields:
        dtype += [(f"t{number}", "u1", (len(_tag(number, 1)),)), (f"v{number}", "<f8")]
    rec = np.zeros(idx.size, dtype=np.dtype(dtype))
    for number, values in fields:
        rec[f"t{number}"] = np.frombuffer(_tag(number, 1), dtype="u1")
        rec[f"v{number}"] = values
    size = rec.dtype.itemsize
    raw = rec.tobytes()
    lt = times[idx].tolist()
    add = w.add_message
    for i in range(idx.size):
        add(cid, log_time=lt[i], data=raw[i * size:(i + 1) * size], publish_time=lt[i],
            sequence=i)


# ---- reading ----------------------------------------------------------------------------
def _check_footer(fh: io.BufferedReader, path: Path) -> None:
    fh.seek(0, io.SEEK_END)
    size = fh.tell()
    if size < 2 * len(MAGIC) + 29:
        raise LogParseError(f"truncated MCAP ({size} bytes): no footer", path=path)
    fh.seek(size - len(MAGIC))
    if fh.read(len(MAGIC)) != MAGIC:
        raise LogParseError("truncated MCAP: the closing magic and footer are missing (the "
                            "file was cut short; re-export or re-copy it)", path=path)
    fh.seek(0)


def _field_names(schema_data: bytes, path: Path) -> dict[int, str]:
    from google.protobuf import descriptor_pb2 as d
    try:
        fds = d.FileDescriptorSet.FromString(schema_data)
    except Exception:
        raise LogParseError(f"MCAP schema '{BLOCK_SCHEMA}' is not a valid protobuf "
                            f"FileDescriptorSet", path=path) from None
    out: dict[int, str] = {}
    for f in fds.file:
        for m in f.message_type:
            if f"{f.package}.{m.name}" == BLOCK_SCHEMA:
                for fld in m.field:
                    if fld.name in CANONICAL_COLUMNS:
                        out[fld.number] = fld.name
    return out


_U64 = struct.Struct("<Q")
_CHUNK_HEAD = struct.Struct("<QQQI")  # start, end, uncompressed size, crc
_MSG_HEAD = struct.Struct("<HIQQ")    # channel id, sequence, log time, publish time
OP_MESSAGE = 0x05
MAX_CHUNK_BYTES = 1 << 30  # a larger chunk is corruption, not data (dbbkit writes 1 MiB)


def _decompress(kind: str, payload: memoryview, size: int) -> bytes | memoryview:
    if kind == "":
        return payload
    if kind == "zstd":
        import zstandard
        return zstandard.ZstdDecompressor().decompress(payload, max_output_size=size)
    if kind == "lz4":
        import lz4.frame
        return lz4.frame.decompress(payload)
    raise LogParseError(f"unsupported MCAP chunk compression '{kind}'")


def _iter_blocks(fh: Any, reader: Any, summary: Any, channel_id: int, sink: Any = None):
    """(first_index, count, fields) of every bulk message, straight from the chunks.

    Reads each chunk record at the offset its index gives, decompresses it once and
    slices the message payloads without copying (the mcap package's generic reader
    copies every record through a stream); falls back to that reader for files
    without chunk indexes. Each chunk's bytes as read go to ``sink.offer`` (the file's
    hash) when a sink is given, from the thread that read them.
    """
    indexes = [ci for ci in summary.chunk_indexes
               if not ci.message_index_offsets or channel_id in ci.message_index_offsets]
    if not summary.chunk_indexes:
        for _, channel, msg in reader.iter_messages(log_time_order=False):
            if channel.id == channel_id:
                fields, first, count = _decode_block(msg.data)
                yield first, count, fields
        return
    fd = fh.fileno()
    file_size = os.fstat(fd).st_size

    def load(ci: Any) -> memoryview:
        if ci.chunk_start_offset + ci.chunk_length > file_size:
            raise LogParseError("MCAP chunk index points past the end of the file (truncated "
                                "or corrupt)")
        raw = os.pread(fd, ci.chunk_length, ci.chunk_start_offset)
        if len(raw) != ci.chunk_length or raw[0] != 0x06:
            raise LogParseError("MCAP chunk index points outside the file or at a non-chunk "
                                "record (truncated or corrupt)")
        mv = memoryview(raw)
        _, _, usize, _ = _CHUNK_HEAD.unpack_from(mv, 9)
        pos = 9 + _CHUNK_HEAD.size
        (clen,) = struct.unpack_from("<I", mv, pos)
        kind = bytes(mv[pos + 4:pos + 4 + clen]).decode("utf-8")
        pos += 4 + clen
        (dlen,) = _U64.unpack_from(mv, pos)
        pos += 8
        if pos + dlen > len(mv):
            raise LogParseError("truncated MCAP chunk")
        if usize > MAX_CHUNK_BYTES:
            raise LogParseError(f"MCAP chunk claims {usize} uncompressed bytes (corrupt)")
        if sink is not None:
            sink.offer(ci.chunk_start_offset, raw)
        return memoryview(_decompress(kind, mv[pos:pos + dlen], usize))

    ordered = sorted(indexes, key=lambda c: c.chunk_start_offset)
    for recs in _prefetch(load, ordered):
        rpos = 0
        end = len(recs)
        while rpos < end:
            op = recs[rpos]
            (length,) = _U64.unpack_from(recs, rpos + 1)
            body = rpos + 9
            rpos = body + length
            if rpos > end:
                raise LogParseError("truncated record inside an MCAP chunk")
            if op != OP_MESSAGE:
                continue
            cid = _MSG_HEAD.unpack_from(recs, body)[0]
            if cid != channel_id:
                continue
            fields, first, count = _decode_block(recs[body + _MSG_HEAD.size:rpos])
            yield first, count, fields


def _prefetch(fn, items: list, window: int = 3):
    """``map(fn, items)`` in order, with up to ``window`` calls running ahead in threads
    (zstd and lz4 release the GIL, so chunks decompress on all cores while the caller
    copies the previous one); memory stays bounded by the window (3 keeps both workers
    busy with one chunk ready; the traced peak of a 200 000-sample read is 1.37x the raw
    arrays, against 1.43x with 4)."""
    workers = min(2, os.cpu_count() or 1)
    if workers < 2 or len(items) < 2:
        yield from map(fn, items)
        return
    from collections import deque
    from concurrent.futures import ThreadPoolExecutor
    with ThreadPoolExecutor(workers) as pool:
        pending: deque = deque()
        it = iter(items)
        for item in it:
            pending.append(pool.submit(fn, item))
            if len(pending) >= window:
                break
        while pending:
            result = pending.popleft().result()
            nxt = next(it, None)
            if nxt is not None:
                pending.append(pool.submit(fn, nxt))
            yield result


def read(path: Path, *, sink: Any = None) -> ServoLog:
    """Read a dbbkit MCAP file (bulk channel and metadata record).

    Parameters
    ----------
    path : Path
        The file.
    sink : object, optional
        Receives the bytes of every bulk chunk as read, ``sink.offer(offset, data)``
        (the registry's SHA-256 of the file, :attr:`LogFormat.offers_bytes`).

    Returns
    -------
    ServoLog
        Its signals are the arrays this reader filled from the blocks, handed over sealed
        (no copy).

    Raises
    ------
    LogParseError
        Truncated or corrupt file, no ``dbbkit`` metadata record or bulk channel, blocks
        that disagree with the announced sample count (the message names the field).
    """
    from mcap.reader import SeekingReader
    with open(path, "rb") as fh:
        _check_footer(fh, path)
        try:
            # no record can be longer than the file: bounds allocations on corrupt input
            reader = SeekingReader(fh, record_size_limit=max(os.fstat(fh.fileno()).st_size,
                                                             1 << 16))
            summary = reader.get_summary()
        except LogParseError:
            raise
        except Exception as exc:
            raise LogParseError(f"corrupt MCAP summary ({type(exc).__name__}: {exc})",
                                path=path) from None
        if summary is None:
            raise LogParseError("MCAP has no summary section (truncated or written without "
                                "one)", path=path)
        meta_rec: dict[str, str] | None = None
        for rec in reader.iter_metadata():
            if rec.name == "dbbkit":
                meta_rec = dict(rec.metadata)
        if meta_rec is None:
            raise LogParseError("MCAP has no 'dbbkit' metadata record; it was not written by "
                                "dbbkit (convert foreign MCAP with a column map)", path=path)
        channel = next((c for c in summary.channels.values() if c.topic == BLOCK_TOPIC), None)
        if channel is None:
            raise LogParseError(f"MCAP has no '{BLOCK_TOPIC}' channel", path=path)
        schema = summary.schemas.get(channel.schema_id)
        if schema is None or schema.name != BLOCK_SCHEMA or schema.encoding != "protobuf":
            raise LogParseError(f"channel '{BLOCK_TOPIC}' must use protobuf schema "
                                f"'{BLOCK_SCHEMA}'", path=path)
        numbers = _field_names(schema.data, path)
        names = [c for c in meta_rec.get(PREFIX + "columns", "").split(",") if c]
        try:
            n = int(meta_rec.get(PREFIX + "samples", ""))
        except ValueError:
            raise LogParseError("MCAP metadata 'dbbkit.samples' is missing or not an integer",
                                path=path, field="dbbkit.samples") from None
        if set(names) - set(numbers.values()):
            raise LogParseError("MCAP metadata 'dbbkit.columns' names signals the block schema "
                                "lacks", path=path, field="dbbkit.columns")
        capacity = sum(ci.uncompressed_size for ci in summary.chunk_indexes)
        if n < 0 or (summary.chunk_indexes and n * 8 * len(names) > capacity):
            raise LogParseError(f"MCAP announces {n} samples of {len(names)} signals, more "
                                f"than its chunks can hold (corrupt metadata)", path=path,
                                field="dbbkit.samples")
        columns = {name: np.empty(n, dtype=np.float64) for name in names}
        filled = 0
        try:
            for first, count, fields in _iter_blocks(fh, reader, summary, channel.id, sink):
                if first < 0 or count < 0 or first + count > n:
                    raise LogParseError(f"MCAP block at sample {first} lies outside the {n} "
                                        f"samples announced", path=path)
                for number, payload in fields.items():
                    name = numbers.get(number)
                    if name is None or name not in columns:
                        continue
                    arr = np.frombuffer(payload, dtype="<f8")
                    if arr.size != count:
                        raise LogParseError(f"MCAP block at sample {first}: '{name}' has "
                                            f"{arr.size} values, expected {count}", path=path,
                                            field=name)
                    columns[name][first:first + count] = arr
                filled += count
        except LogParseError as exc:
            exc.path = exc.path or str(path)
            raise
        except Exception as exc:
            raise LogParseError(f"corrupt MCAP data ({type(exc).__name__}: {exc})",
                                path=path) from None
        if filled != n:
            raise LogParseError(f"MCAP holds {filled} samples in its blocks but announces {n} "
                                f"(truncated or duplicated blocks)", path=path)
    units = {k[len(PREFIX) + 5:]: v for k, v in meta_rec.items()
             if k.startswith(PREFIX + "unit.")}
    md = {k: v for k, v in meta_rec.items() if not k.startswith(PREFIX)}
    metadata = Metadata.from_mapping(md, path=str(path))
    # the arrays were filled here and nothing else holds them: handed over, not copied
    columns = {name: seal_array(arr, name) for name, arr in columns.items()}
    return ServoLog(columns=columns, metadata=metadata, units=units, source_format="mcap",
                    source_path=str(path), header=meta_rec)


#: this module's entry in the registry's table (:data:`dbbkit.log.registry.BUILTIN`)
FORMAT = LogFormat("mcap", (".mcap",), sniff, read, write,
                   "MCAP: protobuf sample blocks + per-sample preview (Foxglove), lz4/zstd chunks",
                   offers_bytes=True)

