"""A direct decoder for the plain Parquet layout dbbkit writes (a fast path of the reader).

A column chunk qualifies when it holds float64 (``DOUBLE``) values, flat (no repetition
levels), ``PLAIN``-encoded in data pages of version 1 or 2 without a dictionary page,
either uncompressed or LZ4 (``LZ4_RAW``, codec 7 of the Parquet format), and every value
is present (the definition levels are runs of ones, or the column is ``REQUIRED``). Its
pages are then read straight from the file: the page header (Thrift compact protocol,
Apache Parquet format ``PageHeader``), one LZ4 block decompressed with its exact size
checked, and the values copied into the output array, which is one Arrow-pool buffer for
all row groups. That skips Arrow's definition-level bitmaps and builder copies, about half
of a read's CPU time.

Anything else (another codec or encoding, a dictionary, a null, a page that does not add
up exactly) makes :func:`read_plain_doubles` return None and the reader decodes the
column with Arrow, which also words the error for a damaged file. The values are the
same IEEE doubles either way: the page bytes are copied, never converted.
"""
from __future__ import annotations

import os
import struct
from typing import Any

import numpy as np

#: Parquet ``CompressionCodec`` values this decoder reads
_UNCOMPRESSED, _LZ4_RAW = 0, 7
#: Parquet ``PageType`` values
_DATA_PAGE, _DICTIONARY_PAGE, _DATA_PAGE_V2 = 0, 2, 3
#: Parquet ``Type.DOUBLE`` and ``Encoding.PLAIN``
_DOUBLE, _PLAIN = 5, 0
_UNPACK_F64 = struct.Struct("<d").unpack_from
_UNPACK_I32 = struct.Struct("<i").unpack_from
#: bytes read for a page header (with its statistics, about 60 bytes for a double column)
_HEADER_BYTES = 512
#: first size of the buffer a page is read into [bytes]; it is reused for every page, so a
#: page stays in the core's cache between the read and the decompression (Arrow writes
#: pages of about 1 MiB before compression)
_WINDOW = 1 << 20


class _NotPlain(Exception):
    """The column chunk is not in the plain layout (the caller uses Arrow)."""


def _varint(buf: memoryview, pos: int) -> tuple[int, int]:
    """An unsigned LEB128 varint at ``pos``: (value, next position)."""
    shift = result = 0
    while True:
        b = buf[pos]
        pos += 1
        result |= (b & 0x7F) << shift
        if not b & 0x80:
            return result, pos
        shift += 7
        if shift > 63:
            raise _NotPlain("varint too long")


def _zigzag(buf: memoryview, pos: int) -> tuple[int, int]:
    """A zigzag-encoded signed varint at ``pos``: (value, next position)."""
    v, pos = _varint(buf, pos)
    return (v >> 1) ^ -(v & 1), pos


def _value(buf: memoryview, pos: int, kind: int) -> tuple[Any, int]:
    """One Thrift compact-protocol value of type ``kind`` at ``pos``."""
    if kind in (1, 2):            # bool inside a list or map: one byte
        return buf[pos] == 1, pos + 1
    if kind == 3:                 # i8
        return buf[pos], pos + 1
    if kind in (4, 5, 6):         # i16, i32, i64
        return _zigzag(buf, pos)
    if kind == 7:                 # double
        return _UNPACK_F64(buf, pos)[0], pos + 8
    if kind == 8:                 # binary / string
        n, pos = _varint(buf, pos)
        if pos + n > len(buf):
            raise _NotPlain("binary runs past the buffer")
        return bytes(buf[pos:pos + n]), pos + n
    if kind in (9, 10):           # list, set
        head = buf[pos]
        pos += 1
        n, elem = head >> 4, head & 0x0F
        if n == 15:
            n, pos = _varint(buf, pos)
        out = []
        for _ in range(n):
            v, pos = _value(buf, pos, elem)
            out.append(v)
        return out, pos
    if kind == 11:                # map
        n, pos = _varint(buf, pos)
        if not n:
            return {}, pos
        types = buf[pos]
        pos += 1
        out = {}
        for _ in range(n):
            k, pos = _value(buf, pos, types >> 4)
            out[k], pos = _value(buf, pos, types & 0x0F)
        return out, pos
    if kind == 12:                # struct
        return _struct(buf, pos)
    raise _NotPlain(f"unknown Thrift type {kind}")


def _struct(buf: memoryview, pos: int) -> tuple[dict[int, Any], int]:
    """A Thrift compact-protocol struct at ``pos``: ({field id: value}, next position)."""
    out: dict[int, Any] = {}
    last = 0
    while True:
        head = buf[pos]
        pos += 1
        if head == 0:             # STOP
            return out, pos
        kind = head & 0x0F
        delta = head >> 4
        if delta:
            fid = last + delta
        else:
            fid, pos = _zigzag(buf, pos)
        if kind == 1:             # a bool field carries its value in the type
            out[fid] = True
        elif kind == 2:
            out[fid] = False
        else:
            out[fid], pos = _value(buf, pos, kind)
        last = fid


def _page_header(fd: int, pos: int, end: int) -> tuple[dict, int]:
    """The page header at file offset ``pos`` (before ``end``) and its length [bytes]."""
    for size in (_HEADER_BYTES, 64 << 10, 1 << 24):
        head = os.pread(fd, min(size, end - pos), pos)
        try:
            return _struct(memoryview(head), 0)
        except IndexError:  # the header is longer than the bytes read
            if len(head) < size:
                raise _NotPlain("page header runs past the column chunk") from None
    raise _NotPlain("page header longer than 16 MiB")


def _all_ones(levels: memoryview, count: int) -> bool:
    """True when the RLE/bit-packed hybrid ``levels`` (bit width 1) are ``count`` ones,
    written as RLE runs (what writers emit for a column without nulls)."""
    pos = total = 0
    while pos < len(levels):
        head, pos = _varint(levels, pos)
        if head & 1:              # a bit-packed run: not the all-present layout
            return False
        if pos >= len(levels) or levels[pos] != 1:
            return False
        pos += 1
        total += head >> 1
    return total == count


def _page_values(page: memoryview, header: dict, max_def: int, codec: int,
                 decompress) -> tuple[memoryview, int]:
    """The PLAIN value bytes of one data page and its value count."""
    kind = header.get(1)
    usize, csize = header.get(2), header.get(3)
    if kind == _DATA_PAGE:
        dph = header.get(5)
        if not isinstance(dph, dict):
            raise _NotPlain("data page without its header")
        n = dph.get(1)
        if dph.get(2) != _PLAIN or not isinstance(n, int) or n < 0:
            raise _NotPlain("not PLAIN")
        data = memoryview(decompress(page, usize)) if codec == _LZ4_RAW else page
        if len(data) != usize:
            raise _NotPlain("page size")
        if max_def:
            if dph.get(3) != 3 or len(data) < 4:  # definition levels must be RLE
                raise _NotPlain("levels")
            nlev = _UNPACK_I32(data, 0)[0]
            if nlev < 0 or 4 + nlev > len(data) or not _all_ones(data[4:4 + nlev], n):
                raise _NotPlain("levels")
            data = data[4 + nlev:]
    elif kind == _DATA_PAGE_V2:
        dph = header.get(8)
        if not isinstance(dph, dict):
            raise _NotPlain("data page without its header")
        n, nulls, enc = dph.get(1), dph.get(2), dph.get(4)
        dlen, rlen = dph.get(5), dph.get(6)
        if enc != _PLAIN or nulls != 0 or rlen != 0 or not isinstance(n, int) or n < 0:
            raise _NotPlain("not PLAIN")
        if not isinstance(dlen, int) or not 0 <= dlen <= len(page):
            raise _NotPlain("levels")
        if max_def and not _all_ones(page[:dlen], n) or not max_def and dlen:
            raise _NotPlain("levels")
        body = page[dlen:]
        if codec == _LZ4_RAW and dph.get(7, True):
            data = memoryview(decompress(body, usize - dlen))
            if len(data) != usize - dlen:
                raise _NotPlain("page size")
        else:
            data = body
    else:
        raise _NotPlain(f"page type {kind}")
    if len(data) != 8 * n:
        raise _NotPlain("value bytes")
    return data, n


def read_plain_doubles(fd: int, chunks: list[dict], n_rows: int, max_def: int,
                       buffer: bytearray | None = None, pool: Any = None
                       ) -> tuple[np.ndarray | None, bytearray | None, bool]:
    """The float64 values of one column from its chunks (one per row group), or None.

    Parameters
    ----------
    fd : int
        The open file's descriptor (read with ``os.preadv``, the position is untouched).
    chunks : list of dict
        Per row group: ``start`` (byte offset of the first page), ``size`` (bytes of all
        its pages), ``rows`` (values), ``codec`` (Parquet codec number), ``type``
        (Parquet physical type number), ``dictionary`` (True if it has a dictionary page).
    n_rows : int
        Values of the column in all row groups.
    max_def : int
        The column's maximum definition level (0 REQUIRED, 1 OPTIONAL).
    buffer : bytearray, optional
        Scratch buffer for a chunk's bytes, reused from the previous column.
    pool : pyarrow.MemoryPool, optional
        Pool of the output buffer (default Arrow's default pool).

    Returns
    -------
    values : numpy.ndarray or None
        A writable float64 view of an Arrow buffer, or None when a chunk is not in the
        plain layout.
    buffer : bytearray or None
        The scratch buffer, for the next column.
    finite : bool
        True when every value is finite (summed page by page while each page was in the
        cache); False when unknown.
    """
    import lz4.block
    import pyarrow as pa
    if max_def not in (0, 1):
        return None, buffer, False
    for c in chunks:
        if (c["type"] != _DOUBLE or c["dictionary"] or c["codec"] not in (_UNCOMPRESSED, _LZ4_RAW)
                or c["size"] < 0 or c["start"] < 0 or c["rows"] < 0):
            return None, buffer, False
    if sum(c["rows"] for c in chunks) != n_rows:
        return None, buffer, False
    out = np.frombuffer(pa.allocate_buffer(8 * n_rows, memory_pool=pool), dtype="<f8",
                        count=n_rows)
    if buffer is None:
        buffer = bytearray(_WINDOW)
    try:
        with np.errstate(over="ignore", invalid="ignore"):
            buffer, finite = _fill(fd, chunks, max_def, out, buffer, lz4.block.decompress)
    except (_NotPlain, IndexError, struct.error, lz4.block.LZ4BlockError, OSError,
            TypeError, ValueError, OverflowError, BufferError):
        return None, buffer, False
    return out, buffer, finite


def _fill(fd: int, chunks: list[dict], max_def: int, out: np.ndarray, buffer: bytearray,
          decompress) -> tuple[bytearray, bool]:
    """Copy the values of ``chunks`` into ``out`` (exactly filled); raise _NotPlain on
    anything unexpected. Returns the scratch buffer (grown for a bigger page) and whether
    every value is finite."""
    at = 0
    finite = True
    for c in chunks:
        pos, end, left = c["start"], c["start"] + c["size"], c["rows"]
        while left > 0:
            header, h = _page_header(fd, pos, end)
            csize = header.get(3)
            if not isinstance(csize, int) or csize < 0 or pos + h + csize > end:
                raise _NotPlain("page runs past its column chunk")
            if header.get(1) == _DICTIONARY_PAGE:
                raise _NotPlain("dictionary page")
            if csize > len(buffer):
                buffer = bytearray(csize)
            page = memoryview(buffer)[:csize]
            if os.preadv(fd, [page], pos + h) != csize:
                raise _NotPlain("file shorter than its footer says")
            pos += h + csize
            data, n = _page_values(page, header, max_def, c["codec"], decompress)
            if n > left:
                raise _NotPlain("more values than the column chunk")
            dest = out[at:at + n]
            dest[...] = np.frombuffer(data, dtype="<f8", count=n)
            # the page is still in the core's cache: a finite sum means no NaN or inf
            finite = finite and bool(np.isfinite(np.add.reduce(dest)))
            at += n
            left -= n
            del page, data, dest
        if pos != end:
            raise _NotPlain("bytes left after the last page")
    if at != out.size:
        raise _NotPlain("fewer values than rows")
    return buffer, finite


def plain_layout(fd: int, file_size: int) -> dict[str, tuple[list[dict], int, int]] | None:
    """The column chunks of each flat leaf column, from the file's footer, or None.

    Parameters
    ----------
    fd : int
        The open file's descriptor.
    file_size : int
        Its size [bytes].

    Returns
    -------
    dict or None
        ``{column name: (chunks, rows, max definition level)}`` for every leaf of a flat
        schema (chunks as :func:`read_plain_doubles` takes them), or None for a footer this
        decoder does not read (nested or encrypted, columns in other files).
    """
    try:
        if file_size < 12:
            return None
        tail = os.pread(fd, 8, file_size - 8)
        if len(tail) != 8 or tail[4:] != b"PAR1":
            return None
        length = _UNPACK_I32(tail, 0)[0]
        if not 0 < length <= file_size - 12:
            return None
        footer = os.pread(fd, length, file_size - 8 - length)
        if len(footer) != length:
            return None
        meta, _ = _struct(memoryview(footer), 0)
        schema, n_rows, groups = meta.get(2), meta.get(3), meta.get(4)
        if not isinstance(schema, list) or not schema or not isinstance(groups, list):
            return None
        root, leaves = schema[0], schema[1:]
        if root.get(5) != len(leaves):
            return None
        names, levels = [], []
        for el in leaves:
            if el.get(5) or el.get(3) not in (0, 1):  # a group, or REPEATED
                return None
            names.append(el.get(4).decode("utf-8"))
            levels.append(int(el.get(3)))
        chunks: list[list[dict]] = [[] for _ in leaves]
        for group in groups:
            cols = group.get(1)
            if not isinstance(cols, list) or len(cols) != len(leaves):
                return None
            for i, col in enumerate(cols):
                md = col.get(3)
                if col.get(1) is not None or not isinstance(md, dict):
                    return None
                if md.get(3) != [names[i].encode("utf-8")]:
                    return None
                dict_at = md.get(11)
                start = md.get(9)
                if dict_at is not None and 0 < dict_at < start:
                    start = dict_at
                chunks[i].append({"start": start, "size": md.get(7), "rows": md.get(5),
                                  "codec": md.get(4), "type": md.get(1),
                                  "dictionary": dict_at is not None and dict_at > 0})
        for cs in chunks:
            for c in cs:
                if not all(isinstance(c[k], int) for k in ("start", "size", "rows")):
                    return None
                if c["start"] + c["size"] > file_size - 8 - length:
                    return None
        return {name: (chunks[i], int(n_rows), levels[i]) for i, name in enumerate(names)}
    except (_NotPlain, IndexError, struct.error, OSError, TypeError, ValueError,
            AttributeError, UnicodeDecodeError, RecursionError):
        return None
