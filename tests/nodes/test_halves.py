from __future__ import annotations

import os
import threading

import pytest

from nodes import halves

TWO_CORES = (os.cpu_count() or 1) >= 2


def _recorder():
    calls = []
    lock = threading.Lock()

    def job(a, b):
        with lock:
            calls.append((a, b, threading.get_ident()))

    return calls, job


@pytest.mark.parametrize("n", [2, 3, 64, 1001])
def test_the_halves_cover_every_item_once(n):
    calls, job = _recorder()
    halves.in_halves(n, job)
    spans = sorted((a, b) for a, b, _ in calls)
    assert spans[0][0] == 0 and spans[-1][1] == n
    assert all(b1 == a2 for (_, b1), (a2, _) in zip(spans, spans[1:]))
    assert len(calls) == (2 if TWO_CORES else 1)


@pytest.mark.skipif(not TWO_CORES, reason="one core: both halves run in the calling thread")
def test_the_second_half_runs_on_one_helper_kept_between_calls():
    seen = set()
    for _ in range(3):
        calls, job = _recorder()
        halves.in_halves(10, job)
        here = [t for a, _, t in calls if a == 0]
        there = [t for a, _, t in calls if a == 5]
        assert here == [threading.get_ident()] and there != here
        seen.update(there)
    assert len(seen) == 1


def test_too_few_items_run_here_in_one_call():
    calls, job = _recorder()
    halves.in_halves(40, job, least=64)
    assert calls == [(0, 40, threading.get_ident())]
    calls, job = _recorder()
    halves.in_halves(1, job)
    assert calls == [(0, 1, threading.get_ident())]


@pytest.mark.parametrize("bad", ["first", "second"])
def test_an_error_of_either_half_is_raised_after_both_stopped(bad):
    finished = []

    def job(a, b):
        if (a == 0) == (bad == "first"):
            raise ValueError(f"half {a}")
        finished.append(a)

    with pytest.raises(ValueError):
        halves.in_halves(8, job)
    if TWO_CORES:
        assert finished == [4 if bad == "first" else 0]


def test_a_job_on_the_helper_that_splits_again_does_not_wait_for_itself():
    calls, inner = _recorder()

    def outer(a, b):
        halves.in_halves(b - a, inner)

    done = threading.Event()
    t = threading.Thread(target=lambda: (halves.in_halves(20, outer), done.set()), daemon=True)
    t.start()
    assert done.wait(30), "in_halves waited for itself"
    assert sum(b - a for a, b, _ in calls) == 20


@pytest.mark.parametrize("cores", [None, 1])
def test_a_machine_of_one_core_or_of_an_unknown_count_runs_all_here(cores, monkeypatch):
    """os.cpu_count() may be None (the count cannot be told): that is taken as one core, and
    one core runs job(0, n) in the calling thread alone."""
    monkeypatch.setattr(halves.os, "cpu_count", lambda: cores)
    calls, job = _recorder()
    halves.in_halves(64, job)
    assert calls == [(0, 64, threading.get_ident())]


def test_two_cores_split_at_the_middle(monkeypatch):
    monkeypatch.setattr(halves.os, "cpu_count", lambda: 2)
    for n, least in ((7, 2), (2, 2), (64, 64)):
        calls, job = _recorder()
        halves.in_halves(n, job, least=least)
        assert sorted((a, b) for a, b, _ in calls) == [(0, n // 2), (n // 2, n)]
    calls, job = _recorder()
    halves.in_halves(63, job, least=64)
    assert [(a, b) for a, b, _ in calls] == [(0, 63)]
