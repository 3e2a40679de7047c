"""The background output writer: order, error hand-over, nothing after a failure."""
import threading

import pytest

from rti_taichi.io.writer import BackgroundWriter


def test_jobs_run_in_order_on_another_thread():
    w = BackgroundWriter(max_pending=2)
    seen, threads = [], set()

    def job(k):
        seen.append(k)
        threads.add(threading.get_ident())

    for k in range(50):
        w.submit(job, k)
    w.drain()
    assert seen == list(range(50))
    assert threads and threading.get_ident() not in threads
    w.close()
    w.close()  # idempotent


def test_a_failure_surfaces_and_stops_later_jobs():
    """A job error is re-raised in the submitting thread, once; no job submitted after
    the failing one runs, even after the error was reported (a checkpoint must never
    land on disk after a frame that was lost)."""
    w = BackgroundWriter()
    gate = threading.Event()
    ran = []

    def fail():
        gate.wait(5)
        raise OSError("disk full")

    w.submit(fail)
    w.submit(ran.append, "checkpoint after the lost frame")
    gate.set()
    with pytest.raises(OSError, match="disk full"):
        w.drain()
    assert w.failed
    with pytest.raises(RuntimeError, match="failed earlier"):
        w.submit(ran.append, "later")
    w.drain()
    assert ran == []
    w.close()
