"""The registry: content sniffing, cross-sniffing, robustness to arbitrary bytes, and
reader conformance (every reader returns a valid ServoLog)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dbbkit import read_log, write_log
from dbbkit.errors import DbbkitError, OutputError, UnknownFormatError, UsageError
from dbbkit.log.model import ServoLog, is_sealed
from dbbkit.log.registry import SNIFF_BYTES, formats, sniff_format
from dbbkit.log.validate import validate_log
from .conftest import assert_same_log, circle_log, metadata
from .formats.test_dspace import docs_example
from .matlab_fixtures import write_dspace, write_dspace_v73

ROOT = Path(__file__).resolve().parents[2]
UMICH = ROOT / "tests" / "data" / "umich_experiment_01.csv"
UMICH_MAP = ROOT / "dbbkit" / "maps" / "umich_mill.toml"
SNIFFED = ["mcap", "parquet", "dbbkit-csv", "polar", "pmc6000"]   # writable ones
READ_ONLY = ["dspace", "dspace-v7.3"]                                # sniffed, map to read


@pytest.fixture(scope="module")
def samples(tmp_path_factory) -> dict[str, Path]:
    """One sample file per sniffable format, plus foreign files no sniffer may claim."""
    d = tmp_path_factory.mktemp("samples")
    log = circle_log(300)
    out = {}
    for name in SNIFFED:
        p = d / f"sample_{name}{formats()[name].suffixes[0]}"
        write_log(log, p, format=name)
        out[name] = p
    write_dspace(d / "capture.mat", n=300)
    out["dspace"] = d / "capture.mat"
    write_dspace_v73(d / "capture73.mat", n=300)
    out["dspace-v7.3"] = d / "capture73.mat"
    (d / "dspace.toml").write_text(docs_example())
    out["dspace-map"] = d / "dspace.toml"
    import scipy.io
    scipy.io.savemat(d / "foreign.mat", {"t": log.t, "x": log["x_fb"]})
    out["foreign-mat"] = d / "foreign.mat"
    out["foreign-csv"] = UMICH
    (d / "foreign.txt").write_text("N X Y\n0 1 2\n")
    out["foreign-txt"] = d / "foreign.txt"
    return out


def test_every_sniffable_format_is_registered():
    assert set(SNIFFED) | {"dspace"} <= set(formats())
    assert formats()["mapped"].needs_map


@pytest.mark.parametrize("owner", SNIFFED + READ_ONLY + ["foreign-mat", "foreign-csv",
                                                         "foreign-txt"])
def test_no_sniffer_claims_another_formats_files(samples, owner):
    path = samples[owner]
    head = path.read_bytes()[:SNIFF_BYTES]
    claims = [name for name, fmt in formats().items() if not fmt.needs_map
              and fmt.sniff(head, path)]
    expected = owner.split("-v")[0] if owner in READ_ONLY else owner
    assert claims == ([expected] if owner in SNIFFED + READ_ONLY else [])


@pytest.mark.parametrize("name", SNIFFED + READ_ONLY)
def test_sniffing_uses_content_not_suffix(samples, tmp_path, name):
    disguised = tmp_path / "renamed.bin"
    disguised.write_bytes(samples[name].read_bytes())
    fmt = name.split("-v")[0]
    assert sniff_format(disguised).name == fmt
    if name in READ_ONLY:
        assert read_log(disguised, map=samples["dspace-map"]).source_format == "mapped-dspace"
    else:
        assert read_log(disguised).source_format == name


@pytest.mark.parametrize("name", SNIFFED + ["mapped"] + READ_ONLY)
def test_conformance_every_reader_returns_a_valid_servolog(samples, name):
    if name == "mapped":
        log = read_log(UMICH, map=UMICH_MAP)
    elif name in READ_ONLY:
        log = read_log(samples[name], map=samples["dspace-map"])
        name = "mapped-dspace"
    else:
        log = read_log(samples[name])
    assert isinstance(log, ServoLog)
    assert log.n_samples >= 2 and log.axes
    n = log.n_samples
    for col, arr in log.columns.items():
        assert arr.dtype == np.float64 and arr.shape == (n,) and not arr.flags.writeable, col
        assert is_sealed(arr), col  # numpy can never make it writeable again
        with pytest.raises(ValueError):
            arr.setflags(write=True)
        assert log.units[col]
    assert validate_log(log) is not None
    assert log.source_format.startswith(name)


MAGICS = [b"", b"\x89MCAP0\r\n", b"PAR1", b"# dbbkit-log: 1\n", b"# dbbkit-polar: 1\n",
          b"[PMC6000 TRACE]\n", b"# dbbkit-log: 1\nt,x_cmd,x_fb\n",
          b"[PMC6000 TRACE]\nTs_us=1000\nCountsPerMM=1\n[DATA]\nN X.CMD X.FB\n",
          b"MATLAB 5.0 MAT-file".ljust(124) + b"\x00\x01IM",
          b"MATLAB 7.3 MAT-file".ljust(124) + b"\x00\x02IM"]


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(prefix=st.sampled_from(MAGICS), body=st.binary(max_size=400))
def test_arbitrary_bytes_raise_only_dbbkit_errors(tmp_path, prefix, body):
    p = tmp_path / "junk.bin"
    p.write_bytes(prefix + body)
    try:
        read_log(p)
    except DbbkitError:
        pass


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(name=st.sampled_from(SNIFFED + READ_ONLY), cut=st.floats(0.0, 1.0),
       flip=st.integers(0, 10**6))
def test_damaged_real_files_raise_only_dbbkit_errors(samples, tmp_path, name, cut, flip):
    data = bytearray(samples[name].read_bytes())
    data = data[: max(1, int(len(data) * cut))]
    i = flip % len(data)
    data[i] ^= 0x5A
    p = tmp_path / "damaged.bin"
    p.write_bytes(bytes(data))
    try:
        read_log(p)
    except DbbkitError:
        pass


def test_unknown_format_and_usage_errors(tmp_path):
    p = tmp_path / "x.dat"
    p.write_text("nothing to see\n")
    with pytest.raises(UnknownFormatError, match="unknown log format"):
        read_log(p)
    with pytest.raises(UsageError, match="unknown format 'xls'"):
        read_log(p, format="xls")
    with pytest.raises(UsageError, match="suffix '.xlsx'"):
        write_log(circle_log(5), tmp_path / "out.xlsx")
    with pytest.raises(DbbkitError, match="no such file"):
        read_log(tmp_path / "missing.csv")


def test_write_is_atomic_and_refuses_to_overwrite(tmp_path):
    p = tmp_path / "o.mcap"
    p.write_bytes(b"keep")
    with pytest.raises(OutputError, match="already exists"):
        write_log(circle_log(5), p)
    assert p.read_bytes() == b"keep"
    write_log(circle_log(5), p, force=True)
    assert read_log(p).n_samples == 5
    assert sorted(x.name for x in tmp_path.iterdir()) == ["o.mcap"]  # no temporary left


SAMPLE_LOGS = sorted(p for p in (ROOT / "sample_logs").glob("*")
                     if p.suffix in (".mcap", ".pmc", ".csv", ".parquet"))


def test_every_committed_sample_log_is_a_valid_servolog():
    assert len(SAMPLE_LOGS) >= 40, "the committed sample_logs/ are missing"
    for path in SAMPLE_LOGS:
        log = read_log(path)
        assert log.axes and log.n_samples > 100, path.name
        assert log.metadata.test is not None, path.name


def test_mapped_format_needs_a_map(tmp_path):
    p = tmp_path / "x.csv"
    p.write_text("a,b\n1,2\n")
    with pytest.raises(UsageError, match="column map") as info:
        read_log(p, format="mapped")
    assert info.value.field == "map"


@st.composite
def _valid_logs(draw):
    n = draw(st.integers(2, 30))
    period = draw(st.sampled_from([1e-4, 1e-3, 0.1]))
    t0 = draw(st.floats(-1e3, 1e3, allow_nan=False))
    cols = {"t": t0 + np.arange(n) * period}
    value = st.floats(-1e9, 1e9, allow_nan=False)
    for axis in draw(st.lists(st.sampled_from("xyz"), min_size=1, max_size=3, unique=True)):
        for suffix in ("cmd", "fb") + tuple(draw(st.lists(st.sampled_from(("vcmd", "vel", "cur")),
                                                          unique=True))):
            cols[f"{axis}_{suffix}"] = np.array(draw(st.lists(value, min_size=n, max_size=n)))
    return ServoLog(columns=cols, metadata=draw(metadata()).replace(sample_period_s=period))


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(log=_valid_logs(), name=st.sampled_from(["mcap", "parquet", "dbbkit-csv"]))
def test_valid_random_logs_pass_validation_after_a_round_trip(tmp_path, log, name):
    p = tmp_path / f"v{formats()[name].suffixes[0]}"
    write_log(log, p, format=name, force=True)
    back = read_log(p)  # validation on
    assert_same_log(log, back)
    assert back.warnings == ()


@pytest.mark.parametrize("name", SNIFFED)
def test_read_log_keeps_the_files_sha256(samples, name):
    import hashlib
    import pickle
    log = read_log(samples[name])
    assert log.sha256 == hashlib.sha256(samples[name].read_bytes()).hexdigest()
    assert pickle.loads(pickle.dumps(log)).sha256 == log.sha256
    assert read_log(samples[name], format=name).sha256 == log.sha256


def _hash_threads() -> list:
    import threading
    return [t for t in threading.enumerate() if t.name == "dbbkit-sha256" and t.is_alive()]


@pytest.mark.parametrize("name", ["parquet", "mcap", "dbbkit-csv"])
def test_a_large_file_is_hashed_in_a_thread_while_it_is_parsed(tmp_path, monkeypatch, name):
    import hashlib
    import threading

    from dbbkit.log import registry
    started = []

    class Spy(threading.Thread):
        def start(self):
            if self.name == "dbbkit-sha256":  # (threading.Thread is patched for all users)
                started.append(self.name)
            super().start()

    monkeypatch.setattr(registry.threading, "Thread", Spy)
    monkeypatch.setattr(registry, "_core_free", lambda: True)
    p = tmp_path / f"big{formats()[name].suffixes[0]}"
    write_log(circle_log(20_000), p, format=name)
    assert p.stat().st_size > SNIFF_BYTES
    monkeypatch.setattr(registry, "OVERLAP_BYTES", p.stat().st_size + 1)
    small = read_log(p)
    assert started == []  # below the threshold: hashed in the sniffing pass
    monkeypatch.setattr(registry, "OVERLAP_BYTES", 1)
    big = read_log(p)
    assert started == ["dbbkit-sha256"]
    assert big.sha256 == small.sha256 == hashlib.sha256(p.read_bytes()).hexdigest()
    assert_same_log(small, big)
    monkeypatch.setattr(registry, "_core_free", lambda: False)  # all cores busy: no thread
    busy = read_log(p)
    assert started == ["dbbkit-sha256"] and busy.sha256 == big.sha256
    assert _hash_threads() == []


def test_core_free_reads_the_affinity_and_the_threads_running_now(monkeypatch):
    import os

    from dbbkit.log import registry
    monkeypatch.setattr(os, "getloadavg", lambda: (50.0, 50.0, 50.0))  # not consulted
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1})
    monkeypatch.setattr(registry, "_running_threads", lambda: 1)  # only the caller
    assert registry._core_free()
    monkeypatch.setattr(registry, "_running_threads", lambda: 2)  # the other core is busy
    assert not registry._core_free()
    monkeypatch.setattr(registry, "_running_threads", lambda: None)  # not readable
    assert registry._core_free()
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {1})  # pinned to one core
    assert not registry._core_free()


def test_running_threads_counts_the_caller_and_a_busy_thread():
    import hashlib
    import threading
    import time

    from dbbkit.log import registry
    assert registry._running_threads() >= 1
    stop = threading.Event()
    data = bytes(1 << 22)

    def spin():
        while not stop.is_set():
            hashlib.sha256(data)  # busy without the interpreter lock
    threading.Thread(target=spin, daemon=True).start()
    try:
        deadline = time.monotonic() + 5
        seen = 0
        while time.monotonic() < deadline and seen < 2:
            seen = max(seen, registry._running_threads())
    finally:
        stop.set()
    assert seen >= 2


def _open_fds() -> set:
    import os
    return set(os.listdir("/proc/self/fd"))


def test_a_failed_parse_stops_the_hash_thread(tmp_path, monkeypatch):
    from dbbkit.errors import LogParseError
    from dbbkit.log import registry
    monkeypatch.setattr(registry, "OVERLAP_BYTES", 1)
    monkeypatch.setattr(registry, "_core_free", lambda: True)
    p = tmp_path / "cut.parquet"
    write_log(circle_log(20_000), p)
    p.write_bytes(p.read_bytes()[:-100])
    with pytest.raises(LogParseError, match="Parquet"):
        read_log(p)
    bad = tmp_path / "bad.parquet"
    write_log(circle_log(20_000).replace(metadata=metadata_with_period(2e-3)), bad)
    with pytest.raises(DbbkitError, match="disagrees"):  # validation fails: same
        read_log(bad)
    assert _hash_threads() == []
    fds = _open_fds()
    for _ in range(3):
        for path in (p, bad):
            with pytest.raises(DbbkitError):
                read_log(path)
    assert _open_fds() == fds  # no file left open by the hash or the reader


def metadata_with_period(period_s: float):
    from dbbkit.log.model import Metadata
    return Metadata.from_mapping({"sample_period_s": period_s})


@pytest.mark.parametrize("overlap", [False, True])
def test_a_read_error_while_hashing_is_one_dbbkit_error(tmp_path, monkeypatch, overlap):
    import errno

    from dbbkit.log import registry
    p = tmp_path / "x.parquet"
    write_log(circle_log(20_000), p)
    monkeypatch.setattr(registry, "OVERLAP_BYTES", 1 if overlap else 1 << 40)
    monkeypatch.setattr(registry, "_core_free", lambda: True)
    real_open = registry._open

    class Failing:
        def __init__(self, fh):
            self.fh = fh

        def read(self, n):
            return self.fh.read(n)

        def fileno(self):
            return self.fh.fileno()

        def seek(self, pos, whence=0):
            return self.fh.seek(pos, whence)

        def readinto(self, buf):
            raise OSError(errno.EIO, "Input/output error")

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.fh.close()

        def close(self):
            self.fh.close()

    monkeypatch.setattr(registry, "_open", lambda path: Failing(real_open(path)))
    with pytest.raises(DbbkitError, match="cannot read: Input/output error") as info:
        read_log(p)
    assert info.value.path == str(p)
    assert _hash_threads() == []


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(size=st.integers(0, 300_000), threaded=st.booleans(), held=st.sampled_from([1, 4096, 1 << 20]),
       offers=st.lists(st.tuples(st.floats(0, 1), st.integers(0, 120_000)), max_size=25))
def test_offered_bytes_in_any_order_give_the_files_sha256(tmp_path, monkeypatch, size, threaded,
                                                          held, offers):
    """Whatever a reader offers (any order, overlaps, gaps, the footer first, nothing),
    the hash is the SHA-256 of the file's bytes."""
    import hashlib

    from dbbkit.log import registry
    data = np.random.default_rng(size).bytes(size)
    p = tmp_path / "f.bin"
    p.write_bytes(data)
    monkeypatch.setattr(registry, "_core_free", lambda: threaded)
    monkeypatch.setattr(registry, "OVERLAP_BYTES", 1)
    monkeypatch.setattr(registry, "MIN_HELD_BYTES", held)
    monkeypatch.setattr(registry, "GAP_READ_BYTES", min(held, 1 << 16))
    digest = registry._FileHash(p)
    digest.start(offers=True)
    for frac, n in offers:
        start = int(frac * size)
        digest.offer(start, data[start:start + n])
    assert digest.hexdigest() == hashlib.sha256(data).hexdigest()
    assert _hash_threads() == []


@pytest.mark.parametrize("threaded", [False, True])
def test_the_hash_takes_the_bytes_the_mcap_reader_read(tmp_path, monkeypatch, threaded):
    """Hashed in the reader's threads (no core idle), MCAP passes the chunks it reads to
    the hash, which reads the file itself only where the reader did not (summary,
    message indexes; no preview here): the file is read about once. A hash thread of its
    own (a core idle) reads the whole file itself. The digest is the same."""
    import hashlib

    from dbbkit.log import registry
    p = tmp_path / "big.mcap"
    write_log(circle_log(200_000), p, preview_hz=0)
    read_itself = [0]
    real = registry._FileHash._hash_until

    def counted(self, stop):
        pos = self._pos
        try:
            return real(self, stop)
        finally:
            read_itself[0] += self._pos - pos
    monkeypatch.setattr(registry._FileHash, "_hash_until", counted)
    monkeypatch.setattr(registry, "_core_free", lambda: threaded)
    monkeypatch.setattr(registry, "OVERLAP_BYTES", 1)
    # room for a chunk that another thread read first (a large file has it: 1/32)
    monkeypatch.setattr(registry, "MIN_HELD_BYTES", 4 << 20)
    log = read_log(p)
    assert log.sha256 == hashlib.sha256(p.read_bytes()).hexdigest()
    if threaded:
        assert read_itself[0] == p.stat().st_size - SNIFF_BYTES
    else:
        assert read_itself[0] < 0.05 * p.stat().st_size
    assert_same_log(circle_log(200_000), log)
    assert _hash_threads() == []


@pytest.mark.parametrize("threaded", [False, True])
@pytest.mark.parametrize("change", ["cut", "append", "rewrite"])
def test_a_file_changed_while_it_is_read_is_an_error(tmp_path, monkeypatch, threaded, change):
    """Another program cuts, extends or rewrites the file after read_log opened it: the
    hash and the parse may have seen different bytes, so the read is refused (no log
    with a digest of other bytes, and a cut file is no crash: a parse error or this)."""
    import os

    from dbbkit.log import registry
    monkeypatch.setattr(registry, "_core_free", lambda: threaded)
    monkeypatch.setattr(registry, "OVERLAP_BYTES", 1)
    p = tmp_path / "c.parquet"
    write_log(circle_log(200_000), p)
    data = p.read_bytes()
    real = registry._parse

    def meddle(fmt, path, options):
        for t in _hash_threads():
            t.join()
        if change == "cut":
            os.truncate(path, len(data) // 3)
        elif change == "append":
            with open(path, "ab") as fh:
                fh.write(b"more")
        else:
            with open(path, "r+b") as fh:  # the same bytes again: only the times move
                fh.seek(len(data) // 2)
                fh.write(data[len(data) // 2:len(data) // 2 + 16])
        return real(fmt, path, options)
    monkeypatch.setattr(registry, "_parse", meddle)
    match = "changed while it was read|corrupt or truncated" if change == "cut" else "changed"
    with pytest.raises(DbbkitError, match=match) as info:
        read_log(p)
    assert info.value.path == str(p)
    assert _hash_threads() == []


_HEAVY = ("h5py", "mcap", "scipy", "scipy.io", "pandas", "pyarrow", "lz4", "google.protobuf",
          "zstandard", "dbbkit.log.ballbar", "dbbkit.log.formats._matfile")


def _modules_after(code: str, *args: str) -> set[str]:
    """The modules a fresh interpreter holds after running ``code``."""
    import subprocess
    import sys
    run = subprocess.run([sys.executable, "-c", code + "\nimport sys, json; "
                          "print(json.dumps(sorted(sys.modules)))", *args],
                         capture_output=True, text=True)
    assert run.returncode == 0, f"exit {run.returncode}; stderr: {run.stderr[-2000:]}"
    out = run.stdout
    import json
    return set(json.loads(out.strip().splitlines()[-1]))


def test_the_command_line_imports_no_reader_before_it_needs_one():
    loaded = _modules_after("import dbbkit.cli")
    assert not loaded & set(_HEAVY)
    assert not {m for m in loaded if m.startswith("dbbkit.log.formats.")}


@pytest.mark.parametrize("name", SNIFFED)
def test_a_read_imports_only_the_formats_sniffed_before_its_own(samples, name):
    """Sniffing stops at the first format that recognises the file: the formats after it
    in the table (the MATLAB and ballbar readers last) are not imported; a format given
    by name imports only its own module."""
    from dbbkit.log.registry import BUILTIN
    order = [n for n, _ in BUILTIN]
    loaded = _modules_after("import sys; from dbbkit import read_log; read_log(sys.argv[1])",
                            str(samples[name]))
    for other, module in BUILTIN:
        assert (module in loaded) == (order.index(other) <= order.index(name)), other
    assert not loaded & {"h5py", "scipy", "dbbkit.log.ballbar", "dbbkit.log.formats._matfile"}
    by_name = _modules_after("import sys; from dbbkit import read_log; "
                             f"read_log(sys.argv[1], format={name!r})", str(samples[name]))
    own = _modules_after(f"import {dict(BUILTIN)[name]}")  # its module and what it imports
    assert {m for _, m in BUILTIN if m in by_name} == {m for _, m in BUILTIN if m in own}


def test_lazy_lookups_agree_with_the_full_table(samples, tmp_path, monkeypatch):
    """With no module imported yet, sniffing, names and suffixes give what the full
    table gives, the same errors included; a plugin replaces the built-in of its name in
    place and is sniffed after the built-in ones otherwise."""
    from dbbkit.log import registry
    full = dict(formats())
    for key in list(samples):
        if samples[key].suffix in (".toml",):
            continue
        monkeypatch.setattr(registry, "FORMATS", {})
        monkeypatch.setattr(registry, "_LOADED", {})
        try:
            lazy = sniff_format(samples[key]).name
        except UnknownFormatError as exc:
            lazy = str(exc)
        try:
            eager = sniff_format(samples[key]).name
        except UnknownFormatError as exc:
            eager = str(exc)
        assert lazy == eager
    for name in list(full) + ["nope"]:
        monkeypatch.setattr(registry, "FORMATS", {})
        assert registry._lookup(name) is full.get(name)
    for suffix in [s for f in full.values() for s in f.suffixes] + [".xyz"]:
        got = []
        for _ in range(2):
            monkeypatch.setattr(registry, "FORMATS", {})
            try:
                got.append(registry.format_for_output(tmp_path / f"o{suffix}").name)
            except UsageError as exc:
                got.append(str(exc))
            formats()
        assert got[0] == got[1]
    monkeypatch.setattr(registry, "FORMATS", {})
    with pytest.raises(UsageError, match="unknown format 'nope'; readable formats: mcap"):
        read_log(samples["mcap"], format="nope")
    plugin = registry.LogFormat("parquet", (".parquet",), lambda h, p: False, None, None, "x")
    extra = registry.LogFormat("zz", (".zz",), lambda h, p: h.startswith(b"ZZ"), None, None,
                               "y")
    monkeypatch.setattr(registry, "_EXTRA", {"parquet": plugin, "zz": extra})
    monkeypatch.setattr(registry, "FORMATS", {})
    lazy = [f.name for f in registry._in_order()]
    monkeypatch.setattr(registry, "FORMATS", {})
    assert lazy == list(formats()) and formats()["parquet"] is plugin
    monkeypatch.setattr(registry, "FORMATS", {})
    assert list(formats())[-1] == "zz"
