"""A run's file output on a background thread, in submission order.

The time loop keeps one core busy (Taichi kernels, then SciPy/pyamg in the PPE); PNG
compression, H.264 encoding, ``np.savez`` and checkpoint pickling/fsync would otherwise
stall it for a few percent of every output step.  They run here instead, on the second
core: the work is C code that releases the GIL (zlib, the ffmpeg pipe, file writes).

Order is part of the crash guarantee: one worker, first in first out, so when a
checkpoint file exists every frame and row submitted before it is on disk too -- a
``--resume`` from it loses nothing.  Jobs must own their data (copies, never views of
buffers the loop reuses).  An exception in a job is kept and re-raised in the loop at
the next :meth:`submit` or :meth:`drain`, so a full disk stops the run as it did when
the writes were inline.
"""
from __future__ import annotations

import queue
import threading
from typing import Callable


class BackgroundWriter:
    """One worker thread running submitted jobs in order (``max_pending`` bounds the
    memory held by queued frames: the loop waits when the writer falls behind)."""

    def __init__(self, max_pending: int = 8):
        self._queue: queue.Queue = queue.Queue(maxsize=max_pending)
        self._error: BaseException | None = None
        # Never cleared: after a failed job no later one runs or is accepted, even once
        # the error has been reported -- a checkpoint written after a lost frame would
        # break the guarantee above.  (The run's failure handling then writes inline.)
        self.failed = False
        self._thread = threading.Thread(target=self._work, name="rti-writer", daemon=True)
        self._thread.start()

    def _work(self) -> None:
        while True:
            job = self._queue.get()
            try:
                if job is None:
                    return
                if not self.failed:
                    fn, args, kwargs = job
                    fn(*args, **kwargs)
            except BaseException as exc:  # noqa: BLE001 -- handed to the loop's thread
                self.failed = True
                self._error = exc
            finally:
                self._queue.task_done()

    def _raise_pending(self) -> None:
        if self._error is not None:
            exc, self._error = self._error, None
            raise exc

    def submit(self, fn: Callable, *args, **kwargs) -> None:
        self._raise_pending()
        if self.failed:
            raise RuntimeError("the output writer failed earlier; no further output")
        if not self._thread.is_alive():
            raise RuntimeError("the output writer has been closed")
        self._queue.put((fn, args, kwargs))

    def drain(self) -> None:
        """Wait until every submitted job has run; re-raise the first failure."""
        self._queue.join()
        self._raise_pending()

    def close(self) -> None:
        """Drain, then stop the thread (idempotent)."""
        if self._thread.is_alive():
            self._queue.join()
            self._queue.put(None)
            self._thread.join()
        self._raise_pending()
