"""Read-only file maps whose pages are populated before use: a page that cannot be read
is an OSError, never a SIGBUS."""
from __future__ import annotations

import mmap
import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbbkit.log import _filemap


def _rss_file_kb() -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("RssFile:"):
                return int(line.split()[1])
    raise AssertionError("no RssFile")


@settings(max_examples=30, deadline=None)
@given(size=st.integers(1, 200_000), cuts=st.lists(st.tuples(st.integers(0, 200_000),
                                                             st.integers(0, 50_000)), max_size=6))
def test_a_map_holds_the_files_bytes_region_by_region(tmp_path_factory, size, cuts):
    data = np.random.default_rng(size).bytes(size)
    p = tmp_path_factory.mktemp("m") / "f.bin"
    p.write_bytes(data)
    fd = os.open(p, os.O_RDONLY)
    try:
        mm = _filemap.map_file(fd, size)
        assert mm is not None and len(mm) == size
        for offset, n in cuts:
            _filemap.populate(mm, offset, n)
            assert mm[offset:offset + n] == data[offset:offset + n]
            _filemap.release(mm, offset, n)
            assert mm[offset:offset + n] == data[offset:offset + n]  # the file's pages again
        assert bytes(mm) == data
        _filemap.close(mm)
        assert mm.closed
    finally:
        os.close(fd)


def test_a_page_past_the_end_is_an_oserror_not_a_sigbus(tmp_path):
    p = tmp_path / "cut.bin"
    p.write_bytes(b"x" * (3 * mmap.PAGESIZE))
    with open(p, "r+b") as fh:
        mm = _filemap.map_file(fh.fileno(), 3 * mmap.PAGESIZE)
        assert mm is not None
        fh.truncate(mmap.PAGESIZE)  # another program cuts the file short
        _filemap.populate(mm, 0, mmap.PAGESIZE)  # what is left reads
        assert mm[:4] == b"xxxx"
        with pytest.raises(OSError):
            _filemap.populate(mm, 0, 3 * mmap.PAGESIZE)
        _filemap.close(mm)
        assert _filemap.map_file(fh.fileno(), 3 * mmap.PAGESIZE) is None  # past the end


def test_map_file_declines_what_it_cannot_map(tmp_path):
    r, w = os.pipe()
    try:
        assert _filemap.map_file(r, 10) is None
    finally:
        os.close(r), os.close(w)
    p = tmp_path / "e.bin"
    p.write_bytes(b"")
    with open(p, "rb") as fh:
        assert _filemap.map_file(fh.fileno(), 0) is None


def test_released_pages_leave_the_resident_set_and_exported_maps_stay(tmp_path):
    n = 16 << 20
    p = tmp_path / "big.bin"
    p.write_bytes(np.random.default_rng(0).bytes(n))
    with open(p, "rb") as fh:
        mm = _filemap.map_file(fh.fileno(), n)
        before = _rss_file_kb()
        _filemap.populate(mm, 0, n)
        assert _rss_file_kb() - before > 0.9 * n / 1024  # populated pages count as file RSS
        _filemap.release(mm, 0, n)
        assert _rss_file_kb() - before < 0.1 * n / 1024
        view = memoryview(mm)[:10]
        _filemap.close(mm)  # a view is exported: left to the last view
        assert not mm.closed and bytes(view) == p.read_bytes()[:10]
        view.release()
        _filemap.close(mm)
        assert mm.closed
        _filemap.close(None)
