"""Parquet: exact round trips; metadata and units in the key-value metadata."""
from __future__ import annotations

import json

import pytest
from hypothesis import HealthCheck, given, settings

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
