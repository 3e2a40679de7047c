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


def test_a_growing_table_writes_the_bytes_of_a_whole_rewrite(tmp_path):
    """output.CsvTable (diagnostics.csv: each row formatted once) gives, after every
    append, the text write_csv makes of all the rows so far -- floats by repr, NumPy
    floats, ints, NaN, empty and quoted strings -- and a table rebuilt from the rows
    (a resumed run) the same text."""
    import numpy as np

    from rti_taichi.io import output

    cols = ["t", "n", "label", "x"]
    rows = [{"t": 0.1, "n": 3, "label": "", "x": np.float64(1 / 3)},
            {"t": 1e-300, "n": 4, "label": "cfl", "x": float("nan")},
            {"t": 2.5, "n": 5, "label": 'a "quoted", label', "x": np.float32(0.1)}]
    table = output.CsvTable(cols)
    for k, r in enumerate(rows, 1):
        table.append(r)
        output.write_csv(tmp_path / f"whole_{k}.csv", cols, rows[:k])
        assert table.text() == (tmp_path / f"whole_{k}.csv").read_text()
    assert output.CsvTable(cols, rows).text() == table.text()
    assert table.rows == rows
    assert output.read_csv(tmp_path / "whole_3.csv")[2]["label"] == 'a "quoted", label'
