"""The direct decoder of plain Parquet pages: the same doubles as Arrow, or it declines."""
from __future__ import annotations

import os
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dbbkit import read_log, write_log
from dbbkit.errors import LogParseError, LogValidationError
from dbbkit.log.formats import _pqplain, parquet
from ..conftest import assert_same_log, circle_log, random_logs

WRITERS = st.fixed_dictionaries({
    "compression": st.sampled_from(["lz4", "none", "zstd", "snappy"]),
    "data_page_version": st.sampled_from(["1.0", "2.0"]),
    "data_page_size": st.sampled_from([64, 1000, 1 << 20]),
    "row_group_size": st.sampled_from([7, 30, 1 << 20]),
    "use_dictionary": st.booleans(),
    "required": st.booleans(),
    "write_statistics": st.booleans(),
})


def write_arrow(log, path, *, required=False, **options):
    """``log`` written by pyarrow with writer ``options`` (fields REQUIRED if asked)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    fields = [pa.field(n, pa.float64(), nullable=not required) for n in log.columns]
    table = pa.table({n: log.columns[n] for n in log.columns}, schema=pa.schema(fields))
    pq.write_table(table, path, **options)


def spy(monkeypatch) -> list:
    """The outcome of every call of the decoder by the reader (True: decoded)."""
    calls = []
    real = parquet.read_plain_doubles

    def recording(*args, **kwargs):
        out = real(*args, **kwargs)
        calls.append(out[0] is not None)
        return out
    monkeypatch.setattr(parquet, "read_plain_doubles", recording)
    return calls


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(log=random_logs(max_rows=120), options=WRITERS)
def test_the_decoder_gives_arrows_doubles_or_declines(tmp_path, monkeypatch, log, options):
    import pyarrow.parquet as pq
    p = tmp_path / "w.parquet"
    write_arrow(log, p, **options)
    calls = spy(monkeypatch)
    back = parquet.read(p)
    arrow = pq.read_table(p)
    for name in log.columns:
        want = arrow.column(name).to_numpy()
        assert back[name].tobytes() == want.tobytes() == log[name].tobytes(), name
    assert_same_log(log.replace(metadata=back.metadata), back)
    plain = options["compression"] in ("lz4", "none") and not options["use_dictionary"]
    assert calls == [plain] * len(log.columns)


def test_dbbkit_files_are_decoded_directly_and_found_finite(tmp_path, monkeypatch):
    from dbbkit.log.validate import _FINITE
    log = circle_log(30_000)
    p = tmp_path / "c.parquet"
    write_log(log, p)
    calls = spy(monkeypatch)
    back = read_log(p)
    assert calls == [True] * len(log.columns)
    assert_same_log(log, back)
    assert all(_FINITE.get(id(a)) is a for a in back.columns.values())


@pytest.mark.parametrize("version", ["1.0", "2.0"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_non_finite_value_is_still_named_with_its_sample(tmp_path, version, bad):
    log = circle_log(5000)
    cols = dict(log.columns)
    x = cols["x_fb"].copy()
    x[3210] = bad
    cols["x_fb"] = x
    p = tmp_path / "nan.parquet"
    write_arrow(log.replace(columns=cols), p, compression="lz4", use_dictionary=False,
                data_page_version=version, data_page_size=4096)
    with pytest.raises(LogValidationError, match="at sample 3211") as info:
        read_log(p)
    assert info.value.field == "x_fb"


@pytest.mark.parametrize("version", ["1.0", "2.0"])
def test_a_null_is_left_to_arrow_and_named(tmp_path, monkeypatch, version):
    import pyarrow as pa
    import pyarrow.parquet as pq
    p = tmp_path / "null.parquet"
    t = pa.table({"t": [0.0, 0.001, 0.002], "x_cmd": [1.0, None, 3.0], "x_fb": [1.0, 2, 3]})
    pq.write_table(t, p, compression="lz4", use_dictionary=False, data_page_version=version)
    calls = spy(monkeypatch)
    with pytest.raises(LogParseError, match="1 null value") as info:
        read_log(p)
    assert info.value.field == "x_cmd"
    assert calls == [True, False]


def test_a_damaged_page_header_is_left_to_arrow(tmp_path, monkeypatch):
    """Bytes of a page header overwritten: the decoder declines, Arrow words the error."""
    import pyarrow.parquet as pq
    p = tmp_path / "d.parquet"
    write_log(circle_log(2000), p)
    md = pq.ParquetFile(p).metadata.row_group(0).column(1)
    raw = bytearray(p.read_bytes())
    raw[md.data_page_offset:md.data_page_offset + 6] = b"\xff" * 6
    p.write_bytes(bytes(raw))
    calls = spy(monkeypatch)
    with pytest.raises(LogParseError, match="Parquet") as info:
        read_log(p)
    assert calls == [True, False]
    assert info.value.field == "x_cmd"


def test_a_short_lz4_block_is_refused():
    """An LZ4 block that decompresses to fewer bytes than the page header says (a damaged
    page Arrow would refuse) is never taken for the page."""
    import lz4.block
    values = np.arange(100, dtype="<f8").tobytes()
    # definition levels: their length, one RLE run of 100 ones (varint header 100 << 1,
    # value 1)
    full = struct.pack("<i", 3) + bytes([0xC8, 0x01, 1]) + values
    header = {1: 0, 2: len(full), 3: 0, 5: {1: 100, 2: 0, 3: 3, 4: 3}}
    page = memoryview(lz4.block.compress(full, store_size=False))
    data, n = _pqplain._page_values(page, header, 1, 7, lz4.block.decompress)
    assert n == 100 and bytes(data) == values
    short = memoryview(lz4.block.compress(full[:-8], store_size=False))
    with pytest.raises((_pqplain._NotPlain, lz4.block.LZ4BlockError)):
        _pqplain._page_values(short, header, 1, 7, lz4.block.decompress)


@pytest.mark.parametrize("levels, count, ones", [
    (bytes([100, 1]), 50, True),
    (bytes([0xC8, 0x01, 1]), 100, True),        # a two-byte varint run header
    (bytes([50, 1, 50, 1]), 50, True),          # two runs of 25
    (bytes([100, 0]), 50, False),               # 50 zeros: nulls
    (bytes([98, 1]), 50, False),                # 49 ones for 50 values
    (bytes([0x03, 0xFF]), 8, False),            # a bit-packed group
    (bytes([100]), 50, False),                  # the run's value is missing
    (b"", 0, True),
])
def test_definition_levels_must_be_runs_of_ones(levels, count, ones):
    assert _pqplain._all_ones(memoryview(levels), count) is ones


def test_the_footer_agrees_with_arrow(tmp_path):
    import pyarrow.parquet as pq
    p = tmp_path / "f.parquet"
    write_arrow(circle_log(3000), p, compression="lz4", use_dictionary=False,
                row_group_size=1000, data_page_size=2048)
    md = pq.ParquetFile(p).metadata
    fd = os.open(p, os.O_RDONLY)
    try:
        layout = _pqplain.plain_layout(fd, p.stat().st_size)
    finally:
        os.close(fd)
    assert list(layout) == [md.schema.column(i).name for i in range(md.num_columns)]
    for i, (chunks, rows, max_def) in enumerate(layout.values()):
        assert rows == md.num_rows == 3000 and max_def == 1
        for g, c in enumerate(chunks):
            col = md.row_group(g).column(i)
            assert (c["start"], c["size"], c["rows"]) == (
                col.data_page_offset, col.total_compressed_size, col.num_values)
            assert c["codec"] == 7 and c["type"] == 5 and not c["dictionary"]


@pytest.mark.parametrize("cut", [1, 7, 100])
def test_a_truncated_footer_declines(tmp_path, cut):
    p = tmp_path / "t.parquet"
    write_log(circle_log(500), p)
    raw = p.read_bytes()
    p.write_bytes(raw[:len(raw) - 8 - cut] + raw[-8:])  # footer shortened, length kept
    fd = os.open(p, os.O_RDONLY)
    try:
        assert _pqplain.plain_layout(fd, p.stat().st_size) is None
    finally:
        os.close(fd)
