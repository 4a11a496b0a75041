"""Parquet: exact round trips; metadata and units in the key-value metadata."""
from __future__ import annotations

import json

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dbbkit import read_log, write_log
from dbbkit.errors import LogParseError
from ..conftest import assert_same_log, circle_log, random_logs


@settings(max_examples=50, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(log=random_logs())
def test_round_trip_bit_for_bit(tmp_path, log):
    p = tmp_path / "r.parquet"
    write_log(log, p, force=True)
    assert_same_log(log, read_log(p, validate=False))


def test_metadata_in_key_value_metadata(tmp_path):
    import pyarrow.parquet as pq
    log = circle_log(50).replace(units={"x_cur": "Nm"})
    p = tmp_path / "m.parquet"
    write_log(log, p)
    kv = pq.read_schema(p).metadata
    info = json.loads(kv[b"dbbkit"])
    assert info["metadata"]["feed_mm_min"] == 3000.0
    assert info["units"]["x_cur"] == "Nm"
    back = read_log(p)
    assert back.units["x_cur"] == "Nm"


def test_plain_parquet_with_canonical_names(tmp_path):
    import pandas as pd
    p = tmp_path / "plain.parquet"
    pd.DataFrame({"t": [0.0, 0.001, 0.002], "x_cmd": [1.0, 2, 3], "x_fb": [1.0, 2, 3]}
                 ).to_parquet(p)
    assert read_log(p).n_samples == 3
    pd.DataFrame({"t": [0.0, 0.001, 0.002], "x_cmd": [1.0, 2, 3], "x_fb": [1.0, 2, 3]},
                 index=[5, 6, 7]).to_parquet(p)  # a stored pandas index is ignored
    assert list(read_log(p).columns) == ["t", "x_cmd", "x_fb"]
    pd.DataFrame({"t": [0.0, 0.001], "speed": [1.0, 2]}).to_parquet(p)
    with pytest.raises(LogParseError, match="unknown column 'speed'"):
        read_log(p)


def test_truncated_parquet(tmp_path):
    p = tmp_path / "t.parquet"
    write_log(circle_log(200), p)
    p.write_bytes(p.read_bytes()[:-20])
    with pytest.raises(LogParseError, match="Parquet"):
        read_log(p)


def test_read_holds_the_arrow_buffers_without_a_copy(tmp_path):
    """The signals are the Arrow buffers the reader decoded (sealed views, no copy): the
    Arrow memory pool holds about the raw array size while the log lives, numpy none."""
    import gc
    import tracemalloc

    import pyarrow as pa
    log = circle_log(200_000)
    p = tmp_path / "big.parquet"
    write_log(log, p)
    raw = sum(a.nbytes for a in log.columns.values())
    gc.collect()
    before = pa.total_allocated_bytes()
    tracemalloc.start()
    back = read_log(p)
    numpy_bytes = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    held = pa.total_allocated_bytes() - before
    assert raw <= held <= 1.1 * raw
    assert numpy_bytes < 0.05 * raw  # no private copies of the signals
    assert_same_log(log, back)
    for arr in back.columns.values():
        with pytest.raises(ValueError):
            arr.setflags(write=True)
    del back, arr
    gc.collect()
    assert pa.total_allocated_bytes() - before < 0.05 * raw  # released with the log


def test_read_imports_no_pandas(tmp_path):
    """pyarrow's to_numpy imports pandas (~0.35 s); the reader views buffers instead."""
    import subprocess
    import sys
    p = tmp_path / "s.parquet"
    write_log(circle_log(100), p)
    code = ("import sys; from dbbkit import read_log; read_log(sys.argv[1]); "
            "print('pandas' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code, str(p)], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "False"


def test_a_repeated_column_is_named(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq
    p = tmp_path / "dup.parquet"
    cols = [pa.array([0.0, 0.001, 0.002]), pa.array([1.0, 2, 3]), pa.array([1.0, 2, 3]),
            pa.array([5.0, 6, 7])]
    pq.write_table(pa.table(cols, names=["t", "x_cmd", "x_fb", "x_fb"]), p)
    with pytest.raises(LogParseError, match="'x_fb' appears 2 times") as info:
        read_log(p)
    assert info.value.field == "x_fb"


def test_several_row_groups_and_float32_are_joined_into_sealed_arrays(tmp_path):
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    from dbbkit.log.model import is_sealed
    log = circle_log(5000)
    p = tmp_path / "groups.parquet"
    table = pa.table({n: log.columns[n] for n in log.columns})
    table = table.set_column(table.schema.get_field_index("x_cur"), "x_cur",
                             pa.array(log["x_cur"].astype(np.float32)))
    pq.write_table(table, p, row_group_size=700)
    assert pq.ParquetFile(p).num_row_groups == 8
    back = read_log(p)
    for name in log.columns:
        want = log[name].astype(np.float32).astype(np.float64) if name == "x_cur" else log[name]
        assert np.array_equal(back[name], want), name
        assert is_sealed(back[name]) and back[name].dtype == np.float64


def test_columns_are_written_required_and_optional_ones_read_the_same(tmp_path):
    """dbbkit writes ``required`` columns (no definition levels); pandas reads them, and
    a file with ``optional`` columns (as dbbkit wrote before) gives the same log."""
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq
    log = circle_log(3000)
    p = tmp_path / "req.parquet"
    write_log(log, p)
    schema = pq.ParquetFile(p).schema
    assert all(schema.column(i).max_definition_level == 0 for i in range(len(schema)))
    frame = pd.read_parquet(p)
    for name, arr in log.columns.items():
        assert frame[name].to_numpy().tobytes() == arr.tobytes()
    old = tmp_path / "opt.parquet"
    table = pq.read_table(p)
    optional = pa.schema([pa.field(f.name, f.type, nullable=True) for f in table.schema],
                         metadata=table.schema.metadata)
    pq.write_table(table.cast(optional), old, compression="lz4", use_dictionary=False)
    assert pq.ParquetFile(old).schema.column(0).max_definition_level == 1
    back, back_old = read_log(p), read_log(old)
    assert_same_log(log, back)
    assert_same_log(back, back_old)
    assert dict(back.header) == dict(back_old.header)


def _mapped_read(p, sink=None):
    """The reader on a map of ``p`` (as read_log gives it), and the map."""
    import os

    from dbbkit.log import _filemap
    from dbbkit.log.formats import parquet
    fd = os.open(p, os.O_RDONLY)
    try:
        mm = _filemap.map_file(fd, os.path.getsize(p))
        assert mm is not None
        try:
            return parquet._read(p, mm, sink)
        finally:
            _filemap.close(mm)
    finally:
        os.close(fd)


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(log=random_logs(max_rows=200), groups=st.sampled_from([None, 1, 7, 50]),
       codec=st.sampled_from(["lz4", "none", "zstd", "snappy"]), dictionary=st.booleans())
def test_a_read_from_the_map_is_the_read_by_path(tmp_path, log, groups, codec, dictionary):
    """Decoded in place from a map of the file (its pages populated and released chunk
    by chunk), the log is the one a read by path gives, for any row groups, codec and
    dictionary pages; the bytes offered to the hash are the file's at their offsets."""
    import pyarrow.parquet as pq

    from dbbkit.log.formats import parquet
    p = tmp_path / "m.parquet"
    write_log(log, p, force=True)
    if groups or codec != "lz4" or dictionary:
        table = pq.read_table(p)
        pq.write_table(table, p, row_group_size=groups, compression=codec,
                       use_dictionary=dictionary)
    data = p.read_bytes()
    offered = []

    class Sink:
        def offer(self, offset, chunk):
            offered.append((offset, bytes(chunk)))
    by_path = parquet._read(p, None, None)
    mapped = _mapped_read(p, Sink())
    assert_same_log(by_path, mapped)
    assert dict(by_path.header) == dict(mapped.header)
    meta = pq.ParquetFile(p).metadata
    chunks = meta.num_row_groups * meta.num_columns
    assert len(offered) == chunks
    for offset, chunk in offered:
        assert chunk == data[offset:offset + len(chunk)] and chunk


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cut=st.integers(0, 4000), flip=st.integers(0, 4000), byte=st.integers(1, 255))
def test_a_damaged_file_raises_on_the_map_what_it_raises_by_path(tmp_path, cut, flip, byte):
    """On the map an Arrow message would name a buffer instead of the file: any failure
    there is read again by path, so the error (or the log) is the one a read by path
    gives."""
    from dbbkit.log.formats import parquet
    p = tmp_path / "d.parquet"
    write_log(circle_log(300), p, force=True)
    data = bytearray(p.read_bytes())
    data[flip % len(data)] ^= byte
    p.write_bytes(bytes(data[:max(1, len(data) - cut)]))

    def outcome(fn):
        try:
            return fn()
        except LogParseError as exc:
            return ("error", str(exc), exc.field)

    import os

    from dbbkit.log import _filemap
    fd = os.open(p, os.O_RDONLY)
    try:
        mm = _filemap.map_file(fd, os.path.getsize(p))
        on_map = outcome(lambda: parquet.read(p, mapped=mm))
        _filemap.close(mm)
    finally:
        os.close(fd)
    by_path = outcome(lambda: parquet.read(p))
    if isinstance(by_path, tuple):
        assert on_map == by_path
    else:
        assert_same_log(by_path, on_map)


def test_a_mapped_read_releases_each_chunk_and_hashes_from_them(tmp_path, monkeypatch):
    """read_log hands the reader its map; each column chunk's pages are populated before
    and released after it is decoded (the resident set holds one chunk of the file at a
    time); with no core idle the hash takes the chunks and reads only the rest."""
    import hashlib

    import pyarrow.parquet as pq

    from dbbkit.log import _filemap, registry
    p = tmp_path / "r.parquet"
    write_log(circle_log(100_000), p)
    size = p.stat().st_size
    released, populated = [], []
    real_rel, real_pop = _filemap.release, _filemap.populate
    monkeypatch.setattr(_filemap, "release", lambda mm, o, n: released.append((o, n)) or
                        real_rel(mm, o, n))
    monkeypatch.setattr(_filemap, "populate", lambda mm, o, n: populated.append((o, n)) or
                        real_pop(mm, o, n))
    monkeypatch.setattr(registry, "_core_free", lambda: False)
    read_itself = [0]
    real_until = registry._FileHash._hash_until

    def counted(self, stop):
        pos = self._pos
        try:
            return real_until(self, stop)
        finally:
            read_itself[0] += self._pos - pos
    monkeypatch.setattr(registry._FileHash, "_hash_until", counted)
    log = read_log(p)
    assert log.sha256 == hashlib.sha256(p.read_bytes()).hexdigest()
    meta = pq.ParquetFile(p).metadata
    chunks = sorted((meta.row_group(0).column(i).data_page_offset,
                     meta.row_group(0).column(i).total_compressed_size)
                    for i in range(meta.num_columns))
    assert sorted(released) == chunks
    assert set(chunks) <= set(populated)
    assert read_itself[0] < size - sum(n for _, n in chunks) + 1  # the footer, not the chunks
