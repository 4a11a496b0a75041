"""dbbkit._cores: an idle core for a second thread, from the affinity and the threads running now."""
import os
import sys

import pytest

from dbbkit import _cores


@pytest.mark.parametrize("unknown", [False, True])
def test_idle_core_from_the_affinity_and_the_running_threads(monkeypatch, unknown):
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    assert _cores.idle_core(1, unknown=unknown)          # only the caller runs
    assert not _cores.idle_core(2, unknown=unknown)      # the other core is busy
    assert _cores.idle_core(None, unknown=unknown) is unknown
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {1}, raising=False)
    assert not _cores.idle_core(1, unknown=unknown)      # pinned to one core
    assert not _cores.idle_core(None, unknown=unknown)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc/loadavg is Linux's")
def test_running_threads_counts_at_least_the_caller():
    assert _cores.running_threads() >= 1


def test_running_threads_is_none_when_proc_loadavg_cannot_be_read(monkeypatch):
    real_open = open

    def no_proc(path, *a, **k):
        if path == "/proc/loadavg":
            raise OSError("no /proc")
        return real_open(path, *a, **k)
    monkeypatch.setattr("builtins.open", no_proc)
    assert _cores.running_threads() is None
