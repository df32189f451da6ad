"""The node's context: progress bars that report, close and cancel."""

from __future__ import annotations

import threading

import pytest

from graph.context import Cancelled, Context, _Watched


class _Bar:
    def __init__(self):
        self.updates, self.closed = [], 0

    def update(self, n=1):
        self.updates.append(n)

    def close(self):
        self.closed += 1


def test_a_watched_bar_reports_each_update_and_is_closed_when_its_block_ends():
    seen = []
    ctx = Context(node="relief", quiet=True, on_progress=lambda *a: seen.append(a))
    bar = _Bar()
    with _Watched(bar, ctx, 3) as watched:
        watched.update()
        watched.update(2)
    assert bar.updates == [1, 2] and bar.closed == 1
    assert seen == [("relief", 1, 3), ("relief", 3, 3)]


def test_a_watched_bar_is_closed_when_the_run_is_cancelled_inside_it():
    cancel = threading.Event()
    ctx = Context(node="relief", quiet=True, cancel=cancel)
    bar = _Bar()
    with pytest.raises(Cancelled):
        with _Watched(bar, ctx, 5) as watched:
            watched.update()
            cancel.set()
            watched.update()
    assert bar.closed == 1 and bar.updates == [1, 1]


def test_a_quiet_context_without_watchers_hands_out_a_silent_bar():
    bar = Context(quiet=True).progress(10, "solve")
    assert not isinstance(bar, _Watched)
    with bar as b:
        b.update(3)  # draws nothing, raises nothing
