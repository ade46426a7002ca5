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


def test_processes_are_not_used_inside_slicer_or_a_worker(monkeypatch):
    import sys

    from sdm_logic.processes import processes_allowed

    monkeypatch.setattr(sys, "platform", "linux")
    assert processes_allowed()
    monkeypatch.setitem(sys.modules, "slicer", object())
    assert not processes_allowed()
    monkeypatch.delitem(sys.modules, "slicer")
    monkeypatch.setattr(multiprocessing, "parent_process", lambda: object())
    assert not processes_allowed()
    monkeypatch.undo()
    monkeypatch.setattr(sys, "platform", "darwin")
    assert not processes_allowed()
