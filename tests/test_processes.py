"""Tests of sdm_logic.processes: a forked call returns its value or raises its error, and
leaves no process behind."""

from __future__ import annotations

import multiprocessing
import time

import pytest

from sdm_logic import ParameterError
from sdm_logic.processes import forked, forked_if_allowed

needs_fork = pytest.mark.skipif("fork" not in multiprocessing.get_all_start_methods(),
                                reason="no fork on this platform")


@needs_fork
def test_a_forked_call_returns_its_value_computed_in_another_process():
    import os

    with forked(os.getpid) as result:
        assert result() != os.getpid()
    assert multiprocessing.active_children() == []


@needs_fork
def test_an_error_in_a_forked_call_is_raised_and_leaves_no_process():
    def fail():
        raise ParameterError("x: test failure")

    with pytest.raises(ParameterError, match="test failure"), forked(fail) as result:
        result()
    with pytest.raises(KeyError), forked(time.sleep, 30):  # the caller's error ends the child
        raise KeyError("here")
    assert multiprocessing.active_children() == []


def test_without_processes_the_call_runs_here_when_asked_for(monkeypatch):
    import os

    import sdm_logic.processes as processes

    monkeypatch.setattr(processes, "processes_allowed", lambda: False)
    calls = []
    with forked_if_allowed(lambda: calls.append(os.getpid()) or 7) as result:
        assert calls == []
        assert result() == 7
    assert calls == [os.getpid()]
