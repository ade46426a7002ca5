"""BackgroundTask: one computation in a thread, its progress relayed to the caller."""

from __future__ import annotations

import threading

import pytest

from sdm_logic.background import BackgroundTask
from sdm_logic.errors import CancelledError, InputError


def _count(n, started: threading.Event, ended: list, relay):
    """Relays ``n`` reports, then returns ``n``; records how it ended."""
    started.set()
    try:
        for k in range(n):
            relay(k / n, f"step {k}")
    except CancelledError:
        ended.append("cancelled")
        raise
    ended.append("done")
    return n


def test_reports_reach_the_caller_in_order_after_its_own_and_the_value_returns():
    seen, ended, started = [], [], threading.Event()
    with BackgroundTask() as task:
        task.submit(_count, 5, started, ended)
        started.wait()
        seen.append((0.0, "caller"))  # the caller's own work meanwhile
        value = task.result(lambda fraction, message: seen.append((fraction, message)))
    assert value == 5 and ended == ["done"]
    assert seen == [(0.0, "caller")] + [(k / 5, f"step {k}") for k in range(5)]


def test_a_cancel_from_the_callback_stops_the_computation():
    ended, started = [], threading.Event()
    gate = threading.Event()

    def slow(relay):
        started.set()
        relay(0.1, "first")
        gate.wait(5.0)  # the caller cancels meanwhile
        return _count(1000, threading.Event(), ended, relay)

    with pytest.raises(CancelledError, match="first"), BackgroundTask() as task:
        task.submit(slow)
        started.wait()

        def cancel(fraction, message):
            gate.set()
            return False

        task.result(cancel)
    assert ended == ["cancelled"]  # left the context: the thread ended, at its next report
    assert not [t for t in threading.enumerate() if t.name.startswith("sdm-background")]


def test_leaving_the_context_on_the_callers_error_stops_the_computation():
    ended, started = [], threading.Event()

    def endless(relay):
        started.set()
        return _count(10**9, threading.Event(), ended, relay)

    with pytest.raises(InputError, match="caller"), BackgroundTask() as task:
        task.submit(endless)
        started.wait()
        raise InputError("the caller failed")
    assert ended == ["cancelled"]


def test_the_computations_error_reaches_the_caller():
    def failing(relay):
        relay(0.5, "half")
        raise InputError("bad points")

    seen = []
    with pytest.raises(InputError, match="bad points"), BackgroundTask() as task:
        task.submit(failing)
        task.result(lambda *report: seen.append(report))
    assert seen == [(0.5, "half")]
