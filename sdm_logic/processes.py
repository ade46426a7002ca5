"""Forked worker processes: when they may be used, and one forked call.

matplotlib and VTK hold the interpreter lock, so threads of one process overlap
little; forked processes each have their own.  A forked child starts as a copy of
this process (its inputs are not pickled); only its answer is sent back.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import sys
from collections.abc import Callable, Iterator
from typing import Any

__all__ = ["forked", "forked_if_allowed", "processes_allowed"]


def processes_allowed() -> bool:
    """Whether SDM forks worker processes (:func:`forked_if_allowed`).

    Only on Linux, whose processes fork safely (macOS system libraries do not
    survive a fork; Windows cannot fork); not inside 3D Slicer (a fork of the
    application would copy its Qt event loop and VTK state); not in a worker
    process (the demo's, a batch worker), whose siblings already keep the
    cores busy.
    """
    return (
        sys.platform.startswith("linux")
        and "slicer" not in sys.modules
        and multiprocessing.parent_process() is None
    )


@contextlib.contextmanager
def forked(fn: Callable[..., Any], *args: Any) -> Iterator[Callable[[], Any]]:
    """Run ``fn(*args)`` in a forked child while the ``with`` body runs here.

    Yields a function that waits for the child and returns ``fn``'s value
    (sent back pickled) or raises its error.  Leaving the body by an error
    ends the child; no child outlives the ``with``.
    """
    context = multiprocessing.get_context("fork")
    receive, send = context.Pipe(duplex=False)

    def child() -> None:
        try:
            answer = (True, fn(*args))
        except BaseException as exc:  # sent to the parent, which raises it
            answer = (False, exc)
        send.send(answer)

    process = context.Process(target=child, daemon=True)
    process.start()
    send.close()

    received = []

    def result() -> Any:
        try:
            ok, value = receive.recv()
            received.append(ok)
        except EOFError:
            raise RuntimeError(f"forked worker ended with exit code {process.exitcode}") from None
        if not ok:
            raise value
        return value

    try:
        yield result
    finally:
        if not received:
            process.terminate()
        process.join()
        receive.close()


def forked_if_allowed(fn: Callable[..., Any], *args: Any) -> contextlib.AbstractContextManager:
    """:func:`forked` where :func:`processes_allowed`, else the same interface run here:
    ``fn(*args)`` is then called when its result is asked for."""
    if processes_allowed():
        return forked(fn, *args)
    return contextlib.nullcontext(lambda: fn(*args))
