"""dbbkit._pages: no huge-page advice inside the block, the previous state after it, and a
user's NUMPY_MADVISE_HUGEPAGE left alone."""
import os

import pytest

from dbbkit import _pages

ma = _pages._multiarray()


@pytest.mark.parametrize("before", [True, False])
def test_no_advice_inside_and_the_previous_setting_after(monkeypatch, before):
    monkeypatch.delenv("NUMPY_MADVISE_HUGEPAGE", raising=False)
    old = ma._set_madvise_hugepage(before)
    try:
        with _pages.no_hugepage_advice():
            assert ma._get_madvise_hugepage() is False
            assert os.environ["NUMPY_MADVISE_HUGEPAGE"] == "0"  # for spawned workers
        assert ma._get_madvise_hugepage() is before
        assert "NUMPY_MADVISE_HUGEPAGE" not in os.environ
    finally:
        ma._set_madvise_hugepage(old)


def test_a_users_setting_is_kept(monkeypatch):
    monkeypatch.setenv("NUMPY_MADVISE_HUGEPAGE", "1")
    old = ma._set_madvise_hugepage(True)
    try:
        with _pages.no_hugepage_advice():
            assert ma._get_madvise_hugepage() is True
            assert os.environ["NUMPY_MADVISE_HUGEPAGE"] == "1"
        assert os.environ["NUMPY_MADVISE_HUGEPAGE"] == "1"
    finally:
        ma._set_madvise_hugepage(old)


def test_the_command_line_runs_without_advice(monkeypatch):
    """A `dbbkit` command runs inside the block (seen from the command's own code)."""
    import argparse

    from dbbkit import cli
    monkeypatch.delenv("NUMPY_MADVISE_HUGEPAGE", raising=False)
    seen = []

    def command(args):
        seen.append(ma._get_madvise_hugepage())
        return 0

    class Parser:
        def parse_args(self, argv):
            return argparse.Namespace(func=command, debug=False)
    monkeypatch.setattr(cli, "build_parser", Parser)
    assert cli.main(["anything"]) == 0
    assert seen == [False]


# ---- glibc keeps freed arrays for the next ones ------------------------------------------------
def _clear_malloc_env(monkeypatch):
    for k in _pages._MALLOC_ENV:
        monkeypatch.delenv(k, raising=False)


@pytest.mark.parametrize("var", _pages._MALLOC_ENV)
def test_a_users_allocator_setting_is_kept(monkeypatch, var):
    _clear_malloc_env(monkeypatch)
    monkeypatch.setenv(var, "65536" if var != "GLIBC_TUNABLES" else "glibc.malloc.trim_threshold=65536")
    calls = []
    monkeypatch.setattr(_pages, "_mallopt", lambda: lambda *a: calls.append(a))
    with _pages.reuse_freed_memory():
        pass
    assert calls == []


def test_the_thresholds_are_set_inside_and_glibcs_defaults_after(monkeypatch):
    _clear_malloc_env(monkeypatch)
    calls = []
    monkeypatch.setattr(_pages, "_mallopt", lambda: lambda *a: calls.append(a) or 1)
    with pytest.raises(KeyError):
        with _pages.reuse_freed_memory():
            assert calls == [(-3, 32 << 20), (-1, 1 << 30), (-8, 1)]
            raise KeyError("restored on an error too")
    assert calls[3:] == [(-3, 128 << 10), (-1, 128 << 10)]


def test_the_command_line_reuses_freed_memory(monkeypatch):
    import argparse

    from dbbkit import cli
    _clear_malloc_env(monkeypatch)
    calls = []
    monkeypatch.setattr(_pages, "_mallopt", lambda: lambda *a: calls.append(a) or 1)
    seen = []

    class Parser:
        def parse_args(self, argv):
            return argparse.Namespace(func=lambda args: seen.append(list(calls)) or 0,
                                      debug=False)
    monkeypatch.setattr(cli, "build_parser", Parser)
    assert cli.main(["anything"]) == 0
    assert seen == [[(-3, 32 << 20), (-1, 1 << 30), (-8, 1)]]
    assert len(calls) == 5


ARENA_SCRIPT = """
import resource, sys, threading
import numpy as np
from dbbkit import _pages
ma = _pages._multiarray()
ma._set_madvise_hugepage(False)
n = 16 * 1024 * 1024 // 8
def freed_by_a_thread():
    if sys.argv[2] == "thread":
        t = threading.Thread(target=lambda: np.empty(n).fill(1.0))  # allocated, written, freed
        t.start()
        t.join()
    else:
        np.empty(n).fill(1.0)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    np.empty(n).fill(2.0)
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
if sys.argv[1] == "block":
    with _pages.reuse_freed_memory():
        print(freed_by_a_thread())
else:
    print(freed_by_a_thread())
"""


@pytest.mark.parametrize("who", ["main", "thread"])
@pytest.mark.parametrize("mode", ["block", "plain"])
def test_freed_memory_is_reused_inside_the_block(mode, who):
    """Measured by the kernel's own count, in a fresh process (a known heap; glibc fixes its
    arena limit once), with 4 KiB pages as the command line has them: the 4096 pages of a
    16 MiB array that the main thread or another thread wrote and freed are not faulted in
    again for the main thread's next array inside the block (the heap kept, one arena), and
    they are without it (glibc's defaults map the array afresh)."""
    import subprocess
    import sys
    from pathlib import Path
    if _pages._mallopt() is None:  # another C library: nothing to measure
        return
    root = str(Path(__file__).resolve().parents[1])
    env = {k: v for k, v in os.environ.items() if k not in _pages._MALLOC_ENV}
    env["PYTHONPATH"] = os.pathsep.join([root] + [p for p in [env.get("PYTHONPATH")] if p])
    faults = int(subprocess.run([sys.executable, "-c", ARENA_SCRIPT, mode, who], env=env,
                                capture_output=True, text=True, check=True).stdout)
    if mode == "block":
        assert faults < 4096 // 20
    else:
        assert faults >= 4096 * 9 // 10
