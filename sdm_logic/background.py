"""One computation in a background thread while the caller works, its progress relayed.

The analysis builds the model and factorizes it while the tag frames are
tracked (both need only the ED points); NumPy, SciPy and BLAS release the GIL
in the heavy parts of either.  The background's progress reports are queued
and handed to the caller's progress callback by :meth:`BackgroundTask.result`,
in the caller's thread and after the caller's own reports, so that a progress
bar never runs backwards and a cancel from the callback stops both.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from concurrent.futures import wait as wait_futures
from typing import Any

from .errors import CancelledError

__all__ = ["BackgroundTask"]

_POLL = 0.05
"""Wall time, s, between two looks at the background's queue while waiting for it."""

Relay = Callable[[float, str], None]
"""Progress callback handed to the background computation: ``relay(fraction, message)``."""


class BackgroundTask:
    """Context manager running at most one ``fn(*args, relay)`` in a thread.

    ``relay(fraction, message)`` queues a report for :meth:`result`; once the
    task is stopped (cancelled, failed, or the context left) it raises
    :class:`~sdm_logic.errors.CancelledError` instead, so the computation ends
    at its next report.  Leaving the context stops the task and waits for it:
    no thread outlives the caller's analysis.
    """

    def __init__(self) -> None:
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._stop = threading.Event()
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="sdm-background")
        self._future: Future | None = None

    def __enter__(self) -> BackgroundTask:
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._pool.shutdown(wait=True)

    def submit(self, fn: Callable[..., Any], *args: Any) -> None:
        """Start ``fn(*args, relay)`` in the background thread (once per task)."""
        if self._future is not None:
            raise RuntimeError("BackgroundTask runs one computation")
        self._future = self._pool.submit(fn, *args, self._relay)

    def _relay(self, fraction: float, message: str) -> None:
        if self._stop.is_set():
            raise CancelledError(f"analysis cancelled at: {message}")
        self._queue.put((float(fraction), message))

    def result(self, progress: Callable[[float, str], object] | None) -> Any:
        """Wait for the computation, handing its queued reports to ``progress`` meanwhile.

        Returns ``fn``'s value or raises its exception; ``progress`` returning
        False (or raising) stops the computation and raises
        :class:`~sdm_logic.errors.CancelledError` (or what it raised).
        """
        if self._future is None:
            raise RuntimeError("BackgroundTask.result before submit")
        while True:
            finished = self._future.done()  # read first: every report is queued by then
            while not self._queue.empty():
                fraction, message = self._queue.get()
                if progress is not None and progress(fraction, message) is False:
                    self._stop.set()
                    raise CancelledError(f"analysis cancelled at: {message}")
            if finished:
                return self._future.result()
            wait_futures([self._future], timeout=_POLL)
