"""MCAP: exact round trips, the Foxglove-facing layout (protobuf schemas, preview,
metadata record), truncation."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dbbkit import read_log, write_log
from dbbkit.errors import LogParseError
from dbbkit.log.formats import mcapfmt
from ..conftest import assert_same_log, circle_log, random_logs

SETTINGS = settings(max_examples=50, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])


@SETTINGS
@given(log=random_logs(), block=st.integers(1, 17), preview=st.sampled_from([None, 0, 100.0]),
       compression=st.sampled_from(["lz4", "zstd", "none"]))
def test_round_trip_bit_for_bit(tmp_path, log, block, preview, compression):
    p = tmp_path / "r.mcap"
    write_log(log, p, force=True, block_samples=block, preview_hz=preview,
              compression=compression)
    back = read_log(p, validate=False)
    assert_same_log(log, back)


def _messages(path):
    from mcap.reader import make_reader
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        msgs = [(s, c, m) for s, c, m in reader.iter_messages()]
    return summary, meta, msgs


def _decode(schema, data):
    """Decode with the real protobuf runtime from the file's own descriptor (as Foxglove does)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
    return cls.FromString(data)


def test_layout_is_self_describing_protobuf(tmp_path):
    log = circle_log(1000)
    p = tmp_path / "c.mcap"
    write_log(log, p, block_samples=300, preview_hz=None)
    summary, meta, msgs = _messages(p)
    topics = {c.topic: c for c in summary.channels.values()}
    assert set(topics) == {"/dbbkit/blocks", "/dbbkit/preview"}
    for c in topics.values():
        assert c.message_encoding == "protobuf"
        assert summary.schemas[c.schema_id].encoding == "protobuf"
    assert all(ci.compression == "lz4" for ci in summary.chunk_indexes)
    blocks = [(s, m.data) for s, c, m in msgs if c.topic == "/dbbkit/blocks"]
    assert len(blocks) == 4  # 300 + 300 + 300 + 100
    msg = _decode(*blocks[1])
    assert msg.first_index == 300 and msg.count == 300
    assert np.array_equal(np.array(msg.x_fb), log["x_fb"][300:600])
    preview = [(s, m) for s, c, m in msgs if c.topic == "/dbbkit/preview"]
    assert len(preview) == 1000
    s, m = preview[7]
    sample = _decode(s, m.data)
    assert sample.t == log["t"][7] and sample.y_fb == log["y_fb"][7]
    assert sample.x_err_um == pytest.approx((log["x_cmd"][7] - log["x_fb"][7]) * 1e3)
    assert m.log_time == round(log["t"][7] * 1e9)
    md = meta["dbbkit"]
    assert md["feed_mm_min"] == "3000.0" and md["direction"] == "ccw"
    assert md["dbbkit.samples"] == "1000" and md["dbbkit.unit.x_vel"] == "rpm"


def test_preview_decimation_rate(tmp_path):
    log = circle_log(1000)  # 1 kHz
    p = tmp_path / "d.mcap"
    write_log(log, p)  # default 100 Hz
    _, _, msgs = _messages(p)
    preview = [m for s, c, m in msgs if c.topic == "/dbbkit/preview"]
    assert len(preview) == 100
    assert [m.log_time for m in preview[:3]] == [0, 10_000_000, 20_000_000]
    write_log(log, p, preview_hz=250.0, force=True)
    _, _, msgs = _messages(p)
    assert len([m for s, c, m in msgs if c.topic == "/dbbkit/preview"]) == 250
    write_log(log, p, preview_hz=0, force=True)
    _, _, msgs = _messages(p)
    assert not [m for s, c, m in msgs if c.topic == "/dbbkit/preview"]
    assert read_log(p).n_samples == 1000


@pytest.mark.parametrize("cut", [0.3, 0.6, 0.95, 0.999])
def test_truncated_file_is_parse_error(tmp_path, cut):
    p = tmp_path / "t.mcap"
    write_log(circle_log(5000), p, block_samples=512)
    data = p.read_bytes()
    p.write_bytes(data[: int(len(data) * cut)])
    with pytest.raises(LogParseError, match="truncated|corrupt") as info:
        read_log(p)
    assert info.value.path == str(p)


def test_foreign_mcap_is_rejected_clearly(tmp_path):
    from mcap.writer import Writer
    p = tmp_path / "f.mcap"
    with open(p, "wb") as fh:
        w = Writer(fh)
        w.start()
        cid = w.register_channel("/other", "json", 0)
        w.add_message(cid, log_time=0, data=b"{}", publish_time=0)
        w.finish()
    with pytest.raises(LogParseError, match="no 'dbbkit' metadata record"):
        read_log(p)


def test_block_codec_matches_protobuf_runtime():
    arr = np.array([0.0, -0.0, 5e-324, 1.7976931348623157e308, 0.1])
    data = mcapfmt._encode_block([(2, arr)], first=123456789, count=5)
    fields, first, count = mcapfmt._decode_block(data)
    assert first == 123456789 and count == 5
    assert np.array_equal(np.frombuffer(fields[2], "<f8").view("i8"), arr.view("i8"))


def test_unchunked_mcap_is_read_through_the_generic_reader(tmp_path):
    """A dbbkit-layout MCAP without chunks (e.g. rewritten by another tool) still reads."""
    from mcap.writer import Writer
    log = circle_log(50)
    names = list(log.columns)
    p = tmp_path / "flat.mcap"
    with open(p, "wb") as fh:
        w = Writer(fh, use_chunking=False)
        w.start()
        sid = w.register_schema("dbbkit.SampleBlock", "protobuf",
                                mcapfmt._descriptor_set(names, preview=False))
        cid = w.register_channel("/dbbkit/blocks", "protobuf", sid)
        cols = [(mcapfmt.CANONICAL_COLUMNS.index(k) + 1, log.columns[k]) for k in names]
        for start in (0, 20):
            stop = min(50, start + 30) if start == 20 else 20
            data = mcapfmt._encode_block([(n, a[start:stop]) for n, a in cols], start,
                                         stop - start)
            w.add_message(cid, log_time=start, data=data, publish_time=start)
        w.add_metadata("dbbkit", mcapfmt._meta_strings(log, names))
        w.finish()
    assert_same_log(log, read_log(p))


def test_read_peak_memory_is_the_arrays_once(tmp_path):
    """The reader fills its own arrays and hands them over (no ServoLog copy): the peak
    traced memory of a read stays near the raw array size, far below two copies."""
    import gc
    import tracemalloc
    log = circle_log(200_000)
    p = tmp_path / "big.mcap"
    write_log(log, p)
    raw = sum(a.nbytes for a in log.columns.values())
    gc.collect()
    tracemalloc.start()
    back = read_log(p)
    held, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert raw <= held <= 1.1 * raw
    assert peak <= 1.5 * raw
    assert_same_log(log, back)
