"""Elementwise work in two halves at once, on one helper thread that the nodes share.

A job ``job(a, b)`` computes the items [a, b) of something elementwise (rows of a picture,
blocks of pixels), so what an item holds does not depend on which thread computed it. Where
there are two cores, :func:`in_halves` runs the first half in the calling thread and the second
on the helper, made once per process: a new thread per call costs its creation and, in a
long-lived process such as the studio, a new stack's pages on every call.

Callers from several threads share the helper: their second halves wait for it in turn. A job
that the helper runs and that calls :func:`in_halves` again runs both halves itself (the helper
cannot wait for itself).
"""

from __future__ import annotations

import concurrent.futures
import os
import threading

_LOCK = threading.Lock()
_POOL: concurrent.futures.ThreadPoolExecutor | None = None
_HELPER: set[int] = set()  # the helper thread's ident, once it has run a job


def _pool() -> concurrent.futures.ThreadPoolExecutor:
    global _POOL
    with _LOCK:
        if _POOL is None:
            _POOL = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="halves")
        return _POOL


def _on_helper(job, a, b):
    _HELPER.add(threading.get_ident())
    job(a, b)


def in_halves(n: int, job, least: int = 2) -> None:
    """``job(0, n // 2)`` here and ``job(n // 2, n)`` on the helper thread, both done on return;
    ``job(0, n)`` here alone where there is one core, for fewer than ``least`` items, and on the
    helper itself. An error of either half is raised once both have stopped."""
    if (os.cpu_count() or 1) < 2 or n < max(2, least) or threading.get_ident() in _HELPER:
        job(0, n)
        return
    other = _pool().submit(_on_helper, job, n // 2, n)
    try:
        job(0, n // 2)
    finally:
        done = other.exception()
    if done is not None:
        raise done
