"""dbb._threads: when a second thread runs, and that its calls behave as serial ones."""
import os
import threading

import pytest

from dbbkit import _blas
from dbbkit.dbb import _threads


def test_short_analyses_and_an_unlimited_blas_stay_on_one_thread(monkeypatch):
    monkeypatch.setattr(_threads, "FORCE", None)
    assert not _threads.spare_core(_threads.MIN_SAMPLES - 1)
    monkeypatch.setattr(_blas, "one_blas_thread", lambda: False)
    assert not _threads.spare_core(10 * _threads.MIN_SAMPLES)


def test_a_busy_machine_gets_no_thread(monkeypatch):
    monkeypatch.setattr(_threads, "FORCE", None)
    monkeypatch.setattr(_blas, "one_blas_thread", lambda: True)
    real_open = open

    def fake_open(path, *a, **k):
        if path == "/proc/loadavg":
            import io
            return io.BytesIO(b"3.1 2.0 1.0 %d/300 123\n" % (64 + 1))
        return real_open(path, *a, **k)
    monkeypatch.setattr("builtins.open", fake_open)
    assert not _threads.spare_core(10 * _threads.MIN_SAMPLES)

    def idle_open(path, *a, **k):
        if path == "/proc/loadavg":
            import io
            return io.BytesIO(b"0.1 0.2 0.3 1/300 123\n")
        return real_open(path, *a, **k)
    monkeypatch.setattr("builtins.open", idle_open)
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    assert _threads.spare_core(10 * _threads.MIN_SAMPLES)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0}, raising=False)
    assert not _threads.spare_core(10 * _threads.MIN_SAMPLES)


@pytest.mark.parametrize("parallel", [False, True])
def test_a_job_returns_and_raises_what_its_call_does(parallel):
    where = []
    job = _threads.Job(lambda a, b=0: where.append(threading.current_thread()) or a + b, 2,
                       b=3, parallel=parallel)
    assert job.result() == 5 and job.result() == 5
    assert (where[0] is threading.main_thread()) != parallel
    bad = _threads.Job(lambda: 1 / 0, parallel=parallel)
    bad.wait()
    with pytest.raises(ZeroDivisionError):
        bad.result()


def test_a_serial_job_runs_where_its_result_is_asked():
    calls = []
    job = _threads.Job(calls.append, 1, parallel=False)
    assert calls == []
    job.result()
    assert calls == [1]
